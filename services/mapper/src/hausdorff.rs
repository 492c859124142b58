//! Exact Hausdorff distance between the *boundaries* of two convex polygons
//! (paper section 4.4: "the largest boundary-to-boundary gap").
//!
//! `geo::HausdorffDistance` compares vertex sets, which misses a gap that
//! opens in the middle of an edge, so this computes it exactly instead. For a
//! point `x` on an edge of `A`, let `f(x)` be its distance to the boundary of
//! the convex polygon `B`:
//! - inside `B`, `f(x) = min_i s_i(x)`, the smallest distance to the lines
//!   carrying `B`'s edges; along the edge each `s_i` is linear, so `f` is
//!   concave and peaks at an end of the edge or where two `s_i` are equal;
//! - outside `B`, `f(x)` is the distance to the convex set `B`, convex along
//!   the edge, so it peaks at an end of the outside stretch (an end of the
//!   edge, or a boundary crossing where `f = 0`).
//!
//! So the sup over an edge is attained at its ends or at one of the
//! pairwise equal-distance points of `B`'s edge lines, `O(|B|^2)` candidates
//! per edge, each scored with the true point-to-boundary distance. Hulls of a
//! work zone have at most a dozen vertices, so this costs microseconds.

use geo::Coord;

use crate::polygon::ConvexPolygon;

/// Symmetric boundary Hausdorff distance, metres.
pub fn boundary_hausdorff_m(a: &ConvexPolygon, b: &ConvexPolygon) -> f64 {
    directed_boundary_hausdorff_m(a, b).max(directed_boundary_hausdorff_m(b, a))
}

/// `sup` over the boundary of `from` of the distance to the boundary of `to`, metres.
pub fn directed_boundary_hausdorff_m(from: &ConvexPolygon, to: &ConvexPolygon) -> f64 {
    let lines: Vec<EdgeLine> = edges(to.ring()).filter_map(|(p, q)| EdgeLine::new(p, q)).collect();
    let target = to.ring();
    let mut worst_m: f64 = 0.0;
    for (u, v) in edges(from.ring()) {
        let dir = v - u;
        let mut score = |t: f64| worst_m = worst_m.max(distance_to_boundary_m(u + dir * t, target));
        score(0.0);
        score(1.0);
        for (i, li) in lines.iter().enumerate() {
            for lj in &lines[i + 1..] {
                // s_i(u + t dir) = s_j(u + t dir), both linear in t.
                let slope = li.rate(dir) - lj.rate(dir);
                if slope != 0.0 {
                    let t = (lj.signed_m(u) - li.signed_m(u)) / slope;
                    if t > 0.0 && t < 1.0 {
                        score(t);
                    }
                }
            }
        }
    }
    worst_m
}

/// The line through one edge of a counter-clockwise polygon, as a unit
/// inward normal, so `signed_m` is positive inside.
struct EdgeLine {
    origin: Coord<f64>,
    inward: Coord<f64>,
}

impl EdgeLine {
    fn new(p: Coord<f64>, q: Coord<f64>) -> Option<Self> {
        let d = q - p;
        let len = d.x.hypot(d.y);
        (len > 0.0).then(|| Self { origin: p, inward: Coord { x: -d.y / len, y: d.x / len } })
    }

    fn signed_m(&self, x: Coord<f64>) -> f64 {
        dot(self.inward, x - self.origin)
    }

    /// Change of `signed_m` per unit of `t` along `dir`.
    fn rate(&self, dir: Coord<f64>) -> f64 {
        dot(self.inward, dir)
    }
}

/// Distance from `x` to the closed polygonal boundary `ring` (vertices, not closed).
fn distance_to_boundary_m(x: Coord<f64>, ring: &[Coord<f64>]) -> f64 {
    edges(ring).map(|(p, q)| point_segment_m(x, p, q)).fold(f64::INFINITY, f64::min)
}

fn point_segment_m(x: Coord<f64>, p: Coord<f64>, q: Coord<f64>) -> f64 {
    let d = q - p;
    let len2 = dot(d, d);
    let t = if len2 > 0.0 { (dot(x - p, d) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let off = x - (p + d * t);
    off.x.hypot(off.y)
}

/// Consecutive vertex pairs, closing the ring.
fn edges(ring: &[Coord<f64>]) -> impl Iterator<Item = (Coord<f64>, Coord<f64>)> + '_ {
    ring.iter().zip(ring.iter().cycle().skip(1)).map(|(&p, &q)| (p, q))
}

fn dot(a: Coord<f64>, b: Coord<f64>) -> f64 {
    a.x * b.x + a.y * b.y
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> ConvexPolygon {
        ConvexPolygon::hull(&[[x0, y0], [x1, y0], [x1, y1], [x0, y1]]).unwrap()
    }

    #[test]
    fn nested_squares() {
        // Gap 1 all round. Every point of the inner boundary is exactly 1 from
        // the outer one; the outer corners are sqrt(2) from the inner corners.
        let (outer, inner) = (rect(0.0, 0.0, 4.0, 4.0), rect(1.0, 1.0, 3.0, 3.0));
        assert!((directed_boundary_hausdorff_m(&inner, &outer) - 1.0).abs() < 1e-12);
        assert!((directed_boundary_hausdorff_m(&outer, &inner) - 2f64.sqrt()).abs() < 1e-12);
        assert!((boundary_hausdorff_m(&outer, &inner) - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(boundary_hausdorff_m(&outer, &outer), 0.0);
    }

    #[test]
    fn the_sup_can_lie_inside_an_edge() {
        // A thin strip across the middle of a 10 m square. From the strip's
        // long edges the nearest square side is at most 4.9 m away, reached at
        // x in [4.9, 5.1], mid-edge; the strip's vertices are only 1 m from
        // the square's left/right sides, so a vertex-set Hausdorff says 1.
        let (strip, square) = (rect(1.0, 4.9, 9.0, 5.1), rect(0.0, 0.0, 10.0, 10.0));
        assert!((directed_boundary_hausdorff_m(&strip, &square) - 4.9).abs() < 1e-12);
        // The other way the worst points are the square's corners, sqrt(1 + 4.9^2) from (1, 4.9).
        assert!((directed_boundary_hausdorff_m(&square, &strip) - 25.01f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn disjoint_triangles_by_hand() {
        // Triangle (0,0),(1,0),(0,1) and its copy shifted by (3, 0). The left
        // edge of the first is 3 from the left edge of the second; the far
        // vertex (4,0) is 3 from (1,0); everything else is closer.
        let a = ConvexPolygon::hull(&[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]).unwrap();
        let b = ConvexPolygon::hull(&[[3.0, 0.0], [4.0, 0.0], [3.0, 1.0]]).unwrap();
        assert!((boundary_hausdorff_m(&a, &b) - 3.0).abs() < 1e-12);
    }

    /// Brute force: every point of `from`'s boundary at `spacing_m`.
    fn densified_directed_m(from: &ConvexPolygon, to: &ConvexPolygon, spacing_m: f64) -> f64 {
        let mut worst: f64 = 0.0;
        for (u, v) in edges(from.ring()) {
            let d = v - u;
            let n = ((d.x.hypot(d.y) / spacing_m).ceil() as usize).max(1);
            for k in 0..=n {
                worst = worst.max(distance_to_boundary_m(u + d * (k as f64 / n as f64), to.ring()));
            }
        }
        worst
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn exact_agrees_with_dense_sampling(
            a in prop::collection::vec(prop::array::uniform2(-10.0f64..10.0), 3..9),
            b in prop::collection::vec(prop::array::uniform2(-10.0f64..10.0), 3..9),
        ) {
            let (Ok(a), Ok(b)) = (ConvexPolygon::hull(&a), ConvexPolygon::hull(&b)) else { return Ok(()) };
            let spacing_m = 5e-3;
            for (from, to) in [(&a, &b), (&b, &a)] {
                let exact = directed_boundary_hausdorff_m(from, to);
                let dense = densified_directed_m(from, to, spacing_m);
                // Sampling can only miss the sup, by at most half a spacing (distance is 1-Lipschitz).
                prop_assert!(exact >= dense - 1e-9, "exact {exact} < dense {dense}");
                prop_assert!(exact <= dense + 0.5 * spacing_m + 1e-9, "exact {exact} > dense {dense}");
            }
        }
    }
}
