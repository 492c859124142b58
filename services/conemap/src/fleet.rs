//! `conemap fleet`: the fleet service in this process, until a signal
//! arrives: every vehicle's pass reports from Zenoh fused into one map,
//! served over HTTP (see the `fleet` crate).

use std::net::SocketAddr;
use std::path::PathBuf;

use ::fleet::service::{FleetConfig, start};
use anyhow::Context;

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

/// Run the fleet service until SIGINT or SIGTERM.
pub fn run(args: &FleetArgs) -> anyhow::Result<()> {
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
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting tokio")?;
    runtime.block_on(async {
        let listen = config.zenoh.listen.join(", ");
        let store = config.store.display().to_string();
        let running = start(config, async {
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
        })
        .await?;
        println!(
            "fleet: reports on zenoh {} (listening on {listen}); store {store}; feed http://{}/wzdx, page http://{}/",
            ::fleet::service::KEY_EXPR,
            running.http,
            running.http
        );
        running.task.await.context("the fleet service's task")?
    })
}
