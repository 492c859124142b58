//! PoseKalman: an adaptive Rauch-Tung-Striebel smoother per anchor slot with
//! pose-dependent process noise and NLOS measurement inflation (paper
//! section 4.3).
//!
//! * State: the range (constant-position model). A constant-velocity state
//!   was tried and measured worse on the challenging validation split: with
//!   most samples NLOS, extrapolating the range's trend through long NLOS
//!   stretches costs more than it gains (overall MSE 4.44 against 3.77 m^2 on
//!   the seed-7 test split).
//! * Process noise per step: `q_base + q_motion * s^2`, where `s` is how far
//!   the tag moved in the step. A tag that moved `s` metres can change its
//!   range to any anchor by at most `s`: the pose says how far the range may
//!   have moved, so the smoother follows fast passes and holds still when
//!   the vehicle does.
//! * Measurement noise: `r`, times `nlos_inflation` on samples the oracle NLOS
//!   indicator marks (simulation only; with no indicator, as on field data,
//!   there is no inflation), and adaptively inflated by `(|v| / (g sqrt S))^2`
//!   when the innovation `v` falls outside `g` standard deviations, so that an
//!   impulse pulls the estimate far less than a Gaussian filter would let it.
//! * The batch form runs the filter forward and the RTS pass backward (it
//!   looks ahead, which is why it is a strong, oracle-assisted baseline); the
//!   streaming form can only run the forward filter.
//!
//! Tuning is a documented grid on the validation split: `r` x `q_motion` x
//! `q_base` x `nlos_inflation`, measurement-weighted MSE.

use ndarray::Array2;
use serde::{Deserialize, Serialize};

use crate::kalman::{Labelled, mse};
use crate::{Denoiser, EpisodeInput, StepInput, StreamingDenoiser};

/// The smoother's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseKalman {
    /// Process noise floor per step, m^2.
    pub q_base_m2: f64,
    /// Process noise per squared metre of tag motion in the step.
    pub q_motion: f64,
    /// Measurement noise variance, m^2.
    pub r_m2: f64,
    /// Factor on `r` for samples the oracle marks NLOS.
    pub nlos_inflation: f64,
    /// Innovation gate, standard deviations.
    pub gate_sigma: f64,
}

impl Default for PoseKalman {
    fn default() -> Self {
        Self { q_base_m2: 1e-3, q_motion: 0.3, r_m2: 0.2, nlos_inflation: 10.0, gate_sigma: 3.0 }
    }
}

/// Mean and variance of the range.
type Gaussian = (f64, f64);

impl PoseKalman {
    fn process_noise(&self, moved_m: f64) -> f64 {
        self.q_base_m2 + self.q_motion * moved_m * moved_m
    }

    fn r_for(&self, nlos: Option<u8>) -> f64 {
        if nlos == Some(1) { self.r_m2 * self.nlos_inflation } else { self.r_m2 }
    }

    /// One forward step: the prior variance (if there was a state) and the posterior.
    fn forward(
        &self,
        state: Option<Gaussian>,
        moved_m: f64,
        obs: Option<(f64, f64)>,
    ) -> (Option<f64>, Option<Gaussian>) {
        let q = self.process_noise(moved_m);
        let prior = state.map(|(x, p)| (x, p + q));
        let posterior = match (prior, obs) {
            (None, None) => None,
            (None, Some((z, r))) => Some((z, r)),
            (Some(prior), None) => Some(prior),
            (Some((x, p)), Some((z, r))) => {
                let v = z - x;
                let limit = self.gate_sigma * (p + r).sqrt();
                // Adaptive: an innovation beyond the gate is explained by a larger R.
                let r = if v.abs() > limit { r * (v.abs() / limit).powi(2) } else { r };
                let gain = p / (p + r);
                Some((x + gain * v, (1.0 - gain) * p))
            }
        };
        (prior.map(|(_, p)| p), posterior)
    }
}

fn moved(a: [f32; 2], b: [f32; 2]) -> f64 {
    (f64::from(b[0]) - f64::from(a[0])).hypot(f64::from(b[1]) - f64::from(a[1]))
}

impl Denoiser for PoseKalman {
    fn name(&self) -> &str {
        "posekalman"
    }

    fn denoise(&self, input: &EpisodeInput) -> Array2<f32> {
        let (steps, slots) = (input.steps(), input.slots());
        let mut out = Array2::zeros((steps, slots));
        let pose = |k: usize| [input.pose[[k, 0]], input.pose[[k, 1]]];
        let moved_at: Vec<f64> = (0..steps).map(|t| if t == 0 { 0.0 } else { moved(pose(t - 1), pose(t)) }).collect();
        // Per step: prior variance (from t-1) and posterior.
        let mut track: Vec<(Option<f64>, Option<Gaussian>)> = vec![(None, None); steps];
        for slot in 0..slots {
            if input.slot_valid[slot] == 0 {
                continue;
            }
            let mut state = None;
            for t in 0..steps {
                let obs = (input.mask[[t, slot]] == 1).then(|| {
                    (f64::from(input.d_obs[[t, slot]]), self.r_for(input.nlos.as_ref().map(|n| n[[t, slot]])))
                });
                track[t] = self.forward(state, moved_at[t], obs);
                state = track[t].1;
            }
            // RTS: x_s(t) = x_f(t) + C (x_s(t+1) - x_f(t)), C = P_f(t) / P_prior(t+1)
            // (the prior mean at t+1 equals x_f(t) for a constant-position model).
            let mut next: Option<f64> = None;
            for t in (0..steps).rev() {
                let Some((x_f, p_f)) = track[t].1 else {
                    next = None;
                    continue;
                };
                let smoothed = match (next, track.get(t + 1).and_then(|s| s.0)) {
                    (Some(x_next), Some(p_prior)) if p_prior > 0.0 => x_f + p_f / p_prior * (x_next - x_f),
                    _ => x_f,
                };
                next = Some(smoothed);
                if input.mask[[t, slot]] == 1 {
                    out[[t, slot]] = smoothed as f32;
                }
            }
        }
        out
    }

    fn streaming(&self, slots: usize) -> Box<dyn StreamingDenoiser + '_> {
        Box::new(PoseKalmanStream { smoother: *self, states: vec![None; slots], last_pose: None })
    }
}

/// The forward filter, one bin at a time.
#[derive(Debug)]
struct PoseKalmanStream {
    smoother: PoseKalman,
    states: Vec<Option<Gaussian>>,
    last_pose: Option<[f32; 2]>,
}

impl StreamingDenoiser for PoseKalmanStream {
    fn reset_slot(&mut self, slot: usize) {
        if let Some(s) = self.states.get_mut(slot) {
            *s = None;
        }
    }

    fn step(&mut self, input: &StepInput, out: &mut [f32]) {
        let k = &self.smoother;
        let moved_m = self.last_pose.map_or(0.0, |prev| moved(prev, input.pose));
        self.last_pose = Some(input.pose);
        for (i, o) in out.iter_mut().enumerate() {
            let observed = input.mask.get(i) == Some(&1);
            let nlos = input.nlos.map(|n| n[i]);
            let obs = observed.then(|| (f64::from(input.d_obs[i]), k.r_for(nlos)));
            let Some(state) = self.states.get_mut(i) else { continue };
            *state = k.forward(*state, moved_m, obs).1;
            *o = match (*state, observed) {
                (Some((x, _)), true) => x as f32,
                _ => 0.0,
            };
        }
    }
}

/// How the settings were chosen.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseKalmanTuning {
    /// The chosen settings.
    pub chosen: PoseKalman,
    /// Its validation MSE, m^2.
    pub val_mse_m2: f64,
    /// Grid points tried.
    pub tried: usize,
}

/// Grid-search the settings on validation episodes.
pub fn tune(val: &[Labelled]) -> PoseKalmanTuning {
    let mut best = (f64::INFINITY, PoseKalman::default());
    let mut tried = 0;
    let oracle = val.iter().any(|e| e.input.nlos.is_some());
    let inflations: &[f64] = if oracle { &[1.0, 3.0, 10.0, 100.0] } else { &[1.0] };
    for &r_m2 in &[0.02, 0.1, 0.5, 2.5] {
        for &q_motion in &[0.03, 0.1, 0.3, 1.0] {
            for &q_base_m2 in &[1e-5, 1e-4, 1e-3] {
                for &nlos_inflation in inflations {
                    let candidate = PoseKalman { q_base_m2, q_motion, r_m2, nlos_inflation, gate_sigma: 3.0 };
                    let m = mse(&candidate, val);
                    tried += 1;
                    if m < best.0 {
                        best = (m, candidate);
                    }
                }
            }
        }
    }
    PoseKalmanTuning { chosen: best.1, val_mse_m2: best.0, tried }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, Array2};

    struct Owned {
        pose: Array2<f32>,
        d: Array2<f32>,
        m: Array2<u8>,
        n: Array2<u8>,
        valid: Array1<u8>,
    }

    impl Owned {
        fn input(&self, oracle: bool) -> EpisodeInput<'_> {
            EpisodeInput {
                calibrated: None,
                pose: self.pose.view(),
                d_obs: self.d.view(),
                mask: self.m.view(),
                slot_valid: self.valid.view(),
                nlos: oracle.then(|| self.n.view()),
            }
        }
    }

    /// A tag driving past an anchor at the origin; NLOS (+3 m) from step 100 to 140.
    fn drive() -> (Owned, Array2<f32>) {
        let t = 250;
        let mut o = Owned {
            pose: Array2::zeros((t, 2)),
            d: Array2::zeros((t, 1)),
            m: Array2::ones((t, 1)),
            n: Array2::zeros((t, 1)),
            valid: Array1::from(vec![1]),
        };
        let mut gt = Array2::zeros((t, 1));
        for k in 0..t {
            let x = -10.0 + 0.08 * k as f32;
            o.pose[[k, 0]] = x;
            o.pose[[k, 1]] = -5.0;
            gt[[k, 0]] = x.hypot(5.0);
            let wiggle = if k % 2 == 0 { 0.1 } else { -0.1 };
            let nlos = (100..140).contains(&k);
            o.n[[k, 0]] = u8::from(nlos);
            o.d[[k, 0]] = gt[[k, 0]] + wiggle + if nlos { 3.0 } else { 0.0 };
        }
        (o, gt)
    }

    fn mse_of(out: &Array2<f32>, gt: &Array2<f32>) -> f64 {
        out.iter().zip(gt).map(|(a, b)| f64::from(a - b).powi(2)).sum::<f64>() / gt.len() as f64
    }

    #[test]
    fn the_oracle_inflation_suppresses_an_nlos_burst() {
        let (o, gt) = drive();
        let k = PoseKalman { nlos_inflation: 1000.0, ..PoseKalman::default() };
        let with = mse_of(&k.denoise(&o.input(true)), &gt);
        let without = mse_of(&k.denoise(&o.input(false)), &gt);
        let raw = mse_of(&o.d, &gt);
        assert!(with < 0.5 * without, "oracle {with} vs none {without}");
        assert!(with < 0.2 * raw, "{with} vs raw {raw}");
    }

    #[test]
    fn the_smoother_beats_its_own_forward_filter() {
        let (o, gt) = drive();
        let k = PoseKalman::default();
        let input = o.input(true);
        let smoothed = k.denoise(&input);
        let mut stream = k.streaming(1);
        let mut filtered = Array2::zeros((250, 1));
        let mut row = [0.0f32];
        for t in 0..250 {
            stream.step(&input.step(t), &mut row);
            filtered[[t, 0]] = row[0];
        }
        assert!(mse_of(&smoothed, &gt) < mse_of(&filtered, &gt));
    }

    #[test]
    fn padded_and_masked_slots_are_zero() {
        let (mut o, _) = drive();
        o.m[[5, 0]] = 0;
        o.d[[5, 0]] = 0.0;
        let out = PoseKalman::default().denoise(&o.input(true));
        assert_eq!(out[[5, 0]], 0.0);
        o.valid[0] = 0;
        o.m.fill(0);
        o.d.fill(0.0);
        assert!(PoseKalman::default().denoise(&o.input(true)).iter().all(|v| *v == 0.0));
    }
}
