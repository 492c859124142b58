//! `conemap fleet`: the fleet service in this process, until a signal
//! arrives: every vehicle's pass reports from Zenoh fused into one map,
//! served over HTTP (see the `fleet` crate).

use std::net::SocketAddr;
use std::path::PathBuf;

use crate::Error;
use ::fleet::service::{FleetConfig, Running, ZenohSettings, start};

/// `conemap fleet` arguments.
#[derive(Debug, clap::Args)]
pub struct FleetArgs {
    /// The fleet's TOML config (`fleet::service::FleetConfig`); without it the
    /// one-machine defaults, changed by the flags below.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where the map's snapshot and journal are kept.
    #[arg(long)]
    pub store: Option<PathBuf>,
    /// Where HTTP is served.
    #[arg(long)]
    pub http: Option<SocketAddr>,
    /// Zenoh endpoints to listen on (repeat for several), e.g. `tcp/0.0.0.0:7447`.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to, e.g. a router's `tcp/router.example:7447`.
    #[arg(long)]
    pub connect: Vec<String>,
}

/// Resolves when SIGINT or SIGTERM arrives.
async fn signalled() {
    match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        }
        Err(_) => {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// Run the fleet service until SIGINT or SIGTERM.
pub fn run(args: &FleetArgs) -> crate::Result<()> {
    let mut config = match &args.config {
        Some(path) => FleetConfig::from_file(path)?,
        None => FleetConfig::default(),
    };
    if let Some(store) = &args.store {
        config.store = store.clone();
    }
    if let Some(http) = args.http {
        config.http = http;
    }
    if !args.listen.is_empty() {
        config.zenoh.listen = args.listen.clone();
    }
    if !args.connect.is_empty() {
        config.zenoh.connect = args.connect.clone();
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|source| Error::Os { what: "starting tokio", source })?;
    runtime.block_on(async {
        let listen = config.zenoh.listen.join(", ");
        let store = config.store.display().to_string();
        let running = start(config, signalled()).await?;
        println!(
            "fleet: reports on zenoh {} (listening on {1}); store {store}; feeds http://{2}/wzdx and \
             http://{2}/wzdx/workzones, page http://{2}/",
            ::fleet::service::KEY_EXPR,
            listen,
            running.http,
        );
        Ok(running.task.await.map_err(Error::FleetTask)??)
    })
}

/// A fleet service in this process, on its own tokio runtime, taking
/// reports from Zenoh on a free localhost port: what `conemap run --serve`
/// and `conemap-lab fleet-sim` feed their vehicles' bridges into.
#[derive(Debug)]
pub struct LocalFleet {
    runtime: tokio::runtime::Runtime,
    stop: tokio::sync::oneshot::Sender<()>,
    running: Running,
    /// The Zenoh endpoint the bridges connect to.
    pub endpoint: String,
}

impl LocalFleet {
    /// Start one with its store in `store` (made afresh) serving HTTP on `http`.
    pub fn start(store: PathBuf, http: SocketAddr) -> crate::Result<Self> {
        let _ = std::fs::remove_dir_all(&store);
        let free_port = |source| Error::Os { what: "finding a free localhost port", source };
        let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map_err(free_port)?.port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let config = FleetConfig {
            store,
            http,
            zenoh: ZenohSettings { listen: vec![endpoint.clone()], ..ZenohSettings::default() },
            ..FleetConfig::default()
        };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .map_err(|source| Error::Os { what: "starting tokio", source })?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let running = runtime.block_on(start(config, async {
            let _ = stopped.await;
        }))?;
        Ok(Self { runtime, stop, running, endpoint })
    }

    /// Where it serves HTTP.
    pub fn http(&self) -> SocketAddr {
        self.running.http
    }

    /// What it serves now.
    pub fn served(&self) -> std::sync::Arc<::fleet::http::Served> {
        // A writer that panicked left the last state whole: it is replaced in one assignment.
        match self.running.shared.read() {
            Ok(s) => s.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    /// Serve until SIGINT or SIGTERM arrives.
    pub fn serve_until_signalled(&self) {
        self.runtime.block_on(signalled());
    }

    /// Stop it (its snapshot written).
    pub fn stop(self) -> crate::Result<()> {
        let _ = self.stop.send(());
        Ok(self.runtime.block_on(self.running.task).map_err(Error::FleetTask)??)
    }
}
