//! Pipeline payloads to Rerun entities: the pure half of the visualiser (no
//! iceoryx2), so tests and offline tools record exactly what the service does.
//!
//! Everything is logged on the [`SENSOR_TIME`] timeline (the payloads' sensor
//! nanoseconds, as a duration), positions in east/north metres of the map's
//! frame. The map is 3-D at z = 0 (x east, y north) under `world`, which gets
//! a static `ViewCoordinates::RIGHT_HAND_Z_UP` with the first frame, so the
//! viewer shows east right and north up (Rerun's 2-D views put +y down):
//!
//! | entity | archetype | from |
//! |---|---|---|
//! | `world` | `ViewCoordinates` `RIGHT_HAND_Z_UP`, static | - |
//! | `world/tag` | `Points3D` | [`AlignedBin::tag_m`] |
//! | `world/tag_path` | `LineStrips3D` (bounded, re-logged every [`PATH_LOG_EVERY_BINS`] bins) | the same |
//! | `world/antenna` | `Points3D` | [`PoseEvent`] lat/lon |
//! | `world/cones` | `Points3D`, labelled with the anchor id, coloured by status | [`MapState::cones_in_slots`]: the zone in hand |
//! | `world/cones/ellipses` | `LineStrips3D`, [`ELLIPSE_SIGMAS`]-sigma | [`ConeEstimate::covariance_m2`] |
//! | `world/cones_mapped/<group>` | the same, in [`MAPPED_GROUPS`] groups by anchor id, each logged only when it changes | [`MapState::cones_retired`]: the cones mapped before |
//! | `world/cones_mapped/<group>/ellipses` | the same | the same |
//! | `world/polygon` | `LineStrips3D`, closed | [`MapState::polygon`] |
//! | `world/truth` | `Points3D`, static | [`AnchorTruth`] lat/lon |
//! | `ranges/events/<anchor_id>` | `Scalars` | [`RangeEvent::range_m`] |
//! | `ranges/raw/<anchor_id>` | `Scalars` | [`AlignedBin::range_m`] where masked in |
//! | `ranges/denoised/<anchor_id>` | `Scalars` | [`DenoisedBin::denoised_m`] where masked in |
//! | `ranges/{events,raw,denoised}/untracked` | `Scalars` | the same, of anchors beyond [`MAX_TRACKED_ANCHORS`] |
//! | `uncertainty/<anchor_id>` | `Scalars` | the model's 1-sigma, [`DenoisedBin::log_variance`] |
//! | `residuals/<anchor_id>` | `Scalars` | denoised range minus the slant range from the tag to the cone's current fix (the antennas' [`Heights`]) |
//! | `vehicle/heading_deg` | `Scalars` | [`PoseEvent::heading_rad`] |
//! | `map/localised_cones` | `Scalars` | [`MapState::cones`] |
//!
//! Lat/lon payloads (truth, poses) need the map's frame: it is taken from the
//! first bin and replaced by the map's own origin once a map arrives. Truth
//! that comes before any frame is kept (one position per anchor) and logged
//! as soon as a frame is known; poses before it are counted and skipped.
//!
//! The recorder's own memory is bounded: the tag path is decimated to at most
//! [`MAX_PATH_POINTS`] points, and at most [`MAX_TRACKED_ANCHORS`] anchors get
//! entities of their own and truth; the ranges of any anchor beyond share
//! the `untracked` entities (counted), so that a stream of stray ids does
//! not grow the recording's entity tree (or the viewer's memory) without
//! bound.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use formats::LocalFrame;
use formats::survey::Heights;
use ipc_types::{
    AlignedBin, AnchorTruth, ConeEstimate, DenoisedBin, FrameOrigin, MAX_SLOTS, MapState, PoseEvent, RangeEvent,
    cone_status,
};
use rerun::{
    Color, EntityPath, LineStrips3D, Points3D, Radius, RecordingStream, RecordingStreamBuilder, RecordingStreamError,
    Scalars, SeriesLines, SeriesPoints, TextLog, TimeCell, ViewCoordinates,
};
use runtime::rotate::Rotation;

use crate::series::SeriesBuffer;

/// Where anchors refused a slot are named (a text log, one line per anchor).
pub const REFUSED_ANCHORS: &str = "diagnostics/refused_anchors";

/// The parent of every map entity, with the map's view coordinates.
const WORLD: &str = "world";

/// The parent of every anchor's range series (raw, denoised, events).
pub const RANGES: &str = "ranges";

/// The parent of every anchor's model uncertainty series.
pub const UNCERTAINTY: &str = "uncertainty";

/// The parent of every anchor's residual series: what the solver is left
/// with (the denoised range minus the range to the cone's estimate).
pub const RESIDUALS: &str = "residuals";

/// The layout the viewer opens a recording with (sent with it, again in
/// every segment): the map (cones coloured by status with their
/// covariance ellipses, the tag and its path, the work-zone polygon) beside
/// every anchor's ranges, the model's uncertainty, the cones localised and
/// the diagnostics.
pub fn blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{Blueprint, Horizontal, Spatial3DView, TextLogView, TimeSeriesView, Vertical};
    Blueprint::new(
        Horizontal::new([
            Spatial3DView::new("Map").with_origin(WORLD).into(),
            Vertical::new([
                TimeSeriesView::new("Ranges per anchor (m)").with_origin(RANGES).into(),
                TimeSeriesView::new("Model uncertainty per anchor (1-sigma, m)").with_origin(UNCERTAINTY).into(),
                TimeSeriesView::new("Residual per anchor (denoised minus range to the estimate, m)")
                    .with_origin(RESIDUALS)
                    .into(),
                TimeSeriesView::new("Cones localised").with_origin("map").into(),
                TextLogView::new("Diagnostics").with_origin("diagnostics").into(),
            ])
            .into(),
        ])
        .with_column_shares([3.0, 2.0]),
    )
    .with_auto_views(false)
}

/// [`blueprint`] as the messages that send it (its store, its entities and
/// the command that makes it the layout to open with and to go back to),
/// made once and sent again into every segment.
///
/// Rerun's `Blueprint::send` builds these in a memory recording that holds
/// itself through its sink and so is never dropped: each call left two
/// threads and their buffers behind (the visualiser's anonymous memory grew
/// by 1.3 to 2 MiB at every rotation of a four-hour route). Here the
/// recording it is sent into is taken apart again ([`RecordingStream::disconnect`]),
/// so only Rerun's own one stays, once per process.
fn blueprint_messages() -> Result<Vec<rerun::log::LogMsg>, RecordError> {
    let (scratch, storage) = RecordingStreamBuilder::new(APPLICATION_ID).memory().map_err(RecordError::Open)?;
    let activation = rerun::blueprint::BlueprintActivation { make_active: true, make_default: true };
    blueprint().send(&scratch, activation).map_err(logged("blueprint"))?;
    let own = scratch.store_info().map(|info| info.store_id);
    let messages = storage.take().into_iter().filter(|m| Some(m.store_id()) != own.as_ref()).collect();
    scratch.disconnect();
    Ok(messages)
}

/// Bytes the recorder holds in flight between its threads at most, before
/// logging waits (Rerun's default: 100 MiB). A drive replayed at 700x
/// logs faster than the file is written; with the default, what waited to
/// be written rose and fell by 10 to 20 MiB from one hour of a route to
/// the next.
pub const RECORDER_BYTES_IN_FLIGHT: u64 = 2 << 20;

/// Bytes of rows the recorder gathers before it makes them chunks
/// (Rerun's default for a file: 2 MiB; `RERUN_FLUSH_NUM_BYTES` overrides).
pub const RECORDER_FLUSH_BYTES: u64 = 256 << 10;

/// The recorder hands its batches on at least once per this many bins
/// (10 s of drive), besides its own tick (every 200 ms of wall time).
pub const FLUSH_EVERY_BINS: u64 = 100;

/// The timeline of every temporal entity: sensor time, as a duration.
pub const SENSOR_TIME: &str = "sensor_time";

/// The Rerun application id of conemap recordings.
pub const APPLICATION_ID: &str = "conemap";

/// Where a Rerun viewer listens by default (`rerun` started with no arguments).
pub const DEFAULT_VIEWER_URL: &str = rerun::DEFAULT_CONNECT_URL;

/// The covariance ellipses are drawn at this many standard deviations.
pub const ELLIPSE_SIGMAS: f64 = 2.0;

/// Vertices of each ellipse outline, the closing one included.
pub const ELLIPSE_POINTS: usize = 49;

/// Most points the tag path keeps; beyond, every other point is dropped.
pub const MAX_PATH_POINTS: usize = 2048;

/// The whole tag path is re-logged once per this many bins with a pose.
pub const PATH_LOG_EVERY_BINS: u64 = 10;

/// The cones mapped before are logged in this many groups (by anchor id),
/// each again only when it changes: a cone that retires costs its group,
/// not every cone of the drive (at the end of a four-hour route each
/// retirement re-logged some 170 cones, and the recorder's memory peaked
/// with them).
pub const MAPPED_GROUPS: usize = 16;

/// Most distinct anchors with cached entity paths and kept truth.
pub const MAX_TRACKED_ANCHORS: usize = 256;

/// How long [`Recorder::finish`] waits for the sinks (a viewer may be slow
/// or gone, a disk full): well inside the launcher's grace between SIGTERM
/// and SIGKILL, so that a flush that cannot finish is reported by the
/// visualiser itself (`flush_failed`) rather than cut short by a kill.
pub const FLUSH_TIMEOUT: Duration = Duration::from_secs(5);

const TAG_RGB: [u8; 3] = [30, 120, 230];
const ANTENNA_RGB: [u8; 3] = [140, 140, 140];
const TRUTH_RGB: [u8; 3] = [240, 160, 0];
const POLYGON_RGB: [u8; 3] = [230, 60, 200];
const LOCALISED_RGB: [u8; 3] = [40, 180, 60];
const FAILED_RGB: [u8; 3] = [220, 40, 40];
/// A fit held back until the path tells its side of the road (grey: not published).
const SIDE_UNKNOWN_RGB: [u8; 3] = [170, 170, 170];

fn color([r, g, b]: [u8; 3]) -> Color {
    Color::from_rgb(r, g, b)
}

/// Failures of the recorder.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// Neither a file nor a viewer to record to.
    #[error("nothing to record to: give an .rrd file, a viewer URL or both")]
    NoSink,
    /// The recording could not be opened (file not creatable, bad viewer URL).
    #[error("opening the recording: {0}")]
    Open(#[source] RecordingStreamError),
    /// An entity could not be logged.
    #[error("logging `{entity}`: {source}")]
    Log {
        /// The entity, or its family (`ranges/raw`) for per-anchor ones.
        entity: &'static str,
        /// Rerun's error.
        source: RecordingStreamError,
    },
    /// The recording could not be flushed to its sinks.
    #[error("flushing the recording: {0}")]
    Flush(#[source] rerun::sink::SinkFlushError),
    /// The recording's file could not be closed as a segment, or its next
    /// segment not opened.
    #[error("rotating the recording {path}: {problem}")]
    Rotate {
        /// The file.
        path: PathBuf,
        /// What failed.
        problem: String,
    },
}

/// What a recorder has logged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderCounters {
    /// Range events.
    pub ranges: u64,
    /// Pose events.
    pub poses: u64,
    /// Pose events that came before any frame was known (heading only).
    pub poses_without_frame: u64,
    /// Truth messages.
    pub truths: u64,
    /// Truth messages of anchors beyond [`MAX_TRACKED_ANCHORS`], not shown.
    pub truths_dropped: u64,
    /// Aligned bins.
    pub bins: u64,
    /// Denoised bins.
    pub denoised: u64,
    /// Map states.
    pub maps: u64,
    /// Of `maps`: those the same as the one logged before them (no cone
    /// moved or changed status, the polygon the same: most bins of a long
    /// drive, far from any cone), not logged again.
    pub maps_unchanged: u64,
    /// Times the map's frame origin was set or changed.
    pub frame_changes: u64,
    /// Ranges of anchors beyond [`MAX_TRACKED_ANCHORS`], logged to the
    /// shared `untracked` entities.
    pub ranges_untracked: u64,
    /// Segments of the `.rrd` file closed (`run.1.rrd`, ...).
    pub rrd_rotations: u64,
    /// Closed segments deleted for the size cap.
    pub rrd_segments_deleted: u64,
    /// Anchors named in the recording as refused a slot (each once).
    pub refused_anchors: u64,
    /// Residuals logged (a denoised range of a cone with a fix).
    pub residuals: u64,
}

impl RecorderCounters {
    /// Name and value of each counter, for a service report.
    pub fn entries(&self) -> [(&'static str, u64); 15] {
        [
            ("refused_anchors_logged", self.refused_anchors),
            ("ranges_logged", self.ranges),
            ("poses_logged", self.poses),
            ("poses_without_frame", self.poses_without_frame),
            ("truths_logged", self.truths),
            ("truths_dropped", self.truths_dropped),
            ("bins_logged", self.bins),
            ("denoised_logged", self.denoised),
            ("maps_logged", self.maps),
            ("maps_unchanged", self.maps_unchanged),
            ("frame_changes", self.frame_changes),
            ("ranges_untracked", self.ranges_untracked),
            ("rrd_rotations", self.rrd_rotations),
            ("rrd_segments_deleted", self.rrd_segments_deleted),
            ("residuals_logged", self.residuals),
        ]
    }
}

/// The semi-axes and orientation of a 2-D Gaussian's n-sigma ellipse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    /// Semi-major axis, metres.
    pub major_m: f64,
    /// Semi-minor axis, metres.
    pub minor_m: f64,
    /// Direction of the major axis, radians counter-clockwise from east.
    pub angle_rad: f64,
}

impl Ellipse {
    /// The `n_sigma` ellipse of a row-major 2x2 covariance (square metres),
    /// from the closed-form eigen-decomposition of its symmetric part; `None`
    /// when it is not finite, zero, or clearly not positive semi-definite.
    pub fn from_covariance(covariance_m2: [f64; 4], n_sigma: f64) -> Option<Self> {
        let [a, b_upper, b_lower, d] = covariance_m2;
        if !covariance_m2.iter().all(|v| v.is_finite()) || !n_sigma.is_finite() || n_sigma <= 0.0 {
            return None;
        }
        let b = 0.5 * (b_upper + b_lower);
        let mean = 0.5 * (a + d);
        let half_diff = 0.5 * (a - d);
        let radius = half_diff.hypot(b);
        let major_var = mean + radius;
        let minor_var = mean - radius;
        // Rounding can push the small eigenvalue of a near-singular covariance just below 0.
        if major_var <= 0.0 || minor_var < -1e-9 * major_var {
            return None;
        }
        Some(Self {
            major_m: n_sigma * major_var.sqrt(),
            minor_m: n_sigma * minor_var.max(0.0).sqrt(),
            angle_rad: 0.5 * b.atan2(half_diff),
        })
    }

    /// `K` points around the ellipse centred at `centre_m`, the last equal to
    /// the first (a closed line strip).
    pub fn outline<const K: usize>(&self, centre_m: [f64; 2]) -> [[f32; 2]; K] {
        let mut points = [[0.0f32; 2]; K];
        let (sin_a, cos_a) = self.angle_rad.sin_cos();
        let steps = K.saturating_sub(1).max(1) as f64;
        for (i, p) in points.iter_mut().enumerate() {
            let (sin_t, cos_t) = (std::f64::consts::TAU * i as f64 / steps).sin_cos();
            let (u, v) = (self.major_m * cos_t, self.minor_m * sin_t);
            *p = [(centre_m[0] + u * cos_a - v * sin_a) as f32, (centre_m[1] + u * sin_a + v * cos_a) as f32];
        }
        if K > 1 {
            points[K - 1] = points[0];
        }
        points
    }
}

/// The tag's path, decimated so that it never holds more than its capacity:
/// when full, every other point goes and only every `stride`-th new one is kept.
#[derive(Debug)]
struct TagPath {
    points: Vec<[f32; 3]>,
    capacity: usize,
    stride: u64,
    offered: u64,
}

impl TagPath {
    fn new(capacity: usize) -> Self {
        Self { points: Vec::with_capacity(capacity), capacity: capacity.max(2), stride: 1, offered: 0 }
    }

    fn push(&mut self, point: [f32; 3]) {
        if self.offered.is_multiple_of(self.stride) {
            if self.points.len() >= self.capacity {
                let mut kept = 0;
                for i in (0..self.points.len()).step_by(2) {
                    self.points[kept] = self.points[i];
                    kept += 1;
                }
                self.points.truncate(kept);
                self.stride *= 2;
            }
            self.points.push(point);
        }
        self.offered += 1;
    }
}

/// The frame that lat/lon payloads are placed in.
#[derive(Debug, Clone, Copy)]
struct MapFrame {
    origin: FrameOrigin,
    local: LocalFrame,
    /// Set by a map (authoritative), not only by a bin.
    from_map: bool,
}

/// The entity paths of one anchor, built once.
#[derive(Debug, Clone)]
struct AnchorEntities {
    events: EntityPath,
    raw: EntityPath,
    denoised: EntityPath,
    sigma: EntityPath,
    residual: EntityPath,
    /// The segment of the recording its series were last named in.
    named_in: u64,
}

impl AnchorEntities {
    fn new(name: &str) -> Self {
        Self {
            events: EntityPath::from(format!("{RANGES}/events/{name}")),
            raw: EntityPath::from(format!("{RANGES}/raw/{name}")),
            denoised: EntityPath::from(format!("{RANGES}/denoised/{name}")),
            sigma: EntityPath::from(format!("{UNCERTAINTY}/{name}")),
            residual: EntityPath::from(format!("{RESIDUALS}/{name}")),
            named_in: 0,
        }
    }
}

/// Writes pipeline payloads to a Rerun recording.
#[derive(Debug)]
pub struct Recorder {
    stream: RecordingStream,
    frame: Option<MapFrame>,
    truth_lat_lon_deg: BTreeMap<u32, [f64; 2]>,
    anchors: BTreeMap<u32, AnchorEntities>,
    /// The shared entities of anchors beyond [`MAX_TRACKED_ANCHORS`], once named.
    untracked: Option<AnchorEntities>,
    /// The segment of the file being written: 1, then one more at each
    /// [`Self::rotate_if_due`].
    segment: u64,
    path: TagPath,
    path_bins: u64,
    /// Reused for every map: the cones shown and their ellipses.
    cone_points: Vec<[f32; 3]>,
    cone_colors: Vec<Color>,
    cone_labels: Vec<String>,
    ellipses: Vec<[[f32; 3]; ELLIPSE_POINTS]>,
    ellipse_colors: Vec<Color>,
    polygon: Vec<[f32; 3]>,
    /// Anchors already named as refused a slot ([`REFUSED_ANCHORS`]).
    refused: std::collections::BTreeSet<u32>,
    counters: RecorderCounters,
    /// The `.rrd` file recorded to, if any, and how it rotates.
    file: Option<FileOut>,
    /// [`blueprint_messages`], sent on opening and into every segment
    /// (none for a recorder made with [`Self::new`]).
    blueprint: Vec<rerun::log::LogMsg>,
    /// Every scalar series (ranges, uncertainty, residuals, heading),
    /// sent as columns with each flush.
    series: SeriesBuffer,
    /// `vehicle/heading_deg`, made once.
    heading: EntityPath,
    /// Whether the flush every [`FLUSH_EVERY_BINS`] waits for the sinks
    /// ([`Self::set_flush_waits`]).
    flush_waits: bool,
    /// [`map_digest`] of the last map logged (`None`: log the next).
    last_map: Option<u64>,
    /// [`MapState::retired_digest`] of the cones mapped before as last
    /// logged (`None`: log them with the next map).
    last_retired: Option<u64>,
    /// The cones mapped before, group by group ([`MAPPED_GROUPS`]): the
    /// entities, the digest of what was last logged (`None`: log it with
    /// the next map) and how many of them were localised.
    mapped: Vec<MappedGroup>,
    /// One group's cones, reused.
    group_cones: Vec<ConeEstimate>,
    /// The antennas' heights, for the residuals' slant ranges.
    heights: Heights,
    /// Every cone in a slot of the last map with a fix (published or held
    /// back until its side of the road is known), sorted by anchor (at most
    /// [`MAX_SLOTS`], reused for every map): what the residuals of
    /// the anchors in range are taken against.
    estimates_m: Vec<(u32, [f64; 2])>,
}

/// One group of the cones mapped before ([`MAPPED_GROUPS`]).
#[derive(Debug)]
struct MappedGroup {
    points: EntityPath,
    ellipses: EntityPath,
    logged: Option<u64>,
    localised: u32,
}

/// FNV-1a over 64-bit words, for the digests that say whether something
/// logged has changed.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    fn eat(&mut self, v: u64) {
        for b in v.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
}

/// What `cones` show (every cone's id, status, position and covariance),
/// hashed: equal digests draw the same.
fn cones_digest(cones: &[ConeEstimate]) -> u64 {
    let mut h = Fnv::new();
    h.eat(cones.len() as u64);
    for c in cones {
        h.eat(u64::from(c.anchor_id) << 8 | u64::from(c.status));
        for v in c.position_m.iter().chain(&c.covariance_m2) {
            h.eat(v.to_bits());
        }
    }
    h.0
}

/// The recording's file and its rotation: past `segment_bytes` it is
/// closed as `STEM.1.rrd` ([`runtime::rotate`]) and a new one begun, which
/// repeats the static entities so that each segment opens on its own.
#[derive(Debug)]
struct FileOut {
    path: PathBuf,
    rotation: Rotation,
    /// The viewer also recorded to, kept across a rotation.
    viewer: Option<rerun::external::re_uri::ProxyUri>,
    /// Whether each segment ends with Rerun's chunk manifest.
    footer: bool,
}

/// What a map shows (its frame, every cone's id, status, position and
/// covariance, the polygon), hashed: equal digests draw the same.
fn map_digest(map: &MapState) -> u64 {
    let mut h = Fnv::new();
    h.eat(map.origin.lat_deg.to_bits());
    h.eat(map.origin.lon_deg.to_bits());
    // The cones mapped before through their digest: a map costs the zone in hand.
    h.eat(map.retired_digest);
    h.eat(u64::from(map.n_cones));
    h.eat(cones_digest(map.cones_in_slots()));
    for v in map.polygon() {
        h.eat(v[0].to_bits());
        h.eat(v[1].to_bits());
    }
    h.0
}

/// Sensor time as Rerun takes it: Rerun clamps what does not fit an i64 to
/// its minimum; saturate instead.
fn sensor_nanos(t_nanos: u64) -> i64 {
    i64::try_from(t_nanos).unwrap_or(i64::MAX)
}

fn logged(entity: &'static str) -> impl FnOnce(RecordingStreamError) -> RecordError {
    move |source| RecordError::Log { entity, source }
}

/// An east/north position on the map's ground plane (z = 0).
fn point(p_m: [f64; 2]) -> [f32; 3] {
    [p_m[0] as f32, p_m[1] as f32, 0.0]
}

fn finite(p_m: [f64; 2]) -> bool {
    p_m[0].is_finite() && p_m[1].is_finite()
}

impl Recorder {
    /// Record to `stream` (any sink: file, viewer, memory).
    pub fn new(stream: RecordingStream) -> Self {
        Self {
            stream,
            frame: None,
            truth_lat_lon_deg: BTreeMap::new(),
            anchors: BTreeMap::new(),
            untracked: None,
            segment: 1,
            path: TagPath::new(MAX_PATH_POINTS),
            path_bins: 0,
            cone_points: Vec::with_capacity(ipc_types::MAX_MAP_CONES),
            cone_colors: Vec::with_capacity(ipc_types::MAX_MAP_CONES),
            cone_labels: Vec::with_capacity(ipc_types::MAX_MAP_CONES),
            ellipses: Vec::with_capacity(ipc_types::MAX_MAP_CONES),
            ellipse_colors: Vec::with_capacity(ipc_types::MAX_MAP_CONES),
            polygon: Vec::with_capacity(ipc_types::MAX_POLYGON_VERTICES + 1),
            refused: std::collections::BTreeSet::new(),
            last_map: None,
            last_retired: None,
            mapped: (0..MAPPED_GROUPS)
                .map(|g| MappedGroup {
                    points: EntityPath::from(format!("world/cones_mapped/{g}")),
                    ellipses: EntityPath::from(format!("world/cones_mapped/{g}/ellipses")),
                    logged: None,
                    localised: 0,
                })
                .collect(),
            group_cones: Vec::with_capacity(ipc_types::MAX_MAP_CONES),
            heights: Heights::default(),
            estimates_m: Vec::with_capacity(MAX_SLOTS),
            counters: RecorderCounters::default(),
            file: None,
            blueprint: Vec::new(),
            series: SeriesBuffer::new(SENSOR_TIME, rerun::log::ChunkBatcherConfig::DEFAULT.flush_tick),
            heading: EntityPath::from("vehicle/heading_deg"),
            flush_waits: false,
        }
    }

    /// Record to the `.rrd` file `out`, to the viewer at `connect` (a Rerun
    /// gRPC proxy URL such as [`DEFAULT_VIEWER_URL`]), or to both.
    /// A file rotates at [`Rotation::LARGE`] ([`Self::set_rotation`]).
    ///
    /// With `footer`, each file segment ends with Rerun's chunk manifest
    /// (faster random access in the viewer); Rerun builds it in memory from
    /// every chunk the segment holds, so the recorder's memory then grows
    /// with the segment (about 25 MiB over a 64 MiB segment of a field
    /// drive) and falls back only when it rotates. Without it memory stays
    /// flat; `rerun rrd optimize` adds the manifest to a file afterwards.
    pub fn open(out: Option<&Path>, connect: Option<&str>, footer: bool) -> Result<Self, RecordError> {
        // Rerun's own choice of batching for the sinks (a viewer alone: its
        // low-latency ticks; RERUN_FLUSH_* from the environment), with less
        // in flight between the recorder's threads.
        let base = if out.is_none() {
            rerun::log::ChunkBatcherConfig::LOW_LATENCY
        } else {
            rerun::log::ChunkBatcherConfig::DEFAULT
        };
        let base = rerun::log::ChunkBatcherConfig { flush_num_bytes: RECORDER_FLUSH_BYTES, ..base };
        let batching = rerun::log::ChunkBatcherConfig {
            max_bytes_in_flight: RECORDER_BYTES_IN_FLIGHT,
            ..base.apply_env().map_err(|e| RecordError::Open(RecordingStreamError::from(e)))?
        };
        let builder = RecordingStreamBuilder::new(APPLICATION_ID).batcher_config(batching);
        let viewer = connect
            .map(|url| url.parse::<rerun::external::re_uri::ProxyUri>())
            .transpose()
            .map_err(|e| RecordError::Open(RecordingStreamError::from(e)))?;
        let file_sink = |path: &Path| {
            rerun::sink::FileSink::with_options(path, rerun::sink::FileSinkOptions { write_footer: footer })
                .map_err(|e| RecordError::Open(RecordingStreamError::from(e)))
        };
        let stream = match (out, &viewer) {
            (None, None) => return Err(RecordError::NoSink),
            (Some(path), None) => builder.set_sinks((file_sink(path)?,)),
            (None, Some(_)) => builder.connect_grpc_opts(connect.unwrap_or_default()),
            (Some(path), Some(uri)) => builder.set_sinks((file_sink(path)?, rerun::sink::GrpcSink::new(uri.clone()))),
        }
        .map_err(RecordError::Open)?;
        let mut recorder = Self::new(stream);
        recorder.series.set_tick(batching.flush_tick);
        recorder.blueprint = blueprint_messages()?;
        recorder.send_blueprint();
        recorder.file = out.map(|path| FileOut { path: path.to_path_buf(), rotation: Rotation::LARGE, viewer, footer });
        Ok(recorder)
    }

    /// The antennas' heights the mapper solves with (`[mapper] heights`),
    /// for the residuals; the default: tag and cones at one height.
    pub fn set_heights(&mut self, heights: Heights) {
        self.heights = heights;
    }

    /// Whether the flush every [`FLUSH_EVERY_BINS`] bins waits for the
    /// sinks: lossless, it bounds what waits for the file (its writer's
    /// queue holds 1024 messages, however large); an observer hands its
    /// batches on and goes on (the default), never held up by a slow sink.
    pub fn set_flush_waits(&mut self, waits: bool) {
        self.flush_waits = waits;
    }

    /// How the recording's file rotates.
    pub fn set_rotation(&mut self, rotation: Rotation) {
        if let Some(file) = self.file.as_mut() {
            file.rotation = rotation;
        }
    }

    /// Close the file as a segment and begin the next one once it has
    /// reached its segment size (checked on every call: cheap, one `stat`);
    /// whether it rotated.
    pub fn rotate_if_due(&mut self) -> Result<bool, RecordError> {
        let Some(file) = &self.file else { return Ok(false) };
        let len = std::fs::metadata(&file.path).map(|m| m.len()).unwrap_or(0);
        if len < file.rotation.segment_bytes {
            return Ok(false);
        }
        let failed = |problem: String| RecordError::Rotate { path: file.path.clone(), problem };
        // The sink still writes to the renamed file; swapping it flushes
        // what is pending there first, then opens the new segment.
        let closed =
            runtime::rotate::close_segment(&file.path, file.rotation.keep).map_err(|e| failed(e.to_string()))?;
        // The series that wait belong to the segment being closed.
        self.series.send(&self.stream).map_err(logged("series"))?;
        let options = rerun::sink::FileSinkOptions { write_footer: file.footer };
        let sink = rerun::sink::FileSink::with_options(&file.path, options).map_err(|e| failed(e.to_string()))?;
        match &file.viewer {
            None => self.stream.set_sink(Box::new(sink)),
            Some(uri) => self.stream.set_sinks((sink, rerun::sink::GrpcSink::new(uri.clone()))),
        }
        self.counters.rrd_rotations += closed.rotations;
        self.counters.rrd_segments_deleted += closed.segments_deleted;
        self.relog_static()?;
        Ok(true)
    }

    /// The static entities again, into a new segment: the view and the
    /// truth. The series are named again as each anchor is next logged
    /// ([`Self::anchor`]): naming every anchor of the drive at once made
    /// a burst of over a thousand rows that the recorder's memory kept
    /// (1.2 MiB at the first rotation of a four-hour route), and a segment
    /// now names only the anchors it holds.
    fn relog_static(&mut self) -> Result<(), RecordError> {
        self.segment += 1;
        self.send_blueprint();
        // The next map opens the new segment, changed or not.
        self.last_map = None;
        self.forget_mapped();
        if self.frame.is_some() {
            self.stream.log_static(WORLD, &ViewCoordinates::RIGHT_HAND_Z_UP()).map_err(logged(WORLD))?;
            self.log_truth_points()?;
        }
        Ok(())
    }

    /// The layout, into the recording (a segment's first lines).
    fn send_blueprint(&self) {
        for message in &self.blueprint {
            self.stream.record_msg(message.clone());
        }
    }

    /// What has been logged so far.
    pub fn counters(&self) -> RecorderCounters {
        self.counters
    }

    /// The recording stream (for anything else a caller wants to log).
    pub fn stream(&self) -> &RecordingStream {
        &self.stream
    }

    /// Flush everything to the sinks (waiting at most [`FLUSH_TIMEOUT`]) and close the recording.
    pub fn finish(mut self) -> Result<RecorderCounters, RecordError> {
        self.flush(FLUSH_TIMEOUT)?;
        Ok(self.counters)
    }

    /// Everything logged so far into the sinks, waiting at most `timeout`.
    pub fn flush(&mut self, timeout: Duration) -> Result<(), RecordError> {
        self.series.send(&self.stream).map_err(logged("series"))?;
        self.stream.flush_with_timeout(timeout).map_err(RecordError::Flush)
    }

    fn set_sensor_time(&self, t_nanos: u64) {
        self.stream.set_time(SENSOR_TIME, TimeCell::from_duration_nanos(sensor_nanos(t_nanos)));
    }

    /// `value` of `entity` at `t_nanos` of sensor time, into the series.
    fn scalar(&mut self, entity: &EntityPath, t_nanos: u64, value: f64, name: &'static str) -> Result<(), RecordError> {
        self.series.push(&self.stream, entity, sensor_nanos(t_nanos), value).map_err(logged(name))
    }

    /// The cached entity paths of `anchor_id`, with their series named on
    /// first sight in each segment; the shared `untracked` ones once
    /// [`MAX_TRACKED_ANCHORS`] anchors have their own.
    fn anchor(&mut self, anchor_id: u32) -> Result<AnchorEntities, RecordError> {
        let segment = self.segment;
        let tracked = self.anchors.contains_key(&anchor_id) || self.anchors.len() < MAX_TRACKED_ANCHORS;
        let entities = if tracked {
            self.anchors.entry(anchor_id).or_insert_with(|| AnchorEntities::new(&anchor_id.to_string()))
        } else {
            self.counters.ranges_untracked += 1;
            self.untracked.get_or_insert_with(|| AnchorEntities::new("untracked"))
        };
        let fresh = entities.named_in != segment;
        entities.named_in = segment;
        let entities = entities.clone();
        if fresh {
            let name = if tracked { anchor_id.to_string() } else { "untracked".to_string() };
            self.name_series(&entities, &name)?;
        }
        Ok(entities)
    }

    /// Name the series of `entities` after `name`.
    fn name_series(&self, entities: &AnchorEntities, name: &str) -> Result<(), RecordError> {
        self.stream
            .log_static(entities.events.clone(), &SeriesPoints::new().with_names([format!("event {name}")]))
            .map_err(logged("ranges/events"))?;
        self.stream
            .log_static(entities.raw.clone(), &SeriesLines::new().with_names([format!("raw {name}")]))
            .map_err(logged("ranges/raw"))?;
        self.stream
            .log_static(entities.denoised.clone(), &SeriesLines::new().with_names([format!("denoised {name}")]))
            .map_err(logged("ranges/denoised"))?;
        self.stream
            .log_static(entities.sigma.clone(), &SeriesLines::new().with_names([format!("sigma {name}")]))
            .map_err(logged("uncertainty"))?;
        self.stream
            .log_static(entities.residual.clone(), &SeriesLines::new().with_names([format!("residual {name}")]))
            .map_err(logged(RESIDUALS))?;
        Ok(())
    }

    /// Adopt `origin` as the map's frame: a bin's only while no map has set
    /// one, a map's whenever it differs. Truth is re-placed on a change.
    fn adopt_frame(&mut self, origin: FrameOrigin, from_map: bool) -> Result<(), RecordError> {
        if !origin.lat_deg.is_finite() || !origin.lon_deg.is_finite() {
            return Ok(());
        }
        let keep = match self.frame {
            Some(frame) => frame.origin == origin || (frame.from_map && !from_map),
            None => false,
        };
        if keep {
            if let Some(frame) = self.frame.as_mut() {
                frame.from_map |= from_map;
            }
            return Ok(());
        }
        if self.frame.is_none() {
            // Once, with the first frame: before it nothing goes under `world`.
            self.stream.log_static(WORLD, &ViewCoordinates::RIGHT_HAND_Z_UP()).map_err(logged(WORLD))?;
        }
        self.frame = Some(MapFrame { origin, local: LocalFrame::new(origin.lat_deg, origin.lon_deg), from_map });
        self.counters.frame_changes += 1;
        // Everything placed in the old frame is placed again.
        self.forget_mapped();
        tracing::debug!(lat_deg = origin.lat_deg, lon_deg = origin.lon_deg, from_map, "map frame set");
        self.log_truth_points()
    }

    /// Every kept truth position in the current frame, as one static entity.
    fn log_truth_points(&self) -> Result<(), RecordError> {
        let Some(frame) = self.frame else { return Ok(()) };
        if self.truth_lat_lon_deg.is_empty() {
            return Ok(());
        }
        let points = self.truth_lat_lon_deg.values().map(|&[lat, lon]| point(frame.local.to_local(lat, lon)));
        let labels = self.truth_lat_lon_deg.keys().map(|id| id.to_string());
        self.stream
            .log_static(
                "world/truth",
                &Points3D::new(points)
                    .with_labels(labels)
                    .with_colors([color(TRUTH_RGB)])
                    .with_radii([Radius::new_ui_points(3.0)]),
            )
            .map_err(logged("world/truth"))
    }

    /// One raw range event, at its measurement time.
    pub fn log_range(&mut self, range: &RangeEvent) -> Result<(), RecordError> {
        self.counters.ranges += 1;
        let entities = self.anchor(range.anchor_id)?;
        self.set_sensor_time(range.t_nanos);
        self.scalar(&entities.events, range.t_nanos, f64::from(range.range_m), "ranges/events")
    }

    /// One GNSS fix: the heading always, the antenna position once a frame is known.
    pub fn log_pose(&mut self, pose: &PoseEvent) -> Result<(), RecordError> {
        self.counters.poses += 1;
        self.set_sensor_time(pose.t_nanos);
        let heading_deg = pose.heading_rad.to_degrees();
        self.series
            .push(&self.stream, &self.heading, sensor_nanos(pose.t_nanos), heading_deg)
            .map_err(logged("vehicle/heading_deg"))?;
        let Some(frame) = self.frame else {
            self.counters.poses_without_frame += 1;
            return Ok(());
        };
        let antenna_m = frame.local.to_local(pose.lat_deg, pose.lon_deg);
        if !finite(antenna_m) {
            return Ok(());
        }
        self.stream
            .log(
                "world/antenna",
                &Points3D::new([point(antenna_m)])
                    .with_colors([color(ANTENNA_RGB)])
                    .with_radii([Radius::new_ui_points(3.0)]),
            )
            .map_err(logged("world/antenna"))
    }

    /// Where an anchor truly is: kept (one position per anchor, the latest)
    /// and logged with the others as soon as the map's frame is known.
    pub fn log_truth(&mut self, truth: &AnchorTruth) -> Result<(), RecordError> {
        self.counters.truths += 1;
        if !truth.lat_deg.is_finite() || !truth.lon_deg.is_finite() {
            return Ok(());
        }
        let position = [truth.lat_deg, truth.lon_deg];
        let full = self.truth_lat_lon_deg.len() >= MAX_TRACKED_ANCHORS;
        match self.truth_lat_lon_deg.get_mut(&truth.anchor_id) {
            Some(kept) if *kept == position => return Ok(()),
            Some(kept) => *kept = position,
            None if full => {
                self.counters.truths_dropped += 1;
                return Ok(());
            }
            None => {
                self.truth_lat_lon_deg.insert(truth.anchor_id, position);
            }
        }
        self.log_truth_points()
    }

    /// One aligned bin: the tag (and, now and then, its path) and the raw
    /// range of every masked-in slot, at the bin's close.
    pub fn log_bin(&mut self, bin: &AlignedBin) -> Result<(), RecordError> {
        self.counters.bins += 1;
        if self.counters.bins.is_multiple_of(FLUSH_EVERY_BINS) {
            // By the data's clock as well as Rerun's wall-clock tick: what
            // waits in the recorder is a few seconds of drive however fast
            // the drive is replayed. The series first, which wait here.
            self.series.send(&self.stream).map_err(logged("series"))?;
            if self.flush_waits {
                self.stream.flush_blocking().map_err(RecordError::Flush)?;
            } else {
                self.stream.flush_async().map_err(RecordError::Flush)?;
            }
        } else if self.series.due() {
            self.series.send(&self.stream).map_err(logged("series"))?;
        }
        self.adopt_frame(bin.origin, false)?;
        self.set_sensor_time(bin.header.t_sensor_nanos);
        if bin.has_pose != 0 && finite(bin.tag_m) {
            let tag = point(bin.tag_m);
            self.stream
                .log(
                    "world/tag",
                    &Points3D::new([tag]).with_colors([color(TAG_RGB)]).with_radii([Radius::new_ui_points(5.0)]),
                )
                .map_err(logged("world/tag"))?;
            self.path.push(tag);
            self.path_bins += 1;
            if self.path_bins.is_multiple_of(PATH_LOG_EVERY_BINS) || self.path_bins == 1 {
                // The newest point too, in case decimation skipped it.
                let strip =
                    self.path.points.iter().copied().chain((self.path.points.last() != Some(&tag)).then_some(tag));
                self.stream
                    .log("world/tag_path", &LineStrips3D::new([strip]).with_colors([color(TAG_RGB)]))
                    .map_err(logged("world/tag_path"))?;
            }
        }
        for slot in 0..MAX_SLOTS {
            if bin.mask[slot] == 0 || bin.owned[slot] == 0 {
                continue;
            }
            let entities = self.anchor(bin.anchor_id[slot])?;
            self.scalar(&entities.raw, bin.header.t_sensor_nanos, f64::from(bin.range_m[slot]), "ranges/raw")?;
        }
        // An anchor that found no slot, named once (at most as many as are tracked).
        let id = bin.refused_anchor_id;
        if bin.refused_ranges > 0 && self.refused.len() < MAX_TRACKED_ANCHORS && self.refused.insert(id) {
            self.counters.refused_anchors += 1;
            let text = format!(
                "anchor {id}: no slot free (all {MAX_SLOTS} held by anchors in range); its ranges are refused, not mapped"
            );
            self.stream
                .log(REFUSED_ANCHORS, &TextLog::new(text).with_level(rerun::TextLogLevel::WARN))
                .map_err(logged(REFUSED_ANCHORS))?;
        }
        Ok(())
    }

    /// One denoised bin: the denoised range of every masked-in slot.
    pub fn log_denoised(&mut self, denoised: &DenoisedBin) -> Result<(), RecordError> {
        self.counters.denoised += 1;
        let bin = &denoised.bin;
        self.set_sensor_time(bin.header.t_sensor_nanos);
        for slot in 0..MAX_SLOTS {
            if bin.mask[slot] == 0 || bin.owned[slot] == 0 {
                continue;
            }
            let entities = self.anchor(bin.anchor_id[slot])?;
            let t = bin.header.t_sensor_nanos;
            self.scalar(&entities.denoised, t, f64::from(denoised.denoised_m[slot]), "ranges/denoised")?;
            // The model's own 1-sigma, where it estimates one.
            let sigma_m = (0.5 * f64::from(denoised.log_variance[slot])).exp();
            if denoised.has_variance == 1 && sigma_m.is_finite() {
                self.scalar(&entities.sigma, t, sigma_m, "uncertainty")?;
            }
            // Against the cone's current fix, once there is one.
            let id = bin.anchor_id[slot];
            if let Ok(at) = self.estimates_m.binary_search_by_key(&id, |&(a, _)| a)
                && let cone_m = self.estimates_m[at].1
                && bin.has_pose != 0
                && finite(bin.tag_m)
            {
                let residual_m = f64::from(denoised.denoised_m[slot]) - self.heights.slant_m(id, bin.tag_m, cone_m);
                if residual_m.is_finite() {
                    self.counters.residuals += 1;
                    self.scalar(&entities.residual, t, residual_m, RESIDUALS)?;
                }
            }
        }
        Ok(())
    }

    /// One map: the cones with a fix (labelled, coloured by status) and their
    /// covariance ellipses, and the work-zone polygon (cleared below 3 vertices).
    pub fn log_map(&mut self, map: &MapState) -> Result<(), RecordError> {
        self.counters.maps += 1;
        // A map that says what the last one said is not logged again: the
        // viewer shows the last value until the next.
        let digest = map_digest(map);
        if self.last_map == Some(digest) {
            self.counters.maps_unchanged += 1;
            return Ok(());
        }
        self.last_map = Some(digest);
        self.adopt_frame(map.origin, true)?;
        self.set_sensor_time(map.header.t_sensor_nanos);

        self.estimates_m.clear();
        self.estimates_m.extend(
            map.cones_in_slots()
                .iter()
                .filter(|c| c.status != cone_status::PENDING && finite(c.position_m))
                .map(|c| (c.anchor_id, c.position_m)),
        );
        self.estimates_m.sort_unstable_by_key(|&(id, _)| id);
        // The zone in hand at every map; the cones mapped before only
        // when they change (one retires, one is heard again), so that a
        // map's cost does not grow with the cones mapped.
        let localised = self.log_cones(map.cones_in_slots(), "world/cones", "world/cones/ellipses")?;
        if self.last_retired != Some(map.retired_digest) {
            self.last_retired = Some(map.retired_digest);
            self.log_mapped(map.cones_retired())?;
        }

        self.polygon.clear();
        let vertices = map.polygon();
        if vertices.len() >= 3 && vertices.iter().all(|v| finite(*v)) {
            self.polygon.extend(vertices.iter().map(|v| point(*v)));
            self.polygon.push(point(vertices[0]));
        }
        let strips = (!self.polygon.is_empty()).then_some(self.polygon.iter().copied());
        self.stream
            .log("world/polygon", &LineStrips3D::new(strips).with_colors([color(POLYGON_RGB)]))
            .map_err(logged("world/polygon"))?;
        self.stream
            .log("map/localised_cones", &Scalars::single(f64::from(localised + self.mapped_localised())))
            .map_err(logged("map/localised_cones"))
    }

    /// The groups of the cones mapped before that changed since they were
    /// last logged.
    fn log_mapped(&mut self, retired: &[ConeEstimate]) -> Result<(), RecordError> {
        let mut cones = std::mem::take(&mut self.group_cones);
        let result = (0..MAPPED_GROUPS).try_for_each(|g| {
            cones.clear();
            cones.extend(retired.iter().filter(|c| c.anchor_id as usize % MAPPED_GROUPS == g));
            let digest = cones_digest(&cones);
            if self.mapped[g].logged != Some(digest) {
                let (points, ellipses) = (self.mapped[g].points.clone(), self.mapped[g].ellipses.clone());
                self.mapped[g].localised = self.log_cones(&cones, points, ellipses)?;
                self.mapped[g].logged = Some(digest);
            }
            Ok(())
        });
        self.group_cones = cones;
        result
    }

    /// Of the cones mapped before as last logged, those localised.
    fn mapped_localised(&self) -> u32 {
        self.mapped.iter().map(|g| g.localised).sum()
    }

    /// Log every group of the cones mapped before with the next map.
    fn forget_mapped(&mut self) {
        self.last_retired = None;
        for group in &mut self.mapped {
            group.logged = None;
        }
    }

    /// `cones` with a fix as points at `points` and their ellipses at
    /// `ellipses`; how many of them are localised.
    fn log_cones(
        &mut self,
        cones: &[ConeEstimate],
        points: impl Into<EntityPath>,
        ellipses: impl Into<EntityPath>,
    ) -> Result<u32, RecordError> {
        self.cone_points.clear();
        self.cone_colors.clear();
        self.cone_labels.clear();
        self.ellipses.clear();
        self.ellipse_colors.clear();
        let mut localised = 0u32;
        for cone in cones {
            let color = match cone.status {
                cone_status::LOCALISED => color(LOCALISED_RGB),
                cone_status::FAILED => color(FAILED_RGB),
                cone_status::SIDE_UNKNOWN => color(SIDE_UNKNOWN_RGB),
                // No fix yet: nothing to draw.
                _ => continue,
            };
            if !finite(cone.position_m) {
                continue;
            }
            localised += u32::from(cone.status == cone_status::LOCALISED);
            self.cone_points.push(point(cone.position_m));
            self.cone_colors.push(color);
            self.cone_labels.push(if cone.status == cone_status::SIDE_UNKNOWN {
                format!("{} (side unknown)", cone.anchor_id)
            } else {
                cone.anchor_id.to_string()
            });
            if let Some(ellipse) = Ellipse::from_covariance(cone.covariance_m2, ELLIPSE_SIGMAS) {
                self.ellipses.push(ellipse.outline(cone.position_m).map(|[x, y]| [x, y, 0.0]));
                self.ellipse_colors.push(color);
            }
        }
        self.stream
            .log(
                points,
                &Points3D::new(self.cone_points.iter().copied())
                    .with_colors(self.cone_colors.iter().copied())
                    .with_labels(self.cone_labels.iter().map(String::as_str))
                    .with_radii([Radius::new_ui_points(5.0)]),
            )
            .map_err(logged("world/cones"))?;
        self.stream
            .log(
                ellipses,
                &LineStrips3D::new(self.ellipses.iter().copied()).with_colors(self.ellipse_colors.iter().copied()),
            )
            .map_err(logged("world/cones/ellipses"))?;
        Ok(localised)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn diagonal_covariance_gives_axis_aligned_two_sigma_semi_axes() {
        let e = Ellipse::from_covariance([4.0, 0.0, 0.0, 1.0], 2.0).unwrap_or(Ellipse {
            major_m: 0.0,
            minor_m: 0.0,
            angle_rad: 1.0,
        });
        assert!(close(e.major_m, 4.0) && close(e.minor_m, 2.0) && close(e.angle_rad, 0.0), "{e:?}");
        // The larger variance north: the major axis points north.
        let e = Ellipse::from_covariance([1.0, 0.0, 0.0, 9.0], 2.0);
        assert!(
            e.is_some_and(|e| close(e.major_m, 6.0)
                && close(e.minor_m, 2.0)
                && close(e.angle_rad, std::f64::consts::FRAC_PI_2)),
            "{e:?}"
        );
        let outline: [[f32; 2]; ELLIPSE_POINTS] =
            Ellipse { major_m: 4.0, minor_m: 2.0, angle_rad: 0.0 }.outline([10.0, -5.0]);
        let max_x = outline.iter().map(|p| p[0]).fold(f32::MIN, f32::max);
        let max_y = outline.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
        assert!((max_x - 14.0).abs() < 1e-4 && (max_y - -3.0).abs() < 1e-2, "{max_x} {max_y}");
        assert_eq!(outline[0], outline[ELLIPSE_POINTS - 1]);
    }

    #[test]
    fn rotated_covariance_is_recovered_and_its_outline_lies_on_the_n_sigma_contour() {
        let (angle, major_var, minor_var) = (0.7f64, 2.5f64, 0.4f64);
        let (s, c) = angle.sin_cos();
        // R diag(major, minor) R^T.
        let cov = [
            c * c * major_var + s * s * minor_var,
            c * s * (major_var - minor_var),
            c * s * (major_var - minor_var),
            s * s * major_var + c * c * minor_var,
        ];
        let e = Ellipse::from_covariance(cov, 2.0);
        assert!(
            e.is_some_and(|e| close(e.major_m, 2.0 * major_var.sqrt())
                && close(e.minor_m, 2.0 * minor_var.sqrt())
                && close(e.angle_rad, angle)),
            "{e:?}"
        );
        let Some(e) = e else { return };
        let det = cov[0] * cov[3] - cov[1] * cov[2];
        let outline: [[f32; 2]; 17] = e.outline([0.0, 0.0]);
        for p in outline {
            let (x, y) = (f64::from(p[0]), f64::from(p[1]));
            // Mahalanobis distance with the inverse [d -b; -b a] / det.
            let m2 = (cov[3] * x * x - 2.0 * cov[1] * x * y + cov[0] * y * y) / det;
            assert!((m2 - 4.0).abs() < 1e-4, "{p:?}: {m2}");
        }
    }

    #[test]
    fn degenerate_covariances_give_no_ellipse() {
        assert!(Ellipse::from_covariance([0.0; 4], 2.0).is_none());
        assert!(Ellipse::from_covariance([f64::NAN, 0.0, 0.0, 1.0], 2.0).is_none());
        assert!(Ellipse::from_covariance([1.0, 2.0, 2.0, 1.0], 2.0).is_none(), "indefinite");
        // Rank one (a line): a flat ellipse.
        let e = Ellipse::from_covariance([1.0, 1.0, 1.0, 1.0], 1.0);
        assert!(e.is_some_and(|e| close(e.minor_m, 0.0) && close(e.major_m, 2f64.sqrt())), "{e:?}");
    }

    #[test]
    fn anchors_beyond_the_tracked_ones_share_one_set_of_entities() -> anyhow::Result<()> {
        let (stream, storage) = RecordingStreamBuilder::new(APPLICATION_ID).memory()?;
        let mut recorder = Recorder::new(stream);
        let extra = 1000;
        for id in 0..(MAX_TRACKED_ANCHORS + extra) as u32 {
            let range = RangeEvent { t_nanos: u64::from(id) * 1000, anchor_id: id, range_m: 5.0, ..Default::default() };
            recorder.log_range(&range)?;
        }
        assert_eq!(recorder.anchors.len(), MAX_TRACKED_ANCHORS);
        assert_eq!(recorder.counters().ranges_untracked, extra as u64);
        assert_eq!(recorder.counters().ranges, (MAX_TRACKED_ANCHORS + extra) as u64);
        recorder.stream.flush_blocking()?;
        // The recording's entity paths: one per tracked anchor and the shared one, not one per id.
        let mut paths = std::collections::BTreeSet::new();
        for msg in storage.take() {
            if let rerun::log::LogMsg::ArrowMsg(_, arrow) = msg {
                let chunk = rerun::log::Chunk::from_arrow_msg(&arrow)?;
                paths.insert(chunk.entity_path().to_string());
            }
        }
        let events: Vec<&String> = paths.iter().filter(|p| p.starts_with("/ranges/events/")).collect();
        assert_eq!(events.len(), MAX_TRACKED_ANCHORS + 1, "{:?}", &events[..3]);
        assert!(paths.contains("/ranges/events/untracked"));
        Ok(())
    }

    #[test]
    fn the_cones_mapped_before_are_logged_when_they_change_and_the_zone_in_hand_at_every_map() -> anyhow::Result<()> {
        let (stream, storage) = RecordingStreamBuilder::new(APPLICATION_ID).memory()?;
        let mut recorder = Recorder::new(stream);
        let cone = |anchor_id: u32, east_m: f64| ConeEstimate {
            anchor_id,
            status: cone_status::LOCALISED,
            position_m: [east_m, 4.0],
            covariance_m2: [0.01, 0.0, 0.0, 0.02],
            ..ConeEstimate::default()
        };
        // 100 cones mapped before, two in hand that move a little at every map.
        let mut map = MapState {
            origin: FrameOrigin { lat_deg: 48.0, lon_deg: 11.0 },
            n_cones: 102,
            n_in_slots: 2,
            retired_digest: 7,
            ..MapState::default()
        };
        for k in 0..100u32 {
            map.cones[2 + k as usize] = cone(100 + k, -1000.0 - f64::from(k));
        }
        for k in 0..20u64 {
            map.header.t_sensor_nanos = (k + 1) * 100_000_000;
            map.cones[0] = cone(1, 0.01 * k as f64);
            map.cones[1] = cone(2, 5.0 + 0.01 * k as f64);
            if k == 10 {
                // One more retires: the store changed.
                map.n_cones = 103;
                map.cones[102] = cone(300, -2000.0);
                map.retired_digest = 8;
            }
            recorder.log_map(&map)?;
        }
        recorder.stream.flush_blocking()?;
        let mut rows: BTreeMap<String, usize> = BTreeMap::new();
        for msg in storage.take() {
            if let rerun::log::LogMsg::ArrowMsg(_, arrow) = msg {
                let chunk = rerun::log::Chunk::from_arrow_msg(&arrow)?;
                *rows.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
            }
        }
        assert_eq!(rows.get("/world/cones"), Some(&20), "{rows:?}");
        // Every group once, then the group of the cone that retired once more.
        let group = |g: usize| format!("/world/cones_mapped/{g}");
        let retired_group = 300 % MAPPED_GROUPS;
        for g in 0..MAPPED_GROUPS {
            let again = usize::from(g == retired_group);
            assert_eq!(rows.get(&group(g)), Some(&(1 + again)), "group {g}: {rows:?}");
            assert_eq!(rows.get(&format!("{}/ellipses", group(g))), Some(&(1 + again)), "group {g}: {rows:?}");
        }
        assert_eq!(recorder.mapped_localised(), 101);
        Ok(())
    }

    #[test]
    fn tag_path_stays_bounded_and_spans_the_whole_drive() {
        let mut path = TagPath::new(16);
        for i in 0..1000 {
            path.push([i as f32, 0.0, 0.0]);
            assert!(path.points.len() <= 16);
        }
        assert_eq!(path.points.first().map(|p| p[0]), Some(0.0));
        assert!(path.points.last().is_some_and(|p| p[0] > 900.0), "{:?}", path.points.last());
        assert!(path.points.windows(2).all(|w| w[0][0] < w[1][0]));
    }
}
