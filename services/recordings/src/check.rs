//! The LIAS import checked against the authors' own calibration
//! (`data/lias/authors-calibration/calibration.csv`): if our robust fit of a
//! tag-anchor pair's bias and slope does not come out close to theirs, the
//! import is wrong (time alignment, quaternion order, tag offset).

use std::collections::BTreeMap;

use calibration::fit::{FitSettings, fit};
use calibration::reference::{Pair, TagGeometry, pairs};
use formats::stats::{mad, median};
use serde::Serialize;

use crate::{Drive, ImportError};

/// One tag-anchor pair, fitted on one run.
#[derive(Debug, Clone, Serialize)]
pub struct PairCheck {
    /// Tag index.
    pub tag: usize,
    /// Anchor index (radio id).
    pub anchor: u32,
    /// The run fitted.
    pub fitted_on: String,
    /// Our fit's bias, metres.
    pub bias_m: f64,
    /// Our fit's slope (scale - 1).
    pub slope: f64,
    /// The authors' bias, metres.
    pub authors_bias_m: f64,
    /// The authors' slope.
    pub authors_slope: f64,
    /// The authors' sigma (the ranges' standard deviation standing still), metres.
    pub authors_sigma_m: f64,
    /// Median absolute deviation of the other run's range errors after our calibration, metres.
    pub other_run_residual_mad_m: f64,
    /// The same with the authors' calibration applied, metres.
    pub other_run_authors_mad_m: f64,
}

/// The whole check.
#[derive(Debug, Clone, Serialize)]
pub struct LiasCheck {
    /// Every pair, fitted on each run.
    pub pairs: Vec<PairCheck>,
    /// Mean of (ours - authors') bias, metres.
    pub bias_diff_mean_m: f64,
    /// Mean of |ours - authors'| bias, metres.
    pub bias_diff_mean_abs_m: f64,
    /// Mean of (ours - authors') slope.
    pub slope_diff_mean: f64,
    /// Mean of |ours - authors'| slope.
    pub slope_diff_mean_abs: f64,
    /// Median over pairs of the other run's residual MAD after our calibration, metres.
    pub residual_mad_median_m: f64,
    /// Median over pairs of the same with the authors' calibration, metres.
    pub authors_residual_mad_median_m: f64,
    /// Median over pairs of the authors' sigma, metres.
    pub authors_sigma_median_m: f64,
    /// Share of pairs whose residual MAD is at most twice their sigma.
    pub pairs_within_twice_sigma: f64,
}

/// The authors' `(bias, slope, sigma)` of each `(tag, anchor)` pair.
type AuthorsCalibration = BTreeMap<(usize, u32), (f64, f64, f64)>;

/// The authors' calibration from `tag,anchor,bias_m,slope,sigma_m` rows.
fn authors(text: &str, name: &str) -> Result<AuthorsCalibration, ImportError> {
    let mut out = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let row = || ImportError::Row {
            file: name.to_string(),
            line: i as u64 + 1,
            problem: format!("`{line}` is not tag,anchor,bias_m,slope,sigma_m"),
        };
        let v: Vec<f64> = line.split(',').map(str::parse).collect::<Result<_, _>>().map_err(|_| row())?;
        let [tag, anchor, bias, slope, sigma] = v[..] else { return Err(row()) };
        out.insert((tag as usize, anchor as u32), (bias, slope, sigma));
    }
    Ok(out)
}

/// Check `drives` (each `(run, drive)`, named `lias-{run}-tag{k}`) against
/// the authors' calibration: fit each pair on one run, compare the fit with
/// theirs, and score both calibrations on the other run.
pub fn check(drives: &[(&str, Drive)], authors_csv: &str, authors_name: &str) -> Result<LiasCheck, ImportError> {
    let authors = authors(authors_csv, authors_name)?;
    let mut by_run_tag: BTreeMap<(String, usize), Vec<Pair>> = BTreeMap::new();
    for (run, d) in drives {
        let tag = d.name.rsplit("-tag").next().and_then(|t| t.parse().ok()).ok_or_else(|| ImportError::File {
            file: d.name.clone(),
            problem: "a LIAS drive's name ends -tagK".into(),
        })?;
        let geometry =
            TagGeometry { lever_arm: formats::LeverArm::default(), tag_height_m: d.tag_height_m.unwrap_or(1.0) };
        by_run_tag.insert(((*run).to_string(), tag), pairs(&d.events, &d.survey, geometry).0);
    }
    let mut out = Vec::new();
    for ((run, tag), p) in &by_run_tag {
        let Some((_, other)) = by_run_tag.iter().find(|((r, t), _)| r != run && t == tag) else { continue };
        let c = fit(p, vec![run.clone()], FitSettings::default());
        for a in &c.anchors {
            let Some(&(bias, slope, sigma)) = authors.get(&(*tag, a.id)) else { continue };
            let residual = |b: f64, s: f64| -> Vec<f64> {
                other.iter().filter(|q| q.anchor_id == a.id).map(|q| (q.measured_m - b) / s - q.reference_m).collect()
            };
            out.push(PairCheck {
                tag: *tag,
                anchor: a.id,
                fitted_on: run.clone(),
                bias_m: a.bias_m,
                slope: a.scale - 1.0,
                authors_bias_m: bias,
                authors_slope: slope,
                authors_sigma_m: sigma,
                other_run_residual_mad_m: mad(&residual(a.bias_m, a.scale)),
                other_run_authors_mad_m: mad(&residual(bias, 1.0 + slope)),
            });
        }
    }
    if out.is_empty() {
        return Err(ImportError::File {
            file: authors_name.to_string(),
            problem: "no pair of two runs to check".into(),
        });
    }
    let n = out.len() as f64;
    let mean = |f: &dyn Fn(&PairCheck) -> f64| out.iter().map(f).sum::<f64>() / n;
    Ok(LiasCheck {
        bias_diff_mean_m: mean(&|p| p.bias_m - p.authors_bias_m),
        bias_diff_mean_abs_m: mean(&|p| (p.bias_m - p.authors_bias_m).abs()),
        slope_diff_mean: mean(&|p| p.slope - p.authors_slope),
        slope_diff_mean_abs: mean(&|p| (p.slope - p.authors_slope).abs()),
        residual_mad_median_m: median(&out.iter().map(|p| p.other_run_residual_mad_m).collect::<Vec<_>>()),
        authors_residual_mad_median_m: median(&out.iter().map(|p| p.other_run_authors_mad_m).collect::<Vec<_>>()),
        authors_sigma_median_m: median(&out.iter().map(|p| p.authors_sigma_m).collect::<Vec<_>>()),
        pairs_within_twice_sigma: mean(&|p| f64::from(u8::from(p.other_run_residual_mad_m <= 2.0 * p.authors_sigma_m))),
        pairs: out,
    })
}
