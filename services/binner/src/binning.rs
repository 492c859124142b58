//! The binner: asynchronous range and pose events to fixed-width bins.
//!
//! Time is cut into bins `[k w, (k+1) w)` of width `w` (0.1 s by default).
//! A bin keeps, for each anchor, the most recent range that fell inside it;
//! anchors with nothing in the bin are masked. The bin's time is its close,
//! `(k+1) w`, and the tag pose is interpolated to that instant from the
//! surrounding GNSS-antenna poses, then moved to the tag by the lever arm.
//!
//! A bin is emitted once the event-time watermark (the newest event time seen
//! on either stream) has passed its close by the allowed lateness and a pose
//! at or after its close is known (or the pose has been missing for longer
//! than the allowed gap, in which case the bin goes out without a pose). Bins
//! are emitted consecutively, empty ones included, so bin indices are dense
//! and strictly increasing.
//!
//! Every sample is accounted for: it is either rejected with a reason (and
//! counted) or folded into exactly one emitted bin, whose `n_samples` say how
//! many samples the kept one stood for. Slots are assigned when a bin is
//! emitted, new anchors in anchor-id order, so the order in which samples of
//! one bin arrived changes nothing.

use std::collections::VecDeque;

use formats::{MAX_ANCHORS_PER_BIN, MAX_SLOTS};
use serde::Serialize;

use crate::slots::SlotTable;
use formats::frame::{LeverArm, angle_diff_rad};

/// Simulator-only truth labels that ride along with a range sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Labels {
    /// The sample was taken in a non-line-of-sight state.
    pub nlos: bool,
    /// The sample lies inside a burst segment (NLOS burst or outage burst).
    pub burst: bool,
}

/// One raw range measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeSample {
    /// Measurement time.
    pub t_nanos: u64,
    /// The anchor's radio id.
    pub anchor_id: u32,
    /// Measured range.
    pub range_m: f32,
    /// Truth labels where a simulator knows them, default otherwise.
    pub labels: Labels,
}

/// One GNSS-antenna pose in the local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// Fix time.
    pub t_nanos: u64,
    /// Antenna east of the frame origin.
    pub east_m: f64,
    /// Antenna north of the frame origin.
    pub north_m: f64,
    /// Navigation heading, clockwise from north.
    pub heading_rad: f64,
    /// The fix's 1-sigma position error per axis, metres; 0 where unknown.
    pub sigma_m: f64,
}

/// The range an anchor contributed to a bin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotReading {
    /// The anchor's radio id.
    pub anchor_id: u32,
    /// The most recent range in the bin.
    pub range_m: f32,
    /// When that range was measured.
    pub t_nanos: u64,
    /// How many samples of this anchor fell into the bin (the kept one included).
    pub n_samples: u32,
    /// Labels of the kept sample.
    pub labels: Labels,
}

/// Tag pose at a bin's close.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinPose {
    /// Tag position `[east_m, north_m]` in the local frame.
    pub tag_m: [f64; 2],
    /// Interpolated navigation heading.
    pub heading_rad: f64,
    /// The larger position error of the two fixes around it, metres; 0 where unknown.
    pub sigma_m: f64,
}

/// One aligned bin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bin {
    /// Bin number `k`: the bin spans `[k w, (k+1) w)`.
    pub index: u64,
    /// The bin's time, its close `(k+1) w`.
    pub t_close_nanos: u64,
    /// Tag pose at the close; `None` when no poses bracket it within the allowed gap.
    pub pose: Option<BinPose>,
    /// Per slot, the anchor's range in this bin; `None` is masked.
    pub slots: [Option<SlotReading>; MAX_SLOTS],
    /// Per slot, the anchor that owns it (whether or not it ranged in this bin).
    pub owners: [Option<u32>; MAX_SLOTS],
    /// Per slot, the tag position when its range was measured (interpolated
    /// between the poses around that instant, moved by the lever arm);
    /// `None` where masked or no poses bracket it. At speed a range and the
    /// bin's close are up to a bin apart: 1.5 m of driving at 15 m/s.
    pub range_tag_m: [Option<[f64; 2]>; MAX_SLOTS],
    /// Empty bins skipped just before this one ([`MAX_EMPTY_RUN_NANOS`]).
    pub skipped_before: u64,
    /// The anchors whose ranges in this bin found no slot free, first
    /// first, and how many of the bin's ranges that refused.
    pub refused: Option<(u32, u64)>,
}

/// The longest run of empty bins, in sensor time, that a jump of the
/// watermark makes the binner emit: ten minutes. A live source's quiet
/// spells close their bins one by one as the watermark moves and never
/// reach it; a clock that jumps an hour (or 30 years: a corrupt stamp)
/// would otherwise emit every bin in between at once. The bins beyond it
/// are skipped, counted (`bins_skipped`), and the next bin says how many
/// ([`Bin::skipped_before`]).
pub const MAX_EMPTY_RUN_NANOS: u64 = 600_000_000_000;

/// Settings of a [`Binner`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinnerConfig {
    /// Bin width.
    pub bin_width_nanos: u64,
    /// Usable anchor slots, at most [`MAX_SLOTS`].
    pub slots: usize,
    /// GNSS antenna to UWB tag offset.
    pub lever_arm: LeverArm,
    /// How long after a bin's close samples for it are still accepted.
    pub allowed_lateness_nanos: u64,
    /// Longest gap between two poses that is still interpolated across; also how
    /// long a bin waits for a pose after its close before going out without one.
    pub max_pose_gap_nanos: u64,
}

impl Default for BinnerConfig {
    fn default() -> Self {
        Self {
            bin_width_nanos: 100_000_000,
            slots: MAX_SLOTS,
            lever_arm: LeverArm::default(),
            allowed_lateness_nanos: 0,
            max_pose_gap_nanos: 500_000_000,
        }
    }
}

/// Why a sample was not taken.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Rejected {
    /// The range is NaN, infinite or negative.
    #[error("range {range_m} m from anchor {anchor_id} at t={t_nanos} ns is not a finite non-negative number")]
    InvalidRange {
        /// Anchor id of the sample.
        anchor_id: u32,
        /// Sample time.
        t_nanos: u64,
        /// The offending value.
        range_m: f32,
    },
    /// The sample belongs to a bin that was already emitted.
    #[error(
        "range from anchor {anchor_id} at t={t_nanos} ns is older than the oldest open bin (starts at {open_from_nanos} ns)"
    )]
    Late {
        /// Anchor id of the sample.
        anchor_id: u32,
        /// Sample time.
        t_nanos: u64,
        /// Start of the oldest bin still open.
        open_from_nanos: u64,
    },
    /// The bin already holds [`MAX_ANCHORS_PER_BIN`] distinct anchors.
    #[error("bin {bin_index} already holds {MAX_ANCHORS_PER_BIN} anchors; anchor {anchor_id} refused")]
    BinFull {
        /// Anchor id of the sample.
        anchor_id: u32,
        /// The bin it belonged to.
        bin_index: u64,
    },
    /// A pose coordinate or heading is NaN or infinite.
    #[error("pose at t={t_nanos} ns has a non-finite coordinate or heading")]
    InvalidPose {
        /// Pose time.
        t_nanos: u64,
    },
    /// The pose is not newer than the previous one.
    #[error("pose at t={t_nanos} ns is not newer than the previous pose at {previous_nanos} ns")]
    PoseOutOfOrder {
        /// Pose time.
        t_nanos: u64,
        /// Time of the newest accepted pose.
        previous_nanos: u64,
    },
}

/// What a [`Binner`] has taken, refused and emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct BinnerCounters {
    /// Range samples taken into an open bin.
    pub ranges_accepted: u64,
    /// Accepted samples accounted for in emitted bins (kept or superseded).
    pub ranges_binned: u64,
    /// NaN, infinite or negative ranges.
    pub ranges_rejected_invalid: u64,
    /// Ranges for a bin already emitted.
    pub ranges_rejected_late: u64,
    /// Ranges refused because their bin held too many distinct anchors.
    pub ranges_rejected_bin_full: u64,
    /// Accepted ranges dropped at emission because every slot had another owner.
    pub ranges_rejected_slots_full: u64,
    /// Poses taken.
    pub poses_accepted: u64,
    /// Poses with a non-finite value.
    pub poses_rejected_invalid: u64,
    /// Poses not newer than the previous one.
    pub poses_rejected_out_of_order: u64,
    /// Bins emitted.
    pub bins_emitted: u64,
    /// Bins emitted without a pose.
    pub bins_without_pose: u64,
    /// Empty bins skipped after a jump of the watermark ([`MAX_EMPTY_RUN_NANOS`]).
    pub bins_skipped: u64,
}

/// Samples gathered for one bin that is still open.
#[derive(Debug, Clone, Copy)]
struct OpenBin {
    index: u64,
    /// Readings sorted by anchor id, the first `len` in use.
    readings: [Option<SlotReading>; MAX_ANCHORS_PER_BIN],
    len: usize,
}

impl OpenBin {
    fn new(index: u64) -> Self {
        Self { index, readings: [None; MAX_ANCHORS_PER_BIN], len: 0 }
    }

    fn add(&mut self, s: &RangeSample) -> Result<(), Rejected> {
        let used = &mut self.readings[..self.len];
        let pos = used.partition_point(|r| r.is_some_and(|r| r.anchor_id < s.anchor_id));
        if let Some(Some(r)) = used.get_mut(pos)
            && r.anchor_id == s.anchor_id
        {
            r.n_samples += 1;
            // Newest wins. On a time tie the shorter range wins (NLOS only
            // lengthens a range), so arrival order never matters and a tie
            // never favours the longer, likelier reflected, value.
            let key = |t: u64, m: f32, l: Labels| (t, std::cmp::Reverse(m.to_bits()), l);
            if key(s.t_nanos, s.range_m, s.labels) > key(r.t_nanos, r.range_m, r.labels) {
                r.t_nanos = s.t_nanos;
                r.range_m = s.range_m;
                r.labels = s.labels;
            }
            return Ok(());
        }
        if self.len == MAX_ANCHORS_PER_BIN {
            return Err(Rejected::BinFull { anchor_id: s.anchor_id, bin_index: self.index });
        }
        self.readings[pos..=self.len].rotate_right(1);
        self.readings[pos] = Some(SlotReading {
            anchor_id: s.anchor_id,
            range_m: s.range_m,
            t_nanos: s.t_nanos,
            n_samples: 1,
            labels: s.labels,
        });
        self.len += 1;
        Ok(())
    }
}

/// Turns range and pose events into bins; see the module docs.
#[derive(Debug, Clone)]
pub struct Binner {
    config: BinnerConfig,
    slots: SlotTable,
    /// The next bin to emit; `None` until the first range arrives.
    next_index: Option<u64>,
    /// Open bins holding samples, sorted by index, all `>= next_index`.
    open: VecDeque<OpenBin>,
    /// Accepted poses, oldest first, pruned to what interpolation still needs.
    poses: VecDeque<PoseSample>,
    watermark_nanos: u64,
    /// Bins skipped since the last emitted one.
    skipped_before: u64,
    counters: BinnerCounters,
    /// Anchors whose ranges were dropped for want of a slot, with how many
    /// (the first [`MAX_NAMED_REFUSED`] named).
    refused_anchors: std::collections::BTreeMap<u32, u64>,
}

/// How many anchors refused for want of a slot are named (each with its
/// count); every refused range is counted whatever its anchor.
pub const MAX_NAMED_REFUSED: usize = 32;

impl Binner {
    /// A binner with the given settings; `config.slots` is capped at [`MAX_SLOTS`].
    pub fn new(config: BinnerConfig) -> Self {
        debug_assert!(config.bin_width_nanos > 0, "bin width must be positive");
        Self {
            config,
            slots: SlotTable::new(config.slots),
            next_index: None,
            open: VecDeque::with_capacity(64),
            poses: VecDeque::with_capacity(256),
            watermark_nanos: 0,
            skipped_before: 0,
            counters: BinnerCounters::default(),
            refused_anchors: std::collections::BTreeMap::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &BinnerConfig {
        &self.config
    }

    /// What was taken, refused and emitted so far.
    pub fn counters(&self) -> &BinnerCounters {
        &self.counters
    }

    /// The anchors whose ranges were dropped because every slot had another
    /// owner, with how many ranges each lost.
    pub fn refused_anchors(&self) -> &std::collections::BTreeMap<u32, u64> {
        &self.refused_anchors
    }

    /// The slot owners so far.
    pub fn slot_table(&self) -> &SlotTable {
        &self.slots
    }

    fn bin_of(&self, t_nanos: u64) -> u64 {
        t_nanos / self.config.bin_width_nanos
    }

    fn bin_close_nanos(&self, index: u64) -> u64 {
        (index + 1).saturating_mul(self.config.bin_width_nanos)
    }

    /// Offer a range sample.
    pub fn push_range(&mut self, s: RangeSample) -> Result<(), Rejected> {
        if !s.range_m.is_finite() || s.range_m < 0.0 {
            self.counters.ranges_rejected_invalid += 1;
            return Err(Rejected::InvalidRange { anchor_id: s.anchor_id, t_nanos: s.t_nanos, range_m: s.range_m });
        }
        let index = self.bin_of(s.t_nanos);
        let next = *self.next_index.get_or_insert(index);
        if index < next {
            self.counters.ranges_rejected_late += 1;
            return Err(Rejected::Late {
                anchor_id: s.anchor_id,
                t_nanos: s.t_nanos,
                open_from_nanos: next * self.config.bin_width_nanos,
            });
        }
        // Most samples go to the newest bin: search from the back.
        let pos = self.open.iter().rposition(|b| b.index <= index);
        let result = match pos {
            Some(p) if self.open[p].index == index => self.open[p].add(&s),
            _ => {
                let mut bin = OpenBin::new(index);
                let added = bin.add(&s);
                self.open.insert(pos.map_or(0, |p| p + 1), bin);
                added
            }
        };
        match result {
            Ok(()) => {
                self.counters.ranges_accepted += 1;
                self.watermark_nanos = self.watermark_nanos.max(s.t_nanos);
                Ok(())
            }
            Err(e) => {
                self.counters.ranges_rejected_bin_full += 1;
                Err(e)
            }
        }
    }

    /// Offer a GNSS-antenna pose; poses must come in strictly increasing time.
    pub fn push_pose(&mut self, p: PoseSample) -> Result<(), Rejected> {
        if !(p.east_m.is_finite()
            && p.north_m.is_finite()
            && p.heading_rad.is_finite()
            && p.sigma_m.is_finite()
            && p.sigma_m >= 0.0)
        {
            self.counters.poses_rejected_invalid += 1;
            return Err(Rejected::InvalidPose { t_nanos: p.t_nanos });
        }
        if let Some(last) = self.poses.back()
            && p.t_nanos <= last.t_nanos
        {
            self.counters.poses_rejected_out_of_order += 1;
            return Err(Rejected::PoseOutOfOrder { t_nanos: p.t_nanos, previous_nanos: last.t_nanos });
        }
        self.poses.push_back(p);
        self.counters.poses_accepted += 1;
        self.watermark_nanos = self.watermark_nanos.max(p.t_nanos);
        Ok(())
    }

    /// Move the watermark forward without an event (a wall clock in a live
    /// service), so bins still close when every device has gone quiet.
    pub fn advance_watermark(&mut self, t_nanos: u64) {
        self.watermark_nanos = self.watermark_nanos.max(t_nanos);
    }

    /// The next bin, if it is complete.
    pub fn pop_ready(&mut self) -> Option<Bin> {
        let mut index = self.next_index?;
        // Every bin before the first open one (or the watermark's) is empty.
        let watermark_bin = self.bin_of(self.watermark_nanos);
        let run_end = self.open.front().map_or(watermark_bin, |b| b.index.min(watermark_bin));
        if run_end.saturating_sub(index) > MAX_EMPTY_RUN_NANOS / self.config.bin_width_nanos {
            self.skipped_before += run_end - index;
            self.counters.bins_skipped += run_end - index;
            index = run_end;
            self.next_index = Some(index);
        }
        let close = self.bin_close_nanos(index);
        let closed = self.watermark_nanos >= close.saturating_add(self.config.allowed_lateness_nanos);
        let pose_known = self.poses.back().is_some_and(|p| p.t_nanos >= close)
            || self.watermark_nanos >= close.saturating_add(self.config.max_pose_gap_nanos);
        (closed && pose_known).then(|| self.emit(index))
    }

    /// The next bin regardless of the watermark, while any open bin holds
    /// samples: for the end of a finite stream.
    pub fn pop_flush(&mut self) -> Option<Bin> {
        let index = self.next_index?;
        (!self.open.is_empty()).then(|| self.emit(index))
    }

    fn emit(&mut self, index: u64) -> Bin {
        let close = self.bin_close_nanos(index);
        let mut bin = Bin {
            index,
            t_close_nanos: close,
            pose: self.pose_at(close),
            slots: [None; MAX_SLOTS],
            owners: [None; MAX_SLOTS],
            range_tag_m: [None; MAX_SLOTS],
            skipped_before: std::mem::take(&mut self.skipped_before),
            refused: None,
        };
        if self.open.front().is_some_and(|b| b.index == index)
            && let Some(open) = self.open.pop_front()
        {
            for reading in open.readings[..open.len].iter().flatten() {
                self.slots.heard(reading.anchor_id, reading.t_nanos);
            }
            for reading in open.readings[..open.len].iter().flatten() {
                match self.slots.get_or_assign(reading.anchor_id, reading.t_nanos) {
                    Some(slot) => {
                        bin.slots[slot] = Some(*reading);
                        bin.range_tag_m[slot] = self.pose_at(reading.t_nanos).map(|p| p.tag_m);
                        self.counters.ranges_binned += u64::from(reading.n_samples);
                    }
                    None => {
                        self.counters.ranges_rejected_slots_full += u64::from(reading.n_samples);
                        bin.refused.get_or_insert((reading.anchor_id, 0)).1 += u64::from(reading.n_samples);
                        if self.refused_anchors.len() < MAX_NAMED_REFUSED
                            || self.refused_anchors.contains_key(&reading.anchor_id)
                        {
                            *self.refused_anchors.entry(reading.anchor_id).or_default() += u64::from(reading.n_samples);
                        }
                    }
                }
            }
        }
        bin.owners = *self.slots.owners();
        self.next_index = Some(index + 1);
        self.counters.bins_emitted += 1;
        if bin.pose.is_none() {
            self.counters.bins_without_pose += 1;
        }
        self.prune_poses(close);
        bin
    }

    /// Tag pose at `t`, from the antenna poses that bracket it.
    fn pose_at(&self, t: u64) -> Option<BinPose> {
        let after = self.poses.partition_point(|p| p.t_nanos < t);
        let b = self.poses.get(after)?;
        let a = if b.t_nanos == t { b } else { self.poses.get(after.checked_sub(1)?)? };
        if b.t_nanos - a.t_nanos > self.config.max_pose_gap_nanos {
            return None;
        }
        let f = if b.t_nanos == a.t_nanos { 0.0 } else { (t - a.t_nanos) as f64 / (b.t_nanos - a.t_nanos) as f64 };
        let antenna = [a.east_m + f * (b.east_m - a.east_m), a.north_m + f * (b.north_m - a.north_m)];
        let heading_rad = a.heading_rad + f * angle_diff_rad(a.heading_rad, b.heading_rad);
        Some(BinPose {
            tag_m: self.config.lever_arm.tag_from_antenna(antenna, heading_rad),
            heading_rad,
            sigma_m: a.sigma_m.max(b.sigma_m),
        })
    }

    /// Drop poses that no later bin (closing after `t`) can need.
    fn prune_poses(&mut self, t: u64) {
        while self.poses.len() >= 2 && self.poses[1].t_nanos <= t {
            self.poses.pop_front();
        }
    }
}

/// Bin a finite, time-ordered pair of streams in one go, as a live binner
/// would see them: every bin from the first range's on that the streams close
/// (trailing empty bins while poses go on included), then the rest flushed.
pub fn bin_all(config: BinnerConfig, ranges: &[RangeSample], poses: &[PoseSample]) -> (Vec<Bin>, BinnerCounters) {
    let mut binner = Binner::new(config);
    let mut bins = Vec::new();
    let (mut r, mut p) = (ranges.iter().peekable(), poses.iter().peekable());
    loop {
        // Merge the two streams by time, poses first on ties.
        let take_pose = match (r.peek(), p.peek()) {
            (None, None) => break,
            (Some(_), None) => false,
            (None, Some(_)) => true,
            (Some(a), Some(b)) => b.t_nanos <= a.t_nanos,
        };
        // Refusals are counted by the binner; a batch caller reads the counters.
        let _ =
            if take_pose { p.next().map(|x| binner.push_pose(*x)) } else { r.next().map(|x| binner.push_range(*x)) };
        while let Some(bin) = binner.pop_ready() {
            bins.push(bin);
        }
    }
    while let Some(bin) = binner.pop_flush() {
        bins.push(bin);
    }
    (bins, *binner.counters())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    fn range(t_ms: u64, anchor_id: u32, range_m: f32) -> RangeSample {
        RangeSample { t_nanos: t_ms * MS, anchor_id, range_m, labels: Labels::default() }
    }

    fn pose(t_ms: u64, east_m: f64, north_m: f64, heading_rad: f64) -> PoseSample {
        PoseSample { t_nanos: t_ms * MS, east_m, north_m, heading_rad, sigma_m: 0.0 }
    }

    /// Poses every `step_ms` moving east at 1 m/s, heading east.
    fn east_track(until_ms: u64, step_ms: u64) -> Vec<PoseSample> {
        (0..=until_ms / step_ms)
            .map(|k| pose(k * step_ms, (k * step_ms) as f64 * 1e-3, 0.0, std::f64::consts::FRAC_PI_2))
            .collect()
    }

    #[test]
    fn keeps_latest_range_per_anchor_and_masks_the_rest() {
        let ranges = [range(10, 5, 1.0), range(60, 5, 2.0), range(40, 9, 3.0), range(150, 9, 4.0)];
        let (bins, counters) = bin_all(BinnerConfig::default(), &ranges, &east_track(400, 50));
        // Poses run to 400 ms, so bins 2 and 3 close too, empty.
        assert_eq!(bins.len(), 4);
        assert!(bins[2..].iter().all(|b| b.slots.iter().all(Option::is_none)));
        let first = &bins[0];
        assert_eq!(first.index, 0);
        assert_eq!(first.t_close_nanos, 100 * MS);
        let (a, b) = (first.slots[0].expect("anchor 5"), first.slots[1].expect("anchor 9"));
        assert_eq!((a.anchor_id, a.range_m, a.n_samples), (5, 2.0, 2));
        assert_eq!((b.anchor_id, b.range_m, b.n_samples), (9, 3.0, 1));
        let second = &bins[1];
        assert!(second.slots[0].is_none(), "anchor 5 silent in bin 1 is masked");
        assert_eq!(second.slots[1].map(|r| r.range_m), Some(4.0));
        assert_eq!(second.owners[0], Some(5), "the slot stays owned while masked");
        assert_eq!(counters.ranges_accepted, 4);
        assert_eq!(counters.ranges_binned, 4);
    }

    #[test]
    fn pose_is_interpolated_to_the_bin_close_and_moved_by_the_lever_arm() {
        let config = BinnerConfig { lever_arm: LeverArm { forward_m: 1.5, right_m: 0.5 }, ..BinnerConfig::default() };
        // Poses at 80 ms and 130 ms straddle the close of bin 0 at 100 ms.
        let poses = [pose(80, 0.0, 0.0, 0.0), pose(130, 0.0, 5.0, 0.0)];
        let (bins, _) = bin_all(config, &[range(20, 1, 1.0)], &poses);
        let p = bins[0].pose.expect("bracketed pose");
        // Antenna at north 2 m heading north; the tag is 1.5 m ahead and 0.5 m right.
        assert!((p.tag_m[0] - 0.5).abs() < 1e-12 && (p.tag_m[1] - 3.5).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn each_range_carries_the_tag_where_it_was_measured() {
        let config = BinnerConfig { lever_arm: LeverArm { forward_m: 1.5, right_m: 0.0 }, ..BinnerConfig::default() };
        // North at 10 m/s: antenna at 0 m at 0 ms, 2 m at 200 ms. A range at 130 ms
        // in bin 1 (close 200 ms) was taken 0.7 m before the close's position.
        let poses = [pose(0, 0.0, 0.0, 0.0), pose(200, 0.0, 2.0, 0.0), pose(300, 0.0, 3.0, 0.0)];
        let (bins, _) = bin_all(config, &[range(130, 1, 5.0), range(150, 2, 6.0)], &poses);
        let bin = &bins[0];
        assert_eq!(bin.index, 1, "binning starts at the first range's bin");
        let close = bin.pose.expect("pose").tag_m;
        assert!((close[1] - 3.5).abs() < 1e-9, "{close:?}");
        let at = |s: usize| bin.range_tag_m[s].expect("bracketed");
        assert!((at(0)[1] - 2.8).abs() < 1e-9 && at(0)[0].abs() < 1e-9, "{:?}", at(0));
        assert!((at(1)[1] - 3.0).abs() < 1e-9, "{:?}", at(1));
        assert!(bin.range_tag_m[2..].iter().all(Option::is_none), "masked slots have none");
    }

    #[test]
    fn heading_is_interpolated_across_north() {
        let poses = [pose(50, 0.0, 0.0, 350f64.to_radians()), pose(150, 0.0, 0.0, 10f64.to_radians())];
        let (bins, _) = bin_all(BinnerConfig::default(), &[range(20, 1, 1.0)], &poses);
        let h = bins[0].pose.expect("pose").heading_rad;
        assert!(angle_diff_rad(h, 0.0).abs() < 1e-9, "heading {}", h.to_degrees());
    }

    #[test]
    fn silent_bins_are_emitted_empty_and_pose_gaps_leave_no_pose() {
        let config = BinnerConfig { max_pose_gap_nanos: 200 * MS, ..BinnerConfig::default() };
        let poses = [pose(0, 0.0, 0.0, 0.0), pose(100, 0.0, 0.1, 0.0), pose(900, 0.0, 0.9, 0.0)];
        let (bins, counters) = bin_all(config, &[range(10, 1, 1.0), range(510, 1, 1.0)], &poses);
        assert_eq!(bins.iter().map(|b| b.index).collect::<Vec<_>>(), (0..=8).collect::<Vec<_>>());
        assert!(bins[1..5].iter().all(|b| b.slots.iter().all(Option::is_none)));
        assert!(bins[0].pose.is_some());
        assert!(bins[2].pose.is_none(), "800 ms between poses is more than the 200 ms allowed");
        assert!(bins[8].pose.is_some(), "a pose exactly at the close needs no partner");
        assert_eq!(counters.bins_without_pose, 7);
    }

    #[test]
    fn refusals_are_typed_and_counted() {
        let mut binner = Binner::new(BinnerConfig::default());
        assert!(matches!(binner.push_range(range(5, 1, f32::NAN)), Err(Rejected::InvalidRange { .. })));
        assert!(matches!(binner.push_range(range(5, 1, -0.5)), Err(Rejected::InvalidRange { .. })));
        binner.push_range(range(150, 1, 2.0)).expect("first sample opens bin 1");
        assert!(matches!(binner.push_range(range(50, 1, 2.0)), Err(Rejected::Late { .. })));
        binner.push_pose(pose(100, 0.0, 0.0, 0.0)).expect("pose");
        assert!(matches!(binner.push_pose(pose(100, 0.0, 0.0, 0.0)), Err(Rejected::PoseOutOfOrder { .. })));
        assert!(matches!(binner.push_pose(pose(120, f64::INFINITY, 0.0, 0.0)), Err(Rejected::InvalidPose { .. })));
        let c = binner.counters();
        assert_eq!(
            (
                c.ranges_rejected_invalid,
                c.ranges_rejected_late,
                c.poses_rejected_out_of_order,
                c.poses_rejected_invalid
            ),
            (2, 1, 1, 1)
        );
    }

    #[test]
    fn an_anchor_past_the_slots_finds_none_and_is_counted_and_named() {
        let n = MAX_SLOTS as u32;
        let ranges: Vec<_> = (0..=n).map(|id| range(10, 100 + id, 1.0)).collect();
        let (bins, counters) = bin_all(BinnerConfig::default(), &ranges, &east_track(200, 50));
        assert_eq!(bins[0].slots.iter().flatten().count(), MAX_SLOTS);
        // New anchors take slots in id order, so the highest id is the one refused.
        assert!(bins[0].slots.iter().flatten().all(|r| r.anchor_id != 100 + n));
        assert_eq!(counters.ranges_rejected_slots_full, 1);
        assert_eq!(counters.ranges_binned, u64::from(n));
        // And in the bin, for the recording.
        assert_eq!(bins[0].refused, Some((100 + n, 1)));
        assert!(bins[1..].iter().all(|b| b.refused.is_none()));
        // Named: fed by hand, the binner says which anchor lost its range.
        let mut binner = Binner::new(BinnerConfig { slots: 12, ..BinnerConfig::default() });
        binner.push_pose(pose(0, 0.0, 0.0, 0.0)).expect("pose");
        for id in 0..13 {
            binner.push_range(range(10, 100 + id, 1.0)).expect("range");
        }
        binner.push_pose(pose(200, 1.0, 0.0, 0.0)).expect("pose");
        while binner.pop_ready().is_some() {}
        while binner.pop_flush().is_some() {}
        assert_eq!(binner.refused_anchors().iter().collect::<Vec<_>>(), [(&112, &1)]);
    }

    #[test]
    fn late_samples_within_the_allowed_lateness_are_taken() {
        let config = BinnerConfig { allowed_lateness_nanos: 30 * MS, ..BinnerConfig::default() };
        let mut binner = Binner::new(config);
        binner.push_pose(pose(0, 0.0, 0.0, 0.0)).expect("pose");
        binner.push_range(range(90, 1, 1.0)).expect("bin 0");
        binner.push_range(range(120, 2, 1.0)).expect("bin 1");
        binner.push_pose(pose(125, 0.0, 0.0, 0.0)).expect("pose");
        assert!(binner.pop_ready().is_none(), "bin 0 waits 30 ms past its close");
        binner.push_range(range(95, 3, 1.0)).expect("still on time");
        binner.push_range(range(131, 1, 1.0)).expect("bin 1");
        let bin = binner.pop_ready().expect("bin 0 closed");
        assert_eq!(bin.slots.iter().flatten().count(), 2);
    }

    #[test]
    fn a_time_tie_keeps_the_shorter_range_whatever_the_order() {
        for ranges in [[range(50, 1, 7.0), range(50, 1, 5.0)], [range(50, 1, 5.0), range(50, 1, 7.0)]] {
            let (bins, _) = bin_all(BinnerConfig::default(), &ranges, &east_track(200, 50));
            assert_eq!(bins[0].slots[0].map(|r| (r.range_m, r.n_samples)), Some((5.0, 2)));
        }
    }

    #[test]
    fn a_jump_of_the_clock_skips_the_empty_bins_and_says_how_many() {
        let hour_ms = 3_600_000;
        let ranges = [range(50, 1, 1.0), range(150, 1, 2.0), range(hour_ms + 50, 1, 3.0)];
        let poses = [
            pose(0, 0.0, 0.0, 0.0),
            pose(200, 0.0, 0.0, 0.0),
            pose(hour_ms, 0.0, 0.0, 0.0),
            pose(hour_ms + 200, 0.0, 0.0, 0.0),
        ];
        let (bins, counters) = bin_all(BinnerConfig::default(), &ranges, &poses);
        // Bins 0 and 1 hold ranges; then ten minutes of empty bins would be
        // emitted at most, and the hour's are skipped to the next range's.
        assert!(bins.len() < 10, "{} bins", bins.len());
        let after =
            bins.iter().find(|b| b.slots[0].is_some_and(|r| r.range_m == 3.0)).expect("the range after the jump");
        assert_eq!(after.index, hour_ms / 100);
        let skipped: u64 = bins.iter().map(|b| b.skipped_before).sum();
        assert_eq!(skipped, counters.bins_skipped);
        assert_eq!(
            bins.len() as u64 + skipped,
            after.index + 1 + (bins.last().unwrap().index - after.index),
            "every index emitted or skipped"
        );
        assert_eq!(after.skipped_before, hour_ms / 100 - 2);
    }

    /// Range samples (time, anchor, value) over five seconds and more anchors
    /// than slots, plus dense poses.
    fn streams() -> impl Strategy<Value = (Vec<RangeSample>, Vec<PoseSample>)> {
        let ranges = prop::collection::vec((0u64..5_000, 0u32..15, 0.0f32..80.0), 0..400);
        let pose_steps = prop::collection::vec(20u64..300, 30);
        (ranges, pose_steps).prop_map(|(raw, steps)| {
            let mut ranges: Vec<_> = raw.into_iter().map(|(t, id, r)| range(t, id, r)).collect();
            ranges.sort_by_key(|r| r.t_nanos);
            let mut poses = Vec::new();
            let mut t = 0;
            while t <= 5_400 {
                poses.push(pose(t, t as f64 * 1e-3, 0.5, 0.1));
                t += steps[poses.len() % steps.len()];
            }
            (ranges, poses)
        })
    }

    proptest! {
        #[test]
        fn no_accepted_sample_is_lost_or_duplicated((ranges, poses) in streams()) {
            let (bins, c) = bin_all(BinnerConfig::default(), &ranges, &poses);
            prop_assert_eq!(c.ranges_accepted, ranges.len() as u64);
            prop_assert_eq!(c.ranges_binned + c.ranges_rejected_slots_full, c.ranges_accepted);
            let in_bins: u64 = bins.iter().flat_map(|b| b.slots.iter().flatten()).map(|r| u64::from(r.n_samples)).sum();
            prop_assert_eq!(in_bins, c.ranges_binned);
            // Each kept reading is the newest sample of its anchor in its bin (on a time tie, the shortest).
            for bin in &bins {
                for r in bin.slots.iter().flatten() {
                    let newest = ranges.iter()
                        .filter(|s| s.anchor_id == r.anchor_id && s.t_nanos / 100_000_000 == bin.index)
                        .map(|s| (s.t_nanos, std::cmp::Reverse(s.range_m.to_bits())))
                        .max();
                    prop_assert_eq!(newest, Some((r.t_nanos, std::cmp::Reverse(r.range_m.to_bits()))));
                }
            }
        }

        #[test]
        fn bins_are_dense_and_strictly_increasing((ranges, poses) in streams()) {
            let (bins, _) = bin_all(BinnerConfig::default(), &ranges, &poses);
            for pair in bins.windows(2) {
                prop_assert_eq!(pair[1].index, pair[0].index + 1);
                prop_assert!(pair[1].t_close_nanos > pair[0].t_close_nanos);
            }
            if let (Some(first), Some(r)) = (bins.first(), ranges.first()) {
                prop_assert_eq!(first.index, r.t_nanos / 100_000_000);
            }
        }

        #[test]
        fn arrival_order_within_a_bin_is_irrelevant((ranges, poses) in streams(), seed in any::<u64>()) {
            let config = BinnerConfig::default();
            let (reference, _) = bin_all(config, &ranges, &poses);
            // Live-style: each bin's ranges in a shuffled order, then that bin's poses.
            let mut binner = Binner::new(config);
            let mut bins = Vec::new();
            let width = config.bin_width_nanos;
            let mut state = seed | 1;
            let last_bin = ranges.iter().map(|r| r.t_nanos / width).max().unwrap_or(0);
            for k in 0..=last_bin {
                let mut in_bin: Vec<_> = ranges.iter().filter(|r| r.t_nanos / width == k).copied().collect();
                for i in (1..in_bin.len()).rev() {
                    state ^= state << 13; state ^= state >> 7; state ^= state << 17;
                    in_bin.swap(i, (state % (i as u64 + 1)) as usize);
                }
                for r in in_bin {
                    binner.push_range(r).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    bins.extend(std::iter::from_fn(|| binner.pop_ready()));
                }
                for p in poses.iter().filter(|p| p.t_nanos / width == k) {
                    binner.push_pose(*p).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    bins.extend(std::iter::from_fn(|| binner.pop_ready()));
                }
            }
            for p in poses.iter().filter(|p| p.t_nanos / width > last_bin) {
                binner.push_pose(*p).map_err(|e| TestCaseError::fail(e.to_string()))?;
                bins.extend(std::iter::from_fn(|| binner.pop_ready()));
            }
            bins.extend(std::iter::from_fn(|| binner.pop_flush()));
            prop_assert_eq!(bins, reference);
        }
    }
}
