//! Planar and slant ranges: the one definition every part of conemap uses.
//!
//! UWB measures the 3D slant range between the tag's and the cone's antennas;
//! datasets store the planar range (`d_gt`), computed in f64 from the stored
//! f32 coordinates and rounded to f32, so that a reader recomputes it exactly.

/// Planar distance between two east-north points, metres.
pub fn planar_m(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Slant distance from a planar distance and the height difference of the
/// two antennas, metres.
pub fn slant_m(planar_m: f64, height_diff_m: f64) -> f64 {
    planar_m.hypot(height_diff_m)
}

/// Planar distance computed the way a dataset's `d_gt` is defined: in f64
/// from the stored f32 coordinates, rounded to f32.
pub fn planar_range(pose: [f32; 2], anchor: [f32; 2]) -> f32 {
    planar_m([f64::from(pose[0]), f64::from(pose[1])], [f64::from(anchor[0]), f64::from(anchor[1])]) as f32
}

/// The instant a range target, and so a denoiser's output, is the range at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RangeTarget {
    /// The bin's close, where the bin's tag pose is: the paper's grid. A
    /// model must then carry each range from when it was measured (up to a
    /// bin earlier, at an instant it is not told) to the close.
    #[default]
    Close,
    /// Where the bin's range was measured (the tag position the binner keeps
    /// beside it): the model only corrects the measurement, and the mapper
    /// solves its output against that position, as it does raw ranges.
    Measured,
}

impl RangeTarget {
    /// The name in files and on command lines.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Close => "close",
            Self::Measured => "measured",
        }
    }
}

impl std::fmt::Display for RangeTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for RangeTarget {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "close" => Ok(Self::Close),
            "measured" => Ok(Self::Measured),
            other => Err(format!("unknown range target `{other}` (close, measured)")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_four_five() {
        assert_eq!(planar_m([0.0, 0.0], [3.0, 4.0]), 5.0);
        assert_eq!(slant_m(3.0, 4.0), 5.0);
        assert_eq!(planar_range([1.0, 1.0], [4.0, 5.0]), 5.0);
    }
}
