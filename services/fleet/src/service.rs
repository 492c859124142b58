//! The fleet service: every vehicle's pass reports from Zenoh into the
//! fleet map (journaled first, so that a restart loses nothing), and the
//! map served over HTTP.
//!
//! Vehicles publish each pass report as JSON under
//! `conemap/fleet/vehicle/<vehicle id>/pass` ([`KEY_EXPR`] subscribes to
//! all of them). A message that is not a report, or whose key names another
//! vehicle than the report does, is counted (`undecodable`) and dropped; a
//! report that fails its checks is counted by the map (`refused`).
//!
//! Once a closed report is journaled and synced to disk, the service says so
//! on `conemap/fleet/vehicle/<vehicle id>/ack` ([`ack_key`]) with an [`Ack`]:
//! a vehicle keeps resending a closed pass until then, so a pass closed
//! while the link was down, or lost on the way, still arrives.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, RwLock};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::error::{FleetError, ZenohError};
use crate::feed::FeedBuilder;
use crate::fusion::{FleetMap, FleetOptions};
use crate::http::{Health, LatencySummary, Served, Shared, router};
use crate::report::PassReport;
use crate::store::{Recovered, Store};

/// The key expression every vehicle's reports are published under.
pub const KEY_EXPR: &str = "conemap/fleet/vehicle/*/pass";

/// The key one vehicle publishes its reports under.
pub fn vehicle_key(vehicle: &str) -> String {
    format!("conemap/fleet/vehicle/{vehicle}/pass")
}

/// The key the fleet acknowledges one vehicle's closed passes under.
pub fn ack_key(vehicle: &str) -> String {
    format!("conemap/fleet/vehicle/{vehicle}/ack")
}

/// The fleet has kept (journaled and synced) every closed pass of the
/// vehicle up to `pass`: JSON under [`ack_key`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ack {
    /// The newest closed pass kept.
    pub pass: u64,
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
    pub fn config(&self) -> Result<zenoh::Config, ZenohError> {
        let mut c = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, key: &str, value: serde_json::Value| {
            c.insert_json5(key, &value.to_string()).map_err(|source| ZenohError::Setting {
                key: key.into(),
                value: value.to_string(),
                source,
            })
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
    pub fn from_file(path: &std::path::Path) -> Result<Self, FleetError> {
        let text = std::fs::read_to_string(path).map_err(formats::IoError::at("reading", path))?;
        toml::from_str(&text).map_err(|source| FleetError::Config { path: path.into(), source })
    }
}

fn default_snapshot_every() -> u64 {
    10_000
}

fn default_true() -> bool {
    true
}

/// The wall clock, Unix nanoseconds (0 before 1970).
pub fn now_unix_nanos() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The map, its store and its feed, and what the service counted.
struct Fleet {
    map: FleetMap,
    store: Store,
    builder: FeedBuilder,
    health: Health,
    /// Closed passes journaled since the last batch, to acknowledge once synced.
    acks: Vec<(String, u64)>,
    /// This batch's reports: when each arrived and its `end_unix_nanos`.
    batch: Vec<(Instant, u64)>,
    arrival_to_feed: hdrhistogram::Histogram<u64>,
    age_at_feed: hdrhistogram::Histogram<u64>,
}

impl Fleet {
    /// What the HTTP side serves now.
    fn served(&mut self) -> Result<Arc<Served>, FleetError> {
        let feed = self.builder.build(&self.map, now_unix_nanos())?;
        self.health.cones = feed.page.cones.len();
        self.health.version = self.map.version();
        self.health.counters = self.map.counters();
        Ok(Arc::new(Served { feed, health: self.health.clone() }))
    }

    fn publish(&mut self, shared: &Shared) -> Result<(), FleetError> {
        let now = now_unix_nanos();
        for (arrived, end) in self.batch.drain(..) {
            self.arrival_to_feed.saturating_record(arrived.elapsed().as_micros() as u64);
            self.age_at_feed.saturating_record(now.saturating_sub(end) / 1000);
        }
        self.health.arrival_to_feed_us = LatencySummary::of(&self.arrival_to_feed);
        self.health.age_at_feed_us = LatencySummary::of(&self.age_at_feed);
        let served = self.served()?;
        match shared.write() {
            Ok(mut s) => *s = served,
            Err(poisoned) => *poisoned.into_inner() = served,
        }
        Ok(())
    }

    /// Take one message from `key` into the map (the feed is published per batch).
    fn take(&mut self, key: &str, payload: &[u8], arrived: Instant) -> Result<(), FleetError> {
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
        self.batch.push((arrived, report.end_unix_nanos));
        if report.check().is_ok() {
            match self.store.record(&report) {
                Ok(()) if report.closed => self.acks.push((report.vehicle.clone(), report.pass)),
                Ok(()) => {}
                Err(e) => {
                    self.health.journal_failures += 1;
                    tracing::error!(error = %formats::Chain(&e), "cannot journal a report: it is mapped but a restart would lose it");
                }
            }
        }
        if let Err(e) = self.map.apply(&report) {
            tracing::warn!(vehicle = report.vehicle, pass = report.pass, error = %e, "report refused");
        }
        if self.store.wants_snapshot() {
            self.store.snapshot(&self.map)?;
        }
        Ok(())
    }
}

/// Tell each vehicle whose closed pass was journaled in this batch that it
/// is kept, once the journal is on disk. A failed sync or send acknowledges
/// nothing: the vehicle sends the pass again, which the map ignores as stale
/// and the journal keeps again.
async fn acknowledge(session: &zenoh::Session, fleet: &mut Fleet) {
    if fleet.acks.is_empty() {
        return;
    }
    if let Err(e) = fleet.store.sync() {
        fleet.health.journal_failures += 1;
        tracing::error!(error = %formats::Chain(&e), "cannot sync the journal: no pass acknowledged");
        fleet.acks.clear();
        return;
    }
    let mut newest: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    for (vehicle, pass) in fleet.acks.drain(..) {
        let n = newest.entry(vehicle).or_insert(pass);
        *n = (*n).max(pass);
    }
    for (vehicle, pass) in newest {
        let body = serde_json::to_vec(&Ack { pass }).unwrap_or_default();
        if let Err(e) = session.put(ack_key(&vehicle), body).await {
            fleet.health.ack_failures += 1;
            tracing::warn!(vehicle, pass, error = %e, "cannot acknowledge a pass: the vehicle will send it again");
        }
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
    pub task: tokio::task::JoinHandle<Result<(), FleetError>>,
}

/// Open the store, rebuild the map, and serve until `shutdown` resolves.
pub async fn start(
    config: FleetConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<Running, FleetError> {
    let (mut store, map, recovered): (Store, FleetMap, Recovered) = Store::open(&config.store, config.options)?;
    store.compact_every = config.snapshot_every.max(1);
    tracing::info!(?recovered, cones = map.cones().len(), "fleet map rebuilt");
    let builder = FeedBuilder::new(config.feed.clone(), config.validate_feed)?;
    let session = zenoh::open(config.zenoh.config()?).await.map_err(ZenohError::Open)?;
    let subscriber = session
        .declare_subscriber(KEY_EXPR)
        .await
        .map_err(|source| ZenohError::Subscribe { key: KEY_EXPR.into(), source })?;
    let bind = |source| FleetError::Bind { addr: config.http, source };
    let listener = tokio::net::TcpListener::bind(config.http).await.map_err(bind)?;
    let http = listener.local_addr().map_err(bind)?;
    // 1 us to an hour, 3 significant figures: a few tens of kilobytes, allocated once.
    let histogram = || hdrhistogram::Histogram::new_with_bounds(1, 3_600_000_000, 3);
    let mut fleet = Fleet {
        map,
        store,
        builder,
        health: Health { recovered, ..Health::default() },
        acks: Vec::new(),
        batch: Vec::with_capacity(MAX_BATCH),
        arrival_to_feed: histogram().map_err(FleetError::Histogram)?,
        age_at_feed: histogram().map_err(FleetError::Histogram)?,
    };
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
        let taken: Result<(), FleetError> = async {
            tokio::pin!(shutdown);
            loop {
                tokio::select! {
                    () = &mut shutdown => return Ok(()),
                    sample = subscriber.recv_async() => {
                        let Ok(sample) = sample else { return Ok(()) };
                        let arrived = Instant::now();
                        fleet.take(sample.key_expr().as_str(), &sample.payload().to_bytes(), arrived)?;
                        // What arrived meanwhile goes into the same feed: under load the
                        // feed is rebuilt once per batch, not once per message.
                        for _ in 1..MAX_BATCH {
                            let Ok(Some(sample)) = subscriber.try_recv() else { break };
                            fleet.take(sample.key_expr().as_str(), &sample.payload().to_bytes(), Instant::now())?;
                        }
                        fleet.health.last_update_to_feed_us = Some(arrived.elapsed().as_micros() as u64);
                        fleet.publish(&published)?;
                        acknowledge(&session, &mut fleet).await;
                    }
                }
            }
        }
        .await;
        let _ = stop_tx.send(true);
        // Everything is journaled; a snapshot now makes the next start quick.
        let saved = fleet.store.snapshot(&fleet.map).map_err(FleetError::from);
        let served = http_task.await.map_err(FleetError::ServerTask)?.map_err(FleetError::Serve);
        let closed = session.close().await.map_err(|e| FleetError::from(ZenohError::Close(e)));
        taken.and(saved).and(served).and(closed)
    });
    Ok(Running { http, shared, task })
}
