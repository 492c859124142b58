//! Surveyed cones: where each radio of a recorded drive really was, as a
//! survey (or motion capture) measured it. Written by the importers, read
//! by `conemap calibrate` and `conemap eval-drives`.
//!
//! ```json
//! [{"anchor_id": 17, "lat_deg": 22.68, "lon_deg": 114.21, "height_m": 1.04}, ...]
//! ```

use std::collections::BTreeMap;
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

/// Antenna heights above the ground, metres: the tag's (on the vehicle)
/// and every cone's (a default, and per radio id where they differ). The
/// mapper (`[mapper] heights`) solves each cone's planar position from the 3D slant range over
/// their difference. With the tag and the cones at one height the model is
/// the paper's planar one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Heights {
    /// The UWB tag's antenna.
    pub tag_m: f64,
    /// A cone's antenna, unless `cones_m` names its radio id.
    pub cone_m: f64,
    /// Per radio id (a TOML table with string keys: `"17" = 0.4`).
    pub cones_m: BTreeMap<u32, f64>,
}

impl Default for Heights {
    fn default() -> Self {
        Self { tag_m: DEFAULT_ANTENNA_HEIGHT_M, cone_m: DEFAULT_ANTENNA_HEIGHT_M, cones_m: BTreeMap::new() }
    }
}

/// The highest antenna taken, metres above the road: a tag on a truck's
/// roof or a radio on a sign gantry is below it.
pub const MAX_ANTENNA_HEIGHT_M: f64 = 10.0;

/// The default height of both antennas, metres: equal heights, so that an
/// unconfigured pipeline solves the planar model.
pub const DEFAULT_ANTENNA_HEIGHT_M: f64 = DEFAULT_HEIGHT_M;

impl Heights {
    /// The slant range from the tag at `tag_m` to the cone `anchor_id` at
    /// `cone_m` (planar positions, metres): what a radio measures.
    pub fn slant_m(&self, anchor_id: u32, tag_m: [f64; 2], cone_m: [f64; 2]) -> f64 {
        let dz = self.difference_m(anchor_id);
        ((tag_m[0] - cone_m[0]).powi(2) + (tag_m[1] - cone_m[1]).powi(2) + dz * dz).sqrt()
    }

    /// The tag's height above the cone `anchor_id`'s antenna.
    pub fn difference_m(&self, anchor_id: u32) -> f64 {
        self.tag_m - self.cones_m.get(&anchor_id).copied().unwrap_or(self.cone_m)
    }

    /// Every height finite and within [`MAX_ANTENNA_HEIGHT_M`] above the
    /// road (an antenna is not under it), or the first that is not.
    pub fn check(&self) -> Result<(), String> {
        let named = [("tag_m".to_string(), self.tag_m), ("cone_m".to_string(), self.cone_m)]
            .into_iter()
            .chain(self.cones_m.iter().map(|(id, v)| (format!("cones_m.{id}"), *v)));
        for (key, v) in named {
            if !(v.is_finite() && (0.0..=MAX_ANTENNA_HEIGHT_M).contains(&v)) {
                return Err(format!(
                    "heights.{key} = {v} must be a height above the road in metres within 0..={MAX_ANTENNA_HEIGHT_M}"
                ));
            }
        }
        Ok(())
    }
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
    fn the_slant_range_spans_the_antennas_height_difference() {
        let heights = Heights { tag_m: 2.0, cone_m: 0.5, cones_m: BTreeMap::from([(7, 2.0)]) };
        // 3-4-5 in the plane, 1.5 m of height: sqrt(25 + 2.25).
        assert!((heights.slant_m(1, [0.0, 0.0], [3.0, 4.0]) - 27.25f64.sqrt()).abs() < 1e-12);
        // A cone at the tag's height: the planar distance.
        assert!((heights.slant_m(7, [1.0, 1.0], [4.0, 5.0]) - 5.0).abs() < 1e-12);
        assert!(heights.check().is_ok());
        assert!(Heights { tag_m: -1.0, ..heights }.check().unwrap_err().contains("heights.tag_m"));
    }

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
