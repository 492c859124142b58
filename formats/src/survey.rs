//! Surveyed cones: where each radio of a recorded drive really was, as a
//! survey (or motion capture) measured it. Written by the importers, read
//! by `conemap calibrate` and `conemap eval-drives`.
//!
//! ```json
//! [{"anchor_id": 17, "lat_deg": 22.68, "lon_deg": 114.21, "height_m": 1.04}, ...]
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

/// The antenna height a cone gets when its survey gives none, metres (the
/// mapper's default for both antennas: equal heights, the planar model).
pub const DEFAULT_HEIGHT_M: f64 = 1.0;

/// A surveyed cone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurveyedCone {
    /// Radio id.
    pub anchor_id: u32,
    /// WGS84 degrees.
    pub lat_deg: f64,
    /// WGS84 degrees.
    pub lon_deg: f64,
    /// Antenna height above the ground, metres.
    #[serde(default = "default_height")]
    pub height_m: f64,
}

fn default_height() -> f64 {
    DEFAULT_HEIGHT_M
}

/// A survey file that cannot be used, and why.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SurveyError {
    /// Not readable.
    #[error("survey {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not a JSON list of surveyed cones.
    #[error("survey {path}: not a list of surveyed cones: {source}")]
    Parse {
        /// The file.
        path: String,
        /// The JSON error (line and column).
        #[source]
        source: serde_json::Error,
    },
    /// A cone placed nowhere.
    #[error("survey {path}: cone {anchor_id} has a non-finite position or height")]
    NotFinite {
        /// The file.
        path: String,
        /// The cone.
        anchor_id: u32,
    },
    /// One radio surveyed twice.
    #[error("survey {path}: cone {anchor_id} appears more than once")]
    Duplicate {
        /// The file.
        path: String,
        /// The cone.
        anchor_id: u32,
    },
}

/// Parse and check a survey; `name` says where it came from in errors.
pub fn parse(text: &str, name: &str) -> Result<Vec<SurveyedCone>, SurveyError> {
    let cones: Vec<SurveyedCone> =
        serde_json::from_str(text).map_err(|source| SurveyError::Parse { path: name.to_string(), source })?;
    let mut seen = std::collections::BTreeSet::new();
    for c in &cones {
        if !(c.lat_deg.abs() <= 90.0 && c.lon_deg.abs() <= 180.0 && c.height_m.is_finite()) {
            return Err(SurveyError::NotFinite { path: name.to_string(), anchor_id: c.anchor_id });
        }
        if !seen.insert(c.anchor_id) {
            return Err(SurveyError::Duplicate { path: name.to_string(), anchor_id: c.anchor_id });
        }
    }
    Ok(cones)
}

/// Read and check a survey file.
pub fn load(path: &Path) -> Result<Vec<SurveyedCone>, SurveyError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| SurveyError::Read { path: name.clone(), source })?;
    parse(&text, &name)
}

/// A survey's text, one cone a line.
pub fn to_json(cones: &[SurveyedCone]) -> String {
    let lines: Vec<String> = cones.iter().filter_map(|c| serde_json::to_string(c).ok()).collect();
    format!("[\n  {}\n]\n", lines.join(",\n  "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_named_errors() {
        let cones = vec![
            SurveyedCone { anchor_id: 1, lat_deg: 22.5, lon_deg: 114.1, height_m: 1.04 },
            SurveyedCone { anchor_id: 2, lat_deg: 22.5001, lon_deg: 114.1, height_m: 0.5 },
        ];
        assert_eq!(parse(&to_json(&cones), "s").expect("reads back"), cones);
        let defaulted = parse(r#"[{"anchor_id": 4, "lat_deg": 1, "lon_deg": 2}]"#, "s").expect("height defaults");
        assert_eq!(defaulted[0].height_m, DEFAULT_HEIGHT_M);
        let e = parse(r#"[{"anchor_id": 4, "lat_deg": 91, "lon_deg": 2}]"#, "t.json").expect_err("lat");
        assert!(e.to_string().contains("t.json") && e.to_string().contains("cone 4"), "{e}");
        let dup = r#"[{"anchor_id": 4, "lat_deg": 1, "lon_deg": 2}, {"anchor_id": 4, "lat_deg": 1, "lon_deg": 2}]"#;
        assert!(matches!(parse(dup, "t"), Err(SurveyError::Duplicate { anchor_id: 4, .. })));
        assert!(matches!(parse(r#"[{"id": 4}]"#, "t"), Err(SurveyError::Parse { .. })));
    }
}
