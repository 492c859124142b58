//! The robust per-anchor affine fit, `d_measured = scale * d_true + bias_m`,
//! and the pooled prior.
//!
//! * **Robust**: Huber-weighted least squares (iteratively reweighted, the
//!   scale of the residuals re-estimated from their MAD at each step, the
//!   usual 1.345 tuning), so NLOS bursts and outliers do not pull the line.
//! * **Scale only where it is observable**: an anchor whose references span
//!   less than [`FitSettings::min_spread_m`] (standard deviation) gets a bias
//!   alone, at the prior's scale.
//! * **Uncertainty**: the weighted fit's covariance, inflated by
//!   `(1 + rho) / (1 - rho)` for the lag-1 autocorrelation `rho` of the
//!   residuals (ranges 10 ms apart are not independent draws).
//! * **Prior**: the median bias and scale of the anchors with a full fit
//!   (at least [`FitSettings::min_prior_anchors`]), with their standard
//!   deviations: what a radio of this kind needs when it has no fit.

use std::collections::BTreeMap;

use formats::stats::{mad, median, sample_sd as sd};

use crate::file::{AnchorFit, Calibration, Prior};
use crate::reference::Pair;

/// Huber's tuning constant (95 % efficiency under Gaussian noise).
const HUBER_K: f64 = 1.345;

/// When an anchor gets a fit, and which.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSettings {
    /// Fewest ranges an anchor needs for a fit of its own.
    pub min_ranges: usize,
    /// Least standard deviation of its references for the scale to be fitted, metres.
    pub min_spread_m: f64,
    /// Fewest fully fitted anchors for a pooled prior.
    pub min_prior_anchors: usize,
}

impl Default for FitSettings {
    fn default() -> Self {
        Self { min_ranges: 100, min_spread_m: 0.5, min_prior_anchors: 3 }
    }
}

/// One line through points, robustly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// Intercept, metres.
    pub bias_m: f64,
    /// Slope.
    pub scale: f64,
    /// 1-sigma of the intercept.
    pub bias_se_m: f64,
    /// 1-sigma of the slope (0 where it was held fixed).
    pub scale_se: f64,
    /// Median absolute deviation of the residuals (unscaled), metres.
    pub residual_mad_m: f64,
}

/// Lag-1 autocorrelation of `r` in its order, clamped to `[0, 0.99]`.
fn lag1_autocorrelation(r: &[f64]) -> f64 {
    if r.len() < 3 {
        return 0.0;
    }
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let var: f64 = r.iter().map(|x| (x - mean).powi(2)).sum();
    if var <= 0.0 {
        return 0.0;
    }
    let cov: f64 = r.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum();
    (cov / var).clamp(0.0, 0.99)
}

/// Huber fit of `y = scale * x + bias` (the scale held at `fixed_scale` if given).
pub fn huber_line(x: &[f64], y: &[f64], fixed_scale: Option<f64>) -> LineFit {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let mut scale = fixed_scale.unwrap_or(1.0);
    let mut bias = median(&x.iter().zip(y).map(|(x, y)| y - scale * x).collect::<Vec<_>>());
    let mut w = vec![1.0; n];
    let mut r = vec![0.0; n];
    let mut cov = [[0.0; 2]; 2];
    for _ in 0..50 {
        for i in 0..n {
            r[i] = y[i] - (scale * x[i] + bias);
        }
        let sigma = (1.4826 * mad(&r)).max(1e-4);
        let c = HUBER_K * sigma;
        for i in 0..n {
            w[i] = if r[i].abs() <= c { 1.0 } else { c / r[i].abs() };
        }
        // Weighted normal equations.
        let (mut sw, mut swx, mut swxx, mut swy, mut swxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            sw += w[i];
            swx += w[i] * x[i];
            swxx += w[i] * x[i] * x[i];
            swy += w[i] * y[i];
            swxy += w[i] * x[i] * y[i];
        }
        let (new_bias, new_scale) = match fixed_scale {
            Some(s) => ((swy - s * swx) / sw, s),
            None => {
                let det = sw * swxx - swx * swx;
                if det.abs() < 1e-12 {
                    ((swy - scale * swx) / sw, scale)
                } else {
                    cov = [[swxx / det, -swx / det], [-swx / det, sw / det]];
                    ((swxx * swy - swx * swxy) / det, (sw * swxy - swx * swy) / det)
                }
            }
        };
        if fixed_scale.is_some() {
            cov = [[1.0 / sw, 0.0], [0.0, 0.0]];
        }
        let moved = (new_bias - bias).abs() + (new_scale - scale).abs();
        bias = new_bias;
        scale = new_scale;
        if moved < 1e-10 {
            break;
        }
    }
    for i in 0..n {
        r[i] = y[i] - (scale * x[i] + bias);
    }
    let params = if fixed_scale.is_some() { 1.0 } else { 2.0 };
    let sw: f64 = w.iter().sum();
    let sigma2 = w.iter().zip(&r).map(|(w, r)| w * r * r).sum::<f64>() / (sw - params).max(1.0);
    let rho = lag1_autocorrelation(&r);
    let inflate = (1.0 + rho) / (1.0 - rho);
    LineFit {
        bias_m: bias,
        scale,
        bias_se_m: (sigma2 * cov[0][0] * inflate).max(0.0).sqrt(),
        scale_se: (sigma2 * cov[1][1] * inflate).max(0.0).sqrt(),
        residual_mad_m: mad(&r),
    }
}

/// Fit every anchor of `pairs` that has enough ranges, and the prior.
pub fn fit(pairs: &[Pair], fitted_from: Vec<String>, settings: FitSettings) -> Calibration {
    let mut by_anchor: BTreeMap<u32, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for p in pairs {
        let e = by_anchor.entry(p.anchor_id).or_default();
        e.0.push(p.reference_m);
        e.1.push(p.measured_m);
    }
    let to_fit = |id: u32, n: usize, f: LineFit| AnchorFit {
        id,
        bias_m: f.bias_m,
        scale: f.scale,
        bias_se_m: f.bias_se_m,
        scale_se: f.scale_se,
        ranges: n as u64,
        residual_mad_m: f.residual_mad_m,
    };
    let mut full = Vec::new();
    let mut bias_only = Vec::new();
    for (&id, (x, y)) in &by_anchor {
        if x.len() < settings.min_ranges {
            continue;
        }
        if sd(x) >= settings.min_spread_m {
            full.push(to_fit(id, x.len(), huber_line(x, y, None)));
        } else {
            bias_only.push(id);
        }
    }
    let prior = (full.len() >= settings.min_prior_anchors).then(|| {
        let biases: Vec<f64> = full.iter().map(|a| a.bias_m).collect();
        let scales: Vec<f64> = full.iter().map(|a| a.scale).collect();
        Prior {
            bias_m: median(&biases),
            scale: median(&scales),
            bias_sd_m: sd(&biases),
            scale_sd: sd(&scales),
            anchors: full.len() as u64,
        }
    });
    let fixed = prior.map_or(1.0, |p| p.scale);
    let mut anchors = full;
    for id in bias_only {
        let (x, y) = &by_anchor[&id];
        anchors.push(to_fit(id, x.len(), huber_line(x, y, Some(fixed))));
    }
    Calibration::new(fitted_from, prior, anchors)
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::rng_for;
    use rand::RngExt;

    fn noisy_pairs(id: u32, bias: f64, scale: f64, seed: u64, n: usize) -> Vec<Pair> {
        let mut rng = rng_for(seed * 100 + u64::from(id), 0);
        (0..n)
            .map(|i| {
                let d = 2.0 + 8.0 * (i as f64 / n as f64);
                // Gaussian-ish noise (sum of uniforms), 5 % outliers of +1 m (NLOS).
                let noise: f64 = (0..4).map(|_| rng.random::<f64>() - 0.5).sum::<f64>() * 0.05;
                let nlos = if rng.random::<f64>() < 0.05 { 1.0 } else { 0.0 };
                Pair { t_nanos: i as u64, anchor_id: id, measured_m: scale * d + bias + noise + nlos, reference_m: d }
            })
            .collect()
    }

    #[test]
    fn recovers_bias_and_scale_through_outliers() {
        let mut pairs = Vec::new();
        let truth = [(1, 0.12, 1.02), (2, 0.20, 1.00), (3, 0.05, 1.03), (4, 0.15, 1.01)];
        for (k, &(id, b, s)) in truth.iter().enumerate() {
            pairs.extend(noisy_pairs(id, b, s, k as u64, 2000));
        }
        let c = fit(&pairs, vec![], FitSettings::default());
        for &(id, b, s) in &truth {
            let a = c.anchor(id).expect("fitted");
            assert!((a.bias_m - b).abs() < 0.02, "anchor {id}: bias {} vs {b}", a.bias_m);
            assert!((a.scale - s).abs() < 0.003, "anchor {id}: scale {} vs {s}", a.scale);
            assert!(a.bias_se_m > 0.0 && a.bias_se_m < 0.01, "{a:?}");
            assert!((a.bias_m - b).abs() < 5.0 * a.bias_se_m + 0.005, "uncertainty covers the error: {a:?}");
        }
        let prior = c.prior.expect("four anchors pool");
        assert!((prior.bias_m - 0.135).abs() < 0.03 && (prior.scale - 1.015).abs() < 0.01, "{prior:?}");
        c.check("fit").expect("a fit is a valid file");
    }

    #[test]
    fn too_few_ranges_or_too_little_spread() {
        let mut pairs = noisy_pairs(1, 0.1, 1.0, 1, 50);
        // Anchor 2: always at 5 m: its scale is not observable.
        pairs.extend((0..500).map(|i| Pair {
            t_nanos: i,
            anchor_id: 2,
            measured_m: 5.3 + if i % 2 == 0 { 0.01 } else { -0.01 },
            reference_m: 5.0,
        }));
        let c = fit(&pairs, vec![], FitSettings::default());
        assert!(c.anchor(1).is_none(), "50 ranges are too few");
        let a = c.anchor(2).expect("bias-only fit");
        assert_eq!((a.scale, a.scale_se), (1.0, 0.0));
        assert!((a.bias_m - 0.3).abs() < 0.011, "{a:?}");
        assert!(c.prior.is_none(), "no fully fitted anchors to pool");
    }
}
