//! Downstream of a whole split: a method's ranges through the shared cone-localisation solver
//! and polygon metrics (paper section 4.4), identical for every method.
//!
//! Weights are `w = m [(1 - n) + 0.2 n]` with the oracle `n` in simulation and
//! `w = m` otherwise. An anchor is *mapped* when its solve converged (or hit
//! the iteration cap with a usable estimate). Episodes with fewer than three
//! mapped anchors, or a zero-area hull, are degenerate: they are excluded
//! from the polygon averages and counted.

use crate::{SolveStatus, SolverOptions, evaluate_episode, localise_episode, map_weights};
use formats::dataset::Dataset;
use ndarray::{Array2, Array3, Axis, Zip, s};
use serde::Serialize;

/// Per-slot status codes in `mapped/<method>.npz`.
pub mod status {
    /// Not a real anchor.
    pub const PADDED: u8 = 0;
    /// Converged.
    pub const CONVERGED: u8 = 1;
    /// Iteration cap reached; estimate usable.
    pub const MAX_ITERATIONS: u8 = 2;
    /// Fewer than three weighted observations.
    pub const TOO_FEW: u8 = 3;
    /// Degenerate geometry.
    pub const ILL_CONDITIONED: u8 = 4;
}

/// The mapped anchors of a split and their scores.
#[derive(Debug, Clone)]
pub struct Mapped {
    /// Estimated anchors [E,N,2], 0 where unmapped.
    pub anchors_hat: Array3<f32>,
    /// Status per slot [E,N], see [`status`].
    pub status: Array2<u8>,
    /// IoU per episode, `None` where degenerate.
    pub iou: Vec<Option<f64>>,
    /// Hausdorff distance per episode, `None` where degenerate.
    pub hausdorff_m: Vec<Option<f64>>,
    /// Anchor Error_w per episode, `None` with no mapped anchor.
    pub anchor_error_m: Vec<Option<f64>>,
}

/// Averages over a split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapSummary {
    /// Mean polygon IoU over non-degenerate episodes.
    pub iou_mean: f64,
    /// Mean symmetric boundary Hausdorff distance over non-degenerate episodes, m.
    pub hausdorff_mean_m: f64,
    /// Mean Anchor Error_w over episodes with a mapped anchor, m.
    pub anchor_error_mean_m: f64,
    /// Episodes with a polygon.
    pub non_degenerate: usize,
    /// Episodes without one.
    pub degenerate: usize,
    /// Share of real anchors mapped.
    pub mapped_share: f64,
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

impl Mapped {
    /// The split's averages.
    pub fn summary(&self) -> MapSummary {
        let real = self.status.iter().filter(|&&s| s != status::PADDED).count();
        let mapped = self.status.iter().filter(|&&s| s == status::CONVERGED || s == status::MAX_ITERATIONS).count();
        MapSummary {
            iou_mean: mean(self.iou.iter().flatten().copied()),
            hausdorff_mean_m: mean(self.hausdorff_m.iter().flatten().copied()),
            anchor_error_mean_m: mean(self.anchor_error_m.iter().flatten().copied()),
            non_degenerate: self.iou.iter().flatten().count(),
            degenerate: self.iou.iter().filter(|v| v.is_none()).count(),
            mapped_share: if real == 0 { 0.0 } else { mapped as f64 / real as f64 },
        }
    }
}

/// Localise every anchor of every episode from `d_hat` and score the maps,
/// with the default (least-squares) solver; each range against the tag where
/// it was measured where the dataset says (`range_pose`), else the bin's pose.
pub fn map_split(data: &Dataset, d_hat: &Array3<f32>, oracle: bool) -> Result<Mapped, crate::EpisodeError> {
    map_split_with(data, d_hat, oracle, &SolverOptions::default())
}

/// [`map_split`] with the solver settings `options` (a robust loss, say).
pub fn map_split_with(
    data: &Dataset,
    d_hat: &Array3<f32>,
    oracle: bool,
    options: &SolverOptions,
) -> Result<Mapped, crate::EpisodeError> {
    let weights =
        |e: usize| map_weights(data.mask.index_axis(Axis(0), e), oracle.then(|| data.nlos.slice(s![e, .., ..])));
    map_split_by(data, d_hat, weights, options)
}

/// [`map_split`] with the map weights `weights` [E,T,N] (each range's
/// inverse variance, say; only ratios within an anchor's solve matter, and
/// the weight is 0 wherever the mask is).
pub fn map_split_weighted(
    data: &Dataset,
    d_hat: &Array3<f32>,
    weights: &Array3<f32>,
    options: &SolverOptions,
) -> Result<Mapped, crate::EpisodeError> {
    if weights.dim() != d_hat.dim() {
        let ((_, t, n), (_, wt, wn)) = (d_hat.dim(), weights.dim());
        return Err(crate::EpisodeError::Shape { array: "weights", expected: [t, n], found: [wt, wn] });
    }
    let per_episode = |e: usize| {
        let mask = data.mask.index_axis(Axis(0), e);
        Ok(Zip::from(&mask).and(&weights.index_axis(Axis(0), e)).map_collect(|&m, &w| if m == 0 { 0.0 } else { w }))
    };
    map_split_by(data, d_hat, per_episode, options)
}

fn map_split_by(
    data: &Dataset,
    d_hat: &Array3<f32>,
    weights_of: impl Fn(usize) -> Result<Array2<f32>, crate::EpisodeError>,
    options: &SolverOptions,
) -> Result<Mapped, crate::EpisodeError> {
    let (episodes, _, slots) = d_hat.dim();
    let mut out = Mapped {
        anchors_hat: Array3::zeros((episodes, slots, 2)),
        status: Array2::zeros((episodes, slots)),
        iou: Vec::with_capacity(episodes),
        hausdorff_m: Vec::with_capacity(episodes),
        anchor_error_m: Vec::with_capacity(episodes),
    };
    for e in 0..episodes {
        let weights = weights_of(e)?;
        let outcomes = localise_episode(
            data.pose.index_axis(Axis(0), e),
            data.range_pose.as_ref().map(|p| p.index_axis(Axis(0), e)),
            d_hat.index_axis(Axis(0), e),
            weights.view(),
            data.slot_valid.index_axis(Axis(0), e),
            data.height.index_axis(Axis(0), e),
            options,
        )?;
        for (slot, outcome) in outcomes.iter().enumerate() {
            let Some(outcome) = outcome else { continue };
            out.status[[e, slot]] = match outcome.status() {
                SolveStatus::Converged => status::CONVERGED,
                SolveStatus::MaxIterations => status::MAX_ITERATIONS,
                SolveStatus::TooFewObservations => status::TOO_FEW,
                SolveStatus::IllConditioned => status::ILL_CONDITIONED,
            };
            if let Some(p) = outcome.position_m() {
                out.anchors_hat[[e, slot, 0]] = p[0] as f32;
                out.anchors_hat[[e, slot, 1]] = p[1] as f32;
            }
        }
        let metrics = evaluate_episode(&outcomes, data.anchors.index_axis(Axis(0), e))?;
        let polygon = metrics.polygon.ok();
        out.iou.push(polygon.map(|p| p.iou));
        out.hausdorff_m.push(polygon.map(|p| p.hausdorff_m));
        out.anchor_error_m.push(metrics.anchor_error_m);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim_feeder::preset::Regime;

    #[test]
    fn true_ranges_map_the_true_zone() {
        let data = sim_feeder::regime::builtin_sample(Regime::Challenging, 4, 12).expect("preset");
        // Perfect ranges wherever observed.
        let perfect = &data.d_gt * &data.mask.mapv(f32::from);
        let mapped = map_split(&data, &perfect, true).expect("map");
        let summary = mapped.summary();
        assert!(summary.mapped_share > 0.9, "{summary:?}");
        assert!(summary.non_degenerate > 0);
        // With exact ranges the only errors are mirror images across nearly straight paths.
        let good = mapped.anchor_error_m.iter().flatten().filter(|e| **e < 0.05).count();
        assert!(good >= 1, "{:?}", mapped.anchor_error_m);
        let raw = map_split(&data, &data.d_obs, true).expect("map").summary();
        assert!(summary.anchor_error_mean_m <= raw.anchor_error_mean_m, "{summary:?} vs raw {raw:?}");
    }

    #[test]
    fn ranges_measured_off_the_bins_pose_are_solved_where_they_were_measured() {
        use sim_feeder::sites;
        let base = sim_feeder::preset::FieldPreset::builtin().expect("preset");
        // A drive that passes its site at road speed: at 10 Hz the tag moves
        // metres between a range and its bin's close.
        let drive = (0..200)
            .map(|id| sites::draw(id, &base))
            .find(|d| d.pass_speeds_mps.iter().all(|v| *v > 8.0))
            .expect("a fast drive");
        let heights: std::collections::BTreeMap<u32, f64> = drive.height_differences_m().into_iter().collect();
        let events = drive.simulate(3);
        let h = |id: u32| heights.get(&id).copied().unwrap_or(0.0);
        let data =
            sim_feeder::field::bin_drive(&base.binning, drive.lever_arm, &h, formats::RangeTarget::Measured, &events)
                .expect("bins")
                .dataset;
        let perfect = &data.d_gt * &data.mask.mapv(f32::from);
        let error = |d: &Dataset| {
            let errors: Vec<f64> =
                map_split(d, &perfect, false).expect("map").anchor_error_m.into_iter().flatten().collect();
            errors.iter().sum::<f64>() / errors.len() as f64
        };
        let at_measurement = error(&data);
        let at_close = error(&Dataset { range_pose: None, ..data.clone() });
        assert!(at_measurement < 0.5 * at_close, "{at_measurement} m solved where measured, {at_close} m at the close");
    }
}
