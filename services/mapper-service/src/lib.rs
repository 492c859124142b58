//! The mapper service: denoised bins in, the map out after every bin (cone
//! estimates with covariance, the work-zone polygon) on iceoryx2, a WZDx
//! v4.2 device feed on disk, and the pipeline's latency measured from the
//! stamps every bin carries.

pub mod journal;
pub mod online;
pub mod range_log;
pub mod snapshot;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};

use ipc_types::{DenoisedBin, MapState, Stage, cone_status, topics};
use runtime::config::CommonConfig;
use runtime::{Flow, Metrics, Publisher, ServiceReport, Subscriber, Task};
use serde::{Deserialize, Serialize};

use crate::online::OnlineMap;

/// The mapper service's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapperServiceConfig {
    /// Instance, subscribers to wait for on the map topic, report.
    #[serde(flatten)]
    pub common: CommonConfig,
    /// Write the WZDx device feed here on every update (coalesced under load; the last map is always written).
    pub wzdx: Option<PathBuf>,
    /// Who publishes the feed.
    pub feed: wzdx::FeedSettings,
    /// Write the final map (JSON) here when stopping.
    pub map_out: Option<PathBuf>,
    /// Write the latency histogram summary (JSON) here when stopping.
    pub latency_out: Option<PathBuf>,
    /// Record every range the mapper is given here (CSV, [`range_log`]).
    pub ranges_out: Option<PathBuf>,
    /// Journal every bin here ([`journal`]): a mapper started again with
    /// the same journal rebuilds its map from it and goes on. The launcher
    /// puts it in `OUT/state/` and removes it when a new run starts.
    pub journal: Option<PathBuf>,
    /// Once the journal holds this many bytes, the mapper's state is saved
    /// as a snapshot beside it ([`snapshot`]) and the journal starts over:
    /// the journal stays under about this size and a restart replays at most
    /// this much (0: never; about 16 MB is an hour of driving). Not while
    /// the ranges are recorded (`ranges_out`: the record is rebuilt from
    /// the whole journal).
    pub journal_compact_bytes: u64,
    /// Antenna heights of the tag and the cones (the slant-range model).
    pub heights: online::Heights,
    /// The cone solver's settings, `loss` among them (default: Huber, see
    /// [`default_solver`]).
    pub solver: mapper::SolverOptions,
    /// Which ranges fix a cone: `best-fit` (the default: both the denoised
    /// and the raw ranges, the better-fitting kept) or `denoised`.
    pub ranges: online::Ranges,
    /// `best-fit`: the raw ranges' fit is kept where their robust residual
    /// scale is at most this times the denoised ranges' ([`DEFAULT_BEST_FIT_MARGIN`]).
    pub best_fit_margin: f64,
    /// A fit is published once its mirror image across the tag path fits
    /// the ranges worse by at least this, in units of their noise (a
    /// chi-square difference); below it the cone is held back as
    /// `side_unknown` ([`online::DEFAULT_SIDE_MIN_CHI2`]; 0: no gate).
    pub side_min_chi2: f64,
    /// A retired cone's ranges are let go into a prior, which a second
    /// pass solves its own ranges with. How far from where a prior was
    /// expanded its quadratic is trusted, metres; an update that ends
    /// further solves every pass's kept ranges together
    /// ([`online::DEFAULT_PRIOR_TRUST_M`]).
    pub prior_trust_m: f64,
    /// Check both feeds against the bundled official WZDx v4.2 schemas
    /// before every write (the default); a feed that fails is not written
    /// (the last good one stays) and is counted (`wzdx_feeds_invalid`).
    pub validate_feeds: bool,
}

impl Default for MapperServiceConfig {
    fn default() -> Self {
        Self {
            common: CommonConfig::default(),
            wzdx: None,
            feed: wzdx::FeedSettings {
                publisher: "conemap".into(),
                data_source_id: "6f0e4c1a-2b7d-4e35-9a64-5c0f3e8b7d21".into(),
                organization_name: "conemap".into(),
                road_names: Vec::new(),
            },
            map_out: None,
            latency_out: None,
            ranges_out: None,
            journal: None,
            journal_compact_bytes: DEFAULT_JOURNAL_COMPACT_BYTES,
            heights: online::Heights::default(),
            solver: default_solver(),
            ranges: online::Ranges::BestFit,
            best_fit_margin: DEFAULT_BEST_FIT_MARGIN,
            side_min_chi2: online::DEFAULT_SIDE_MIN_CHI2,
            prior_trust_m: online::DEFAULT_PRIOR_TRUST_M,
            validate_feeds: true,
        }
    }
}

/// The journal's default cap before a snapshot: 16 MiB, about an hour of
/// driving at 0.1 s bins, replayed in seconds.
pub const DEFAULT_JOURNAL_COMPACT_BYTES: u64 = 16 << 20;

/// `best-fit`'s default margin: the raw fit must lie at least 10 % closer to
/// its ranges than the denoised fit to theirs to be kept. Chosen on 20
/// held-out sites that the evaluation does not score (layouts 1000060 to
/// 1000079): margins of 0.7-0.95 gave median cone errors of 0.070-0.077 m,
/// 1.0 gave 0.083 m, raw ranges alone 0.169 m (docs/evaluation.md).
pub const DEFAULT_BEST_FIT_MARGIN: f64 = 0.9;

/// A mapper setting outside its range, named with its value and what it must be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value} must be {must}")]
pub struct SettingError {
    /// The setting's key.
    pub key: &'static str,
    /// What it was given.
    pub value: f64,
    /// What it must be.
    pub must: &'static str,
}

/// The mapper's own flags: how it solves the cones, over its config. The
/// mapper binary and `conemap run` flatten this one struct in (as a viewer's
/// flags come from rerun's `RerunArgs`), so that both take the same flags,
/// named and documented once.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct MapperArgs {
    /// The cone solver's loss: squared (least squares), huber or cauchy
    /// (robust, scale estimated from the residuals).
    #[arg(long)]
    pub loss: Option<mapper::Loss>,
    /// Which ranges fix the cones: best-fit (each cone solved from the
    /// denoised and from the raw ranges, the fit whose ranges lie closer
    /// kept; with `--method raw` the two are one), best-fit-held (best-fit
    /// that holds a kept raw fit until the denoised one is better by the
    /// margin), or denoised. Default: the mapper's.
    #[arg(long)]
    pub ranges: Option<online::Ranges>,
    /// best-fit: the raw ranges' fit is kept where their residual scale is at
    /// most this times the denoised ranges' (default 0.9).
    #[arg(long)]
    pub best_fit_margin: Option<f64>,
    /// A cone is published once its mirror image across the tag path fits
    /// the ranges worse by at least this (a chi-square difference in units
    /// of their noise); until then it is held back as `side_unknown` (a
    /// single straight pass cannot tell the two sides of the road apart).
    /// 0: publish every fit. Default: the mapper's (25).
    #[arg(long)]
    pub side_min_chi2: Option<f64>,
    /// Height of the vehicle's UWB tag antenna above the ground, metres.
    #[arg(long)]
    pub tag_height_m: Option<f64>,
    /// Height of the cones' UWB antennas above the ground, metres
    /// (per-cone heights: `[mapper.heights.cones_m]` in the config).
    #[arg(long)]
    pub cone_height_m: Option<f64>,
}

impl MapperArgs {
    /// Put the flags given over `config` (the checks come when it is used).
    pub fn apply(&self, config: &mut MapperServiceConfig) {
        if let Some(loss) = self.loss {
            config.solver = config.solver.with_loss(loss);
        }
        if let Some(ranges) = self.ranges {
            config.ranges = ranges;
        }
        if let Some(margin) = self.best_fit_margin {
            config.best_fit_margin = margin;
        }
        if let Some(v) = self.side_min_chi2 {
            config.side_min_chi2 = v;
        }
        if let Some(h) = self.tag_height_m {
            config.heights.tag_m = h;
        }
        if let Some(h) = self.cone_height_m {
            config.heights.cone_m = h;
        }
    }
}

/// `best_fit_margin` finite and within 0..=10, or why not.
pub fn check_best_fit_margin(v: f64) -> Result<(), SettingError> {
    if v.is_finite() && (0.0..=10.0).contains(&v) {
        Ok(())
    } else {
        Err(SettingError { key: "best_fit_margin", value: v, must: "a ratio within 0..=10" })
    }
}

/// `side_min_chi2` finite and at least 0, or why not.
pub fn check_side_min_chi2(v: f64) -> Result<(), SettingError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SettingError { key: "side_min_chi2", value: v, must: "a finite chi-square difference, at least 0" })
    }
}

/// `prior_trust_m` finite and at least 0, or why not.
pub fn check_prior_trust_m(v: f64) -> Result<(), SettingError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SettingError { key: "prior_trust_m", value: v, must: "a finite distance in metres, at least 0" })
    }
}

/// What stops the mapper service, or one of its files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapperServiceError {
    /// A setting is out of its range.
    #[error(transparent)]
    Setting(#[from] SettingError),
    /// The antenna heights are unusable.
    #[error("[mapper] heights: {0}")]
    Heights(String),
    /// A file could not be created, read, written or cut.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// The journal could not be read back.
    #[error("reading the journal {path} at byte {byte}")]
    JournalRead {
        /// The journal.
        path: PathBuf,
        /// Where the read failed.
        byte: u64,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The mapper snapshot does not encode.
    #[error("encoding the mapper snapshot")]
    SnapshotEncode(#[source] postcard::Error),
    /// The mapper snapshot could not be written whole.
    #[error("writing the mapper snapshot")]
    SnapshotWrite(#[from] formats::staged::AtomicWriteError),
    /// The file is not a mapper snapshot of this format.
    #[error("{path} is not a mapper snapshot (its first bytes are not {:?})", snapshot::MAGIC)]
    NotASnapshot {
        /// The file.
        path: PathBuf,
    },
    /// The file starts as a mapper snapshot but does not decode as one.
    #[error("{path} does not decode as a mapper snapshot")]
    SnapshotDecode {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: postcard::Error,
    },
    /// The snapshot does not fit this mapper.
    #[error("restoring {path}: the mapper snapshot does not fit this mapper")]
    Restore {
        /// The snapshot.
        path: PathBuf,
        /// Why.
        #[source]
        source: online::RestoreError,
    },
    /// A row of a range record does not read.
    #[error("{path}: not a range record")]
    RangeRecord {
        /// The file.
        path: PathBuf,
        /// What and where.
        #[source]
        source: csv::Error,
    },
    /// The bundled WZDx schemas do not load.
    #[error(transparent)]
    Schemas(#[from] wzdx::SchemaError),
    /// The thread that writes the WZDx feeds failed.
    #[error("the WZDx writer thread {0}")]
    FeedWriter(&'static str),
    /// A JSON output does not encode.
    #[error("encoding {path}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The runtime failed (a topic, a node, a setting of every stage, the report).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
}

/// A feed that cannot be published as it is.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    /// It does not serialise to JSON.
    #[error("the {what} does not serialise: {source}")]
    Encode {
        /// Which feed.
        what: &'static str,
        /// Why.
        source: serde_json::Error,
    },
    /// It fails its official schema.
    #[error("the {what} fails its schema: {}", .errors.join("; "))]
    Schema {
        /// Which feed.
        what: &'static str,
        /// The schema's complaints.
        errors: Vec<String>,
    },
}

/// The live mapper's solver: the paper's weighted Gauss-Newton under a Huber
/// loss (scale from the residuals). Raw ranges carry NLOS bursts that a
/// least-squares fit follows; on the simulated field drive (seeds 7 and 11,
/// raw ranges) Huber lowered the mean cone error from 0.62/0.58 m to
/// 0.50/0.51 m, and on clean ranges it agrees with least squares (tested in
/// `mapper`). `loss = "squared"` gives the paper's solver.
pub fn default_solver() -> mapper::SolverOptions {
    mapper::SolverOptions::default().with_loss(mapper::Loss::Huber)
}

/// One cone of the final map file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappedCone {
    /// Radio id.
    pub anchor_id: u32,
    /// `pending`, `localised`, `failed` or `side_unknown` (a fit held back:
    /// its mirror image across the tag path fits about as well).
    pub status: String,
    /// East/north metres in the map frame.
    pub position_m: [f64; 2],
    /// WGS84 degrees.
    pub lat_lon_deg: [f64; 2],
    /// Row-major 2x2, m^2.
    pub covariance_m2: [f64; 4],
    /// Observations the estimate rests on.
    pub observations: u32,
    /// How much worse the fit's mirror image across the tag path fits its
    /// ranges, in units of their noise ([`online::OnlineMap::mirror_tests`]):
    /// near 0, a single straight pass that cannot tell the two sides apart.
    /// `None` before a fit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror_delta_chi2: Option<f64>,
}

/// The final map file: what a replay must reproduce bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapFile {
    /// Bins mapped.
    pub bins: u64,
    /// Frame origin `[lat, lon]` degrees.
    pub origin_lat_lon_deg: [f64; 2],
    /// Every cone seen.
    pub cones: Vec<MappedCone>,
    /// Work-zone polygon, east/north metres.
    pub polygon_m: Vec<[f64; 2]>,
    /// Hash of every map state published, in order (stamps and sequence
    /// numbers left out): equal digests mean equal map timelines.
    pub timeline_digest: String,
    /// `best-fit` ranges: each cone's last choice between its raw and denoised fits.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fits: Vec<online::FitChoice>,
    /// The work zones of the published cones ([`wzdx::zones::zones`]).
    #[serde(default)]
    pub zones: Vec<wzdx::zones::MappedZone>,
}

fn status_name(s: u8) -> &'static str {
    match s {
        cone_status::LOCALISED => "localised",
        cone_status::FAILED => "failed",
        cone_status::SIDE_UNKNOWN => "side_unknown",
        _ => "pending",
    }
}

/// The timeline digest after a map whose state is `state` and whose
/// content digest is `content` ([`OnlineMap::content_digest`]), from the
/// digest before it: XXH3-64 of the digest before, the bin index, the
/// bin's sensor time and the content digest, each a little-endian u64.
fn chain_digest(before: u64, state: &MapState, content: u64) -> u64 {
    let mut b = [0u8; 32];
    for (k, v) in [before, state.bin_index, state.header.t_sensor_nanos, content].into_iter().enumerate() {
        b[8 * k..8 * k + 8].copy_from_slice(&v.to_le_bytes());
    }
    xxhash_rust::xxh3::xxh3_64(&b)
}

/// The final map file of `state`.
pub fn map_file(map: &OnlineMap, bins: u64, digest: u64) -> MapFile {
    let (state, mirror) = (map.state(), map.mirror_tests());
    MapFile {
        bins,
        origin_lat_lon_deg: [state.origin.lat_deg, state.origin.lon_deg],
        cones: state
            .cones()
            .iter()
            .map(|c| MappedCone {
                anchor_id: c.anchor_id,
                status: status_name(c.status).into(),
                position_m: c.position_m,
                lat_lon_deg: c.lat_lon_deg,
                covariance_m2: c.covariance_m2,
                observations: c.observations,
                mirror_delta_chi2: mirror.get(&c.anchor_id).copied(),
            })
            .collect(),
        polygon_m: state.polygon().to_vec(),
        timeline_digest: format!("{digest:016x}"),
        fits: map.fit_choices(),
        zones: wzdx::zones::zones(&map.zone_cones()),
    }
}

/// The WZDx cones of a map: localised (or last-fixed) cones only, not those
/// whose side of the path is not known yet.
pub fn feed_cones(state: &MapState) -> Vec<wzdx::Cone> {
    state
        .cones()
        .iter()
        .filter(|c| cone_status::published(c.status))
        .map(|c| wzdx::Cone {
            anchor_id: c.anchor_id,
            lat_deg: c.lat_lon_deg[0],
            lon_deg: c.lat_lon_deg[1],
            std_m: Some(wzdx::horizontal_sd_m([c.covariance_m2[0], c.covariance_m2[1], c.covariance_m2[3]])),
        })
        .collect()
}

/// Writes the feed off the real-time path: the loop hands over the newest
/// map and goes on; the writer takes whatever is newest when it is free.
/// The newest map not yet written, and whether the writer should stop.
type FeedSlot = Arc<(Mutex<(Option<(MapState, Arc<Vec<wzdx::zones::MappedZone>>)>, bool)>, Condvar)>;

/// The work zone feed's file: `wzdx-workzones.geojson` beside the device feed at `device`.
pub fn work_zone_feed_path(device: &std::path::Path) -> PathBuf {
    device.with_file_name("wzdx-workzones.geojson")
}

/// Zones are made again every this many bins (a second), not every bin:
/// they change as cones are published, not with every range.
pub const ZONES_EVERY_BINS: u64 = 10;

/// When the feed writer first and last saw each zone's cones ranged.
#[derive(Debug, Default)]
struct ZoneClock {
    /// Per radio id: observations at the last write.
    observations: std::collections::BTreeMap<u32, u32>,
    /// Per radio id: when its observations last grew, Unix nanoseconds.
    ranged_at: std::collections::BTreeMap<u32, u64>,
    /// Per zone key: when it was first written.
    first_seen: std::collections::BTreeMap<u32, u64>,
}

impl ZoneClock {
    /// The WZDx zones of `zones` over `state` at `now`.
    fn zones(&mut self, state: &MapState, zones: &[wzdx::zones::MappedZone], now: u64) -> Vec<wzdx::Zone> {
        for c in state.cones() {
            if self.observations.insert(c.anchor_id, c.observations) != Some(c.observations) {
                self.ranged_at.insert(c.anchor_id, now);
            }
        }
        let at: std::collections::BTreeMap<u32, [f64; 2]> = state
            .cones()
            .iter()
            .filter(|c| cone_status::published(c.status))
            .map(|c| (c.anchor_id, c.lat_lon_deg))
            .collect();
        zones
            .iter()
            .map(|z| {
                let first = *self.first_seen.entry(z.key_anchor_id).or_insert(now);
                let last = z.anchor_ids.iter().filter_map(|id| self.ranged_at.get(id)).copied().max().unwrap_or(now);
                wzdx::Zone {
                    key_anchor_id: z.key_anchor_id,
                    cones: z.anchor_ids.iter().filter_map(|id| at.get(id).map(|p| (*id, p[0], p[1]))).collect(),
                    direction: z.heading_deg.map_or(wzdx::Direction::Unknown, wzdx::Direction::from_heading_deg),
                    vehicle_impact: z.impact,
                    first_seen_unix_nanos: first,
                    last_seen_unix_nanos: last.max(first),
                }
            })
            .filter(|z| !z.cones.is_empty())
            .collect()
    }
}

/// The feeds are written at most this often (the newest map each time,
/// and the last one at the end): a feed that consumers poll every few
/// seconds gains nothing from more, and a drive replayed as fast as it
/// goes wrote, and checked against the schemas, 260 a second on a core the
/// pipeline needs.
const FEED_WRITE_EVERY: std::time::Duration = std::time::Duration::from_millis(100);

/// Wait out what is left of [`FEED_WRITE_EVERY`] since `last`, then mark now.
fn pace(last: &mut std::time::Instant) {
    if let Some(left) = FEED_WRITE_EVERY.checked_sub(last.elapsed()) {
        std::thread::sleep(left);
    }
    *last = std::time::Instant::now();
}

struct FeedWriter {
    slot: FeedSlot,
    thread: Option<std::thread::JoinHandle<Result<FeedsWritten, MapperServiceError>>>,
}

/// What the feed writer did.
#[derive(Debug, Clone, Copy, Default)]
struct FeedsWritten {
    written: u64,
    /// Writes that failed (a full disk, a directory gone): each is logged,
    /// and the writer goes on with the next map.
    failed: u64,
    /// Feeds checked against the schemas before their write.
    validated: u64,
    /// Feeds that failed the schemas: not written, logged.
    invalid: u64,
}

/// The bundled official schemas of the device feed and of the work zone feed.
struct FeedSchemas {
    device: wzdx::Validator,
    work_zones: wzdx::Validator,
}

impl FeedSchemas {
    fn load() -> Result<Self, MapperServiceError> {
        Ok(Self { device: wzdx::Validator::new()?, work_zones: wzdx::Validator::work_zone_feed()? })
    }

    /// Both feeds against their schemas: what fails, named.
    fn check(&self, device: &impl Serialize, work_zones: &impl Serialize) -> Result<(), FeedError> {
        check_feed(&self.device, device, "device feed")?;
        check_feed(&self.work_zones, work_zones, "work zone feed")
    }
}

/// `feed` (the `what`) against `validator`'s schema.
fn check_feed(validator: &wzdx::Validator, feed: &impl Serialize, what: &'static str) -> Result<(), FeedError> {
    let value = serde_json::to_value(feed).map_err(|source| FeedError::Encode { what, source })?;
    validator.validate(&value).map_err(|errors| FeedError::Schema { what, errors })
}

impl FeedWriter {
    /// With `validate`, each feed is checked against the bundled schemas
    /// before it is written ([`MapperServiceConfig::validate_feeds`]).
    fn start(path: PathBuf, settings: wzdx::FeedSettings, validate: bool) -> Self {
        let slot: FeedSlot = Arc::new((Mutex::new((None, false)), Condvar::new()));
        let shared = Arc::clone(&slot);
        let thread = std::thread::spawn(move || -> Result<FeedsWritten, MapperServiceError> {
            let (lock, ready) = &*shared;
            let mut counts = FeedsWritten::default();
            let schemas = validate.then(FeedSchemas::load).transpose()?;
            let mut last_write = std::time::Instant::now();
            let zones_path = work_zone_feed_path(&path);
            let mut clock = ZoneClock::default();
            loop {
                let (state, done) = {
                    let mut guard =
                        lock.lock().map_err(|_| MapperServiceError::FeedWriter("found its lock poisoned"))?;
                    while guard.0.is_none() && !guard.1 {
                        guard =
                            ready.wait(guard).map_err(|_| MapperServiceError::FeedWriter("found its lock poisoned"))?;
                    }
                    (guard.0.take(), guard.1)
                };
                if let Some((state, zones)) = state {
                    let now = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map(|d| d.as_nanos() as u64)
                        .unwrap_or(0);
                    // Each cone names its zone's road event; the zones are their own feed.
                    let zones = clock.zones(&state, &zones, now);
                    let road_events: std::collections::BTreeMap<u32, String> = zones
                        .iter()
                        .flat_map(|z| {
                            let id = wzdx::road_event_id(&settings.data_source_id, z.key_anchor_id);
                            z.cones.iter().map(move |c| (c.0, id.clone()))
                        })
                        .collect();
                    let feed = wzdx::device_feed_in_zones(&settings, &feed_cones(&state), &road_events, now);
                    let zone_feed = wzdx::work_zone_feed(&settings, &zones, now);
                    if let Some(schemas) = &schemas {
                        if let Err(problem) = schemas.check(&feed, &zone_feed) {
                            counts.invalid += 1;
                            if runtime::worth_logging(counts.invalid) {
                                tracing::error!(%problem, invalid = counts.invalid, "WZDx feeds not written: the last valid ones stay");
                            }
                            if done {
                                return Ok(counts);
                            }
                            pace(&mut last_write);
                            continue;
                        }
                        counts.validated += 1;
                    }
                    let written =
                        wzdx::write_atomic(&path, &feed).and_then(|()| wzdx::write_atomic(&zones_path, &zone_feed));
                    match written {
                        Ok(()) => counts.written += 1,
                        Err(e) => {
                            counts.failed += 1;
                            // Every failure at first, then one in a hundred: a full disk must not flood the log.
                            if counts.failed <= 10 || counts.failed.is_multiple_of(100) {
                                tracing::error!(path = %path.display(), error = %e, failed = counts.failed, "WZDx feed not written; the next map will be tried");
                            }
                        }
                    }
                    if !done {
                        pace(&mut last_write);
                    }
                }
                if done {
                    return Ok(counts);
                }
            }
        });
        Self { slot, thread: Some(thread) }
    }

    fn offer(&self, state: &MapState, zones: &Arc<Vec<wzdx::zones::MappedZone>>) {
        let (lock, ready) = &*self.slot;
        if let Ok(mut guard) = lock.lock() {
            guard.0 = Some((*state, Arc::clone(zones)));
            ready.notify_one();
        }
    }

    fn finish(mut self) -> Result<FeedsWritten, MapperServiceError> {
        let (lock, ready) = &*self.slot;
        if let Ok(mut guard) = lock.lock() {
            guard.1 = true;
            ready.notify_one();
        }
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(MapperServiceError::FeedWriter("panicked")),
            None => Ok(FeedsWritten::default()),
        }
    }
}

/// Latency spans measured from each bin's stamps, by name.
const SPANS: [&str; 6] = [
    "end_to_end_bin_close_to_map_sent",
    "binner_close_to_send",
    "ipc_hop_binner_to_denoiser",
    "denoiser_step",
    "ipc_hop_denoiser_to_mapper",
    "mapper_update",
];

/// Record the [`SPANS`] of `bin`, whose map went out at `map_sent_nanos`.
fn record_spans(metrics: &mut Metrics, bin: &DenoisedBin, map_sent_nanos: u64) {
    let h = &bin.bin.header;
    let b = h.stamp(Stage::Binner);
    let d = h.stamp(Stage::Denoiser);
    let m = h.stamp(Stage::Mapper);
    let pairs = [
        (b.received_mono_nanos, map_sent_nanos),
        (b.received_mono_nanos, b.sent_mono_nanos),
        (b.sent_mono_nanos, d.received_mono_nanos),
        (d.received_mono_nanos, d.sent_mono_nanos),
        (d.sent_mono_nanos, m.received_mono_nanos),
        (m.received_mono_nanos, map_sent_nanos),
    ];
    for (name, (from, to)) in SPANS.into_iter().zip(pairs) {
        metrics.histogram(name).record_span(from, to);
    }
}

/// The mapper's update time in the drive's first hour and in its latest,
/// by sensor time: a cost per bin that grows with hours driven shows as a
/// last hour slower than the first.
#[derive(Debug, Default)]
struct DriveHours {
    /// Sensor time of the first bin, ns.
    start_nanos: Option<u64>,
    /// The hour (from the first bin) of the latest bin.
    hour: u64,
    first: runtime::LatencyHistogram,
    last: runtime::LatencyHistogram,
}

impl DriveHours {
    const HOUR_NANOS: u64 = 3_600_000_000_000;

    /// Record an update from `from_nanos` to `to_nanos` of the bin closed at `t_sensor_nanos`.
    fn record(&mut self, t_sensor_nanos: u64, from_nanos: u64, to_nanos: u64) {
        let start = *self.start_nanos.get_or_insert(t_sensor_nanos);
        let hour = t_sensor_nanos.saturating_sub(start) / Self::HOUR_NANOS;
        if hour > self.hour {
            // Once an hour: the only allocation here.
            self.hour = hour;
            self.last = runtime::LatencyHistogram::new();
        }
        if hour == 0 {
            self.first.record_span(from_nanos, to_nanos);
        }
        self.last.record_span(from_nanos, to_nanos);
    }

    /// Into `metrics` as `mapper_update_first_hour` and `mapper_update_last_hour`,
    /// where the drive reached a second hour.
    fn report(&self, metrics: &mut Metrics) {
        if self.hour >= 1 {
            *metrics.histogram("mapper_update_first_hour") = self.first.clone();
            *metrics.histogram("mapper_update_last_hour") = self.last.clone();
        }
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), MapperServiceError> {
    let bytes =
        serde_json::to_vec_pretty(value).map_err(|source| MapperServiceError::Encode { path: path.into(), source })?;
    Ok(std::fs::write(path, bytes).map_err(formats::IoError::at("writing", path))?)
}

/// The mapper's step: each bin into the online map, the map sent and offered to the feed writer.
struct MapperTask<'a> {
    config: &'a MapperServiceConfig,
    writer: Option<FeedWriter>,
    map: OnlineMap,
    /// The map's zones, made again every [`ZONES_EVERY_BINS`] bins.
    zones: Arc<Vec<wzdx::zones::MappedZone>>,
    /// The map's [`OnlineMap::revision`] the zones were made from.
    zones_revision: u64,
    /// The update's time in the first and the latest hour of the drive.
    hours: DriveHours,
    /// The timeline digest so far ([`chain_digest`]).
    digest: u64,
    mapped: u64,
    /// Bin indices are dense: a jump means bins that never reached the
    /// mapper (an upstream stage died with them in its buffers).
    last_index: Option<u64>,
    bins_missing: u64,
    /// Of `bins_missing`: those sent before this mapper's first bin (a late join).
    bins_before_join: u64,
    /// Bins the binner skipped and said so ([`ipc_types::AlignedBin::skipped_before`]).
    bins_skipped: u64,
    /// The map's frame: that of the first bin with a pose.
    origin: Option<ipc_types::FrameOrigin>,
    /// Bins that came in another frame (a restarted binner takes its
    /// origin from the first fix it sees) and were re-expressed in the map's.
    bins_reframed: u64,
    ranges: Option<range_log::RangeLog>,
    journal: Option<journal::Journal>,
    /// The close of the last bin taken in (after a restart, the last the
    /// journal held): a bin handed over again up to it is already in the map.
    resumed_at_close: Option<u64>,
    /// Bins handed over again (a restart's history), already in the map.
    bins_resent: u64,
    /// What the journal held when this mapper started (`ended`: this mapper
    /// was started again after its input had ended).
    recovered: journal::Recovered,
    /// Bins the snapshot held when this mapper started.
    bins_from_snapshot: u64,
    /// Snapshots written, and those that could not be.
    snapshots_written: u64,
    snapshot_writes_failed: u64,
    /// After a snapshot that could not be written, the journal size at
    /// which the next is tried (not again at every bin).
    retry_compact_at: u64,
}

/// `bin` with its positions moved from its own frame into `map`'s (through
/// WGS84: both are local tangent frames).
fn reframe(bin: &DenoisedBin, map: ipc_types::FrameOrigin) -> DenoisedBin {
    let mut out = *bin;
    let from = formats::LocalFrame::new(bin.bin.origin.lat_deg, bin.bin.origin.lon_deg);
    let to = formats::LocalFrame::new(map.lat_deg, map.lon_deg);
    let moved = |p: [f64; 2]| {
        let [lat, lon] = from.to_geodetic(p);
        to.to_local(lat, lon)
    };
    out.bin.origin = map;
    if bin.bin.has_pose == 1 {
        out.bin.tag_m = moved(bin.bin.tag_m);
    }
    for s in 0..ipc_types::MAX_SLOTS {
        if bin.bin.mask[s] == 1 {
            out.bin.range_tag_m[s] = moved(bin.bin.range_tag_m[s]);
        }
    }
    out
}

impl MapperTask<'_> {
    /// `bin` into the map (gaps counted, moved into the map's frame,
    /// recorded, hashed): the bin as mapped, in the map's frame.
    fn take_in(&mut self, bin: &DenoisedBin) -> DenoisedBin {
        // The first bin this map takes in came after others: a mapper that
        // joined its input late (started after the denoiser had sent, with no
        // journal of what went before) never had them. The input's sequence
        // number counts the denoiser's bins from 0; bin indices, from the
        // sensor clock, do not.
        if self.last_index.is_none() && bin.bin.header.seq > 0 {
            let missing = bin.bin.header.seq;
            self.bins_missing += missing;
            self.bins_before_join = missing;
            tracing::error!(missing, "joined late: the denoiser had sent bins before this mapper took any");
        }
        // Bins the binner skipped (an empty run after a clock jump) are not missing.
        if let Some(last) = self.last_index.filter(|l| bin.bin.index > l + 1 + bin.bin.skipped_before) {
            let missing = bin.bin.index - last - 1 - bin.bin.skipped_before;
            self.bins_missing += missing;
            tracing::error!(first = last + 1, last = bin.bin.index - 1, missing, "bins never arrived");
        }
        self.last_index = Some(bin.bin.index);
        self.bins_skipped += bin.bin.skipped_before;
        let reframed;
        let bin = match self.origin {
            Some(map) if map != bin.bin.origin => {
                if self.bins_reframed == 0 {
                    tracing::warn!(?map, incoming = ?bin.bin.origin, "bins arrive in another frame (a restarted binner?): moved into the map's");
                }
                self.bins_reframed += 1;
                reframed = reframe(bin, map);
                &reframed
            }
            None if bin.bin.has_pose == 1 => {
                self.origin = Some(bin.bin.origin);
                bin
            }
            _ => bin,
        };
        let bin = *bin;
        if let Some(log) = &mut self.ranges {
            log.record(&bin);
        }
        self.map.update(&bin);
        self.digest = chain_digest(self.digest, self.map.state(), self.map.content_digest());
        self.mapped += 1;
        bin
    }

    fn map_bin(
        &mut self,
        bin: &DenoisedBin,
        out: &mut Publisher<MapState>,
        metrics: &mut Metrics,
    ) -> Result<(), MapperServiceError> {
        // Bins close in sensor-time order: one that closes no later than the
        // last taken in was taken in already (sent again from a history: a
        // restarted mapper's, a restarted binner's re-binning).
        if self.resumed_at_close.is_some_and(|close| bin.bin.header.t_sensor_nanos <= close) {
            self.bins_resent += 1;
            return Ok(());
        }
        self.resumed_at_close = Some(bin.bin.header.t_sensor_nanos);
        if let Some(j) = &mut self.journal {
            j.append(&journal::RecordRef::Bin(bin));
        }
        let received = bin.bin.header.stamp(Stage::Mapper).received_mono_nanos;
        let bin = &self.take_in(bin);
        self.compact_if_due();
        let state = self.map.state();
        let mut header = bin.bin.header;
        header.stamp_mut(Stage::Mapper).received_mono_nanos = received;
        out.send_with(|p| {
            *p = *state;
            p.header.stamps = header.stamps;
        })?;
        let sent = runtime::clock::mono_nanos();
        record_spans(metrics, bin, sent);
        self.hours.record(bin.bin.header.t_sensor_nanos, received, sent);
        if let Some(w) = &self.writer {
            // Off the latency span: the zones are for the feeds, made once a second.
            // Only when the cones changed since: between zones, never.
            let revision = self.map.revision();
            if (self.mapped.is_multiple_of(ZONES_EVERY_BINS) || self.zones.is_empty())
                && revision != self.zones_revision
            {
                self.zones = Arc::new(wzdx::zones::zones(&self.map.zone_cones()));
                self.zones_revision = revision;
            }
            w.offer(self.map.state(), &self.zones);
        }
        Ok(())
    }
}

impl MapperTask<'_> {
    /// What a restart would rebuild, saved.
    fn snapshot(&self) -> snapshot::TaskSnapshot {
        snapshot::TaskSnapshot {
            map: self.map.snapshot(),
            digest: self.digest,
            mapped: self.mapped,
            last_index: self.last_index,
            bins_missing: self.bins_missing,
            bins_before_join: self.bins_before_join,
            bins_skipped: self.bins_skipped,
            origin: self.origin,
            bins_reframed: self.bins_reframed,
            last_close: self.resumed_at_close.unwrap_or(0),
        }
    }

    /// Set to `saved` (an empty task, before anything is taken in).
    fn restore(&mut self, saved: &snapshot::TaskSnapshot, path: &Path) -> Result<(), MapperServiceError> {
        self.map.restore(&saved.map).map_err(|source| MapperServiceError::Restore { path: path.into(), source })?;
        self.digest = saved.digest;
        self.mapped = saved.mapped;
        self.last_index = saved.last_index;
        self.bins_missing = saved.bins_missing;
        self.bins_before_join = saved.bins_before_join;
        self.bins_skipped = saved.bins_skipped;
        self.origin = saved.origin;
        self.bins_reframed = saved.bins_reframed;
        self.resumed_at_close = Some(saved.last_close);
        self.bins_from_snapshot = saved.mapped;
        Ok(())
    }

    /// Past the journal's cap: save a snapshot, then empty the journal (kept
    /// whole where the snapshot cannot be written).
    fn compact_if_due(&mut self) {
        let limit = self.config.journal_compact_bytes;
        let Some(path) = self.config.journal.as_deref() else { return };
        let due = limit.max(self.retry_compact_at);
        if limit == 0 || self.ranges.is_some() || self.journal.as_ref().is_none_or(|j| j.bytes() < due) {
            return;
        }
        let result = snapshot::save(&snapshot::path_for(path), &self.snapshot()).and_then(|bytes| {
            self.journal
                .as_mut()
                .map_or(Ok(()), journal::Journal::clear)
                .map_err(formats::IoError::at("emptying the journal", path))?;
            Ok(bytes)
        });
        match result {
            Ok(bytes) => {
                self.snapshots_written += 1;
                self.retry_compact_at = 0;
                tracing::info!(bytes, bins = self.mapped, "mapper snapshot written, journal emptied");
            }
            Err(e) => {
                self.snapshot_writes_failed += 1;
                let bytes = self.journal.as_ref().map_or(0, journal::Journal::bytes);
                self.retry_compact_at = bytes + (limit / 8).max(1);
                if runtime::worth_logging(self.snapshot_writes_failed) {
                    tracing::error!(error = %formats::Chain(&e), "mapper snapshot not written: the journal grows on");
                }
            }
        }
    }
}

impl Task for MapperTask<'_> {
    type Inputs = Subscriber<DenoisedBin>;
    type Outputs = Publisher<MapState>;
    type Error = MapperServiceError;

    fn latency(&self) -> &'static [&'static str] {
        &SPANS
    }

    fn step(
        &mut self,
        bins: &Self::Inputs,
        out: &mut Self::Outputs,
        metrics: &mut Metrics,
    ) -> Result<Flow, MapperServiceError> {
        if self.recovered.ended {
            // Started again after the input had ended: the journal held it all.
            return Ok(Flow::Stop);
        }
        bins.try_drain(|bin| self.map_bin(bin, out, metrics))?;
        if bins.ended() {
            if let Some(j) = &mut self.journal {
                j.append(&journal::RecordRef::End);
            }
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }

    fn flush(&mut self, _: runtime::Exit, _: &mut Self::Outputs, _: &mut Metrics) -> Result<u64, MapperServiceError> {
        Ok(self.map.state().header.t_sensor_nanos)
    }

    fn finish(&mut self, metrics: &mut Metrics) -> Result<(), MapperServiceError> {
        self.hours.report(metrics);
        // The map, latency and counters are written even if the feed writer failed.
        let feeds = match self.writer.take() {
            Some(w) => {
                // The last feeds with the zones as the map ends.
                self.zones = Arc::new(wzdx::zones::zones(&self.map.zone_cones()));
                w.offer(self.map.state(), &self.zones);
                w.finish()
            }
            None => Ok(FeedsWritten::default()),
        };
        if let Some(log) = self.ranges.take() {
            match log.finish() {
                Ok((written, lost)) => {
                    metrics.set("ranges_recorded", written);
                    if lost > 0 {
                        metrics.reject_n("range_record_lost", lost);
                    }
                }
                // The record is incomplete; the map is still written.
                Err(e) => {
                    tracing::error!(error = %formats::Chain(&e), "the range record is incomplete");
                    metrics.set("range_record_flush_failed", 1);
                }
            }
        }
        if let Some(path) = &self.config.map_out {
            write_json(path, &map_file(&self.map, self.mapped, self.digest))?;
        }
        // A mapper started again after the end measured nothing: the first one's latency stands.
        if let Some(path) = self.config.latency_out.as_ref().filter(|p| !(self.recovered.ended && p.exists())) {
            write_json(path, &metrics.latency())?;
        }
        let c = self.map.counters();
        metrics.reject_n("observation_refused", c.refused);
        if self.recovered.torn_bytes > 0 {
            metrics.reject_n("journal_torn_bytes", self.recovered.torn_bytes);
        }
        let mut counters = vec![
            ("bins_mapped", self.mapped),
            ("bins_missing", self.bins_missing),
            ("bins_before_join", self.bins_before_join),
            ("bins_skipped", self.bins_skipped),
            ("bins_reframed", self.bins_reframed),
            ("bins_resent", self.bins_resent),
            ("bins_recovered", self.recovered.bins + self.bins_from_snapshot),
            ("bins_from_snapshot", self.bins_from_snapshot),
            ("snapshots_written", self.snapshots_written),
            ("observations", c.observations),
            ("bins_without_pose", c.bins_without_pose),
            ("failed_updates", c.failed_updates),
            ("cones_retired", c.cones_retired),
            ("cones_resumed", c.cones_resumed),
            ("cones_forgotten", c.cones_forgotten),
            ("fits_let_go", c.fits_let_go),
            ("fits_kept_whole", c.fits_kept_whole),
            ("prior_reexpansions", c.prior_reexpansions),
        ];
        if self.snapshot_writes_failed > 0 {
            counters.push(("snapshot_writes_failed", self.snapshot_writes_failed));
        }
        if let Some(j) = &self.journal {
            counters.push(("journal_writes_failed", j.failed));
        }
        if self.config.ranges.best_fit() {
            counters.extend([("raw_fits_chosen", c.raw_fits_chosen), ("denoised_fits_chosen", c.denoised_fits_chosen)]);
        }
        for (name, value) in counters {
            metrics.set(name, value);
        }
        let feeds = feeds?;
        for (name, value) in [
            ("wzdx_feeds_written", feeds.written),
            ("wzdx_feed_writes_failed", feeds.failed),
            ("wzdx_feeds_validated", feeds.validated),
            ("wzdx_feeds_invalid", feeds.invalid),
        ] {
            metrics.set(name, value);
        }
        Ok(())
    }
}

/// Run the mapper service until its input ends or a signal arrives.
pub fn run(config: &MapperServiceConfig) -> Result<ServiceReport, MapperServiceError> {
    config.heights.check().map_err(MapperServiceError::Heights)?;
    check_best_fit_margin(config.best_fit_margin)?;
    check_side_min_chi2(config.side_min_chi2)?;
    check_prior_trust_m(config.prior_trust_m)?;
    let service = config.common.service(Stage::Mapper)?;
    // With a journal, the input's history too: bins sent while this mapper
    // was down (killed, then started again) are handed over.
    let bins = if config.journal.is_some() {
        service.subscriber_with_history(topics::DENOISED)?
    } else {
        service.subscriber(topics::DENOISED)?
    };
    let mut task = MapperTask {
        config,
        writer: config.wzdx.clone().map(|p| FeedWriter::start(p, config.feed.clone(), config.validate_feeds)),
        map: OnlineMap::with_ranges(config.solver, config.heights.clone(), config.ranges, config.best_fit_margin)
            .with_side_gate(config.side_min_chi2)
            .with_prior_trust(config.prior_trust_m),
        zones: Arc::new(Vec::new()),
        zones_revision: u64::MAX,
        hours: DriveHours::default(),
        digest: 0,
        mapped: 0,
        last_index: None,
        bins_missing: 0,
        bins_before_join: 0,
        bins_skipped: 0,
        origin: None,
        bins_reframed: 0,
        ranges: config.ranges_out.as_deref().map(range_log::RangeLog::create).transpose()?,
        journal: None,
        resumed_at_close: None,
        bins_resent: 0,
        recovered: journal::Recovered::default(),
        bins_from_snapshot: 0,
        snapshots_written: 0,
        snapshot_writes_failed: 0,
        retry_compact_at: 0,
    };
    if let Some(path) = &config.journal {
        let snapshot_path = snapshot::path_for(path);
        let saved = snapshot::load(&snapshot_path)?;
        if let Some(saved) = &saved {
            task.restore(saved, &snapshot_path)?;
        }
        let mut last_close = task.resumed_at_close;
        let in_snapshot = task.resumed_at_close;
        let (journal, recovered) = journal::Journal::open(path, |bin| {
            // Held by the snapshot already (a kill between its write and the journal's emptying).
            if in_snapshot.is_some_and(|c| bin.bin.header.t_sensor_nanos <= c) {
                return;
            }
            last_close = Some(bin.bin.header.t_sensor_nanos);
            task.take_in(bin);
        })?;
        if recovered.bins > 0 || recovered.ended || saved.is_some() {
            tracing::warn!(
                from_snapshot = task.bins_from_snapshot,
                bins = recovered.bins,
                ended = recovered.ended,
                torn_bytes = recovered.torn_bytes,
                "started again: the map rebuilt from the journal"
            );
        }
        task.journal = Some(journal);
        task.resumed_at_close = last_close;
        task.recovered = recovered;
    }
    // Started again after the end, nobody is left to wait for.
    let wait = if task.recovered.ended { 0 } else { config.common.wait_for_subscribers };
    let mut out = service.publisher(topics::MAP, wait)?;
    if (task.recovered.bins > 0 || task.bins_from_snapshot > 0) && !task.recovered.ended {
        // The rebuilt map goes out at once (and to the feed).
        let state = *task.map.state();
        out.send(&state)?;
        if let Some(w) = &task.writer {
            task.zones = Arc::new(wzdx::zones::zones(&task.map.zone_cones()));
            w.offer(&state, &task.zones);
        }
    }
    service.run(bins, out, &mut task)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prior_trust_radius_that_is_no_distance_is_refused_by_name() {
        assert_eq!(check_prior_trust_m(online::DEFAULT_PRIOR_TRUST_M), Ok(()));
        assert_eq!(check_prior_trust_m(0.0), Ok(()));
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            let e = check_prior_trust_m(bad).unwrap_err();
            assert_eq!(e.key, "prior_trust_m");
            assert!(e.to_string().starts_with("prior_trust_m = "), "{e}");
        }
        // Read from a config file by that key.
        let config: MapperServiceConfig = toml::from_str("prior_trust_m = 0.25").unwrap();
        assert_eq!(config.prior_trust_m, 0.25);
    }

    #[test]
    fn a_bin_in_another_frame_is_moved_into_the_map_s() {
        let map = ipc_types::FrameOrigin { lat_deg: 48.0, lon_deg: 11.0 };
        let frame = formats::LocalFrame::new(map.lat_deg, map.lon_deg);
        // The restarted binner's origin: 35 m east and 10 m north of the map's.
        let [lat, lon] = frame.to_geodetic([35.0, 10.0]);
        let mut bin = DenoisedBin::default();
        bin.bin.origin = ipc_types::FrameOrigin { lat_deg: lat, lon_deg: lon };
        bin.bin.has_pose = 1;
        bin.bin.tag_m = [1.0, 2.0];
        bin.bin.mask[3] = 1;
        bin.bin.range_tag_m[3] = [0.5, 2.0];
        let moved = reframe(&bin, map);
        assert_eq!(moved.bin.origin, map);
        let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-4;
        assert!(near(moved.bin.tag_m, [36.0, 12.0]), "{:?}", moved.bin.tag_m);
        assert!(near(moved.bin.range_tag_m[3], [35.5, 12.0]), "{:?}", moved.bin.range_tag_m[3]);
        assert_eq!(moved.bin.range_tag_m[0], [0.0, 0.0], "masked slots are left alone");
    }

    #[test]
    fn every_feed_is_checked_against_the_schemas_and_one_that_fails_is_not_written() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-feed-schemas-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let feed = dir.join("wzdx.geojson");
        let mut state = MapState::default();
        state.cones[0] = ipc_types::ConeEstimate {
            anchor_id: 7,
            status: cone_status::LOCALISED,
            lat_lon_deg: [52.1, 4.3],
            covariance_m2: [0.01, 0.0, 0.0, 0.01],
            ..ipc_types::ConeEstimate::default()
        };
        state.n_cones = 1;
        let offer_and_wait = |writer: &FeedWriter, state: &MapState| {
            writer.offer(state, &Arc::new(Vec::new()));
            while writer.slot.0.lock().map(|g| g.0.is_some()).unwrap_or(false) {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        };
        let writer = FeedWriter::start(feed.clone(), MapperServiceConfig::default().feed, true);
        offer_and_wait(&writer, &state);
        // No latitude (a fix gone wrong upstream): the schema refuses the
        // feed (JSON has no NaN: null), and the file keeps the last good one.
        let mut bad = state;
        bad.cones[0].lat_lon_deg = [f64::NAN, 4.3];
        offer_and_wait(&writer, &bad);
        let good = std::fs::read(&feed)?;
        let counts = writer.finish()?;
        assert_eq!((counts.validated, counts.invalid, counts.written), (1, 1, 1), "{counts:?}");
        let written: serde_json::Value = serde_json::from_slice(&good)?;
        assert!(written.to_string().contains("52.1"), "the valid feed stays");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn a_failed_feed_write_is_counted_and_the_writer_goes_on() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-feed-writer-{}", std::process::id()));
        let feed = dir.join("wzdx.geojson");
        // The feed's path is a directory with a file in it: no rename can replace it.
        std::fs::create_dir_all(feed.join("in-the-way"))?;
        let writer = FeedWriter::start(feed.clone(), MapperServiceConfig::default().feed, true);
        for _ in 0..2 {
            writer.offer(&MapState::default(), &Arc::new(Vec::new()));
            // Wait until the writer has taken the map (it takes the newest when free).
            while writer.slot.0.lock().map(|g| g.0.is_some()).unwrap_or(false) {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        }
        let counts = writer.finish()?;
        assert_eq!((counts.failed, counts.written), (2, 0), "the first failure did not stop the writer: {counts:?}");
        std::fs::remove_dir_all(&feed)?;
        let writer = FeedWriter::start(feed.clone(), MapperServiceConfig::default().feed, true);
        writer.offer(&MapState::default(), &Arc::new(Vec::new()));
        assert_eq!(writer.finish()?.written, 1);
        assert!(feed.is_file());
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
