//! The calibration file: TOML, written by `conemap calibrate`, read by
//! `conemap run --calibration` (or the pipeline config's `[calibration]`).
//!
//! ```toml
//! format = "conemap-calibration v1"
//! fitted_from = ["drive-1.log"]
//!
//! [prior]            # for anchors with no fit of their own (optional)
//! bias_m = 0.15
//! scale = 1.012
//! bias_sd_m = 0.06   # the spread of the fitted anchors' biases
//! scale_sd = 0.011
//! anchors = 8        # anchors it pools
//!
//! [[anchors]]
//! id = 3
//! bias_m = 0.155     # d_true = (d_measured - bias_m) / scale
//! scale = 0.997
//! bias_se_m = 0.004  # 1-sigma uncertainty of the fit
//! scale_se = 0.001
//! ranges = 1240      # ranges the fit used
//! residual_mad_m = 0.041
//! ```

use std::collections::BTreeSet;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// The first key of every calibration file.
pub const FORMAT: &str = "conemap-calibration v1";

/// The scales a file may hold: a radio whose ranges are more than 20 % off
/// is broken, not miscalibrated.
pub const SCALE_RANGE: std::ops::RangeInclusive<f64> = 0.8..=1.2;

/// The biases a file may hold, metres.
pub const MAX_ABS_BIAS_M: f64 = 5.0;

/// One anchor's fitted correction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnchorFit {
    /// Radio id.
    pub id: u32,
    /// Range bias, metres.
    pub bias_m: f64,
    /// Range scale (1 + slope).
    pub scale: f64,
    /// 1-sigma uncertainty of `bias_m`, metres.
    #[serde(default)]
    pub bias_se_m: f64,
    /// 1-sigma uncertainty of `scale`.
    #[serde(default)]
    pub scale_se: f64,
    /// Ranges the fit used.
    #[serde(default)]
    pub ranges: u64,
    /// Median absolute deviation of the fit's residuals, metres.
    #[serde(default)]
    pub residual_mad_m: f64,
}

/// What a radio of this kind typically needs: the pooled fit of many anchors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prior {
    /// Typical bias (the median of the anchors' biases), metres.
    pub bias_m: f64,
    /// Typical scale (the median of the anchors' scales).
    pub scale: f64,
    /// Standard deviation of the anchors' biases, metres.
    #[serde(default)]
    pub bias_sd_m: f64,
    /// Standard deviation of the anchors' scales.
    #[serde(default)]
    pub scale_sd: f64,
    /// Anchors pooled.
    #[serde(default)]
    pub anchors: u64,
}

/// A whole calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Always [`FORMAT`].
    pub format: String,
    /// The drives it was fitted from (for the reader; not checked).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fitted_from: Vec<String>,
    /// For anchors without a fit of their own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<Prior>,
    /// Per-anchor fits, by id.
    #[serde(default)]
    pub anchors: Vec<AnchorFit>,
}

/// A calibration that cannot be used, and where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("calibration {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not TOML of the calibration's shape.
    #[error("calibration {path}: {source}")]
    Parse {
        /// The file (or `[calibration]` of a config).
        path: String,
        /// The TOML error (it names the line and the key).
        #[source]
        source: Box<toml::de::Error>,
    },
    /// Another format or version.
    #[error("calibration {path}: format is `{found}`, expected `{FORMAT}`")]
    Format {
        /// The file.
        path: String,
        /// What it says.
        found: String,
    },
    /// A value out of its range.
    #[error("calibration {path}: {field} = {value}: {problem}")]
    Value {
        /// The file.
        path: String,
        /// `anchors[id=3].scale`, `prior.bias_m`, ...
        field: String,
        /// The value.
        value: f64,
        /// What a good one is.
        problem: &'static str,
    },
    /// Two fits for one anchor.
    #[error("calibration {path}: anchor {id} has more than one fit")]
    DuplicateAnchor {
        /// The file.
        path: String,
        /// The anchor.
        id: u32,
    },
}

fn check_correction(path: &str, at: &str, bias_m: f64, scale: f64) -> Result<(), CalibrationError> {
    let value = |field: &str, value: f64, problem| CalibrationError::Value {
        path: path.to_string(),
        field: format!("{at}.{field}"),
        value,
        problem,
    };
    if !(bias_m.is_finite() && bias_m.abs() <= MAX_ABS_BIAS_M) {
        return Err(value("bias_m", bias_m, "give a finite bias of at most 5 m either way"));
    }
    if !(scale.is_finite() && SCALE_RANGE.contains(&scale)) {
        return Err(value("scale", scale, "give a scale from 0.8 to 1.2 (1 + slope)"));
    }
    Ok(())
}

fn check_spread(path: &str, field: String, value: f64) -> Result<(), CalibrationError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(CalibrationError::Value {
            path: path.to_string(),
            field,
            value,
            problem: "an uncertainty or spread is finite and not negative",
        })
    }
}

impl Calibration {
    /// An empty calibration of the current format.
    pub fn new(fitted_from: Vec<String>, prior: Option<Prior>, mut anchors: Vec<AnchorFit>) -> Self {
        anchors.sort_by_key(|a| a.id);
        Self { format: FORMAT.to_string(), fitted_from, prior, anchors }
    }

    /// Parse and check a calibration's TOML; `name` says where it came from in errors.
    pub fn from_toml(text: &str, name: &str) -> Result<Self, CalibrationError> {
        let c: Self = toml::from_str(text)
            .map_err(|source| CalibrationError::Parse { path: name.to_string(), source: Box::new(source) })?;
        c.check(name)?;
        Ok(c)
    }

    /// Read and check a calibration file.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|source| CalibrationError::Read { path: name.clone(), source })?;
        Self::from_toml(&text, &name)
    }

    /// The file's text (what [`Self::from_toml`] reads back).
    pub fn to_toml(&self) -> String {
        // A struct of plain numbers and strings always serialises.
        toml::to_string(self).unwrap_or_default()
    }

    /// What is wrong with these values, named; `name` says where they came from.
    pub fn check(&self, name: &str) -> Result<(), CalibrationError> {
        if self.format != FORMAT {
            return Err(CalibrationError::Format { path: name.to_string(), found: self.format.clone() });
        }
        if let Some(p) = &self.prior {
            check_correction(name, "prior", p.bias_m, p.scale)?;
            check_spread(name, "prior.bias_sd_m".into(), p.bias_sd_m)?;
            check_spread(name, "prior.scale_sd".into(), p.scale_sd)?;
        }
        let mut seen = BTreeSet::new();
        for a in &self.anchors {
            let at = format!("anchors[id={}]", a.id);
            check_correction(name, &at, a.bias_m, a.scale)?;
            check_spread(name, format!("{at}.bias_se_m"), a.bias_se_m)?;
            check_spread(name, format!("{at}.scale_se"), a.scale_se)?;
            check_spread(name, format!("{at}.residual_mad_m"), a.residual_mad_m)?;
            if !seen.insert(a.id) {
                return Err(CalibrationError::DuplicateAnchor { path: name.to_string(), id: a.id });
            }
        }
        Ok(())
    }

    /// The fit of anchor `id`, if it has one.
    pub fn anchor(&self, id: u32) -> Option<&AnchorFit> {
        self.anchors.iter().find(|a| a.id == id)
    }

    /// Whether anchor `id`'s ranges are corrected: by its own fit, or by
    /// the prior where it has none ([`crate::Corrector`]).
    pub fn corrects(&self, id: u32) -> bool {
        self.prior.is_some() || self.anchor(id).is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> Calibration {
        Calibration::new(
            vec!["a.log".into()],
            Some(Prior { bias_m: 0.15, scale: 1.01, bias_sd_m: 0.05, scale_sd: 0.01, anchors: 2 }),
            vec![
                AnchorFit {
                    id: 9,
                    bias_m: 0.2,
                    scale: 1.02,
                    bias_se_m: 0.01,
                    scale_se: 0.002,
                    ranges: 500,
                    residual_mad_m: 0.04,
                },
                AnchorFit {
                    id: 3,
                    bias_m: 0.1,
                    scale: 1.0,
                    bias_se_m: 0.0,
                    scale_se: 0.0,
                    ranges: 10,
                    residual_mad_m: 0.0,
                },
            ],
        )
    }

    #[test]
    fn round_trips_through_toml() {
        let c = example();
        assert_eq!(c.anchors[0].id, 3, "sorted by id");
        let back = Calibration::from_toml(&c.to_toml(), "mem").expect("reads back");
        assert_eq!(back, c);
    }

    #[test]
    fn bad_files_are_named() {
        let text = example().to_toml();
        let err = Calibration::from_toml(&text.replace("scale = 1.02", "scale = 1.5"), "cal.toml").expect_err("scale");
        assert!(err.to_string().contains("cal.toml") && err.to_string().contains("anchors[id=9].scale"), "{err}");
        let err = Calibration::from_toml(&text.replace(FORMAT, "conemap-calibration v9"), "cal.toml").expect_err("v9");
        assert!(matches!(err, CalibrationError::Format { .. }), "{err}");
        let err = Calibration::from_toml(&text.replace("id = 9", "id = 3"), "cal.toml").expect_err("duplicate");
        assert!(matches!(err, CalibrationError::DuplicateAnchor { id: 3, .. }), "{err}");
        let err = Calibration::from_toml(&format!("{text}\nwhat = 1\n"), "cal.toml").expect_err("unknown key");
        assert!(err.to_string().contains("what"), "{err}");
        let err = Calibration::from_toml(&text.replace("bias_sd_m = 0.05", "bias_sd_m = -1.0"), "c").expect_err("sd");
        assert!(err.to_string().contains("prior.bias_sd_m"), "{err}");
        let err = Calibration::load(Path::new("/nonexistent/cal.toml")).expect_err("missing");
        assert!(err.to_string().contains("/nonexistent/cal.toml"), "{err}");
    }
}
