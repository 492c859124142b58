//! The error of a run's ranges against the slant reference: the 3D distance
//! from the tag (where the mapper solved each range, at its antenna height)
//! to the cone's true place (at its antenna height), as the paper's field
//! reference (section 5.1) and `reproduce`'s field table define it.

use std::collections::BTreeMap;

use formats::LocalFrame;
use mapper::map::Heights;
use mapper_service::range_log::RangeRecord;
use serde::{Deserialize, Serialize};

/// The true cones `(id, east/north metres)` in one frame.
type ConesInFrame = Vec<(u32, [f64; 2])>;

/// Sums over the scored ranges of a run (or of several: [`Self::merge`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RangeError {
    /// Ranges scored.
    pub ranges: u64,
    /// Ranges of anchors with no true place, or not finite: not scored.
    pub unscored: u64,
    /// Sum of the squared errors of the ranges the mapper was given, square metres.
    pub sum_sq_m2: f64,
    /// Sum of their absolute errors, metres.
    pub sum_abs_m: f64,
    /// Sum of their signed errors (range minus reference), metres.
    #[serde(default)]
    pub sum_m: f64,
    /// The same sums for the raw ranges of the same bins (at the tag where each was measured).
    pub raw_sum_sq_m2: f64,
    /// See `raw_sum_sq_m2`.
    pub raw_sum_abs_m: f64,
}

impl RangeError {
    /// Score `records` against the cones `truth` (`(id, lat, lon)`) at `heights`.
    pub fn score(records: &[RangeRecord], truth: &[(u32, f64, f64)], heights: &Heights) -> Self {
        let mut out = Self::default();
        // The true cones in each frame the records use, by the origin's bits (a run has one).
        let mut frames: BTreeMap<(u64, u64), ConesInFrame> = BTreeMap::new();
        for r in records {
            let key = (r.origin_lat_deg.to_bits(), r.origin_lon_deg.to_bits());
            let cones = frames.entry(key).or_insert_with(|| {
                let frame = LocalFrame::new(r.origin_lat_deg, r.origin_lon_deg);
                truth.iter().map(|&(id, lat, lon)| (id, frame.to_local(lat, lon))).collect()
            });
            let Some(&(_, cone)) = cones.iter().find(|(id, _)| *id == r.anchor_id) else {
                out.unscored += 1;
                continue;
            };
            let dz = heights.difference_m(r.anchor_id);
            let slant = |tag: [f64; 2]| ((tag[0] - cone[0]).powi(2) + (tag[1] - cone[1]).powi(2) + dz * dz).sqrt();
            let e = r.range_m - slant([r.tag_east_m, r.tag_north_m]);
            let raw = r.raw_m - slant([r.raw_tag_east_m, r.raw_tag_north_m]);
            if !(e.is_finite() && raw.is_finite()) {
                out.unscored += 1;
                continue;
            }
            out.ranges += 1;
            out.sum_sq_m2 += e * e;
            out.sum_abs_m += e.abs();
            out.sum_m += e;
            out.raw_sum_sq_m2 += raw * raw;
            out.raw_sum_abs_m += raw.abs();
        }
        out
    }

    /// Add `other`'s sums.
    pub fn merge(&mut self, other: &Self) {
        self.ranges += other.ranges;
        self.unscored += other.unscored;
        self.sum_sq_m2 += other.sum_sq_m2;
        self.sum_abs_m += other.sum_abs_m;
        self.sum_m += other.sum_m;
        self.raw_sum_sq_m2 += other.raw_sum_sq_m2;
        self.raw_sum_abs_m += other.raw_sum_abs_m;
    }

    fn mean(&self, sum: f64) -> f64 {
        if self.ranges == 0 { f64::NAN } else { sum / self.ranges as f64 }
    }

    /// Mean squared error of the ranges the mapper was given, square metres (NaN: none scored).
    pub fn mse_m2(&self) -> f64 {
        self.mean(self.sum_sq_m2)
    }

    /// Mean absolute error, metres.
    pub fn mae_m(&self) -> f64 {
        self.mean(self.sum_abs_m)
    }

    /// Mean signed error (range minus reference: positive, too long), metres.
    pub fn bias_m(&self) -> f64 {
        self.mean(self.sum_m)
    }

    /// The raw ranges' mean squared error, square metres.
    pub fn raw_mse_m2(&self) -> f64 {
        self.mean(self.raw_sum_sq_m2)
    }

    /// The raw ranges' mean absolute error, metres.
    pub fn raw_mae_m(&self) -> f64 {
        self.mean(self.raw_sum_abs_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(anchor_id: u32, tag: [f64; 2], range_m: f64, raw_m: f64) -> RangeRecord {
        RangeRecord {
            bin: 0,
            t_sensor_ns: 0,
            anchor_id,
            origin_lat_deg: 48.0,
            origin_lon_deg: 11.0,
            tag_east_m: tag[0],
            tag_north_m: tag[1],
            range_m,
            raw_tag_east_m: tag[0] - 1.0,
            raw_tag_north_m: tag[1],
            raw_m,
        }
    }

    #[test]
    fn errors_are_against_the_slant_range_at_both_heights() {
        let frame = LocalFrame::new(48.0, 11.0);
        let [lat, lon] = frame.to_geodetic([3.0, 0.0]);
        let truth = [(7, lat, lon)];
        let heights = Heights { tag_m: 2.0, cone_m: 0.5, cones_m: BTreeMap::from([(7, 0.0)]) };
        // Tag at the origin, 2 m above a cone 3 m east: the slant range is sqrt(13).
        let exact = 13f64.sqrt();
        // The raw tag is 1 m further west: its slant range is sqrt(20).
        let records = [record(7, [0.0, 0.0], exact + 0.5, 20f64.sqrt() - 0.25), record(8, [0.0, 0.0], 1.0, 1.0)];
        let e = RangeError::score(&records, &truth, &heights);
        assert_eq!((e.ranges, e.unscored), (1, 1), "anchor 8 has no true place");
        assert!((e.mse_m2() - 0.25).abs() < 1e-6 && (e.mae_m() - 0.5).abs() < 1e-6, "{e:?}");
        assert!((e.bias_m() - 0.5).abs() < 1e-6, "{e:?}");
        assert!((e.raw_mse_m2() - 0.0625).abs() < 1e-6 && (e.raw_mae_m() - 0.25).abs() < 1e-6, "{e:?}");
        let mut twice = e;
        twice.merge(&e);
        assert_eq!(twice.ranges, 2);
        assert!((twice.mse_m2() - 0.25).abs() < 1e-6);
        assert!(RangeError::default().mse_m2().is_nan(), "nothing scored is not an error of 0");
    }
}
