//! What every conemap process agrees on: the fixed capacities, the
//! `#[repr(C)]` zero-copy payloads passed between the pipeline's services,
//! and the services' names and buffer sizes.
//!
//! ```text
//! ingest ──RangeEvent/PoseEvent/AnchorTruth──► binner ──AlignedBin──► denoiser ──DenoisedBin──► mapper ──MapState──►
//! ```
//!
//! Every payload starts with a [`Header`]: a per-publisher sequence number
//! (gaps are how a subscriber sees a lost sample), the sensor time of the bin
//! it belongs to, and per-stage host-clock stamps from which the pipeline
//! measures its own latency. Keeping the capacities here means a dataset, a
//! model and a service can never disagree on how many anchor slots a bin has.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

pub mod topics;

pub use formats::{MAX_ANCHORS_PER_BIN, MAX_MAP_CONES, MAX_POLYGON_VERTICES, MAX_SLOTS, N_MAX_ANCHORS};

/// The pipeline's stages, in order: the index of each one's [`StageStamp`].
#[repr(usize)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Stage {
    /// Device, log or simulator events in.
    Ingest = 0,
    /// Events to aligned bins.
    Binner = 1,
    /// Ranges denoised.
    Denoiser = 2,
    /// Cones localised, polygon built.
    Mapper = 3,
}

impl Stage {
    /// Every stage, in pipeline order.
    pub const ALL: [Stage; 4] = [Stage::Ingest, Stage::Binner, Stage::Denoiser, Stage::Mapper];

    /// The stage's name in logs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Ingest => "ingest",
            Stage::Binner => "binner",
            Stage::Denoiser => "denoiser",
            Stage::Mapper => "mapper",
        }
    }
}

/// When one stage took a payload in and sent its result on, in nanoseconds
/// of the host's monotonic clock (`CLOCK_MONOTONIC`, shared by all processes
/// on one machine); 0 where the stage has not seen the payload.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::StageStamp"))]
pub struct StageStamp {
    /// The input arrived (for the binner: the bin closed).
    pub received_mono_nanos: u64,
    /// The output was handed to iceoryx2.
    pub sent_mono_nanos: u64,
}

/// The header every payload carries.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::Header"))]
pub struct Header {
    /// Per-publisher sequence number, 0 for its first sample and one more for
    /// each after: a jump is a lost sample, a drop back to 0 a restarted publisher.
    pub seq: u64,
    /// Sensor time of the event, or of the bin's close, nanoseconds.
    pub t_sensor_nanos: u64,
    /// Flags ([`Header::END_OF_STREAM`]).
    pub flags: u32,
    /// Padding, always 0.
    pub reserved: u32,
    /// Per-stage stamps, indexed by [`Stage`].
    pub stamps: [StageStamp; 4],
}

impl Header {
    /// The source has ended: no payload follows on this topic. The payload
    /// that carries it holds no data; each stage flushes and passes it on.
    pub const END_OF_STREAM: u32 = 1;

    /// Whether this is an end-of-stream marker.
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & Self::END_OF_STREAM != 0
    }

    /// The stamp of `stage`.
    pub fn stamp(&self, stage: Stage) -> &StageStamp {
        &self.stamps[stage as usize]
    }

    /// The stamp of `stage`, to fill in.
    pub fn stamp_mut(&mut self, stage: Stage) -> &mut StageStamp {
        &mut self.stamps[stage as usize]
    }
}

/// Simulator truth labels of a range ([`RangeEvent::labels`]).
pub mod labels {
    /// The range carries labels at all (simulator data).
    pub const KNOWN: u8 = 1;
    /// The range was taken in non-line-of-sight.
    pub const NLOS: u8 = 2;
    /// The range lies in a burst segment.
    pub const BURST: u8 = 4;
}

/// One two-way-ranging result, as ingest read it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::RangeEvent"))]
pub struct RangeEvent {
    /// Sequence, sensor time (= `t_nanos`) and stamps.
    pub header: Header,
    /// Measurement time on the sensor clock.
    pub t_nanos: u64,
    /// The anchor's radio id.
    pub anchor_id: u32,
    /// Measured range.
    pub range_m: f32,
    /// Bit set of [`labels`]; 0 for real devices.
    pub labels: u8,
    /// Padding, always 0.
    pub reserved: [u8; 7],
}

/// One GNSS-antenna fix with heading, as ingest read it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::PoseEvent"))]
pub struct PoseEvent {
    /// Sequence, sensor time (= `t_nanos`) and stamps.
    pub header: Header,
    /// Fix time on the sensor clock.
    pub t_nanos: u64,
    /// Antenna latitude, WGS84 degrees.
    pub lat_deg: f64,
    /// Antenna longitude, WGS84 degrees.
    pub lon_deg: f64,
    /// Heading clockwise from north.
    pub heading_rad: f64,
    /// The fix's 1-sigma position error per horizontal axis, metres, where
    /// the receiver says it (NMEA GST); 0 where it does not.
    pub sigma_m: f64,
}

/// Where an anchor truly is (simulator only); the visualiser and the run
/// summary score the map against it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::AnchorTruth"))]
pub struct AnchorTruth {
    /// Sequence and stamps.
    pub header: Header,
    /// The anchor's radio id.
    pub anchor_id: u32,
    /// Padding, always 0.
    pub reserved: u32,
    /// Latitude, WGS84 degrees.
    pub lat_deg: f64,
    /// Longitude, WGS84 degrees.
    pub lon_deg: f64,
}

/// The local planar frame of a bin: east/north metres from an origin.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::FrameOrigin"))]
pub struct FrameOrigin {
    /// Origin latitude, WGS84 degrees.
    pub lat_deg: f64,
    /// Origin longitude, WGS84 degrees.
    pub lon_deg: f64,
}

/// One 0.1 s bin: the newest range of each visible anchor in its slot and
/// the tag pose interpolated to the bin's close.
#[repr(C)]
#[serde_with::serde_as]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::AlignedBin"))]
pub struct AlignedBin {
    /// Sequence, sensor time of the bin's close and stamps.
    pub header: Header,
    /// Bin index since the binner started (dense, strictly increasing).
    pub index: u64,
    /// The frame that `tag_m` is in.
    pub origin: FrameOrigin,
    /// Tag position, east/north metres; meaningless where `has_pose` is 0.
    pub tag_m: [f64; 2],
    /// Vehicle heading clockwise from north.
    pub heading_rad: f64,
    /// 1 if the pose is known at the bin's close.
    pub has_pose: u8,
    /// 1 if `nlos` holds simulator labels.
    pub has_labels: u8,
    /// 1 where the slot holds a range in this bin.
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub mask: [u8; MAX_SLOTS],
    /// 1 where the slot belongs to an anchor (it may still be masked).
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub owned: [u8; MAX_SLOTS],
    /// Simulator NLOS label per slot, 0 elsewhere.
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub nlos: [u8; MAX_SLOTS],
    /// Padding, always 0.
    pub reserved: [u8; 2],
    /// The anchor id owning each slot, 0 where `owned` is 0.
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub anchor_id: [u32; MAX_SLOTS],
    /// The slot's range in this bin, 0 where masked.
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub range_m: [f32; MAX_SLOTS],
    /// The 1-sigma position error per horizontal axis of the fixes that
    /// place this bin's ranges, metres: the larger of the two around the
    /// close; 0 where the receiver gives none.
    pub pose_sigma_m: f32,
    /// The tag position, east/north metres, when the slot's range was
    /// measured (up to a bin before the close that `tag_m` is at); `tag_m`
    /// where that is not known, 0 where masked.
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub range_tag_m: [[f64; 2]; MAX_SLOTS],
    /// Empty bins the binner skipped just before this one (the sensor clock
    /// jumped ahead by more than its empty-run limit): the gap in `index`
    /// they leave is not a loss.
    pub skipped_before: u64,
    /// The first anchor whose ranges in this bin found no slot free (every
    /// one held by another), 0 where none did.
    pub refused_anchor_id: u32,
    /// Ranges of this bin refused for want of a slot, every anchor's.
    pub refused_ranges: u32,
}

/// An aligned bin with its ranges denoised.
#[repr(C)]
#[serde_with::serde_as]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::DenoisedBin"))]
pub struct DenoisedBin {
    /// The bin as the binner sent it (its header's stamps extended).
    pub bin: AlignedBin,
    /// Denoised range per slot, 0 where masked.
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub denoised_m: [f32; MAX_SLOTS],
    /// 1 where `denoised_m` are the raw ranges themselves (method `raw`),
    /// each measured where `range_tag_m` says; 0 for a denoiser's output.
    pub passthrough: u8,
    /// 1 where a denoiser's output is the range where `range_tag_m` says
    /// (its training target was the range where it was measured); 0 where it
    /// is the range at the bin's close, where `tag_m` is.
    pub at_measurement: u8,
    /// 1 where `log_variance` holds the denoiser's own estimate of each
    /// range's error variance (a model with an uncertainty output); 0 where
    /// it estimates none and every range weighs alike.
    pub has_variance: u8,
    /// Padding, always 0.
    pub reserved: [u8; 5],
    /// Log of each denoised range's error variance (log m^2) where
    /// `has_variance` is 1, 0 where masked or none is estimated.
    #[serde_as(as = "[_; MAX_SLOTS]")]
    pub log_variance: [f32; MAX_SLOTS],
}

impl Default for AlignedBin {
    /// Every field 0: no pose, no slot owned.
    fn default() -> Self {
        Self {
            header: Header::default(),
            index: 0,
            origin: FrameOrigin::default(),
            tag_m: [0.0; 2],
            heading_rad: 0.0,
            has_pose: 0,
            has_labels: 0,
            mask: [0; MAX_SLOTS],
            owned: [0; MAX_SLOTS],
            nlos: [0; MAX_SLOTS],
            reserved: [0; 2],
            anchor_id: [0; MAX_SLOTS],
            range_m: [0.0; MAX_SLOTS],
            pose_sigma_m: 0.0,
            range_tag_m: [[0.0; 2]; MAX_SLOTS],
            skipped_before: 0,
            refused_anchor_id: 0,
            refused_ranges: 0,
        }
    }
}

impl Default for DenoisedBin {
    /// Every field 0.
    fn default() -> Self {
        Self {
            bin: AlignedBin::default(),
            denoised_m: [0.0; MAX_SLOTS],
            passthrough: 0,
            at_measurement: 0,
            has_variance: 0,
            reserved: [0; 5],
            log_variance: [0.0; MAX_SLOTS],
        }
    }
}

impl DenoisedBin {
    /// Where the tag was for slot `slot`'s `denoised_m`: where its range
    /// was measured for raw ranges and models trained on that instant, the
    /// bin's close otherwise.
    pub fn denoised_tag_m(&self, slot: usize) -> [f64; 2] {
        if self.passthrough == 1 || self.at_measurement == 1 { self.bin.range_tag_m[slot] } else { self.bin.tag_m }
    }

    /// The map weight of slot `slot`'s range: the inverse of its estimated
    /// variance where the denoiser estimates one, else 1; with the fix's own
    /// error ([`AlignedBin::pose_sigma_m`]) added to that variance where
    /// the receiver gives one (a weight of 1 standing for
    /// [`NOMINAL_RANGE_SIGMA_M`]). `None` for a variance that gives no
    /// finite positive weight (a NaN, or a log so large or small that its
    /// inverse is 0 or infinite), which the mapper refuses and counts.
    pub fn map_weight(&self, slot: usize) -> Option<f64> {
        if self.has_variance == 0 {
            return Some(self.bin.raw_weight());
        }
        let w = (-f64::from(self.log_variance[slot])).exp();
        let pose = self.bin.pose_variance_m2();
        let w = if pose > 0.0 && w.is_finite() && w > 0.0 { 1.0 / (1.0 / w + pose) } else { w };
        (w.is_finite() && w > 0.0).then_some(w)
    }
}

/// The range error that a raw range's weight of 1 stands for, metres: a
/// UWB two-way range's 1-sigma in line of sight. Only the ratio to a fix's
/// own error matters (a constant weight moves no estimate).
pub const NOMINAL_RANGE_SIGMA_M: f64 = 0.1;

impl AlignedBin {
    /// The variance the fixes placing this bin add to each of its ranges,
    /// m^2: [`AlignedBin::pose_sigma_m`] squared (a position error per axis
    /// projects onto any line of sight whole), 0 where the receiver gives
    /// none or a value that is not a finite positive length.
    pub fn pose_variance_m2(&self) -> f64 {
        let s = f64::from(self.pose_sigma_m);
        if s.is_finite() && s > 0.0 { s * s } else { 0.0 }
    }

    /// The weight of a raw range in this bin: 1 where the fixes carry no
    /// error of their own, less as it grows against [`NOMINAL_RANGE_SIGMA_M`].
    pub fn raw_weight(&self) -> f64 {
        1.0 / (1.0 + self.pose_variance_m2() / (NOMINAL_RANGE_SIGMA_M * NOMINAL_RANGE_SIGMA_M))
    }
}

/// What the mapper knows of one cone.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::ConeEstimate"))]
pub struct ConeEstimate {
    /// The anchor's radio id.
    pub anchor_id: u32,
    /// A [`cone_status`] value.
    pub status: u8,
    /// Padding, always 0.
    pub reserved: [u8; 3],
    /// Observations the estimate rests on.
    pub observations: u32,
    /// Gauss-Newton iterations of the last update.
    pub iterations: u32,
    /// Position, east/north metres in the map's frame.
    pub position_m: [f64; 2],
    /// Position, WGS84 `[lat, lon]` degrees.
    pub lat_lon_deg: [f64; 2],
    /// Position covariance, row-major 2x2, square metres.
    pub covariance_m2: [f64; 4],
}

/// States of a [`ConeEstimate`].
pub mod cone_status {
    /// Too few observations or too poor a geometry for a fix yet.
    pub const PENDING: u8 = 0;
    /// Localised.
    pub const LOCALISED: u8 = 1;
    /// The last solve failed; the previous fix, if any, is kept.
    pub const FAILED: u8 = 2;
    /// A fit, held back: its mirror image across the tag path fits the
    /// ranges about as well (a single straight pass cannot tell the two
    /// sides of the road apart), so which side the cone is on is not known
    /// yet. Its position is the fit the mapper would publish; feeds, the
    /// work-zone polygon and the fleet leave it out until a bend in the
    /// path or another pass settles the side.
    pub const SIDE_UNKNOWN: u8 = 3;

    /// Whether a cone in this state is published where it is (a fix, or a
    /// failed update's last fix).
    pub const fn published(status: u8) -> bool {
        matches!(status, LOCALISED | FAILED)
    }
}

/// The map after a bin: every cone seen so far and the work-zone polygon.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("conemap::MapState"))]
pub struct MapState {
    /// Sequence, sensor time of the bin's close and stamps.
    pub header: Header,
    /// Index of the bin this map includes last.
    pub bin_index: u64,
    /// The frame of every position.
    pub origin: FrameOrigin,
    /// Cones in use in `cones`.
    pub n_cones: u32,
    /// Vertices in use in `polygon_m`, counter-clockwise (0 below 3 localised cones).
    pub n_polygon_vertices: u32,
    /// Of the cones in use, the first this many own a slot; the rest gave it up.
    pub n_in_slots: u32,
    /// A digest of the cones that gave their slot up: it changes when they
    /// do (one retires, one is heard again), and only then; 0 with none.
    pub retired_digest: u64,
    /// Cones: those owning a slot in slot order, then those that gave
    /// their slot up (silent for a while), oldest first.
    pub cones: [ConeEstimate; MAX_MAP_CONES],
    /// Work-zone polygon, east/north metres.
    pub polygon_m: [[f64; 2]; MAX_POLYGON_VERTICES],
}

// By hand: arrays longer than 32 have no `Default`.
impl Default for MapState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            bin_index: 0,
            origin: FrameOrigin::default(),
            n_cones: 0,
            n_polygon_vertices: 0,
            n_in_slots: 0,
            retired_digest: 0,
            cones: [ConeEstimate::default(); MAX_MAP_CONES],
            polygon_m: [[0.0; 2]; MAX_POLYGON_VERTICES],
        }
    }
}

impl MapState {
    /// The cones in use.
    pub fn cones(&self) -> &[ConeEstimate] {
        &self.cones[..(self.n_cones as usize).min(MAX_MAP_CONES)]
    }

    /// The cones in use that own a slot: the zone in hand.
    pub fn cones_in_slots(&self) -> &[ConeEstimate] {
        let cones = self.cones();
        &cones[..(self.n_in_slots as usize).min(cones.len())]
    }

    /// The cones in use that gave their slot up: mapped before.
    pub fn cones_retired(&self) -> &[ConeEstimate] {
        let cones = self.cones();
        &cones[(self.n_in_slots as usize).min(cones.len())..]
    }

    /// The polygon's vertices in use.
    pub fn polygon(&self) -> &[[f64; 2]] {
        &self.polygon_m[..(self.n_polygon_vertices as usize).min(MAX_POLYGON_VERTICES)]
    }
}

/// Payloads that start with a [`Header`], so generic code can stamp them
/// (with the `shm` feature: what travels over iceoryx2).
#[cfg(feature = "shm")]
pub trait Payload: Copy + Default + core::fmt::Debug + ZeroCopySend + 'static {
    /// The header.
    fn header(&self) -> &Header;
    /// The header, to fill in.
    fn header_mut(&mut self) -> &mut Header;
}

#[cfg(feature = "shm")]
macro_rules! payload {
    ($($t:ty => $($field:ident).+;)*) => {$(
        impl Payload for $t {
            fn header(&self) -> &Header {
                &self.$($field).+
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.$($field).+
            }
        }
    )*};
}

#[cfg(feature = "shm")]
payload! {
    RangeEvent => header;
    PoseEvent => header;
    AnchorTruth => header;
    AlignedBin => header;
    DenoisedBin => bin.header;
    MapState => header;
}

#[cfg(test)]
mod tests {
    use core::mem::{align_of, offset_of, size_of};

    use super::*;

    // The layouts are the wire format between processes that may be built
    // apart: a change here must be deliberate.
    #[test]
    fn header_layout() {
        assert_eq!(size_of::<StageStamp>(), 16);
        assert_eq!(size_of::<Header>(), 24 + 4 * 16);
        assert_eq!(align_of::<Header>(), 8);
        assert_eq!(offset_of!(Header, seq), 0);
        assert_eq!(offset_of!(Header, t_sensor_nanos), 8);
        assert_eq!(offset_of!(Header, flags), 16);
        assert_eq!(offset_of!(Header, stamps), 24);
    }

    #[test]
    fn event_layouts() {
        assert_eq!(size_of::<RangeEvent>(), 88 + 24);
        assert_eq!(offset_of!(RangeEvent, t_nanos), 88);
        assert_eq!(offset_of!(RangeEvent, anchor_id), 96);
        assert_eq!(offset_of!(RangeEvent, range_m), 100);
        assert_eq!(offset_of!(RangeEvent, labels), 104);
        assert_eq!(size_of::<PoseEvent>(), 88 + 40);
        assert_eq!(offset_of!(PoseEvent, heading_rad), 112);
        assert_eq!(offset_of!(PoseEvent, sigma_m), 120);
        assert_eq!(size_of::<AnchorTruth>(), 88 + 24);
        assert_eq!(offset_of!(AnchorTruth, lat_deg), 96);
    }

    #[test]
    fn bin_layouts() {
        assert_eq!(offset_of!(AlignedBin, index), 88);
        assert_eq!(offset_of!(AlignedBin, origin), 96);
        assert_eq!(offset_of!(AlignedBin, tag_m), 112);
        assert_eq!(offset_of!(AlignedBin, heading_rad), 128);
        assert_eq!(offset_of!(AlignedBin, has_pose), 136);
        // Explicit padding only: every byte of a sample is a field.
        assert_eq!(offset_of!(AlignedBin, mask), 138);
        assert_eq!(offset_of!(AlignedBin, owned), 138 + 64);
        assert_eq!(offset_of!(AlignedBin, nlos), 138 + 128);
        assert_eq!(offset_of!(AlignedBin, reserved), 138 + 192);
        assert_eq!(offset_of!(AlignedBin, anchor_id), 332);
        assert_eq!(offset_of!(AlignedBin, range_m), 332 + 256);
        assert_eq!(offset_of!(AlignedBin, pose_sigma_m), 332 + 512);
        assert_eq!(offset_of!(AlignedBin, range_tag_m), 848);
        assert_eq!(offset_of!(AlignedBin, skipped_before), 848 + 1024);
        assert_eq!(offset_of!(AlignedBin, refused_anchor_id), 1880);
        assert_eq!(size_of::<AlignedBin>(), 1888);
        assert_eq!(offset_of!(DenoisedBin, denoised_m), 1888);
        assert_eq!(offset_of!(DenoisedBin, passthrough), 1888 + 256);
        assert_eq!(offset_of!(DenoisedBin, has_variance), 2146);
        assert_eq!(offset_of!(DenoisedBin, log_variance), 2152);
        assert_eq!(size_of::<DenoisedBin>(), 2408);
    }

    #[test]
    fn map_layouts() {
        assert_eq!(size_of::<ConeEstimate>(), 16 + 16 + 16 + 32);
        assert_eq!(offset_of!(ConeEstimate, position_m), 16);
        assert_eq!(offset_of!(ConeEstimate, covariance_m2), 48);
        assert_eq!(offset_of!(MapState, bin_index), 88);
        assert_eq!(offset_of!(MapState, origin), 96);
        assert_eq!(offset_of!(MapState, n_cones), 112);
        assert_eq!(offset_of!(MapState, n_in_slots), 120);
        assert_eq!(offset_of!(MapState, retired_digest), 128);
        assert_eq!(offset_of!(MapState, cones), 136);
        assert_eq!(offset_of!(MapState, polygon_m), 136 + 256 * 80);
        assert_eq!(size_of::<MapState>(), 136 + 256 * 80 + 256 * 16);
    }

    #[test]
    #[cfg(feature = "shm")]
    fn type_names_are_explicit_and_distinct() {
        #[allow(unsafe_code)] // `type_name` is an unsafe trait fn of iceoryx2; it only returns the attribute.
        let names = unsafe {
            [
                Header::type_name(),
                RangeEvent::type_name(),
                PoseEvent::type_name(),
                AnchorTruth::type_name(),
                AlignedBin::type_name(),
                DenoisedBin::type_name(),
                MapState::type_name(),
            ]
        };
        assert_eq!(names[1], "conemap::RangeEvent");
        let mut sorted = names.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len());
    }

    #[test]
    fn a_range_weighs_by_its_inverse_variance_where_one_is_estimated() {
        let mut bin = DenoisedBin::default();
        bin.log_variance[0] = 2.0;
        assert_eq!(bin.map_weight(0), Some(1.0), "no estimate: every range alike");
        bin.has_variance = 1;
        assert!((bin.map_weight(0).expect("weight") - (-2.0f64).exp()).abs() < 1e-15);
        for bad in [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e4, -1e4] {
            bin.log_variance[1] = bad;
            assert_eq!(bin.map_weight(1), None, "log-variance {bad}");
        }
    }

    #[test]
    fn a_fix_s_own_error_adds_to_every_range_s_variance() {
        let mut bin = DenoisedBin::default();
        bin.bin.pose_sigma_m = 0.1;
        assert!((bin.map_weight(0).expect("weight") - 0.5).abs() < 1e-7, "raw: 0.1 m of pose error halves it");
        bin.has_variance = 1;
        bin.log_variance[0] = (0.04f32).ln();
        let w = bin.map_weight(0).expect("weight");
        assert!((w - 1.0 / (0.04 + 0.01)).abs() < 1e-4, "{w}");
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            bin.bin.pose_sigma_m = bad;
            assert!((bin.map_weight(0).expect("weight") - 25.0).abs() < 1e-4, "sigma {bad} is no sigma");
        }
    }

    #[test]
    #[cfg(feature = "shm")]
    fn the_payload_header_is_the_bins() {
        let mut bin = DenoisedBin::default();
        bin.header_mut().stamp_mut(Stage::Denoiser).received_mono_nanos = 5;
        bin.header_mut().flags = Header::END_OF_STREAM;
        assert_eq!(bin.bin.header.stamps[2].received_mono_nanos, 5);
        assert!(bin.header().is_end_of_stream());
    }

    #[test]
    fn map_state_counts_cannot_read_past_the_arrays() {
        let mut map = MapState { n_cones: 400, ..MapState::default() };
        assert_eq!(map.cones().len(), MAX_MAP_CONES, "a bad count cannot read past the array");
        map.n_cones = 3;
        assert_eq!(map.cones().len(), 3);
    }
}
