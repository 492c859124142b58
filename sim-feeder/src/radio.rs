//! Real radios: the range-error model fitted to recordings of real UWB
//! radios past surveyed anchors, and real against simulated error
//! statistics on the same drive.
//!
//! Which parameter comes from which statistic ([`fit_radio`]); `e` is a
//! range's error against its slant reference, `r` its residual after the
//! anchor's own robust calibration (`calibration::fit`):
//!
//! | parameter | statistic |
//! |---|---|
//! | `radio.scale_about_m` | the mean reference distance of the ranges fitted |
//! | `radio.bias_mean_m`, `radio.bias_sd_m` | mean and standard deviation over the anchors (tag-anchor pairs) of the fitted error at that distance, `bias + (scale - 1) scale_about_m` (a fit's bias at zero range and its scale trade off against each other; the error where the ranges are does not) |
//! | `radio.scale_mean`, `radio.scale_sd` | the same of the fitted scales minus 1 |
//! | `los.sigma_base_m` | 1.4826 x the MAD of `r` (`sigma_per_m` = 0: not fitted) |
//! | `los.corr_time_s` | `-0.1 s / ln(rho)`, `rho` the autocorrelation of `r` (clipped at 4 sigma) 0.1 s apart (a bin) |
//! | `outliers.prob` | share of `|r|` above 4 sigma, over a Laplace tail's share above it, `exp(-4 sigma / scale)` |
//! | `outliers.scale_m` | mean excess of those over 4 sigma (a Laplace tail's excess is exponential with that mean) |
//! | `packet_loss_prob` | share of each anchor's ranges missing: 1 - ranges / (its span / the median interval + 1) |
//! | rate | the median interval between one anchor's ranges (reported, not a noise term) |
//!
//! NLOS bursts, outages, drift and the field-of-view term are off: the
//! recordings have no NLOS labels, and the heavy tail stands in for them.

use std::collections::BTreeMap;

use ::calibration::fit::{FitSettings, fit};
use ::calibration::reference::Pair;
use formats::rng_for;
use formats::stats::{mad, sample_sd as sd};
use serde::{Deserialize, Serialize};

use crate::noise::AnchorNoise;
use crate::preset::{NoiseModel, RadioError};

/// Above this many normalised MADs a residual is an outlier.
const OUTLIER_SIGMAS: f64 = 4.0;

/// A range error this far from its anchor's median is an outlier in [`ErrorStats`], metres.
pub const OUTLIER_M: f64 = 0.3;

/// The error statistics of a drive's ranges against their references.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Ranges.
    pub ranges: usize,
    /// Median error, metres.
    pub median_m: f64,
    /// Median absolute deviation of the error (unscaled), metres.
    pub mad_m: f64,
    /// 90th percentile of the error, metres.
    pub p90_m: f64,
    /// 99th percentile of the error, metres.
    pub p99_m: f64,
    /// Standard deviation over anchors of their median errors, metres.
    pub anchor_bias_sd_m: f64,
    /// Share of errors more than [`OUTLIER_M`] from their anchor's median.
    pub outlier_share: f64,
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

fn quantile(sorted: &[f64], p: f64) -> f64 {
    formats::stats::percentile_sorted(sorted, p).unwrap_or(f64::NAN)
}

fn by_anchor(pairs: &[Pair]) -> BTreeMap<u32, Vec<&Pair>> {
    let mut out: BTreeMap<u32, Vec<&Pair>> = BTreeMap::new();
    for p in pairs {
        out.entry(p.anchor_id).or_default().push(p);
    }
    out
}

/// The statistics of `pairs`' errors.
pub fn error_stats(pairs: &[Pair]) -> ErrorStats {
    let e: Vec<f64> = pairs.iter().map(|p| p.measured_m - p.reference_m).collect();
    let s = sorted(e.clone());
    let mut medians = Vec::new();
    let mut outliers = 0usize;
    for ps in by_anchor(pairs).values() {
        let own = sorted(ps.iter().map(|p| p.measured_m - p.reference_m).collect());
        let m = quantile(&own, 0.5);
        outliers += own.iter().filter(|x| (*x - m).abs() > OUTLIER_M).count();
        medians.push(m);
    }
    ErrorStats {
        ranges: e.len(),
        median_m: quantile(&s, 0.5),
        mad_m: mad(&e),
        p90_m: quantile(&s, 0.9),
        p99_m: quantile(&s, 0.99),
        anchor_bias_sd_m: sd(&medians),
        outlier_share: outliers as f64 / e.len().max(1) as f64,
    }
}

/// A range-error model fitted to real drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioFit {
    /// Tag-anchor pairs fitted.
    pub pairs: usize,
    /// Ranges used.
    pub ranges: usize,
    /// Median interval between one anchor's ranges, as a rate, Hz.
    pub rate_hz: f64,
    /// The systematic per-radio error.
    pub radio: RadioError,
    /// LOS noise standard deviation, metres.
    pub los_sigma_m: f64,
    /// LOS noise correlation time, seconds.
    pub corr_time_s: f64,
    /// Share of ranges that are outliers.
    pub outlier_prob: f64,
    /// Laplace scale of an outlier, metres.
    pub outlier_scale_m: f64,
    /// Share of ranges missing.
    pub dropout_share: f64,
}

impl RadioFit {
    /// The observation model these parameters give, every other term off.
    pub fn noise_model(&self) -> NoiseModel {
        use crate::preset::{Bias, FieldOfView, LosNoise, NlosBurst, OutageBurst, Outliers};
        NoiseModel {
            los: LosNoise { sigma_base_m: self.los_sigma_m, sigma_per_m: 0.0, corr_time_s: self.corr_time_s },
            bias: Bias { offset_sd_m: 0.0, drift_sd_m_per_sqrt_s: 0.0, drift_reversion_s: None },
            outliers: Outliers { prob: self.outlier_prob, scale_m: self.outlier_scale_m },
            nlos_burst: NlosBurst {
                rate_hz: 0.0,
                mean_dwell_s: 1.0,
                bias_mean_m: 0.0,
                bias_sd_m: 0.0,
                rate_log_sd: 0.0,
            },
            outage_burst: OutageBurst { rate_hz: 0.0, mean_dwell_s: 1.0, drop_prob: 0.0, error_scale_m: 0.0 },
            fov: FieldOfView { half_angle_deg: 180.0, offset_m: 0.0, offset_sd_m: 0.0 },
            packet_loss_prob: self.dropout_share,
            radio: self.radio,
        }
    }
}

/// Autocorrelation of `r` (one anchor's residuals in time order) `lag` samples apart.
fn autocorrelation(r: &[f64], lag: usize) -> Option<(f64, f64, usize)> {
    if r.len() <= lag + 2 {
        return None;
    }
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let var: f64 = r.iter().map(|x| (x - mean).powi(2)).sum();
    let cov: f64 = r.iter().zip(&r[lag..]).map(|(a, b)| (a - mean) * (b - mean)).sum();
    Some((cov, var, r.len()))
}

/// Fit the model to drives, each given as its ranges with their references.
pub fn fit_radio(drives: &[Vec<Pair>]) -> RadioFit {
    let (mut biases, mut scales, mut residuals) = (Vec::new(), Vec::new(), Vec::new());
    let mut series: Vec<Vec<(u64, f64)>> = Vec::new();
    let mut intervals = Vec::new();
    let mut ranges = 0usize;
    let mut spans = Vec::new();
    let all = drives.iter().flatten();
    let about_m = all.clone().map(|p| p.reference_m).sum::<f64>() / all.count().max(1) as f64;
    for pairs in drives {
        ranges += pairs.len();
        let c = fit(pairs, Vec::new(), FitSettings::default());
        for (id, ps) in by_anchor(pairs) {
            let Some(a) = c.anchor(id) else { continue };
            biases.push(a.bias_m + (a.scale - 1.0) * about_m);
            scales.push(a.scale - 1.0);
            let r: Vec<(u64, f64)> =
                ps.iter().map(|p| (p.t_nanos, p.measured_m - (a.scale * p.reference_m + a.bias_m))).collect();
            intervals.extend(r.windows(2).map(|w| w[1].0.saturating_sub(w[0].0) as f64 / 1e9));
            if let (Some(first), Some(last)) = (r.first(), r.last()) {
                spans.push((last.0.saturating_sub(first.0) as f64 / 1e9, r.len()));
            }
            residuals.extend(r.iter().map(|x| x.1));
            series.push(r);
        }
    }
    let interval_s = quantile(&sorted(intervals), 0.5);
    let expected: f64 = spans.iter().map(|(span_s, _)| (span_s / interval_s).round() + 1.0).sum();
    let received: f64 = spans.iter().map(|(_, n)| *n as f64).sum();
    let sigma = 1.4826 * mad(&residuals);
    let threshold = OUTLIER_SIGMAS * sigma;
    // Autocorrelation one bin (0.1 s) apart, pooled over the anchors, of
    // the residuals clipped at the outlier threshold (the white impulses
    // would otherwise hide the LOS noise's correlation).
    let lag = ((0.1 / interval_s).round() as usize).max(1);
    let (mut cov, mut var) = (0.0, 0.0);
    for s in &series {
        let r: Vec<f64> = s.iter().map(|x| x.1.clamp(-threshold, threshold)).collect();
        if let Some((c, v, _)) = autocorrelation(&r, lag) {
            cov += c;
            var += v;
        }
    }
    let rho = if var > 0.0 { (cov / var).clamp(0.01, 0.99) } else { 0.01 };
    let lag_s = lag as f64 * interval_s;
    let excess: Vec<f64> = residuals.iter().filter(|r| r.abs() > threshold).map(|r| r.abs() - threshold).collect();
    let mean = |v: &[f64]| if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 };
    let scale_m = mean(&excess);
    let tail_share = if scale_m > 0.0 { (-threshold / scale_m).exp() } else { 1.0 };
    RadioFit {
        pairs: biases.len(),
        ranges,
        rate_hz: 1.0 / interval_s,
        radio: RadioError {
            bias_mean_m: mean(&biases),
            bias_sd_m: sd(&biases),
            scale_mean: mean(&scales),
            scale_sd: sd(&scales),
            scale_about_m: about_m,
        },
        los_sigma_m: sigma,
        corr_time_s: -lag_s / rho.ln(),
        outlier_prob: (excess.len() as f64 / residuals.len().max(1) as f64 / tail_share).min(1.0),
        outlier_scale_m: scale_m,
        dropout_share: (1.0 - received / expected.max(1.0)).max(0.0_f64),
    }
}

/// The same drive with simulated radios: every range of `pairs` drawn anew
/// from `model` at its reference, each anchor its own radio (seeded stream
/// per anchor, in id order); ranges the model loses are left out.
pub fn simulate_along(pairs: &[Pair], model: &NoiseModel, seed: u64) -> Vec<Pair> {
    let mut radios: BTreeMap<u32, (AnchorNoise, rand_chacha::ChaCha8Rng, Option<u64>)> = BTreeMap::new();
    let ids: Vec<u32> = by_anchor(pairs).into_keys().collect();
    for (i, id) in ids.iter().enumerate() {
        let mut rng = rng_for(seed, 1 + i as u64);
        let noise = AnchorNoise::new(model, 0.0, &mut rng);
        radios.insert(*id, (noise, rng, None));
    }
    let mut out = Vec::with_capacity(pairs.len());
    for p in pairs {
        let Some((noise, rng, last)) = radios.get_mut(&p.anchor_id) else { continue };
        let dt_s = last.map_or(0.01, |l| (p.t_nanos.saturating_sub(l) as f64 / 1e9).max(1e-4));
        *last = Some(p.t_nanos);
        if let Some(range) = noise.step(model, rng, dt_s, p.reference_m, true).range_m {
            out.push(Pair { measured_m: range, ..*p });
        }
    }
    out
}

/// A radio fit that cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("radio fit {name}: {source}")]
pub struct RadioFitError {
    /// Where it came from.
    pub name: String,
    /// The TOML error.
    #[source]
    pub source: Box<toml::de::Error>,
}

/// A radio fit file that cannot be read or parsed.
#[derive(Debug, thiserror::Error)]
pub enum RadioFitFileError {
    /// The file could not be read.
    #[error("reading {path}")]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Its TOML is not a radio fit.
    #[error(transparent)]
    Parse(#[from] RadioFitError),
}

impl RadioFit {
    /// Parse a radio fit's TOML.
    pub fn from_toml(text: &str, name: &str) -> Result<Self, RadioFitError> {
        toml::from_str(text).map_err(|source| RadioFitError { name: name.to_string(), source: Box::new(source) })
    }

    /// Read a radio fit file (`sim-feeder fit-radio --out`; the LIAS one is
    /// `sim-feeder/presets/radio-lias.toml`).
    pub fn load(path: &std::path::Path) -> Result<Self, RadioFitFileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| RadioFitFileError::Read { path: path.to_owned(), source })?;
        Ok(Self::from_toml(&text, &path.display().to_string())?)
    }

    /// The fit as TOML, headed by how it was made (`command`) and how each parameter was found.
    pub fn to_toml(&self, command: &str) -> String {
        let header = format!(
            "# A real radio's range-error model, fitted by `{command}`.\n\
             # radio.bias_*: mean / sd over tag-anchor pairs of the robust per-pair fit's error at\n\
             # radio.scale_about_m (the ranges' mean reference distance);\n\
             # radio.scale_*: the same of its scale - 1; los_sigma_m: 1.4826 MAD of the residuals\n\
             # after each pair's own calibration; corr_time_s: -0.1 s / ln(autocorrelation 0.1 s apart);\n\
             # outlier_prob / outlier_scale_m: the Laplace tail beyond 4 sigma; dropout_share: ranges\n\
             # missing against each anchor's median interval. NLOS bursts, outages and drift: not fitted (off).\n"
        );
        format!("{header}{}", toml::to_string(self).unwrap_or_default())
    }
}

/// Real against simulated statistics, with the band each ratio must lie in.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The recording's.
    pub real: ErrorStats,
    /// The same drive with simulated radios.
    pub simulated: ErrorStats,
    /// `(statistic, real, simulated, low, high, holds)` for each banded ratio.
    pub rows: Vec<(String, f64, f64, f64, f64, bool)>,
}

/// The bands on simulated / real: the location and spread within a third,
/// the bias spread and the outlier share within a factor of two (they rest
/// on a few anchors and a few hundred ranges).
pub const BANDS: [(&str, f64, f64); 6] = [
    ("median_m", 0.75, 1.33),
    ("mad_m", 0.75, 1.33),
    ("p90_m", 0.75, 1.33),
    ("p99_m", 0.67, 1.5),
    ("anchor_bias_sd_m", 0.5, 2.0),
    ("outlier_share", 0.5, 2.0),
];

fn stat(s: &ErrorStats, name: &str) -> f64 {
    match name {
        "median_m" => s.median_m,
        "mad_m" => s.mad_m,
        "p90_m" => s.p90_m,
        "p99_m" => s.p99_m,
        "anchor_bias_sd_m" => s.anchor_bias_sd_m,
        "outlier_share" => s.outlier_share,
        _ => f64::NAN,
    }
}

/// Compare recorded drives (pooled: one recording's run of several tags)
/// with the same drives under `fit`'s radios, drive `k` simulated under
/// `seed + k`. Each drive's anchors are radios of their own (a tag-anchor
/// pair): their ids are kept apart by the drive's index in the high bits.
pub fn compare(drives: &[Vec<Pair>], fit: &RadioFit, seed: u64) -> Comparison {
    let model = fit.noise_model();
    let (mut real, mut simulated) = (Vec::new(), Vec::new());
    for (k, pairs) in drives.iter().enumerate() {
        let apart = |p: Pair| Pair { anchor_id: p.anchor_id | ((k as u32) << 24), ..p };
        simulated.extend(simulate_along(pairs, &model, seed + k as u64).into_iter().map(apart));
        real.extend(pairs.iter().copied().map(apart));
    }
    let real = error_stats(&real);
    let simulated = error_stats(&simulated);
    let rows = BANDS
        .iter()
        .map(|&(name, lo, hi)| {
            let (r, s) = (stat(&real, name), stat(&simulated, name));
            let ratio = s / r;
            (name.to_string(), r, s, lo, hi, (lo..=hi).contains(&ratio))
        })
        .collect();
    Comparison { real, simulated, rows }
}

impl Comparison {
    /// Whether every band holds.
    pub fn holds(&self) -> bool {
        self.rows.iter().all(|r| r.5)
    }

    /// The table.
    pub fn markdown(&self, title: &str) -> String {
        let mut s = format!(
            "## {title}\n\n{} real ranges, {} simulated\n\n| statistic | real | simulated | simulated / real | band | holds |\n|---|---|---|---|---|---|\n",
            self.real.ranges, self.simulated.ranges
        );
        for (name, r, sim, lo, hi, ok) in &self.rows {
            s.push_str(&format!(
                "| {name} | {r:.4} | {sim:.4} | {:.2} | {lo}-{hi} | {} |\n",
                sim / r,
                if *ok { "yes" } else { "**no**" }
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A drive's worth of references: one anchor every 10 ms, its range sweeping 2-8 m.
    fn references(n: u64) -> Vec<Pair> {
        (0..n)
            .flat_map(|k| {
                (0..4u32).map(move |id| Pair {
                    t_nanos: k * 10_000_000,
                    anchor_id: id,
                    measured_m: 0.0,
                    reference_m: 5.0 + 3.0 * (k as f64 * 0.001 + f64::from(id)).sin(),
                })
            })
            .collect()
    }

    #[test]
    fn a_fit_recovers_the_model_it_is_fitted_on() {
        let truth = RadioFit {
            pairs: 0,
            ranges: 0,
            rate_hz: 100.0,
            radio: RadioError {
                bias_mean_m: 0.25,
                bias_sd_m: 0.0,
                scale_mean: 0.02,
                scale_sd: 0.0,
                scale_about_m: 5.0,
            },
            los_sigma_m: 0.04,
            corr_time_s: 0.05,
            outlier_prob: 0.01,
            outlier_scale_m: 0.5,
            dropout_share: 0.05,
        };
        let sim = simulate_along(&references(20_000), &truth.noise_model(), 3);
        let got = fit_radio(std::slice::from_ref(&sim));
        assert_eq!(got.pairs, 4);
        assert!((got.rate_hz - 100.0).abs() < 1.0, "{got:?}");
        assert!((got.radio.scale_about_m - 5.0).abs() < 0.3, "{got:?}");
        // The error at the fit's own mean distance: 0.25 m at 5 m, plus 2 % of the difference.
        let expected = 0.25 + 0.02 * (got.radio.scale_about_m - 5.0);
        assert!(
            (got.radio.bias_mean_m - expected).abs() < 0.01 && (got.radio.scale_mean - 0.02).abs() < 0.002,
            "{got:?}"
        );
        assert!((got.los_sigma_m / 0.04 - 1.0).abs() < 0.1, "{got:?}");
        assert!((got.corr_time_s / 0.05 - 1.0).abs() < 0.3, "{got:?}");
        assert!((got.outlier_prob / 0.01 - 1.0).abs() < 0.4, "{got:?}");
        assert!((got.outlier_scale_m / 0.5 - 1.0).abs() < 0.3, "{got:?}");
        assert!((got.dropout_share - 0.05).abs() < 0.01, "{got:?}");
        let stats = error_stats(&sim);
        assert!(stats.median_m > 0.2 && stats.outlier_share > 0.003, "{stats:?}");
        assert_eq!(
            simulate_along(&references(100), &truth.noise_model(), 3),
            simulate_along(&references(100), &truth.noise_model(), 3)
        );
    }
}
