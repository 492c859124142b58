//! The per-anchor error process of the observation model (paper eq. 4):
//!
//! `d_obs = m (d_gt + b + beta_NLOS + eps)`, with six terms:
//! 1. heteroscedastic AR(1) LOS noise, sd `sigma_base + sigma_per_m * d_gt`;
//! 2. a signed per-anchor offset with random-walk drift (`b`);
//! 3. signed Laplace impulses;
//! 4. NLOS bursts: a two-state Markov chain with geometric dwell that adds a
//!    positive bias (an exponential level per burst plus AR(1) variation);
//! 5. outage bursts: lost lock, samples missing or carrying one large signed
//!    error per outage;
//! 6. a positive offset while the anchor is outside the front-facing field of
//!    view.
//!
//! Terms 4 and 6 set the NLOS label; terms 4 and 5 set the burst label. Rates
//! are per second and converted to per-step probabilities for the step
//! length, so the same preset works for fixed 50 Hz steps and for the field
//! regime's irregular event times.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp1, StandardNormal};

use crate::preset::NoiseModel;

/// One draw of the process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    /// The observed range, `None` when the sample is missing.
    pub range_m: Option<f64>,
    /// The sample is NLOS-affected (burst or outside the field of view).
    pub nlos: bool,
    /// The sample lies in a burst segment (NLOS burst or outage).
    pub burst: bool,
}

/// Error state of one anchor as seen from one tag.
#[derive(Debug, Clone)]
pub struct AnchorNoise {
    /// This anchor's NLOS burst rate, Hz.
    burst_rate_hz: f64,
    /// Unit-variance AR(1) state of the LOS noise.
    los_ar: f64,
    /// Current offset, metres.
    bias_m: f64,
    /// The drift's share of it, metres (kept for its reversion).
    drift_m: f64,
    /// Bias level of the NLOS burst in progress.
    nlos_level_m: Option<f64>,
    /// Unit-variance AR(1) state of the NLOS variation.
    nlos_ar: f64,
    /// Signed error of the outage in progress.
    outage_error_m: Option<f64>,
    /// This radio's scale (1 + its scale error).
    scale: f64,
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

fn exp1(rng: &mut ChaCha8Rng) -> f64 {
    Exp1.sample(rng)
}

/// Signed Laplace draw with scale `b`.
fn laplace(rng: &mut ChaCha8Rng, b: f64) -> f64 {
    let magnitude = exp1(rng);
    if rng.random_bool(0.5) { b * magnitude } else { -b * magnitude }
}

/// Probability of at least one event of a Poisson process of `rate_hz` in `dt_s`.
fn hazard(rate_hz: f64, dt_s: f64) -> f64 {
    -(-rate_hz * dt_s).exp_m1()
}

/// Long-run share of time a two-state chain spends in its burst state.
fn stationary_share(rate_hz: f64, mean_dwell_s: f64) -> f64 {
    let r = rate_hz * mean_dwell_s;
    r / (1.0 + r)
}

impl AnchorNoise {
    /// A fresh process for an anchor whose calibration offset is `offset_m`,
    /// with its burst chains drawn from their long-run distribution so that an
    /// episode does not start unusually clean.
    pub fn new(model: &NoiseModel, offset_m: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut s = Self {
            burst_rate_hz: model.nlos_burst.rate_hz,
            los_ar: normal(rng),
            bias_m: offset_m,
            drift_m: 0.0,
            nlos_level_m: None,
            nlos_ar: normal(rng),
            outage_error_m: None,
            scale: 1.0,
        };
        // Drawn only when set, so that presets without it keep their streams.
        let radio = &model.radio;
        if radio.is_set() {
            let bias_m = radio.bias_mean_m + radio.bias_sd_m * normal(rng);
            let scale_error = radio.scale_mean + radio.scale_sd * normal(rng);
            // d + b + k (d - d0) = (1 + k) d + (b - k d0).
            s.bias_m += bias_m - scale_error * radio.scale_about_m;
            s.scale = 1.0 + scale_error;
        }
        let nb = &model.nlos_burst;
        // Drawn only when it spreads, so that presets without it keep their streams.
        if nb.rate_log_sd > 0.0 {
            s.burst_rate_hz = nb.rate_hz * (nb.rate_log_sd * normal(rng)).exp();
        }
        if s.burst_rate_hz > 0.0 && rng.random_bool(stationary_share(s.burst_rate_hz, nb.mean_dwell_s)) {
            s.nlos_level_m = Some(nb.bias_mean_m * exp1(rng));
        }
        let ob = &model.outage_burst;
        if ob.rate_hz > 0.0 && rng.random_bool(stationary_share(ob.rate_hz, ob.mean_dwell_s)) {
            s.outage_error_m = Some(laplace(rng, ob.error_scale_m));
        }
        s
    }

    /// Give this anchor a radio's own error: `scale * d + bias_m` (on top of
    /// its calibration offset; replaces the noise model's radio draw).
    pub fn add_radio_error(&mut self, bias_m: f64, scale: f64) {
        self.bias_m += bias_m;
        self.scale = scale;
    }

    /// Advance by `dt_s` and observe an anchor at true range `d_gt_m`.
    pub fn step(&mut self, model: &NoiseModel, rng: &mut ChaCha8Rng, dt_s: f64, d_gt_m: f64, in_view: bool) -> Draw {
        // 1. LOS noise, AR(1) with correlation time corr_time_s.
        let rho = if model.los.corr_time_s > 0.0 { (-dt_s / model.los.corr_time_s).exp() } else { 0.0 };
        self.los_ar = rho * self.los_ar + (1.0 - rho * rho).sqrt() * normal(rng);
        let eps_m = self.los_ar * (model.los.sigma_base_m + model.los.sigma_per_m * d_gt_m);
        // 2. Offset drift: a random walk, or one reverting to the offset (one draw either way).
        let sd = model.bias.drift_sd_m_per_sqrt_s;
        match model.bias.drift_reversion_s {
            Some(tau) if tau > 0.0 => {
                let a = (-dt_s / tau).exp();
                let next = a * self.drift_m + sd * (0.5 * tau * (1.0 - a * a)).sqrt() * normal(rng);
                self.bias_m += next - self.drift_m;
                self.drift_m = next;
            }
            _ => self.bias_m += sd * dt_s.sqrt() * normal(rng),
        }
        // 3. Impulses.
        let impulse_m = if rng.random_bool(model.outliers.prob) { laplace(rng, model.outliers.scale_m) } else { 0.0 };
        // 4. NLOS burst chain.
        let nb = &model.nlos_burst;
        self.nlos_level_m = match self.nlos_level_m {
            Some(level) if !rng.random_bool(hazard(1.0 / nb.mean_dwell_s, dt_s)) => Some(level),
            Some(_) => None,
            None if self.burst_rate_hz > 0.0 && rng.random_bool(hazard(self.burst_rate_hz, dt_s)) => {
                Some(nb.bias_mean_m * exp1(rng))
            }
            None => None,
        };
        let rho_nlos = if model.los.corr_time_s > 0.0 { rho } else { 0.0 };
        self.nlos_ar = rho_nlos * self.nlos_ar + (1.0 - rho_nlos * rho_nlos).sqrt() * normal(rng);
        let nlos_bias_m = self.nlos_level_m.map_or(0.0, |level| (level + nb.bias_sd_m * self.nlos_ar).max(0.0));
        // 5. Outage chain.
        let ob = &model.outage_burst;
        self.outage_error_m = match self.outage_error_m {
            Some(e) if !rng.random_bool(hazard(1.0 / ob.mean_dwell_s, dt_s)) => Some(e),
            Some(_) => None,
            None if ob.rate_hz > 0.0 && rng.random_bool(hazard(ob.rate_hz, dt_s)) => {
                Some(laplace(rng, ob.error_scale_m))
            }
            None => None,
        };
        let dropped_in_outage = self.outage_error_m.is_some() && rng.random_bool(ob.drop_prob);
        // 6. Field of view.
        let fov_offset_m =
            if in_view { 0.0 } else { (model.fov.offset_m + model.fov.offset_sd_m * normal(rng)).max(0.0) };
        let lost = rng.random_bool(model.packet_loss_prob);

        let value = self.scale * d_gt_m
            + self.bias_m
            + nlos_bias_m
            + fov_offset_m
            + eps_m
            + impulse_m
            + self.outage_error_m.unwrap_or(0.0);
        Draw {
            // A radio never reports a negative range.
            range_m: (!(lost || dropped_in_outage)).then_some(value.max(0.0)),
            nlos: self.nlos_level_m.is_some() || !in_view,
            burst: self.nlos_level_m.is_some() || self.outage_error_m.is_some(),
        }
    }
}

/// Whether an anchor at `bearing_rad` (navigation convention) is within
/// `half_angle_deg` of `heading_rad`.
pub fn in_view(heading_rad: f64, bearing_rad: f64, half_angle_deg: f64) -> bool {
    formats::frame::angle_diff_rad(heading_rad, bearing_rad).abs() <= half_angle_deg.to_radians()
}

/// Navigation bearing (clockwise from north) from `from` to `to`, both `[east, north]`.
pub fn bearing_rad(from: [f64; 2], to: [f64; 2]) -> f64 {
    (to[0] - from[0]).atan2(to[1] - from[1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::{Bias, Preset, Regime};
    use rand::SeedableRng;

    fn model(regime: Regime) -> NoiseModel {
        match Preset::builtin(regime) {
            Ok(Preset::Episodes(p)) => p.noise,
            Ok(Preset::Field(p)) => p.noise,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn a_reverting_drift_walks_as_the_random_walk_at_first_and_stays_bounded_after() {
        // Only the drift: every other term off, ranges of 10 m.
        let fit = crate::radio::RadioFit {
            pairs: 1,
            ranges: 1,
            rate_hz: 1.0,
            radio: Default::default(),
            los_sigma_m: 0.0,
            corr_time_s: 0.0,
            outlier_prob: 0.0,
            outlier_scale_m: 0.0,
            dropout_share: 0.0,
        };
        let mut walk = fit.noise_model();
        walk.bias.drift_sd_m_per_sqrt_s = 0.01;
        let reverting = NoiseModel { bias: Bias { drift_reversion_s: Some(600.0), ..walk.bias }, ..walk };
        // Spread of the bias across 400 anchors after `t` seconds in 1 s steps.
        let spread_at = |m: &NoiseModel, t: usize| {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let ends: Vec<f64> = (0..400)
                .map(|_| {
                    let mut a = AnchorNoise::new(m, 0.0, &mut rng);
                    let mut last = 0.0;
                    for _ in 0..t {
                        last = a.step(m, &mut rng, 1.0, 10.0, true).range_m.unwrap_or(f64::NAN) - 10.0;
                    }
                    last
                })
                .collect();
            (ends.iter().map(|e| e * e).sum::<f64>() / ends.len() as f64).sqrt()
        };
        // A minute: within a few per cent of the walk's 0.01 * sqrt(60) = 0.077 m.
        let (w, r) = (spread_at(&walk, 60), spread_at(&reverting, 60));
        assert!((r / w - 1.0).abs() < 0.06, "walk {w}, reverting {r}");
        // Two hours: the walk has gone 0.85 m; the reverting one stays near 0.01 * sqrt(300) = 0.17 m.
        let (w, r) = (spread_at(&walk, 7200), spread_at(&reverting, 7200));
        assert!(w > 0.7 && (0.14..0.21).contains(&r), "walk {w}, reverting {r}");
    }

    /// Share of steps in the NLOS-burst state over a long run, against the chain's long-run share.
    #[test]
    fn burst_share_matches_the_markov_chain() {
        let mut m = model(Regime::Challenging);
        m.nlos_burst.rate_log_sd = 0.0;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut noise = AnchorNoise::new(&m, 0.0, &mut rng);
        let n = 400_000;
        let bursts = (0..n).filter(|_| noise.step(&m, &mut rng, 0.02, 10.0, true).nlos).count();
        let expected = stationary_share(m.nlos_burst.rate_hz, m.nlos_burst.mean_dwell_s);
        let got = bursts as f64 / n as f64;
        // The chain runs in 0.02 s steps, slightly off the continuous-time share.
        assert!((got - expected).abs() < 0.02, "burst share {got}, expected {expected}");
    }

    /// With the rate spread, anchors differ: some mostly blocked, some mostly clear.
    #[test]
    fn the_rate_spread_makes_some_anchors_mostly_blocked_and_others_mostly_clear() {
        let m = model(Regime::Challenging);
        assert!(m.nlos_burst.rate_log_sd > 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut shares: Vec<f64> = (0..200)
            .map(|_| {
                let mut noise = AnchorNoise::new(&m, 0.0, &mut rng);
                (0..2000).filter(|_| noise.step(&m, &mut rng, 0.02, 10.0, true).nlos).count() as f64 / 2000.0
            })
            .collect();
        shares.sort_by(f64::total_cmp);
        let (low, median, high) = (shares[20], shares[100], shares[180]);
        let expected = stationary_share(m.nlos_burst.rate_hz, m.nlos_burst.mean_dwell_s);
        assert!((median - expected).abs() < 0.08, "median anchor's share {median}, its chain's {expected}");
        assert!(low < 0.5 && high > 0.95, "10th percentile {low}, 90th {high}");
    }

    #[test]
    fn clean_regime_has_no_bursts_and_no_nlos_in_view() {
        let m = model(Regime::Clean);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut noise = AnchorNoise::new(&m, 0.0, &mut rng);
        for _ in 0..50_000 {
            let d = noise.step(&m, &mut rng, 0.02, 20.0, true);
            assert!(!d.burst && !d.nlos);
        }
        let d = noise.step(&m, &mut rng, 0.02, 20.0, false);
        assert!(d.nlos && !d.burst, "outside the view is NLOS, not a burst");
    }

    #[test]
    fn los_noise_grows_with_distance() {
        let mut m = model(Regime::Clean);
        m.outliers.prob = 0.0;
        m.packet_loss_prob = 0.0;
        m.bias.drift_sd_m_per_sqrt_s = 0.0;
        let sd_at = |d: f64| {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let mut noise = AnchorNoise::new(&m, 0.0, &mut rng);
            let errs: Vec<f64> =
                (0..20_000).filter_map(|_| noise.step(&m, &mut rng, 0.02, d, true).range_m).map(|r| r - d).collect();
            (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt()
        };
        let (near, far) = (sd_at(5.0), sd_at(50.0));
        let expect = |d: f64| m.los.sigma_base_m + m.los.sigma_per_m * d;
        assert!((near / expect(5.0) - 1.0).abs() < 0.1, "near sd {near}");
        assert!((far / expect(50.0) - 1.0).abs() < 0.1, "far sd {far}");
    }

    #[test]
    fn field_of_view_is_centred_on_the_heading() {
        let east = std::f64::consts::FRAC_PI_2;
        assert!(in_view(east, bearing_rad([0.0, 0.0], [10.0, 1.0]), 60.0));
        assert!(!in_view(east, bearing_rad([0.0, 0.0], [-10.0, 0.0]), 60.0));
        assert!(in_view(0.0, bearing_rad([0.0, 0.0], [-1.0, 10.0]), 10.0), "across north");
    }
}
