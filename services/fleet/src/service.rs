//! The fleet service: every vehicle's pass reports from Zenoh into the
//! fleet map (journaled first, so that a restart loses nothing), and the
//! map served over HTTP.
//!
//! Vehicles publish each pass report as JSON under
//! `conemap/fleet/vehicle/<vehicle id>/pass` ([`KEY_EXPR`] subscribes to
//! all of them). A message that is not a report, or whose key names another
//! vehicle than the report does, is counted (`undecodable`) and dropped; a
//! report that fails its checks is counted by the map (`refused`).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, RwLock};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use crate::feed::FeedBuilder;
use crate::fusion::{FleetMap, FleetOptions};
use crate::http::{Health, Served, Shared, router};
use crate::report::PassReport;
use crate::store::{Recovered, Store};

/// The key expression every vehicle's reports are published under.
pub const KEY_EXPR: &str = "conemap/fleet/vehicle/*/pass";

/// The key one vehicle publishes its reports under.
pub fn vehicle_key(vehicle: &str) -> String {
    format!("conemap/fleet/vehicle/{vehicle}/pass")
}

/// Zenoh endpoints and scouting, for the fleet and for the vehicles.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSettings {
    /// `peer`, `client` or `router`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (a router, or the fleet), retried for ever.
    pub connect: Vec<String>,
    /// Find peers by UDP multicast on the local network.
    pub multicast_scouting: bool,
}

impl Default for ZenohSettings {
    fn default() -> Self {
        Self { mode: "peer".into(), listen: Vec::new(), connect: Vec::new(), multicast_scouting: false }
    }
}

impl ZenohSettings {
    /// The Zenoh configuration.
    pub fn config(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, key: &str, value: serde_json::Value| {
            c.insert_json5(key, &value.to_string()).map_err(|e| anyhow::anyhow!("zenoh setting {key} = {value}: {e}"))
        };
        set(&mut c, "mode", serde_json::json!(self.mode))?;
        set(&mut c, "listen/endpoints", serde_json::json!(self.listen))?;
        set(&mut c, "connect/endpoints", serde_json::json!(self.connect))?;
        // Keep trying: a vehicle without network goes on and connects when it can.
        set(&mut c, "connect/timeout_ms", serde_json::json!(-1))?;
        set(&mut c, "connect/exit_on_failure", serde_json::json!(false))?;
        set(&mut c, "scouting/multicast/enabled", serde_json::json!(self.multicast_scouting))?;
        Ok(c)
    }
}

/// The fleet service's settings (`[fleet]` of its TOML file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetConfig {
    /// Where the map's snapshot and journal are kept.
    pub store: PathBuf,
    /// Where HTTP is served.
    pub http: SocketAddr,
    /// Zenoh.
    #[serde(default)]
    pub zenoh: ZenohSettings,
    /// Who publishes the feed.
    pub feed: wzdx::FeedSettings,
    /// Association, fusion and retirement.
    #[serde(default)]
    pub options: FleetOptions,
    /// Reports between snapshots.
    #[serde(default = "default_snapshot_every")]
    pub snapshot_every: u64,
    /// Check every feed against the bundled WZDx schemas before serving it.
    #[serde(default = "default_true")]
    pub validate_feed: bool,
}

impl Default for FleetConfig {
    /// One machine: the store under `out/fleet`, HTTP on `127.0.0.1:8080`,
    /// Zenoh listening on every interface's port 7447.
    fn default() -> Self {
        Self {
            store: PathBuf::from("out/fleet"),
            http: SocketAddr::from(([127, 0, 0, 1], 8080)),
            zenoh: ZenohSettings { listen: vec!["tcp/0.0.0.0:7447".into()], ..ZenohSettings::default() },
            feed: wzdx::FeedSettings {
                publisher: "conemap fleet".into(),
                data_source_id: "3b9d0f6e-5c1a-4f27-8e4d-7a2c9b1e0f53".into(),
                organization_name: "conemap".into(),
                road_names: Vec::new(),
            },
            options: FleetOptions::default(),
            snapshot_every: default_snapshot_every(),
            validate_feed: true,
        }
    }
}

impl FleetConfig {
    /// Read a TOML file; an unknown key or a bad value is named with its place.
    pub fn from_file(path: &std::path::Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("{} is not a fleet config", path.display()))
    }
}

fn default_snapshot_every() -> u64 {
    10_000
}

fn default_true() -> bool {
    true
}

fn now_unix_nanos() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The map, its store and its feed, and what the service counted.
struct Fleet {
    map: FleetMap,
    store: Store,
    builder: FeedBuilder,
    health: Health,
}

impl Fleet {
    /// What the HTTP side serves now.
    fn served(&mut self) -> anyhow::Result<Arc<Served>> {
        let feed = self.builder.build(&self.map, now_unix_nanos())?;
        self.health.cones = feed.page.cones.len();
        self.health.version = self.map.version();
        self.health.counters = self.map.counters();
        Ok(Arc::new(Served { feed, health: self.health.clone() }))
    }

    fn publish(&mut self, shared: &Shared) -> anyhow::Result<()> {
        let served = self.served()?;
        match shared.write() {
            Ok(mut s) => *s = served,
            Err(poisoned) => *poisoned.into_inner() = served,
        }
        Ok(())
    }

    /// Take one message from `key` into the map (the feed is published per batch).
    fn take(&mut self, key: &str, payload: &[u8]) -> anyhow::Result<()> {
        let report = match serde_json::from_slice::<PassReport>(payload) {
            Ok(r) if key == vehicle_key(&r.vehicle) => r,
            Ok(r) => {
                self.health.undecodable += 1;
                tracing::warn!(key, vehicle = r.vehicle, "a report under another vehicle's key: dropped");
                return Ok(());
            }
            Err(e) => {
                self.health.undecodable += 1;
                tracing::warn!(key, error = %e, "not a pass report: dropped");
                return Ok(());
            }
        };
        if report.check().is_ok()
            && let Err(e) = self.store.record(&report)
        {
            self.health.journal_failures += 1;
            tracing::error!(error = %format!("{e:#}"), "cannot journal a report: it is mapped but a restart would lose it");
        }
        if let Err(e) = self.map.apply(&report) {
            tracing::warn!(vehicle = report.vehicle, pass = report.pass, error = %e, "report refused");
        }
        if self.store.wants_snapshot() {
            self.store.snapshot(&self.map).context("writing the fleet snapshot")?;
        }
        Ok(())
    }
}

/// The most messages taken into the map before its feed is published again.
const MAX_BATCH: usize = 256;

/// A running fleet service.
#[derive(Debug)]
pub struct Running {
    /// The HTTP address it serves on (the port the OS chose for port 0).
    pub http: SocketAddr,
    /// What it serves.
    pub shared: Shared,
    /// Ends with the service.
    pub task: tokio::task::JoinHandle<anyhow::Result<()>>,
}

/// Open the store, rebuild the map, and serve until `shutdown` resolves.
pub async fn start(
    config: FleetConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<Running> {
    let (mut store, map, recovered): (Store, FleetMap, Recovered) = Store::open(&config.store, config.options)?;
    store.compact_every = config.snapshot_every.max(1);
    tracing::info!(?recovered, cones = map.cones().len(), "fleet map rebuilt");
    let builder = FeedBuilder::new(config.feed.clone(), config.validate_feed)?;
    let session = zenoh::open(config.zenoh.config()?).await.map_err(|e| anyhow::anyhow!("opening zenoh: {e}"))?;
    let subscriber =
        session.declare_subscriber(KEY_EXPR).await.map_err(|e| anyhow::anyhow!("subscribing to {KEY_EXPR}: {e}"))?;
    let listener = tokio::net::TcpListener::bind(config.http)
        .await
        .with_context(|| format!("binding the HTTP address {}", config.http))?;
    let http = listener.local_addr()?;
    let mut fleet = Fleet { map, store, builder, health: Health { recovered, ..Health::default() } };
    let shared: Shared = Arc::new(RwLock::new(fleet.served()?));
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    let app = router(shared.clone());
    let http_task = tokio::spawn(async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = stop_rx.wait_for(|stopped| *stopped).await;
            })
            .await
    });
    let published = shared.clone();
    let task = tokio::spawn(async move {
        let taken: anyhow::Result<()> = async {
            tokio::pin!(shutdown);
            loop {
                tokio::select! {
                    () = &mut shutdown => return Ok(()),
                    sample = subscriber.recv_async() => {
                        let Ok(sample) = sample else { return Ok(()) };
                        let arrived = Instant::now();
                        fleet.take(sample.key_expr().as_str(), &sample.payload().to_bytes())?;
                        // What arrived meanwhile goes into the same feed: under load the
                        // feed is rebuilt once per batch, not once per message.
                        for _ in 1..MAX_BATCH {
                            let Ok(Some(sample)) = subscriber.try_recv() else { break };
                            fleet.take(sample.key_expr().as_str(), &sample.payload().to_bytes())?;
                        }
                        fleet.health.last_update_to_feed_us = Some(arrived.elapsed().as_micros() as u64);
                        fleet.publish(&published)?;
                    }
                }
            }
        }
        .await;
        let _ = stop_tx.send(true);
        // Everything is journaled; a snapshot now makes the next start quick.
        let saved = fleet.store.snapshot(&fleet.map);
        let served = http_task.await.context("the HTTP server's task")?.context("serving HTTP");
        let closed = session.close().await.map_err(|e| anyhow::anyhow!("closing zenoh: {e}"));
        taken.and(saved).and(served).and(closed)
    });
    Ok(Running { http, shared, task })
}
