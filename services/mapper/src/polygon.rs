//! The work-zone polygon: the convex hull of a set of anchors (paper section
//! 4.4), and the intersection-over-union of two of them.
//!
//! Hull, area and intersection come from `geo`; the type guarantees what the
//! exact boundary Hausdorff distance ([`crate::hausdorff`]) relies on: at
//! least three vertices, counter-clockwise, convex, positive area.

use geo::{Area, BooleanOps, ConvexHull, Coord, MultiPoint, Point, Polygon, Winding};

/// A hull whose area is at most this fraction of its squared bounding-box
/// diagonal counts as zero-area (collinear anchors, up to rounding).
pub const ZERO_AREA_RELATIVE: f64 = 1e-12;

/// A convex polygon of positive area, vertices counter-clockwise, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPolygon {
    polygon: Polygon<f64>,
    area_m2: f64,
}

/// Why a point set has no (non-degenerate) convex hull.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HullError {
    /// Fewer than three points.
    #[error("{count} points cannot span a polygon")]
    TooFewPoints {
        /// How many were given.
        count: usize,
    },
    /// The points are collinear (or coincide): the hull has no area.
    #[error("the points are collinear: the hull has zero area")]
    ZeroArea,
    /// A coordinate was NaN or infinite.
    #[error("point {index} is not finite")]
    NonFinite {
        /// Index of the point.
        index: usize,
    },
}

impl ConvexPolygon {
    /// The convex hull of `points_m`.
    pub fn hull(points_m: &[[f64; 2]]) -> Result<Self, HullError> {
        if let Some(index) = points_m.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(HullError::NonFinite { index });
        }
        if points_m.len() < 3 {
            return Err(HullError::TooFewPoints { count: points_m.len() });
        }
        let points: MultiPoint<f64> = points_m.iter().map(|&[x, y]| Point::new(x, y)).collect();
        let mut polygon = points.convex_hull();
        polygon.exterior_mut(|ring| ring.make_ccw_winding());
        let area_m2 = polygon.unsigned_area();
        let (min, max) = bounds(points_m);
        let diagonal2 = (max[0] - min[0]).powi(2) + (max[1] - min[1]).powi(2);
        if polygon.exterior().0.len() < 4 || area_m2 <= ZERO_AREA_RELATIVE * diagonal2 {
            return Err(HullError::ZeroArea);
        }
        Ok(Self { polygon, area_m2 })
    }

    /// Vertices, counter-clockwise, without repeating the first.
    pub fn vertices_m(&self) -> Vec<[f64; 2]> {
        self.ring().iter().map(|c| [c.x, c.y]).collect()
    }

    /// Area, m^2.
    pub fn area_m2(&self) -> f64 {
        self.area_m2
    }

    /// Intersection-over-union with `other`, in [0, 1].
    pub fn iou(&self, other: &Self) -> f64 {
        let intersection_m2 = self.polygon.intersection(&other.polygon).unsigned_area();
        let union_m2 = self.area_m2 + other.area_m2 - intersection_m2;
        (intersection_m2 / union_m2).clamp(0.0, 1.0)
    }

    /// Vertex coordinates without the closing repeat (geo rings are closed).
    pub(crate) fn ring(&self) -> &[Coord<f64>] {
        let coords = &self.polygon.exterior().0;
        &coords[..coords.len().saturating_sub(1)]
    }

    /// The hull as a `geo` polygon (closed, counter-clockwise ring).
    pub fn as_geo(&self) -> &Polygon<f64> {
        &self.polygon
    }
}

fn bounds(points_m: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    points_m.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), p| {
        ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: f64, y0: f64, side: f64) -> ConvexPolygon {
        ConvexPolygon::hull(&[[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]]).unwrap()
    }

    #[test]
    fn hull_drops_interior_points_and_is_counter_clockwise() {
        let pts = [[0.0, 0.0], [2.0, 2.0], [1.0, 1.0], [0.0, 2.0], [2.0, 0.0], [1.0, 0.5]];
        let hull = ConvexPolygon::hull(&pts).unwrap();
        assert_eq!(hull.vertices_m().len(), 4);
        assert!((hull.area_m2() - 4.0).abs() < 1e-12);
        let v = hull.vertices_m();
        let twice_signed: f64 =
            (0..v.len()).map(|i| v[i][0] * v[(i + 1) % v.len()][1] - v[(i + 1) % v.len()][0] * v[i][1]).sum();
        assert!(twice_signed > 0.0, "counter-clockwise");
    }

    #[test]
    fn degenerate_point_sets_are_typed() {
        assert_eq!(ConvexPolygon::hull(&[[0.0, 0.0], [1.0, 1.0]]), Err(HullError::TooFewPoints { count: 2 }));
        assert_eq!(ConvexPolygon::hull(&[[0.0, 0.0], [1.0, 1.0], [3.0, 3.0], [2.0, 2.0]]), Err(HullError::ZeroArea));
        assert_eq!(ConvexPolygon::hull(&[[1.0, 1.0]; 5]), Err(HullError::ZeroArea));
        assert_eq!(
            ConvexPolygon::hull(&[[0.0, 0.0], [1.0, f64::NAN], [0.0, 1.0]]),
            Err(HullError::NonFinite { index: 1 })
        );
    }

    #[test]
    fn iou_of_hand_computed_squares() {
        let unit = square(0.0, 0.0, 1.0);
        assert!((unit.iou(&unit) - 1.0).abs() < 1e-12);
        // Offset by half a side: intersection 1/2, union 3/2.
        assert!((unit.iou(&square(0.5, 0.0, 1.0)) - 1.0 / 3.0).abs() < 1e-12);
        // Nested: 4 / 16.
        assert!((square(0.0, 0.0, 4.0).iou(&square(1.0, 1.0, 2.0)) - 0.25).abs() < 1e-12);
        assert_eq!(unit.iou(&square(3.0, 3.0, 1.0)), 0.0);
    }
}
