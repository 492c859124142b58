//! The binner service: ranges and poses from ingest, merged into one
//! sensor-time order, binned by the [`binner`] library, published as
//! [`AlignedBin`]s.

pub mod merge;

use binner::{Bin, Binner, BinnerConfig, PoseSample, RangeSample};
use formats::{LeverArm, LocalFrame};
use ipc_types::{AlignedBin, FrameOrigin, MAX_SLOTS, PoseEvent, RangeEvent, Stage, labels, topics};
use runtime::config::CommonConfig;
use runtime::{Exit, Flow, Metrics, Publisher, RuntimeError, ServiceReport, Subscriber, Task};
use serde::{Deserialize, Serialize};

use crate::merge::{Merge, Merged, Release, Stream};

/// The binner service's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BinnerServiceConfig {
    /// Instance, subscribers to wait for on the bin topic, report.
    #[serde(flatten)]
    pub common: CommonConfig,
    /// Bin width, seconds.
    pub bin_s: f64,
    /// GNSS antenna to UWB tag, vehicle frame.
    pub lever_arm: LeverArm,
    /// Local frame origin `[lat, lon]` degrees; default: the first fix.
    pub origin_lat_lon_deg: Option<[f64; 2]>,
    /// Longest pose gap interpolated across, seconds.
    pub max_pose_gap_s: f64,
    /// A silent stream (a device gone) stops holding the other back once the
    /// other has run this far past the held event, seconds of sensor time...
    pub max_skew_s: f64,
    /// ...and it has sent nothing for this long, seconds of wall time.
    pub max_silence_s: f64,
}

impl Default for BinnerServiceConfig {
    fn default() -> Self {
        Self {
            common: CommonConfig::default(),
            bin_s: 0.1,
            // The paper's field vehicle.
            lever_arm: LeverArm { forward_m: 1.50, right_m: 0.56 },
            origin_lat_lon_deg: None,
            max_pose_gap_s: 0.5,
            max_skew_s: 1.0,
            max_silence_s: 0.5,
        }
    }
}

/// Fill `out` from a binner bin.
pub fn to_payload(bin: &Bin, frame: &LocalFrame, out: &mut AlignedBin) {
    out.header.t_sensor_nanos = bin.t_close_nanos;
    out.index = bin.index;
    out.skipped_before = bin.skipped_before;
    if let Some((id, n)) = bin.refused {
        out.refused_anchor_id = id;
        out.refused_ranges = u32::try_from(n).unwrap_or(u32::MAX);
    }
    out.origin = FrameOrigin { lat_deg: frame.origin_lat_deg(), lon_deg: frame.origin_lon_deg() };
    if let Some(pose) = bin.pose {
        out.has_pose = 1;
        out.tag_m = pose.tag_m;
        out.heading_rad = pose.heading_rad;
        out.pose_sigma_m = pose.sigma_m as f32;
    }
    for s in 0..MAX_SLOTS {
        if let Some(id) = bin.owners[s] {
            out.owned[s] = 1;
            out.anchor_id[s] = id;
        }
        if let Some(reading) = bin.slots[s] {
            out.mask[s] = 1;
            out.range_m[s] = reading.range_m;
            out.nlos[s] = u8::from(reading.labels.nlos);
            out.range_tag_m[s] = bin.range_tag_m[s].unwrap_or(out.tag_m);
        }
    }
}

fn range_sample(e: &RangeEvent) -> RangeSample {
    RangeSample {
        t_nanos: e.t_nanos,
        anchor_id: e.anchor_id,
        range_m: e.range_m,
        labels: binner::Labels { nlos: e.labels & labels::NLOS != 0, burst: e.labels & labels::BURST != 0 },
    }
}

/// The latency span the binner measures: a bin's close to its send.
const CLOSE_TO_SEND: &str = "bin_close_to_send";

/// What stops the binner service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BinnerServiceError {
    /// A duration setting is out of its range.
    #[error("binner {key} = {value} must be a number of seconds from 0.001 to 3600")]
    Seconds {
        /// The setting.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// The lever arm is unusable.
    #[error("[binner] {0}")]
    LeverArm(String),
    /// The runtime failed (a topic, a node, a setting of every stage, the report).
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

/// The binner's step: both inputs merged into one sensor-time order, binned, sent.
struct BinnerTask {
    binner: Binner,
    frame: Option<LocalFrame>,
    has_labels: bool,
    release: Release,
    merge: Merge<RangeEvent, PoseEvent>,
}

impl BinnerTask {
    fn new(config: &BinnerServiceConfig) -> Result<Self, BinnerServiceError> {
        let secs = |value: f64, key: &'static str| {
            if value.is_finite() && (0.001..=3600.0).contains(&value) {
                Ok((value * 1e9).round() as u64)
            } else {
                Err(BinnerServiceError::Seconds { key, value })
            }
        };
        config.lever_arm.check().map_err(BinnerServiceError::LeverArm)?;
        let binner_config = BinnerConfig {
            bin_width_nanos: secs(config.bin_s, "bin_s")?,
            slots: MAX_SLOTS,
            lever_arm: config.lever_arm,
            allowed_lateness_nanos: 0,
            max_pose_gap_nanos: secs(config.max_pose_gap_s, "max_pose_gap_s")?,
        };
        let release = Release {
            max_skew_nanos: secs(config.max_skew_s, "max_skew_s")?,
            max_silence_nanos: secs(config.max_silence_s, "max_silence_s")?,
        };
        Ok(Self {
            binner: Binner::new(binner_config),
            frame: config.origin_lat_lon_deg.map(|[lat, lon]| LocalFrame::new(lat, lon)),
            has_labels: false,
            release,
            merge: Merge::new(topics::RANGES.subscriber_buffer, release, runtime::clock::mono_nanos()),
        })
    }

    fn feed(&mut self, merged: Merged<RangeEvent, PoseEvent>, metrics: &mut Metrics) {
        let result = match merged {
            Merged::Range(e) => {
                self.has_labels |= e.labels & labels::KNOWN != 0;
                self.binner.push_range(range_sample(&e))
            }
            Merged::Pose(e) => {
                let frame = *self.frame.get_or_insert_with(|| LocalFrame::new(e.lat_deg, e.lon_deg));
                let [east_m, north_m] = frame.to_local(e.lat_deg, e.lon_deg);
                self.binner.push_pose(PoseSample {
                    t_nanos: e.t_nanos,
                    east_m,
                    north_m,
                    heading_rad: e.heading_rad,
                    sigma_m: e.sigma_m,
                })
            }
        };
        if let Err(rejected) = result
            && runtime::worth_logging(metrics.reject(rejected_reason(&rejected)))
        {
            tracing::warn!(%rejected, "sample refused by the binner (logged: the first ten of a reason, then the 100th, 1000th, ...)");
        }
    }

    fn publish(&self, bin: &Bin, out: &mut Publisher<AlignedBin>, metrics: &mut Metrics) -> Result<(), RuntimeError> {
        // Bins before the first fix have no frame yet; they carry no pose either.
        let frame = self.frame.unwrap_or_else(|| LocalFrame::new(0.0, 0.0));
        let closed = runtime::clock::mono_nanos();
        let has_labels = self.has_labels;
        out.send_with(|p| {
            to_payload(bin, &frame, p);
            p.has_labels = u8::from(has_labels);
            p.header.stamp_mut(Stage::Binner).received_mono_nanos = closed;
        })?;
        metrics.histogram(CLOSE_TO_SEND).record_span(closed, runtime::clock::mono_nanos());
        tracing::trace!(index = bin.index, "bin sent");
        Ok(())
    }
}

impl Task for BinnerTask {
    type Inputs = (Subscriber<RangeEvent>, Subscriber<PoseEvent>);
    type Outputs = Publisher<AlignedBin>;
    type Error = BinnerServiceError;

    fn latency(&self) -> &'static [&'static str] {
        &[CLOSE_TO_SEND]
    }

    fn start(&mut self) {
        // Silence is wall time since the first step, not since set-up.
        self.merge = Merge::new(topics::RANGES.subscriber_buffer, self.release, runtime::clock::mono_nanos());
    }

    fn step(
        &mut self,
        (ranges, poses): &Self::Inputs,
        out: &mut Self::Outputs,
        metrics: &mut Metrics,
    ) -> Result<Flow, BinnerServiceError> {
        let now = runtime::clock::mono_nanos();
        ranges.drain(|e| self.merge.push_range(e.t_nanos, *e, now));
        poses.drain(|e| self.merge.push_pose(e.t_nanos, *e, now));
        if ranges.ended() {
            self.merge.end(Stream::Range);
        }
        if poses.ended() {
            self.merge.end(Stream::Pose);
        }
        while let Some(m) = self.merge.pop(now) {
            self.feed(m, metrics);
            while let Some(bin) = self.binner.pop_ready() {
                self.publish(&bin, out, metrics)?;
            }
        }
        Ok(if self.merge.finished() { Flow::Stop } else { Flow::Continue })
    }

    fn flush(&mut self, exit: Exit, out: &mut Self::Outputs, metrics: &mut Metrics) -> Result<u64, BinnerServiceError> {
        if exit == Exit::Finished {
            while let Some(bin) = self.binner.pop_flush() {
                self.publish(&bin, out, metrics)?;
            }
        }
        Ok(0)
    }

    fn finish(&mut self, metrics: &mut Metrics) -> Result<(), BinnerServiceError> {
        let counters = self.binner.counters();
        metrics.reject_n("held_at_exit", self.merge.held() as u64);
        // Ranges taken into a bin but dropped when it was emitted: every slot had another owner.
        metrics.reject_n("slots_full", counters.ranges_rejected_slots_full);
        // Named: which cones lost ranges for want of a slot.
        for (id, n) in self.binner.refused_anchors() {
            metrics.set(&format!("slots_full_anchor_{id}"), *n);
        }
        metrics.set("ranges_binned", counters.ranges_binned);
        metrics.set("poses_accepted", counters.poses_accepted);
        metrics.set("bins_emitted", counters.bins_emitted);
        metrics.set("bins_without_pose", counters.bins_without_pose);
        metrics.set("bins_skipped", counters.bins_skipped);
        metrics.set("slots_reassigned", self.binner.slot_table().reassigned());
        metrics.set("released_on_silence", self.merge.released_silent());
        Ok(())
    }
}

fn rejected_reason(r: &binner::Rejected) -> &'static str {
    use binner::Rejected::*;
    match r {
        InvalidRange { .. } => "invalid_range",
        Late { .. } => "late",
        BinFull { .. } => "bin_full",
        InvalidPose { .. } => "invalid_pose",
        PoseOutOfOrder { .. } => "pose_out_of_order",
        _ => "other",
    }
}

/// The settings usable, or the first that is not (named).
pub fn check(config: &BinnerServiceConfig) -> Result<(), BinnerServiceError> {
    BinnerTask::new(config).map(drop)
}

/// Run the binner service until both inputs have ended or a signal arrives.
pub fn run(config: &BinnerServiceConfig) -> Result<ServiceReport, BinnerServiceError> {
    let mut task = BinnerTask::new(config)?;
    let service = config.common.service(Stage::Binner)?;
    // With the inputs' history: a binner started again mid-run bins what
    // ingest sent while it was down (the bins it had sent already, again:
    // the stages after it skip those by their close).
    let inputs = (service.subscriber_with_history(topics::RANGES)?, service.subscriber_with_history(topics::POSES)?);
    let out = service.publisher(topics::BINS, config.common.wait_for_subscribers)?;
    service.run(inputs, out, &mut task)
}
