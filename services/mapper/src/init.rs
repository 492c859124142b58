//! Closed-form starting points for the Gauss-Newton refinement.
//!
//! The linearised initialiser squares each range equation,
//! `|p_t - a|^2 = d_t^2`, into `2 p_t . a - s = |p_t|^2 - d_t^2` with
//! `s = |a|^2` treated as a third unknown, and solves it by weighted least
//! squares. Tag positions are first centred on their weighted mean and scaled
//! by their RMS spread so that the three unknowns have comparable magnitude.
//!
//! On a straight tag path the 3x3 system is singular: the lateral offset only
//! enters through `s`. Then the along-line initialiser solves for the
//! along-line coordinate and `s`, recovers the offset as `sqrt(s - along^2)`,
//! and puts the anchor on the left of the direction of travel. That choice is
//! arbitrary (the mirror image fits equally well) but deterministic.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::observation::RangeObservation;

/// What the initialisers found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Initial {
    /// A starting point, metres.
    Point(Vector2<f64>),
    /// No starting point: the tag hardly moved. `reciprocal_condition` in [0, 1].
    Degenerate { reciprocal_condition: f64 },
}

/// Weighted centre and RMS spread of the tag positions, from which the
/// initialisers work in scaled coordinates `(p - centre) / spread`.
struct Frame {
    centre_m: Vector2<f64>,
    spread_m: f64,
}

/// Starting point from the observations with positive weight (validated by the caller).
pub(crate) fn initial_point(observations: &[RangeObservation], max_condition_number: f64) -> Initial {
    let Some(frame) = frame(observations) else {
        return Initial::Degenerate { reciprocal_condition: 0.0 };
    };
    let min_rcond = 1.0 / max_condition_number;
    let mut normal = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for (u, y, w) in scaled(observations, &frame) {
        let x = Vector3::new(2.0 * u.x, 2.0 * u.y, -1.0);
        normal += w * x * x.transpose();
        rhs += w * y * x;
    }
    let rcond = reciprocal_condition3(&normal);
    if rcond >= min_rcond
        && let Some(solution) = normal.cholesky().map(|c| c.solve(&rhs))
    {
        let point = frame.centre_m + frame.spread_m * Vector2::new(solution.x, solution.y);
        if point.iter().all(|v| v.is_finite()) {
            return Initial::Point(point);
        }
    }
    along_line_point(observations, &frame, min_rcond)
}

/// Starting point for a (nearly) straight tag path: see the module docs.
fn along_line_point(observations: &[RangeObservation], frame: &Frame, min_rcond: f64) -> Initial {
    let mut along = major_axis(observations, frame);
    if along.dot(&travel_m(observations)) < 0.0 {
        along = -along;
    }
    let left = Vector2::new(-along.y, along.x);

    let mut normal = Matrix2::zeros();
    let mut rhs = Vector2::zeros();
    for (u, y, w) in scaled(observations, frame) {
        let x = Vector2::new(2.0 * along.dot(&u), -1.0);
        normal += w * x * x.transpose();
        rhs += w * y * x;
    }
    let rcond = reciprocal_condition2(&normal);
    let solution = if rcond >= min_rcond { normal.cholesky().map(|c| c.solve(&rhs)) } else { None };
    let Some(solution) = solution else {
        return Initial::Degenerate { reciprocal_condition: rcond };
    };
    let (along_coord, s) = (solution.x, solution.y);
    let offset = (s - along_coord * along_coord).max(0.0).sqrt();
    let point = frame.centre_m + frame.spread_m * (along_coord * along + offset * left);
    if point.iter().all(|v| v.is_finite()) {
        Initial::Point(point)
    } else {
        Initial::Degenerate { reciprocal_condition: 0.0 }
    }
}

/// The tag path's principal line (through the weighted mean of the tag
/// positions, along their major axis) and how far they spread along it and
/// across it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PathLine {
    centre_m: Vector2<f64>,
    along: Vector2<f64>,
    /// Weighted RMS distance of the tag positions from the centre along the
    /// line, and from the line, metres (across near 0 for a straight pass,
    /// near along for a loop).
    pub(crate) along_rms_m: f64,
    pub(crate) across_rms_m: f64,
}

impl PathLine {
    /// `point` reflected across the line: the other side of a (nearly)
    /// straight pass, where a range-only fit may have settled in the mirror
    /// of the truth.
    pub(crate) fn mirror(&self, point: Vector2<f64>) -> Option<Vector2<f64>> {
        let d = point - self.centre_m;
        let mirrored = self.centre_m + 2.0 * d.dot(&self.along) * self.along - d;
        mirrored.iter().all(|v| v.is_finite()).then_some(mirrored)
    }
}

/// The tag path's principal line; `None` when the tag positions all coincide.
pub(crate) fn path_line(observations: &[RangeObservation]) -> Option<PathLine> {
    let frame = frame(observations)?;
    let (along, [major, minor]) = principal_axes(observations, &frame);
    // The scatter is of positions scaled by the spread, weights summing to 1.
    let rms = |eigenvalue: f64| frame.spread_m * eigenvalue.max(0.0).sqrt();
    Some(PathLine { centre_m: frame.centre_m, along, along_rms_m: rms(major), across_rms_m: rms(minor) })
}

/// The weighted moments of tag positions (what [`path_line`] is made of),
/// kept in place of the positions themselves: moments of two sets of
/// observations add up to the moments of both, so a pass let go
/// ([`crate::PassPrior`]) still takes its part in the path's line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PathMoments {
    /// Sum of the weights.
    pub weight: f64,
    /// Weighted sum of the tag positions [east, north], weight x m.
    pub sum_m: [f64; 2],
    /// Weighted sums of east^2, east x north and north^2, weight x m^2.
    pub sum_sq_m2: [f64; 3],
}

impl PathMoments {
    /// The moments of the weighted observations.
    pub(crate) fn of(observations: &[RangeObservation]) -> Self {
        let mut m = Self::default();
        for o in weighted(observations) {
            let [x, y] = o.tag_m;
            let w = o.weight;
            m.weight += w;
            m.sum_m[0] += w * x;
            m.sum_m[1] += w * y;
            m.sum_sq_m2[0] += w * x * x;
            m.sum_sq_m2[1] += w * x * y;
            m.sum_sq_m2[2] += w * y * y;
        }
        m
    }

    /// The moments of both sets.
    pub(crate) fn plus(&self, other: &Self) -> Self {
        Self {
            weight: self.weight + other.weight,
            sum_m: [0, 1].map(|k| self.sum_m[k] + other.sum_m[k]),
            sum_sq_m2: [0, 1, 2].map(|k| self.sum_sq_m2[k] + other.sum_sq_m2[k]),
        }
    }

    /// Whether every moment is a finite number and the weight not negative.
    pub(crate) fn is_valid(&self) -> bool {
        self.weight >= 0.0 && self.sum_m.iter().chain(&self.sum_sq_m2).chain([&self.weight]).all(|v| v.is_finite())
    }

    /// The principal line of the positions these are the moments of: the
    /// [`path_line`] of them. `None` when they all coincide.
    pub(crate) fn line(&self) -> Option<PathLine> {
        if self.weight <= 0.0 {
            return None;
        }
        let centre_m = Vector2::from(self.sum_m) / self.weight;
        let [xx, xy, yy] = self.sum_sq_m2.map(|s| s / self.weight);
        let scatter = Matrix2::new(
            xx - centre_m.x * centre_m.x,
            xy - centre_m.x * centre_m.y,
            xy - centre_m.x * centre_m.y,
            yy - centre_m.y * centre_m.y,
        );
        let floor = 1e-12 * (1.0 + centre_m.amax());
        if !(scatter.trace().is_finite() && scatter.trace().max(0.0).sqrt() > floor) {
            return None;
        }
        let eigen = scatter.symmetric_eigen();
        let (major, minor) = if eigen.eigenvalues.x >= eigen.eigenvalues.y { (0, 1) } else { (1, 0) };
        let rms = |eigenvalue: f64| eigenvalue.max(0.0).sqrt();
        Some(PathLine {
            centre_m,
            along: eigen.eigenvectors.column(major).into_owned(),
            along_rms_m: rms(eigen.eigenvalues[major]),
            across_rms_m: rms(eigen.eigenvalues[minor]),
        })
    }
}

/// Unit direction of the tag positions' major axis (either sign).
fn major_axis(observations: &[RangeObservation], frame: &Frame) -> Vector2<f64> {
    principal_axes(observations, frame).0
}

/// The major axis of the scaled tag positions' scatter and its eigenvalues
/// `[major, minor]`.
fn principal_axes(observations: &[RangeObservation], frame: &Frame) -> (Vector2<f64>, [f64; 2]) {
    let mut scatter = Matrix2::zeros();
    for (u, _, w) in scaled(observations, frame) {
        scatter += w * u * u.transpose();
    }
    let eigen = scatter.symmetric_eigen();
    let (major, minor) = if eigen.eigenvalues.x >= eigen.eigenvalues.y { (0, 1) } else { (1, 0) };
    (eigen.eigenvectors.column(major).into_owned(), [eigen.eigenvalues[major], eigen.eigenvalues[minor]])
}

/// Weighted mean and RMS spread of the tag positions; `None` when they all coincide.
fn frame(observations: &[RangeObservation]) -> Option<Frame> {
    let mut total_w = 0.0;
    let mut sum = Vector2::zeros();
    for o in weighted(observations) {
        total_w += o.weight;
        sum += o.weight * Vector2::from(o.tag_m);
    }
    if total_w <= 0.0 {
        return None;
    }
    let centre_m = sum / total_w;
    let spread2: f64 =
        weighted(observations).map(|o| o.weight * (Vector2::from(o.tag_m) - centre_m).norm_squared()).sum::<f64>()
            / total_w;
    let spread_m = spread2.sqrt();
    // A spread at rounding level of the coordinates is no spread at all.
    let floor = 1e-12 * (1.0 + centre_m.amax());
    (spread_m.is_finite() && spread_m > floor).then_some(Frame { centre_m, spread_m })
}

/// Scaled tag position `u`, right-hand side `|u|^2 - (d_h/spread)^2` and
/// weight, where `d_h^2 = d^2 - h^2` is the squared planar range of a slant
/// range `d` over the height difference `h` (exact in the squared equation),
/// with the weights normalised by their sum so the matrices stay O(1).
fn scaled<'a>(
    observations: &'a [RangeObservation],
    frame: &'a Frame,
) -> impl Iterator<Item = (Vector2<f64>, f64, f64)> + 'a {
    let total_w: f64 = weighted(observations).map(|o| o.weight).sum();
    weighted(observations).map(move |o| {
        let u = (Vector2::from(o.tag_m) - frame.centre_m) / frame.spread_m;
        let d = o.range_m / frame.spread_m;
        let h = o.height_m / frame.spread_m;
        (u, u.norm_squared() - (d * d - h * h), o.weight / total_w)
    })
}

/// Net displacement from the first to the last weighted tag position, which
/// orients the along-line axis with the direction of travel.
fn travel_m(observations: &[RangeObservation]) -> Vector2<f64> {
    let mut it = weighted(observations);
    let first = it.next().map(|o| Vector2::from(o.tag_m)).unwrap_or_default();
    let last = it.last().map(|o| Vector2::from(o.tag_m)).unwrap_or(first);
    last - first
}

pub(crate) fn weighted(observations: &[RangeObservation]) -> impl Iterator<Item = &RangeObservation> {
    observations.iter().filter(|o| o.weight > 0.0)
}

/// `lambda_min / lambda_max` of a symmetric positive semi-definite matrix, in [0, 1].
fn reciprocal_condition3(m: &Matrix3<f64>) -> f64 {
    let e = m.symmetric_eigen().eigenvalues;
    ratio(e.min(), e.max())
}

/// `lambda_min / lambda_max` of a symmetric positive semi-definite 2x2 matrix, in [0, 1].
pub(crate) fn reciprocal_condition2(m: &Matrix2<f64>) -> f64 {
    let e = m.symmetric_eigen().eigenvalues;
    ratio(e.min(), e.max())
}

fn ratio(min: f64, max: f64) -> f64 {
    if max > 0.0 && min > 0.0 && (min / max).is_finite() { (min / max).min(1.0) } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(tag_m: [f64; 2], anchor_m: [f64; 2]) -> RangeObservation {
        let range_m = (tag_m[0] - anchor_m[0]).hypot(tag_m[1] - anchor_m[1]);
        RangeObservation { tag_m, range_m, height_m: 0.0, weight: 1.0 }
    }

    #[test]
    fn the_moments_of_two_parts_give_the_line_of_the_whole() {
        // A bending pass far from the frame's origin (a route's kilometres), weights of every kind.
        let o: Vec<_> = (0..60)
            .map(|k| {
                let t = f64::from(k);
                let mut o = obs([120_000.0 + 0.8 * t, -40_000.0 + 0.02 * t * t], [120_010.0, -39_990.0]);
                o.weight = if k % 5 == 0 { 0.0 } else { 1.0 + 0.1 * f64::from(k % 3) };
                o
            })
            .collect();
        let whole = path_line(&o).expect("a path");
        let parts = PathMoments::of(&o[..25]).plus(&PathMoments::of(&o[25..])).line().expect("a path");
        assert!((whole.centre_m - parts.centre_m).norm() < 1e-6, "{} vs {}", whole.centre_m, parts.centre_m);
        assert!(whole.along.dot(&parts.along).abs() > 1.0 - 1e-9);
        assert!((whole.along_rms_m - parts.along_rms_m).abs() < 1e-6);
        assert!((whole.across_rms_m - parts.across_rms_m).abs() < 1e-5, "{whole:?} vs {parts:?}");
        assert!(whole.across_rms_m > 1.0, "the pass bends: {whole:?}");
        let still: Vec<_> = (0..5).map(|_| obs([1.0e5, 1.0], [5.0, 7.0])).collect();
        assert!(PathMoments::of(&still).line().is_none(), "a standing tag has no line");
        assert!(PathMoments::default().line().is_none(), "nor has no tag");
    }

    #[test]
    fn a_point_is_mirrored_across_the_line_of_the_pass() {
        // A pass along y = 2 from x = 0 to 20: (5, 7) mirrors to (5, -3).
        let o: Vec<_> = (0..21).map(|k| obs([k as f64, 2.0], [5.0, 7.0])).collect();
        let m = path_line(&o).and_then(|l| l.mirror(Vector2::new(5.0, 7.0))).expect("a path");
        assert!((m - Vector2::new(5.0, -3.0)).norm() < 1e-9, "{m}");
        let back = path_line(&o).and_then(|l| l.mirror(m)).expect("a path");
        assert!((back - Vector2::new(5.0, 7.0)).norm() < 1e-9, "{back}");
        let still: Vec<_> = (0..5).map(|_| obs([1.0, 1.0], [5.0, 7.0])).collect();
        assert_eq!(
            path_line(&still).and_then(|l| l.mirror(Vector2::new(5.0, 7.0))),
            None,
            "a standing tag has no line"
        );
    }

    #[test]
    fn exact_ranges_off_a_curved_path_give_the_anchor_in_closed_form() {
        let anchor = [512_345.0, 5_401_234.0]; // UTM-sized coordinates, to exercise the centring
        let o: Vec<_> = (0..20)
            .map(|t| {
                let t = f64::from(t);
                obs([anchor[0] - 30.0 + 2.0 * t, anchor[1] + 10.0 + 0.05 * t * t], anchor)
            })
            .collect();
        let Initial::Point(p) = initial_point(&o, 1e8) else { panic!("degenerate") };
        assert!((p - Vector2::from(anchor)).norm() < 1e-6, "{p}");
    }

    #[test]
    fn a_straight_path_puts_the_anchor_left_of_travel() {
        // Driving east along y = 0; the anchor is 3 m to the south (right).
        let anchor = [4.0, -3.0];
        let east: Vec<_> = (0..30).map(|t| obs([f64::from(t), 0.0], anchor)).collect();
        let Initial::Point(p) = initial_point(&east, 1e8) else { panic!("degenerate") };
        assert!((p - Vector2::new(4.0, 3.0)).norm() < 1e-9, "mirror on the left: {p}");
        // Driving west instead: now the true anchor is on the left.
        let west: Vec<_> = east.iter().rev().copied().collect();
        let Initial::Point(p) = initial_point(&west, 1e8) else { panic!("degenerate") };
        assert!((p - Vector2::from(anchor)).norm() < 1e-9, "{p}");
    }

    #[test]
    fn a_standing_tag_has_no_starting_point() {
        let o = vec![obs([1.0, 2.0], [5.0, 5.0]); 10];
        assert_eq!(initial_point(&o, 1e8), Initial::Degenerate { reciprocal_condition: 0.0 });
    }
}
