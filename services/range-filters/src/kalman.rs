//! Kalman (1D): an independent constant-position Kalman filter per anchor
//! slot (paper section 4.3), with scalar process noise `Q` and measurement
//! noise `R` tuned on the validation split.
//!
//! The filtered estimate depends on `Q` and `R` only through their ratio
//! `q = Q / R` (every variance scales with `R` once the initial variance is
//! `R`), so tuning searches `q` alone, with `R = 1` m^2: a log-spaced grid
//! over `1e-6 .. 1e2`, then a finer grid around the best point; the criterion
//! is the measurement-weighted MSE against `d_gt` over observed samples.

use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::{Denoiser, EpisodeInput, StepInput, StreamingDenoiser};

/// The 1D constant-position Kalman filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kalman {
    /// Process noise variance per step, m^2.
    pub q_m2: f64,
    /// Measurement noise variance, m^2.
    pub r_m2: f64,
}

impl Default for Kalman {
    fn default() -> Self {
        Self { q_m2: 0.01, r_m2: 1.0 }
    }
}

/// Filter state of one slot.
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    /// Estimate and its variance, once the slot has been observed.
    state: Option<(f64, f64)>,
}

impl Slot {
    /// Predict one step, then update with `z` if observed; the estimate.
    fn step(&mut self, k: &Kalman, z: Option<f64>) -> Option<f64> {
        self.state = match (self.state, z) {
            (None, None) => None,
            (None, Some(z)) => Some((z, k.r_m2)),
            (Some((x, p)), None) => Some((x, p + k.q_m2)),
            (Some((x, p)), Some(z)) => {
                let p = p + k.q_m2;
                let gain = p / (p + k.r_m2);
                Some((x + gain * (z - x), (1.0 - gain) * p))
            }
        };
        self.state.map(|(x, _)| x)
    }
}

#[derive(Debug)]
struct KalmanStream {
    filter: Kalman,
    slots: Vec<Slot>,
}

impl StreamingDenoiser for KalmanStream {
    fn reset_slot(&mut self, slot: usize) {
        if let Some(s) = self.slots.get_mut(slot) {
            *s = Slot::default();
        }
    }

    fn step(&mut self, input: &StepInput, out: &mut [f32]) {
        for (i, o) in out.iter_mut().enumerate() {
            let observed = input.mask.get(i) == Some(&1);
            let z = observed.then(|| f64::from(input.d_obs[i]));
            let x = self.slots.get_mut(i).and_then(|s| s.step(&self.filter, z));
            *o = if observed { x.unwrap_or(0.0) as f32 } else { 0.0 };
        }
    }
}

impl Denoiser for Kalman {
    fn name(&self) -> &str {
        "kalman"
    }

    fn streaming(&self, slots: usize) -> Box<dyn StreamingDenoiser + '_> {
        Box::new(KalmanStream { filter: *self, slots: vec![Slot::default(); slots] })
    }
}

/// An episode with its truth, for tuning.
#[derive(Debug, Clone, Copy)]
pub struct Labelled<'a> {
    /// What the denoiser sees.
    pub input: EpisodeInput<'a>,
    /// True ranges [T,N].
    pub d_gt: ArrayView2<'a, f32>,
}

/// Overall MSE of a denoiser over labelled episodes (0 for no observation).
pub fn mse(denoiser: &dyn Denoiser, episodes: &[Labelled]) -> f64 {
    let mut acc = formats::stats::SquaredError::default();
    for e in episodes {
        acc.add_masked(&denoiser.denoise(&e.input), e.d_gt, e.input.mask);
    }
    acc.mean().unwrap_or(0.0)
}

/// How the ratio was chosen.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KalmanTuning {
    /// The chosen filter.
    pub chosen: Kalman,
    /// Validation MSE of the chosen filter, m^2.
    pub val_mse_m2: f64,
    /// Every `(q/R, validation MSE)` tried, in order.
    pub tried: Vec<(f64, f64)>,
}

/// Tune `q = Q/R` on validation episodes (see the module docs).
pub fn tune(val: &[Labelled]) -> KalmanTuning {
    let mut tried = Vec::new();
    let mut eval = |log_q: f64| {
        let q = 10f64.powf(log_q);
        let m = mse(&Kalman { q_m2: q, r_m2: 1.0 }, val);
        tried.push((q, m));
        m
    };
    let coarse: Vec<f64> = (0..=16).map(|k| -6.0 + 0.5 * f64::from(k)).collect();
    let mut best = (f64::INFINITY, 0.0);
    for &lq in &coarse {
        let m = eval(lq);
        if m < best.0 {
            best = (m, lq);
        }
    }
    let centre = best.1;
    for k in -4..=4 {
        let lq = centre + 0.125 * f64::from(k);
        if k != 0 {
            let m = eval(lq);
            if m < best.0 {
                best = (m, lq);
            }
        }
    }
    KalmanTuning { chosen: Kalman { q_m2: 10f64.powf(best.1), r_m2: 1.0 }, val_mse_m2: best.0, tried }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, Array2};

    fn episode(
        d_obs: &Array2<f32>,
        mask: &Array2<u8>,
        pose: &Array2<f32>,
        valid: &Array1<u8>,
    ) -> EpisodeInput<'static> {
        // Leak for 'static views in tests only.
        let d: &'static Array2<f32> = Box::leak(Box::new(d_obs.clone()));
        let m: &'static Array2<u8> = Box::leak(Box::new(mask.clone()));
        let p: &'static Array2<f32> = Box::leak(Box::new(pose.clone()));
        let v: &'static Array1<u8> = Box::leak(Box::new(valid.clone()));
        EpisodeInput {
            calibrated: None,
            pose: p.view(),
            d_obs: d.view(),
            mask: m.view(),
            slot_valid: v.view(),
            nlos: None,
        }
    }

    #[test]
    fn a_constant_range_is_recovered_and_masked_steps_are_zero() {
        let t = 200;
        let mut d = Array2::zeros((t, 2));
        let mut m = Array2::zeros((t, 2));
        for k in 0..t {
            // Alternating +-1 m noise around 10 m on slot 0; slot 1 never observed.
            d[[k, 0]] = if k % 2 == 0 { 11.0 } else { 9.0 };
            m[[k, 0]] = u8::from(k % 10 != 3);
            if m[[k, 0]] == 0 {
                d[[k, 0]] = 0.0;
            }
        }
        let input = episode(&d, &m, &Array2::zeros((t, 2)), &Array1::from(vec![1, 0]));
        let out = Kalman { q_m2: 1e-4, r_m2: 1.0 }.denoise(&input);
        assert!((out[[t - 1, 0]] - 10.0).abs() < 0.2, "{}", out[[t - 1, 0]]);
        assert_eq!(out[[13, 0]], 0.0, "masked step gated to 0");
        assert!(out.column(1).iter().all(|v| *v == 0.0));
    }

    #[test]
    fn the_gain_matches_the_closed_form() {
        // One update from the prior P = R: gain = (R + Q) / (2R + Q).
        let k = Kalman { q_m2: 0.5, r_m2: 2.0 };
        let mut s = Slot::default();
        s.step(&k, Some(0.0));
        let x = s.step(&k, Some(10.0)).expect("estimate");
        assert!((x - 10.0 * 2.5 / 4.5).abs() < 1e-12);
    }

    #[test]
    fn tuning_prefers_more_smoothing_for_noisier_data() {
        let t = 300;
        let make = |noise: f32| {
            let mut d = Array2::zeros((t, 1));
            let mut g = Array2::zeros((t, 1));
            for k in 0..t {
                g[[k, 0]] = 20.0 + 0.02 * k as f32;
                let sign = if (k * 7919) % 3 == 0 { 1.0 } else { -0.5 };
                d[[k, 0]] = g[[k, 0]] + noise * sign;
            }
            (d, g)
        };
        let m = Array2::ones((t, 1));
        let pose = Array2::zeros((t, 2));
        let valid = Array1::from(vec![1u8]);
        let q = |noise: f32| {
            let (d, g) = make(noise);
            let g: &'static Array2<f32> = Box::leak(Box::new(g));
            let e = Labelled { input: episode(&d, &m, &pose, &valid), d_gt: g.view() };
            tune(&[e]).chosen.q_m2
        };
        assert!(q(2.0) < q(0.05), "noisier ranges, smaller Q/R");
    }
}
