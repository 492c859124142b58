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
