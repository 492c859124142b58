//! One method through every range metric and stress test, on the test split.

use formats::dataset::Dataset;
use ndarray::{Array3, Axis};
use range_filters::Denoiser;
use serde::Serialize;

use mapper::EpisodeError;

use crate::downstream::{MapSummary, Mapped, map_split, map_split_weighted, map_split_with};
use crate::range_metrics::{RangeMetrics, overall_mse, range_metrics};
use crate::statistics::{Interval, bootstrap_mean, paired_difference, spearman};
use crate::stress;
use mapper::{Loss, SolverOptions};
use range_filters::split::{denoise_split, episode, stack};

/// Dropout rates of the stress test.
pub const DROPOUT_RATES: [f64; 3] = [0.1, 0.3, 0.5];
/// Pose-noise levels of the stress test, metres.
pub const POSE_NOISE_M: [f64; 4] = [0.0, 0.25, 0.5, 1.0];
/// Episode-consistent permutations of the stress test.
pub const PERMUTATIONS: u64 = 20;
/// Bootstrap resamples.
pub const RESAMPLES: usize = 1000;

/// What the evaluation asks of a method.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Pass the oracle NLOS indicator to methods that use it (simulation).
    pub oracle: bool,
    /// Seed of every stress perturbation and of the bootstrap.
    pub seed: u64,
}

/// Figures under one stress setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StressPoint {
    /// The dropout rate or pose-noise sd.
    pub level: f64,
    /// Overall MSE, m^2.
    pub mse_m2: f64,
    /// Downstream maps (dropout only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map: Option<MapSummary>,
}

/// Mean and standard deviation over permutations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

impl MeanStd {
    /// Of a set of values.
    pub fn of(values: &[f64]) -> Self {
        let n = values.len().max(1) as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        Self { mean, std }
    }
}

/// How often the truth lies within one and two predicted standard
/// deviations of a denoised range, over the observed test samples (a
/// calibrated Gaussian: 0.683 and 0.954).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Coverage {
    /// Share with `|d_hat - d_gt| <= sigma`.
    pub within_1sd: f64,
    /// Share with `|d_hat - d_gt| <= 2 sigma`.
    pub within_2sd: f64,
}

/// The coverage of the intervals `d_hat ± k exp(log_var / 2)` of `data`.
pub fn coverage(data: &Dataset, d_hat: &Array3<f32>, log_var: &Array3<f32>) -> Coverage {
    let (mut one, mut two, mut n) = (0u64, 0u64, 0u64);
    for (((&m, &d), &g), &s) in data.mask.iter().zip(d_hat).zip(&data.d_gt).zip(log_var) {
        if m == 0 {
            continue;
        }
        let (error, sigma) = ((d - g).abs(), (0.5 * s).exp());
        one += u64::from(error <= sigma);
        two += u64::from(error <= 2.0 * sigma);
        n += 1;
    }
    let share = |k: u64| if n == 0 { f64::NAN } else { k as f64 / n as f64 };
    Coverage { within_1sd: share(one), within_2sd: share(two) }
}

/// The mean per-episode IoU gain of the learned weights over the other two,
/// with paired bootstrap 95 % intervals (episodes where both maps have a
/// polygon): whether learned weights beat oracle or uniform beyond what the
/// episodes' sampling explains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WeightGain {
    /// Learned minus the evaluation's own weights (the oracle labels in
    /// simulation, uniform without them).
    pub over_map: Interval,
    /// Episodes paired for `over_map`.
    pub over_map_pairs: usize,
    /// Learned minus uniform weights.
    pub over_uniform: Interval,
    /// Episodes paired for `over_uniform`.
    pub over_uniform_pairs: usize,
}

/// A method's log-variances on every episode of `data` [E,T,N], where it estimates them.
pub fn log_variance_all(method: &dyn Denoiser, data: &Dataset, settings: &Settings) -> Option<Array3<f32>> {
    let shape = data.shape();
    let outputs: Option<Vec<_>> =
        (0..shape.episodes).map(|e| method.log_variance(&episode(data, e, settings.oracle))).collect();
    outputs.map(|o| stack(o, shape.steps, shape.slots))
}

/// Everything measured of one method.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    /// Range figures on the unperturbed test split.
    pub range: RangeMetrics,
    /// Episode-weighted MSE with its bootstrap 95 % interval.
    pub episode_mse: Interval,
    /// Polygon IoU over the non-degenerate test episodes with its
    /// bootstrap 95 % interval (the same resampling as `episode_mse`).
    pub episode_iou: Interval,
    /// Downstream maps on the unperturbed test split.
    pub map: MapSummary,
    /// The same maps solved with the robust (Huber IRLS) loss.
    pub map_robust: MapSummary,
    /// The maps with every range weighted alike (what field data without
    /// labels gets), whatever `map` was weighted by.
    pub map_uniform: MapSummary,
    /// The maps with each range weighted by the inverse of the variance the
    /// method predicts for it, where it predicts one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map_learned: Option<MapSummary>,
    /// The learned weights' IoU gain per episode, paired.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned_iou_gain: Option<WeightGain>,
    /// How well those variances cover the errors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coverage: Option<Coverage>,
    /// Spearman correlation of episode MSE with episode IoU (non-degenerate episodes).
    pub spearman_mse_iou: Option<f64>,
    /// Spearman correlation of episode MSE with episode Hausdorff distance.
    pub spearman_mse_hausdorff: Option<f64>,
    /// Range and map figures under anchor dropout.
    pub dropout: Vec<StressPoint>,
    /// Overall MSE over the permutations.
    pub permutation_mse: MeanStd,
    /// Polygon IoU over the permutations.
    pub permutation_iou: MeanStd,
    /// Overall MSE with noise on the pose input.
    pub pose_noise: Vec<StressPoint>,
}

/// A method's output on every episode of `data`, [E,T,N].
pub fn denoise_all(method: &dyn Denoiser, data: &Dataset, settings: &Settings) -> Array3<f32> {
    denoise_split(method, data, settings.oracle)
}

/// Episode MSE paired with a per-episode map figure, where the figure exists.
fn paired(mse: &[f64], figure: &[Option<f64>]) -> Option<f64> {
    let (a, b): (Vec<f64>, Vec<f64>) = mse.iter().zip(figure).filter_map(|(m, f)| f.map(|f| (*m, f))).unzip();
    spearman(&a, &b)
}

/// Every figure of one method, whose test output is `d_hat`; `progress` is
/// called once per stage ([`STAGES`] in all). Also returns the test maps.
pub fn evaluate(
    method: &dyn Denoiser,
    test: &Dataset,
    d_hat: &Array3<f32>,
    settings: &Settings,
    mut progress: impl FnMut(),
) -> Result<(Evaluation, Mapped), EpisodeError> {
    let range = range_metrics(test, d_hat);
    let episode_mse = bootstrap_mean(&range.episode_mse, RESAMPLES, settings.seed);
    let mapped = map_split(test, d_hat, settings.oracle)?;
    let ious: Vec<f64> = mapped.iou.iter().flatten().copied().collect();
    let episode_iou = bootstrap_mean(&ious, RESAMPLES, settings.seed);
    let robust = SolverOptions::default().with_loss(Loss::Huber);
    let map_robust = map_split_with(test, d_hat, settings.oracle, &robust)?.summary();
    let uniform = map_split(test, d_hat, false)?;
    let log_var = log_variance_all(method, test, settings);
    let learned = match &log_var {
        Some(s) => Some(map_split_weighted(test, d_hat, &s.mapv(|v| (-v).exp()), &SolverOptions::default())?),
        None => None,
    };
    let learned_iou_gain = learned.as_ref().map(|l| {
        let (over_map, over_map_pairs) = paired_difference(&l.iou, &mapped.iou, RESAMPLES, settings.seed);
        let (over_uniform, over_uniform_pairs) = paired_difference(&l.iou, &uniform.iou, RESAMPLES, settings.seed);
        WeightGain { over_map, over_map_pairs, over_uniform, over_uniform_pairs }
    });
    let coverage = log_var.as_ref().map(|s| coverage(test, d_hat, s));
    let spearman_mse_iou = paired(&range.episode_mse, &mapped.iou);
    let spearman_mse_hausdorff = paired(&range.episode_mse, &mapped.hausdorff_m);
    progress();
    let mut dropout = Vec::new();
    for &rate in &DROPOUT_RATES {
        let dropped = stress::dropout(test, rate, settings.seed);
        let out = denoise_all(method, &dropped, settings);
        let map = map_split(&dropped, &out, settings.oracle)?.summary();
        dropout.push(StressPoint { level: rate, mse_m2: overall_mse(&dropped, &out), map: Some(map) });
        progress();
    }
    let slots = test.shape().slots;
    let (mut perm_mse, mut perm_iou) = (Vec::new(), Vec::new());
    for k in 0..PERMUTATIONS {
        let permuted = test.permute_slots(&stress::permutation(slots, settings.seed, k));
        let out = denoise_all(method, &permuted, settings);
        perm_mse.push(overall_mse(&permuted, &out));
        perm_iou.push(map_split(&permuted, &out, settings.oracle)?.summary().iou_mean);
        progress();
    }
    let pose_noise = POSE_NOISE_M
        .iter()
        .map(|&sigma| {
            let noisy = stress::pose_noise(test, sigma, settings.seed);
            // Truth stays that of the clean test split.
            let mse_m2 = overall_mse(test, &denoise_all(method, &noisy, settings));
            progress();
            StressPoint { level: sigma, mse_m2, map: None }
        })
        .collect();
    let evaluation = Evaluation {
        range,
        episode_mse,
        episode_iou,
        map: mapped.summary(),
        map_robust,
        map_uniform: uniform.summary(),
        map_learned: learned.as_ref().map(Mapped::summary),
        learned_iou_gain,
        coverage,
        spearman_mse_iou,
        spearman_mse_hausdorff,
        dropout,
        permutation_mse: MeanStd::of(&perm_mse),
        permutation_iou: MeanStd::of(&perm_iou),
        pose_noise,
    };
    Ok((evaluation, mapped))
}

/// Stages [`evaluate`] reports progress for.
pub const STAGES: u64 = 1 + DROPOUT_RATES.len() as u64 + PERMUTATIONS + POSE_NOISE_M.len() as u64;

/// Undo a slot permutation on a method's output: slot `perm[s]` of the result is slot `s` of `d_hat`.
pub fn unpermute(d_hat: &Array3<f32>, perm: &[usize]) -> Array3<f32> {
    let mut inverse = vec![0; perm.len()];
    for (s, &p) in perm.iter().enumerate() {
        inverse[p] = s;
    }
    d_hat.select(Axis(2), &inverse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use range_filters::{Raw, kalman::Kalman};

    #[test]
    fn a_model_with_variances_is_also_mapped_by_them_and_its_coverage_measured() {
        use denoisers::proposed::{ProposedConfig, ProposedDenoiser};
        let test = crate::testing::challenging(8, 16);
        let settings = Settings { oracle: true, seed: 1 };
        let config = ProposedConfig { hidden: 8, decoder_hidden: 8, uncertainty: true, ..ProposedConfig::paper() };
        let model = ProposedDenoiser::seeded(config, 3);
        let d_hat = denoise_all(&model, &test, &settings);
        let (report, _) = evaluate(&model, &test, &d_hat, &settings, || {}).expect("evaluate");
        let learned = report.map_learned.expect("maps weighted by the model's variances");
        assert!((0.0..=1.0).contains(&learned.iou_mean), "{learned:?}");
        let gain = report.learned_iou_gain.expect("a paired gain");
        assert!(gain.over_map_pairs <= learned.non_degenerate.min(report.map.non_degenerate), "{gain:?}");
        assert!(gain.over_map.lo <= gain.over_map.mean && gain.over_map.mean <= gain.over_map.hi, "{gain:?}");
        let side = (learned.iou_mean - report.map_uniform.iou_mean).abs();
        if gain.over_uniform_pairs == learned.non_degenerate {
            // Over the same episodes, the paired mean is the means' difference.
            assert!((gain.over_uniform.mean.abs() - side).abs() < 1e-9, "{gain:?}");
        }
        let c = report.coverage.expect("a coverage");
        assert!(0.0 < c.within_1sd && c.within_1sd <= c.within_2sd && c.within_2sd <= 1.0, "{c:?}");
        // Weighted alike, the maps do not depend on the labels.
        assert_ne!(report.map_uniform, report.map, "oracle weights change the maps");
        let (kalman, _) =
            evaluate(&Kalman::default(), &test, &denoise_all(&Kalman::default(), &test, &settings), &settings, || {})
                .expect("evaluate");
        assert!(kalman.map_learned.is_none() && kalman.coverage.is_none());
    }

    #[test]
    fn per_anchor_filters_are_blind_to_permutation() {
        let test = crate::testing::challenging(8, 16);
        let settings = Settings { oracle: true, seed: 1 };
        let d_hat = denoise_all(&Kalman::default(), &test, &settings);
        let (report, _) = evaluate(&Kalman::default(), &test, &d_hat, &settings, || {}).expect("evaluate");
        assert!(report.permutation_mse.std < 1e-12, "{:?}", report.permutation_mse);
        assert!((report.permutation_mse.mean - report.range.overall.mse_m2).abs() < 1e-9);
        assert!((report.pose_noise[0].mse_m2 - report.range.overall.mse_m2).abs() < 1e-9);
        assert!(report.permutation_iou.std < 1e-9, "maps do not depend on slot order");
        assert!((report.permutation_iou.mean - report.map.iou_mean).abs() < 1e-9);
    }

    #[test]
    fn raw_output_is_the_input_and_unpermute_inverts() {
        let test = crate::testing::challenging(8, 16);
        let settings = Settings { oracle: false, seed: 1 };
        let d_hat = denoise_all(&Raw, &test, &settings);
        assert_eq!(d_hat, test.d_obs);
        let perm = stress::permutation(12, 1, 0);
        let permuted = test.permute_slots(&perm);
        assert_eq!(unpermute(&denoise_all(&Raw, &permuted, &settings), &perm), d_hat);
    }
}
