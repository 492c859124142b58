//! What the solver takes and works on: one range to the anchor being
//! solved, and the normal equations of a set of them at one point. Data
//! only, shared by the start (`init`), the prior (`prior`) and the solver.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// One range from the tag to the anchor being solved.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeObservation {
    /// Tag position [east, north], metres, in the same planar frame as the result.
    pub tag_m: [f64; 2],
    /// Denoised tag-anchor range, metres: the 3D slant range between the
    /// antennas.
    pub range_m: f64,
    /// Height of the tag's antenna above the anchor's, metres (either sign;
    /// 0 when both are at the same height or the ranges are planar).
    #[serde(default)]
    pub height_m: f64,
    /// Weight, >= 0; 0 means "no observation" (see [`crate::map_weight`]).
    pub weight: f64,
}

/// Cost, gradient `J^T W r` and Gauss-Newton matrix `J^T W J` at one point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct NormalEquations {
    pub(crate) jtwj: Matrix2<f64>,
    pub(crate) jtwr: Vector2<f64>,
    pub(crate) cost: f64,
}
