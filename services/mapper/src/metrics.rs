//! Downstream metrics of one episode (paper section 4.4): Anchor Error_w,
//! and polygon IoU and symmetric boundary Hausdorff distance between the
//! hull of the mapped anchors and the hull of the true ones.

use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::episode::EpisodeError;
use crate::hausdorff::boundary_hausdorff_m;
use crate::polygon::{ConvexPolygon, HullError};
use crate::solver::AnchorOutcome;

/// Work-zone geometry of a non-degenerate episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolygonMetrics {
    /// Intersection-over-union of the mapped and true hulls, in [0, 1].
    pub iou: f64,
    /// Symmetric Hausdorff distance between the two hull boundaries, metres.
    pub hausdorff_m: f64,
}

/// Why an episode has no polygon metrics.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PolygonError {
    /// The mapped anchors have no proper hull (fewer than 3, or collinear).
    #[error("mapped hull: {0}")]
    Mapped(#[source] HullError),
    /// The true anchors have no proper hull (fewer than 3, or collinear).
    #[error("true hull: {0}")]
    Truth(#[source] HullError),
}

impl PolygonError {
    /// A degenerate episode (too few or collinear anchors): the paper excludes
    /// these from polygon averages and callers should count them. `false`
    /// only for non-finite coordinates, which are a bug upstream.
    pub fn is_degenerate(&self) -> bool {
        let (Self::Mapped(e) | Self::Truth(e)) = self;
        matches!(e, HullError::TooFewPoints { .. } | HullError::ZeroArea)
    }
}

/// IoU and boundary Hausdorff distance between the hulls of two point sets.
pub fn polygon_metrics(mapped_m: &[[f64; 2]], truth_m: &[[f64; 2]]) -> Result<PolygonMetrics, PolygonError> {
    let mapped = ConvexPolygon::hull(mapped_m).map_err(PolygonError::Mapped)?;
    let truth = ConvexPolygon::hull(truth_m).map_err(PolygonError::Truth)?;
    Ok(PolygonMetrics { iou: mapped.iou(&truth), hausdorff_m: boundary_hausdorff_m(&mapped, &truth) })
}

/// Mean Euclidean error over (estimate, truth) pairs, metres; `None` for no pairs.
pub fn anchor_error_m(pairs_m: impl IntoIterator<Item = ([f64; 2], [f64; 2])>) -> Option<f64> {
    let (sum, count) = pairs_m
        .into_iter()
        .fold((0.0, 0usize), |(sum, count), (e, t)| (sum + (e[0] - t[0]).hypot(e[1] - t[1]), count + 1));
    (count > 0).then(|| sum / count as f64)
}

/// All downstream metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeMetrics {
    /// Valid slots (real anchors).
    pub valid_anchors: usize,
    /// Valid slots with a usable estimate (`Converged` or `MaxIterations`).
    pub mapped_anchors: usize,
    /// Anchor Error_w: mean error over the mapped anchors, metres; `None` if none was mapped.
    pub anchor_error_m: Option<f64>,
    /// Polygon metrics, or why the episode is degenerate.
    pub polygon: Result<PolygonMetrics, PolygonError>,
}

/// Scores [`crate::localise_episode`]'s output against the true anchors.
///
/// `outcomes` has one entry per slot (`None` = invalid slot) and `truth_m` is
/// `[N,2]`. The true polygon is the hull of *every* valid slot's true anchor,
/// the mapped polygon the hull of the usable estimates only: an anchor that
/// fails to localise shrinks the mapped zone, as it would in the field.
pub fn evaluate_episode<F>(
    outcomes: &[Option<AnchorOutcome>],
    truth_m: ArrayView2<F>,
) -> Result<EpisodeMetrics, EpisodeError>
where
    F: Copy + Into<f64>,
{
    if truth_m.dim() != (outcomes.len(), 2) {
        return Err(EpisodeError::Shape {
            array: "truth_m",
            expected: [outcomes.len(), 2],
            found: truth_m.dim().into(),
        });
    }
    let mut truth = Vec::with_capacity(outcomes.len());
    let mut pairs = Vec::with_capacity(outcomes.len());
    for (slot, outcome) in outcomes.iter().enumerate() {
        let Some(outcome) = outcome else { continue };
        let t: [f64; 2] = [truth_m[[slot, 0]].into(), truth_m[[slot, 1]].into()];
        if !t.iter().all(|v| v.is_finite()) {
            return Err(EpisodeError::NonFiniteTruth { slot });
        }
        truth.push(t);
        if let Some(p) = outcome.position_m() {
            pairs.push((p, t));
        }
    }
    let mapped: Vec<[f64; 2]> = pairs.iter().map(|&(p, _)| p).collect();
    Ok(EpisodeMetrics {
        valid_anchors: truth.len(),
        mapped_anchors: mapped.len(),
        anchor_error_m: anchor_error_m(pairs.iter().copied()),
        polygon: polygon_metrics(&mapped, &truth),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::AnchorFit;
    use ndarray::array;

    fn mapped(position_m: [f64; 2]) -> Option<AnchorOutcome> {
        Some(AnchorOutcome::Converged(AnchorFit {
            position_m,
            covariance_m2: [[0.0; 2]; 2],
            cost: 0.0,
            iterations: 1,
            weighted_observations: 10,
        }))
    }

    #[test]
    fn a_shifted_square_scores_by_hand() {
        let truth = array![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [9.0, 9.0]];
        // Slot 4 is padding; every mapped anchor is 0.5 m east of the truth.
        let outcomes = [mapped([0.5, 0.0]), mapped([1.5, 0.0]), mapped([1.5, 1.0]), mapped([0.5, 1.0]), None];
        let m = evaluate_episode(&outcomes, truth.view()).unwrap();
        assert_eq!((m.valid_anchors, m.mapped_anchors), (4, 4));
        assert!((m.anchor_error_m.unwrap() - 0.5).abs() < 1e-12);
        let p = m.polygon.unwrap();
        assert!((p.iou - 1.0 / 3.0).abs() < 1e-12);
        assert!((p.hausdorff_m - 0.5).abs() < 1e-12);
    }

    #[test]
    fn too_few_or_collinear_mapped_anchors_are_degenerate_but_keep_anchor_error() {
        let truth = array![[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];
        let failed = Some(AnchorOutcome::IllConditioned { reciprocal_condition: 0.0 });
        let m = evaluate_episode(&[mapped([0.0, 1.0]), mapped([4.0, 0.0]), failed], truth.view()).unwrap();
        assert_eq!(m.polygon, Err(PolygonError::Mapped(HullError::TooFewPoints { count: 2 })));
        assert!(m.polygon.is_err_and(|e| e.is_degenerate()));
        assert!((m.anchor_error_m.unwrap() - 0.5).abs() < 1e-12);
        let line = [mapped([0.0, 0.0]), mapped([1.0, 1.0]), mapped([2.0, 2.0])];
        let m = evaluate_episode(&line, truth.view()).unwrap();
        assert_eq!(m.polygon, Err(PolygonError::Mapped(HullError::ZeroArea)));
        let none = evaluate_episode(&[None, None, None], truth.view()).unwrap();
        assert_eq!(none.anchor_error_m, None);
        assert_eq!(none.polygon, Err(PolygonError::Mapped(HullError::TooFewPoints { count: 0 })));
    }

    #[test]
    fn truth_shape_and_values_are_checked() {
        let outcomes = [mapped([0.0, 0.0]), mapped([1.0, 0.0])];
        assert!(matches!(
            evaluate_episode(&outcomes, array![[0.0, 0.0]].view()),
            Err(EpisodeError::Shape { array: "truth_m", .. })
        ));
        assert_eq!(
            evaluate_episode(&outcomes, array![[0.0, 0.0], [f64::NAN, 0.0]].view()),
            Err(EpisodeError::NonFiniteTruth { slot: 1 })
        );
    }
}
