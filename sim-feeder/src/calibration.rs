//! Calibration of a regime against the paper's *baseline* figures (never
//! against the proposed model's): how the classical filters and the shared
//! downstream solver do on a regime's test split, and the band each figure
//! must fall in.
//!
//! The filters are tuned on the validation split exactly as the evaluation
//! tunes them (`range_filters::kalman::tune`, `range_filters::posekalman::tune`,
//! oracle NLOS labels given to PoseKalman), run on the test split, and scored
//! over the observed samples (measurement-weighted). The downstream figures
//! are the tuned Kalman filter's ranges through the shared solver with the
//! oracle map weights (`mapper::split::map_split`), as `eval` maps them.

use formats::dataset::{Dataset, split_episodes};
use mapper::split::MapSummary;
use ndarray::Array3;
use range_filters::split::{denoise_split, labelled};
use range_filters::{Denoiser, Raw, kalman, posekalman};
use serde::Serialize;

use crate::preset::{EpisodePreset, Regime};

/// Range MSE over the observed samples of a split, m^2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mse {
    /// Over LOS samples.
    pub los: f64,
    /// Over NLOS samples.
    pub nlos: f64,
    /// Over every observed sample.
    pub overall: f64,
}

impl Mse {
    /// The MSE of `d_hat` [E,T,N] against `data`'s truth (0 for an empty subset).
    pub fn of(data: &Dataset, d_hat: &Array3<f32>) -> Self {
        let mut acc = [(0.0f64, 0u64); 2];
        for (((&m, &n), &h), &g) in data.mask.iter().zip(&data.nlos).zip(d_hat).zip(&data.d_gt) {
            if m == 1 {
                let a = &mut acc[usize::from(n == 1)];
                a.0 += f64::from(h - g).powi(2);
                a.1 += 1;
            }
        }
        let mean = |(s, n): (f64, u64)| if n == 0 { 0.0 } else { s / n as f64 };
        let all = (acc[0].0 + acc[1].0, acc[0].1 + acc[1].1);
        Self { los: mean(acc[0]), nlos: mean(acc[1]), overall: mean(all) }
    }
}

/// What the baselines do on a regime's test split.
#[derive(Debug, Clone, Serialize)]
pub struct Baselines {
    /// Share of observed samples labelled NLOS.
    pub nlos_share: f64,
    /// Share of the NLOS samples that lie outside every burst segment: those
    /// that only the persistent field-of-view term makes NLOS.
    pub nlos_outside_bursts: f64,
    /// The raw input.
    pub raw: Mse,
    /// The tuned 1D Kalman filter.
    pub kalman: Mse,
    /// The tuned PoseKalman smoother (oracle NLOS labels).
    pub posekalman: Mse,
    /// The Kalman filter's chosen `Q/R`.
    pub kalman_q_over_r: f64,
    /// The Kalman ranges mapped (polygon IoU, Anchor Error_w, ...).
    pub kalman_map: MapSummary,
    /// The raw ranges mapped, for comparison.
    pub raw_map: MapSummary,
}

/// The figures could not be measured.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// The test split could not be mapped.
    #[error("mapping the test split: {0}")]
    Map(#[from] mapper::EpisodeError),
    /// A split has no episode.
    #[error("the {0} split is empty")]
    Empty(&'static str),
}

/// Tune the filters on `val` and measure every figure on `test`.
pub fn measure(val: &Dataset, test: &Dataset) -> Result<Baselines, CalibrationError> {
    if val.shape().episodes == 0 {
        return Err(CalibrationError::Empty("validation"));
    }
    if test.shape().episodes == 0 {
        return Err(CalibrationError::Empty("test"));
    }
    let val_episodes = labelled(val, true);
    let k = kalman::tune(&val_episodes).chosen;
    let pk = posekalman::tune(&val_episodes).chosen;
    let run = |m: &dyn Denoiser| denoise_split(m, test, true);
    let (raw_hat, k_hat, pk_hat) = (run(&Raw), run(&k), run(&pk));
    let k_map = mapper::split::map_split(test, &k_hat, true)?.summary();
    let raw_map = mapper::split::map_split(test, &raw_hat, true)?.summary();
    let (mut nlos, mut persistent, mut observed) = (0u64, 0u64, 0u64);
    for ((&m, &n), &b) in test.mask.iter().zip(&test.nlos).zip(&test.burst) {
        if m == 1 {
            observed += 1;
            nlos += u64::from(n);
            persistent += u64::from(n == 1 && b == 0);
        }
    }
    let share = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Ok(Baselines {
        nlos_share: share(nlos, observed),
        nlos_outside_bursts: share(persistent, nlos),
        raw: Mse::of(test, &raw_hat),
        kalman: Mse::of(test, &k_hat),
        posekalman: Mse::of(test, &pk_hat),
        kalman_q_over_r: k.q_m2 / k.r_m2,
        kalman_map: k_map,
        raw_map,
    })
}

/// Generate `preset`'s episodes at `seed` (the preset's count unless
/// `episodes` says), split them as `generate` does, and measure the
/// validation and test splits.
pub fn measure_preset(
    preset: &EpisodePreset,
    seed: u64,
    episodes: Option<usize>,
    progress: impl FnMut(),
) -> Result<Baselines, CalibrationError> {
    let n = episodes.unwrap_or(preset.dataset.episodes as usize);
    let all = crate::regime::generate(preset, seed, n, progress);
    let split = split_episodes(n, seed);
    measure(&all.select(&split.val), &all.select(&split.test))
}

/// One calibration target: a figure of the paper's and the band ours must fall in.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    /// What is measured.
    pub figure: &'static str,
    /// The paper's value, where it gives one.
    pub paper: Option<f64>,
    /// Lowest value in band.
    pub low: f64,
    /// Highest value in band (`f64::INFINITY`: no upper bound).
    pub high: f64,
    /// Ours.
    pub measured: f64,
    /// Whether ours is in the band.
    pub in_band: bool,
}

fn target(figure: &'static str, paper: Option<f64>, (low, high): (f64, f64), measured: f64) -> Target {
    Target { figure, paper, low, high, measured, in_band: (low..=high).contains(&measured) }
}

/// The targets of `regime` (paper section 5 and the SPEC) against `b`; the
/// field regime has none (it is calibrated on real drives, not on the tables).
pub fn targets(regime: Regime, b: &Baselines) -> Vec<Target> {
    match regime {
        Regime::Challenging => vec![
            target("NLOS share of observed samples", Some(0.78), (0.73, 0.83), b.nlos_share),
            target(
                "share of NLOS samples outside bursts (field of view only)",
                None,
                (0.0, 0.2),
                b.nlos_outside_bursts,
            ),
            target("Kalman MSE, LOS (m^2)", Some(1.674), (1.2, 2.6), b.kalman.los),
            target("Kalman MSE, NLOS (m^2)", Some(4.798), (4.0, 5.6), b.kalman.nlos),
            target("Kalman MSE, overall (m^2)", Some(4.117), (3.5, 4.7), b.kalman.overall),
            target(
                "PoseKalman / Kalman, overall MSE",
                Some(1.751 / 4.117),
                (0.33, 0.53),
                b.posekalman.overall / b.kalman.overall,
            ),
            target("PoseKalman MSE, NLOS (m^2)", Some(2.081), (1.6, 2.6), b.posekalman.nlos),
            target("Kalman IoU", Some(0.264), (0.18, 0.34), b.kalman_map.iou_mean),
            target("Kalman Anchor Error_w (m)", Some(33.16), (18.0, 42.0), b.kalman_map.anchor_error_mean_m),
        ],
        Regime::Clean => vec![
            target("NLOS share of observed samples", Some(0.37), (0.32, 0.42), b.nlos_share),
            target("Kalman MSE, overall (m^2)", Some(0.0353), (0.025, 0.045), b.kalman.overall),
            target("raw / Kalman, overall MSE", None, (1.3, f64::INFINITY), b.raw.overall / b.kalman.overall),
        ],
        Regime::Field => Vec::new(),
    }
}

/// The targets as a Markdown table.
pub fn markdown(targets: &[Target]) -> String {
    let mut out = String::from("| figure | paper | band | ours | in band |\n|---|---|---|---|---|\n");
    for t in targets {
        let paper = t.paper.map_or("-".to_string(), |p| format!("{p:.3}"));
        let band =
            if t.high.is_infinite() { format!(">= {:.3}", t.low) } else { format!("{:.3} .. {:.3}", t.low, t.high) };
        let ok = if t.in_band { "yes" } else { "**no**" };
        out.push_str(&format!("| {} | {paper} | {band} | {:.3} | {ok} |\n", t.figure, t.measured));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mse_splits_los_and_nlos_over_observed_samples() {
        let mut data = Dataset::zeros(1, 3, 1);
        for (t, (m, n)) in [(1u8, 0u8), (1, 1), (0, 1)].into_iter().enumerate() {
            data.mask[[0, t, 0]] = m;
            data.nlos[[0, t, 0]] = n;
        }
        let d_hat = Array3::from_shape_vec((1, 3, 1), vec![1.0, 3.0, 100.0]).expect("shape");
        let mse = Mse::of(&data, &d_hat);
        assert_eq!((mse.los, mse.nlos, mse.overall), (1.0, 9.0, 5.0));
    }

    #[test]
    fn a_figure_outside_its_band_is_flagged() {
        let inside = target("x", None, (1.0, 2.0), 1.5);
        let outside = target("x", None, (1.0, 2.0), 2.5);
        let open = target("x", None, (1.3, f64::INFINITY), 9.0);
        assert!(inside.in_band && !outside.in_band && open.in_band);
        assert!(markdown(&[outside]).contains("**no**"));
    }
}
