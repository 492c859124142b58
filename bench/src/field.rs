//! The paper's field evaluation (section 5.1, table `real_results`), on
//! simulated field drives: every method's output scored against the slant
//! reference, then mapped episode by episode with the shared solver, with
//! no NLOS labels anywhere (as on field data).
//!
//! The paper's two field calibrations are explicit, opt-in rows, each fitted
//! on a calibration segment that is not scored: the earliest
//! [`CALIBRATION_SHARE`] of each site's episodes (at least one; a site with
//! a single episode is left out of the calibrated rows). On what remains:
//! - **per-anchor affine input calibration** (shared by all methods): per
//!   site and slot, `d_ref ~ a d_obs + b` by least squares on the
//!   calibration segment's observed samples; a slope outside
//!   [`SLOPE_RANGE`], or ranges spread over less than [`MIN_SPREAD_M`], fall
//!   back to an offset alone; fewer than [`MIN_SAMPLES`] samples leave the
//!   slot as it is;
//! - **degree-2 output calibration** of the proposed model: per site, one
//!   polynomial `d_ref ~ c0 + c1 y + c2 y^2` of its outputs `y` on the
//!   calibrated input, by least squares over every slot of the calibration
//!   segment.

use std::collections::BTreeMap;

use formats::dataset::Dataset;
use mapper::split::{Mapped, map_split_with, status};
use mapper::{EpisodeError, SolverOptions};
use nalgebra::{DMatrix, DVector};
use ndarray::{Array3, Axis};
use serde::Serialize;

use crate::range_metrics::{percentile, range_metrics};

/// Share of each site's episodes that calibrates and is not scored.
pub const CALIBRATION_SHARE: f64 = 0.2;
/// Fewest observed samples a slot's (or a site's) fit takes.
pub const MIN_SAMPLES: usize = 10;
/// Least spread (max - min) of a slot's ranges for a slope to be fitted, metres.
pub const MIN_SPREAD_M: f32 = 2.0;
/// Slopes of an input calibration outside this are refused (offset only).
pub const SLOPE_RANGE: (f64, f64) = (0.8, 1.25);

/// One method's figures on a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scored {
    /// Episodes scored.
    pub episodes: usize,
    /// Range MSE against the slant reference, measurement-weighted, m^2.
    pub mse_m2: f64,
    /// Range MAE, m.
    pub mae_m: f64,
    /// Anchor Error_w: per-episode mean cone error, mean over episodes, m.
    pub anchor_error_m: f64,
    /// Median error of the localised cones, m.
    pub cone_median_m: f64,
    /// 90th percentile of the localised cones' error, m.
    pub cone_p90_m: f64,
    /// Mean polygon IoU over non-degenerate episodes.
    pub iou: f64,
    /// Mean symmetric Hausdorff distance, m.
    pub hausdorff_m: f64,
    /// Share of real cones the solver localised.
    pub mapped_share: f64,
}

impl Scored {
    /// The figures in the order of [`COLUMNS`].
    pub fn row(&self) -> Vec<f64> {
        vec![
            self.mse_m2,
            self.mae_m,
            self.anchor_error_m,
            self.cone_median_m,
            self.cone_p90_m,
            self.iou,
            self.hausdorff_m,
            100.0 * self.mapped_share,
        ]
    }
}

/// Column headers of [`Scored::row`]: name, lower is better, decimals.
pub const COLUMNS: [(&str, bool, usize); 8] = [
    ("MSE (m^2)", true, 3),
    ("MAE (m)", true, 3),
    ("Anchor Error_w (m)", true, 3),
    ("cone median (m)", true, 3),
    ("cone p90 (m)", true, 3),
    ("IoU", false, 3),
    ("Hausdorff (m)", true, 3),
    ("cones mapped (%)", false, 1),
];

/// Errors of the localised cones of `mapped` (converged or stopped at the
/// iteration limit), metres.
pub fn cone_errors(data: &Dataset, mapped: &Mapped) -> Vec<f64> {
    let mut out = Vec::new();
    for ((e, s), &st) in mapped.status.indexed_iter() {
        if (st == status::CONVERGED || st == status::MAX_ITERATIONS) && data.slot_valid[[e, s]] != 0 {
            let dx = f64::from(mapped.anchors_hat[[e, s, 0]] - data.anchors[[e, s, 0]]);
            let dy = f64::from(mapped.anchors_hat[[e, s, 1]] - data.anchors[[e, s, 1]]);
            out.push(dx.hypot(dy));
        }
    }
    out
}

/// Score `d_hat` (the output on all of `data`) on the episodes `episodes`,
/// mapping with `options` and without NLOS labels.
pub fn score(
    data: &Dataset,
    d_hat: &Array3<f32>,
    episodes: &[usize],
    options: &SolverOptions,
) -> Result<Scored, EpisodeError> {
    let sub = data.select(episodes);
    let out = d_hat.select(Axis(0), episodes);
    let range = range_metrics(&sub, &out);
    let mapped = map_split_with(&sub, &out, false, options)?;
    let summary = mapped.summary();
    let mut cones = cone_errors(&sub, &mapped);
    let (median, p90) = if cones.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        (percentile(&mut cones, 0.5), percentile(&mut cones, 0.9))
    };
    Ok(Scored {
        episodes: episodes.len(),
        mse_m2: range.overall.mse_m2,
        mae_m: range.overall.mae_m,
        anchor_error_m: summary.anchor_error_mean_m,
        cone_median_m: median,
        cone_p90_m: p90,
        iou: summary.iou_mean,
        hausdorff_m: summary.hausdorff_mean_m,
        mapped_share: summary.mapped_share,
    })
}

/// Episodes of each site (the dataset's `layout` id), earliest first.
pub fn sites(data: &Dataset) -> BTreeMap<u32, Vec<usize>> {
    let mut out: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (e, &layout) in data.layout.iter().enumerate() {
        out.entry(layout).or_default().push(e);
    }
    for episodes in out.values_mut() {
        episodes.sort_by_key(|&e| data.episode[e]);
    }
    out
}

/// Which episodes calibrate and which are scored.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Segments {
    /// Per site, its calibration episodes (never scored).
    pub calibration: BTreeMap<u32, Vec<usize>>,
    /// Every scored episode, in dataset order.
    pub scored: Vec<usize>,
    /// Sites with a single episode, left out of the calibrated rows.
    pub sites_left_out: usize,
}

/// The earliest [`CALIBRATION_SHARE`] of each site's episodes calibrate
/// (rounded, at least one); the rest are scored.
pub fn segments(data: &Dataset) -> Segments {
    let mut calibration = BTreeMap::new();
    let mut scored = Vec::new();
    let mut sites_left_out = 0;
    for (layout, episodes) in sites(data) {
        if episodes.len() < 2 {
            sites_left_out += 1;
            continue;
        }
        let k = ((episodes.len() as f64 * CALIBRATION_SHARE).round() as usize).clamp(1, episodes.len() - 1);
        scored.extend_from_slice(&episodes[k..]);
        calibration.insert(layout, episodes[..k].to_vec());
    }
    scored.sort_unstable();
    Segments { calibration, scored, sites_left_out }
}

/// Least-squares polynomial of degree `degree` through `(x, y)`, lowest
/// coefficient first; `None` when the fit is not determined.
pub fn polyfit(x: &[f64], y: &[f64], degree: usize) -> Option<Vec<f64>> {
    let cols = degree + 1;
    if x.len() != y.len() || x.len() < cols {
        return None;
    }
    let a = DMatrix::from_fn(x.len(), cols, |r, c| x[r].powi(c as i32));
    let svd = a.svd(true, true);
    let rank = svd.rank(1e-9 * svd.singular_values.max());
    if rank < cols {
        return None;
    }
    let coefficients = svd.solve(&DVector::from_column_slice(y), 1e-12).ok()?;
    coefficients.iter().all(|c| c.is_finite()).then(|| coefficients.iter().copied().collect())
}

/// How one slot's input was calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum InputFit {
    /// `a d_obs + b`.
    Affine {
        /// Slope.
        a: f64,
        /// Offset, m.
        b: f64,
    },
    /// `d_obs + b`: too little spread for a slope, or a slope refused.
    Offset {
        /// Offset, m.
        b: f64,
    },
    /// Left as it is: too few samples.
    None,
}

impl InputFit {
    fn apply(self, d: f32) -> f32 {
        let d = f64::from(d);
        let out = match self {
            Self::Affine { a, b } => a * d + b,
            Self::Offset { b } => d + b,
            Self::None => d,
        };
        out.max(0.0) as f32
    }
}

/// The observed `(value, reference)` samples of slot `slot` (or every slot) over `episodes`.
fn samples(data: &Dataset, values: &Array3<f32>, episodes: &[usize], slot: Option<usize>) -> (Vec<f64>, Vec<f64>) {
    let (mut x, mut y) = (Vec::new(), Vec::new());
    let slots = data.shape().slots;
    for &e in episodes {
        for s in slot.map_or(0..slots, |s| s..s + 1) {
            if data.slot_valid[[e, s]] == 0 {
                continue;
            }
            for t in 0..data.shape().steps {
                if data.mask[[e, t, s]] != 0 {
                    x.push(f64::from(values[[e, t, s]]));
                    y.push(f64::from(data.d_gt[[e, t, s]]));
                }
            }
        }
    }
    (x, y)
}

/// The input calibration of one slot from its calibration samples.
pub fn fit_input(x: &[f64], y: &[f64]) -> InputFit {
    if x.len() < MIN_SAMPLES {
        return InputFit::None;
    }
    let offset = InputFit::Offset { b: y.iter().zip(x).map(|(y, x)| y - x).sum::<f64>() / x.len() as f64 };
    let (lo, hi) = x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    if hi - lo < f64::from(MIN_SPREAD_M) {
        return offset;
    }
    match polyfit(x, y, 1) {
        Some(c) if (SLOPE_RANGE.0..=SLOPE_RANGE.1).contains(&c[1]) => InputFit::Affine { a: c[1], b: c[0] },
        _ => offset,
    }
}

/// Fits of one calibration, per site and slot, for the report.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FitCounts {
    /// Slots given an affine fit.
    pub affine: usize,
    /// Slots given an offset alone.
    pub offset: usize,
    /// Slots observed, but too little to fit (left as they were).
    pub none: usize,
}

/// `data` with every site's observed ranges calibrated per slot on its
/// calibration segment (the calibration episodes change too, and are not scored).
pub fn calibrate_input(data: &Dataset, segments: &Segments) -> (Dataset, FitCounts) {
    let mut out = data.clone();
    let mut counts = FitCounts::default();
    let by_site = sites(data);
    for (layout, calibration) in &segments.calibration {
        for s in 0..data.shape().slots {
            let (x, y) = samples(data, &data.d_obs, calibration, Some(s));
            if x.is_empty() {
                continue;
            }
            let fit = fit_input(&x, &y);
            match fit {
                InputFit::Affine { .. } => counts.affine += 1,
                InputFit::Offset { .. } => counts.offset += 1,
                InputFit::None => counts.none += 1,
            }
            for &e in &by_site[layout] {
                for t in 0..data.shape().steps {
                    if data.mask[[e, t, s]] != 0 {
                        out.d_obs[[e, t, s]] = fit.apply(data.d_obs[[e, t, s]]);
                    }
                }
            }
        }
    }
    (out, counts)
}

/// `d_hat` (a method's output on `data`) with each site's degree-2 output
/// calibration fitted on its calibration segment; sites whose fit is not
/// determined keep their outputs (counted).
pub fn calibrate_output(data: &Dataset, d_hat: &Array3<f32>, segments: &Segments) -> (Array3<f32>, usize) {
    let mut out = d_hat.clone();
    let mut unfitted = 0;
    let by_site = sites(data);
    for (layout, calibration) in &segments.calibration {
        let (x, y) = samples(data, d_hat, calibration, None);
        let Some(c) = (x.len() >= MIN_SAMPLES).then(|| polyfit(&x, &y, 2)).flatten() else {
            unfitted += 1;
            continue;
        };
        for &e in &by_site[layout] {
            for v in out.index_axis_mut(Axis(0), e).iter_mut() {
                let d = f64::from(*v);
                *v = (c[0] + c[1] * d + c[2] * d * d).max(0.0) as f32;
            }
        }
    }
    (out, unfitted)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim_feeder::preset::Regime;

    #[test]
    fn polyfit_recovers_a_quadratic_and_refuses_too_few_points() {
        let x: Vec<f64> = (0..20).map(f64::from).collect();
        let y: Vec<f64> = x.iter().map(|x| 0.5 - 0.2 * x + 0.03 * x * x).collect();
        let c = polyfit(&x, &y, 2).expect("fit");
        assert!((c[0] - 0.5).abs() < 1e-9 && (c[1] + 0.2).abs() < 1e-9 && (c[2] - 0.03).abs() < 1e-9, "{c:?}");
        assert!(polyfit(&x[..2], &y[..2], 2).is_none());
        assert!(polyfit(&[1.0; 10], &[2.0; 10], 1).is_none(), "one x value fixes no slope");
    }

    #[test]
    fn input_fits_fall_back_to_an_offset_then_to_nothing() {
        let x: Vec<f64> = (0..40).map(|i| 5.0 + f64::from(i) * 0.5).collect();
        let y: Vec<f64> = x.iter().map(|x| 0.9 * x - 0.3).collect();
        let InputFit::Affine { a, b } = fit_input(&x, &y) else { panic!("affine expected") };
        assert!((a - 0.9).abs() < 1e-9 && (b + 0.3).abs() < 1e-9);
        // Too little spread: an offset.
        let near: Vec<f64> = x.iter().map(|x| 5.0 + x * 0.01).collect();
        let shifted: Vec<f64> = near.iter().map(|x| x - 0.25).collect();
        let InputFit::Offset { b } = fit_input(&near, &shifted) else { panic!("offset expected") };
        assert!((b + 0.25).abs() < 1e-9);
        // A slope out of range: an offset.
        let steep: Vec<f64> = x.iter().map(|x| 2.0 * x).collect();
        assert!(matches!(fit_input(&x, &steep), InputFit::Offset { .. }));
        assert_eq!(fit_input(&x[..3], &y[..3]), InputFit::None);
    }

    fn field_like() -> Dataset {
        let mut d = sim_feeder::regime::builtin_sample(Regime::Challenging, 3, 10).expect("preset");
        // Two sites: episodes 0..4 and 4..10, in reversed time order within each.
        for e in 0..10 {
            d.layout[e] = if e < 4 { 7 } else { 9 };
            d.episode[e] = (100 - e) as u32;
        }
        d
    }

    #[test]
    fn calibration_segments_are_the_earliest_episodes_and_never_scored() {
        let d = field_like();
        let s = segments(&d);
        assert_eq!(s.calibration[&7], vec![3], "site 7: 4 episodes, the latest-numbered index is earliest");
        assert_eq!(s.calibration[&9], vec![9]);
        assert_eq!(s.scored, vec![0, 1, 2, 4, 5, 6, 7, 8]);
        assert_eq!(s.sites_left_out, 0);
    }

    #[test]
    fn a_per_slot_bias_is_taken_out_on_the_scored_episodes() {
        let mut d = field_like();
        // Ranges that are the truth plus a bias of 0.5 m + 3 cm per slot index.
        for ((e, t, s), v) in d.d_obs.indexed_iter_mut() {
            if d.mask[[e, t, s]] != 0 {
                *v = d.d_gt[[e, t, s]] + 0.5 + 0.03 * s as f32;
            }
        }
        let s = segments(&d);
        let (calibrated, counts) = calibrate_input(&d, &s);
        assert!(counts.affine + counts.offset > 0, "{counts:?}");
        let before = crate::range_metrics::overall_mse(&d.select(&s.scored), &d.d_obs.select(Axis(0), &s.scored));
        let sub = calibrated.select(&s.scored);
        let after = crate::range_metrics::overall_mse(&sub, &sub.d_obs);
        assert!(before > 0.2 && after < 1e-6, "before {before}, after {after}");
        // The output calibration of an already calibrated output changes nothing.
        let (out, unfitted) = calibrate_output(&calibrated, &calibrated.d_obs, &s);
        assert_eq!(unfitted, 0);
        let again = crate::range_metrics::overall_mse(&sub, &out.select(Axis(0), &s.scored));
        assert!(again < 1e-6, "{again}");
    }

    #[test]
    fn truth_scores_zero_and_maps_its_cones() {
        let d = field_like();
        let all: Vec<usize> = (0..10).collect();
        let scored = score(&d, &d.d_gt, &all, &SolverOptions::default()).expect("score");
        assert!(scored.mse_m2 < 1e-9 && scored.mae_m < 1e-6, "{scored:?}");
        assert!(scored.mapped_share > 0.5 && scored.cone_median_m < scored.cone_p90_m + 1e-9, "{scored:?}");
        let noisy = score(&d, &d.d_obs, &all, &SolverOptions::default()).expect("score");
        assert!(noisy.mse_m2 > 0.1 && noisy.cone_median_m > scored.cone_median_m, "{noisy:?} vs {scored:?}");
    }
}
