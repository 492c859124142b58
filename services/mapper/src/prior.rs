//! What a pass leaves of a cone once its ranges are let go: a marginalised
//! prior.
//!
//! A cone the vehicle has left is kept, and a cone heard again hours later
//! (the route's way back) goes on from what it had. Solving the second
//! pass over the first pass's ranges too makes every update of it cost
//! both passes. Instead the first pass's cost, `sum w r^2` over its ranges,
//! is kept as its second-order expansion about where it is least,
//! `c + (a - m)^T J^T W J (a - m)`: the Gauss-Newton approximation the
//! solver itself makes at every step, exact to second order about the fix
//! the ranges gave. A straight pass cannot tell a cone from its mirror
//! image across the path, and its cost has a second low point there; the
//! prior keeps that one as a second quadratic, and the cost of either
//! point is the lower of the two. So a prior from a straight pass stays
//! two-sided until a later pass tells the sides apart, as the ranges
//! themselves would have.
//!
//! Beside the cost, the prior keeps what the solve's other tests take from
//! the ranges: how many there were and their weight (the residual variance
//! and the noise floor of the mirror test) and the moments of the tag
//! positions (the path's line, for the mirror). The residual scale (the
//! robust weights, the best-fit choice) is a median, which no summary
//! gives: it is taken over the kept record of the ranges with the new
//! ones, one pass over them, as without a prior.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::init::PathMoments;
use crate::observation::NormalEquations;

/// A let-go pass's cost about one point, as its Gauss-Newton model there:
/// `c + 2 g^T d + d^T H d` with `d` the offset from the point (the sum of
/// squares of the linearised residuals, never negative).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PriorMode {
    /// Where it is expanded, [east, north], metres: a fix (where the pass
    /// left the cone, its gradient taken as 0) or where a later update
    /// went (expanded again from the kept record).
    pub position_m: [f64; 2],
    /// `J^T W r` there, `g`, weight x m.
    pub gradient: [f64; 2],
    /// `J^T W J` there, `H`, weight (the information of the pass).
    pub information: [[f64; 2]; 2],
    /// The pass's cost there, `c`, weight x m^2.
    pub cost: f64,
}

impl PriorMode {
    fn information(&self) -> Matrix2<f64> {
        let [[a, b], [c, d]] = self.information;
        Matrix2::new(a, b, c, d)
    }

    fn offset_m(&self, anchor_m: Vector2<f64>) -> Vector2<f64> {
        anchor_m - Vector2::from(self.position_m)
    }

    /// The quadratic's value at `anchor_m`.
    fn cost_at(&self, anchor_m: Vector2<f64>) -> f64 {
        let d = self.offset_m(anchor_m);
        self.cost + 2.0 * Vector2::from(self.gradient).dot(&d) + d.dot(&(self.information() * d))
    }

    fn is_valid(&self) -> bool {
        let mut finite =
            self.position_m.iter().chain(&self.gradient).chain(self.information.iter().flatten()).chain([&self.cost]);
        let [[a, b], [c, d]] = self.information;
        finite.all(|v| v.is_finite()) && self.cost >= 0.0 && a >= 0.0 && d >= 0.0 && b == c && a * d >= b * c
    }
}

/// A let-go pass of one cone, in place of its ranges (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PassPrior {
    /// The pass's cost about its fix.
    pub least: PriorMode,
    /// About the fix's mirror image across the pass's path, where that is
    /// a point the cost could be told from (a straight pass: about as low).
    pub mirror: Option<PriorMode>,
    /// Ranges with positive weight it stands for.
    pub weighted_observations: usize,
    /// Ranges it stands for, weighted or not.
    pub observations: usize,
    /// Their weights' sum.
    pub weight_sum: f64,
    /// Moments of the tag positions they were ranged from.
    pub path: PathMoments,
    /// How far from a mode its quadratic is trusted, metres: an estimate
    /// further from both solves the kept record of the ranges with the new
    /// ones ([`crate::OnlineAnchor::update`]), and the record is expanded
    /// again there. Across a straight pass by a cone near its line the
    /// cost rises as the fourth power, and a quadratic that is right at the
    /// fix lets a single new range draw the estimate metres along it.
    pub trust_m: f64,
}

impl PassPrior {
    /// The mode whose quadratic is lower at `anchor_m`.
    fn mode_at(&self, anchor_m: Vector2<f64>) -> (&PriorMode, f64) {
        let least = (&self.least, self.least.cost_at(anchor_m));
        match &self.mirror {
            Some(mirror) => {
                let other = mirror.cost_at(anchor_m);
                if other < least.1 { (mirror, other) } else { least }
            }
            None => least,
        }
    }

    /// Whether `anchor_m` is within [`Self::trust_m`] of a mode.
    pub(crate) fn trusts(&self, anchor_m: Vector2<f64>) -> bool {
        let near = |m: &PriorMode| m.offset_m(anchor_m).norm() <= self.trust_m;
        near(&self.least) || self.mirror.as_ref().is_some_and(near)
    }

    /// The pass's cost at `anchor_m`.
    pub(crate) fn cost_at(&self, anchor_m: Vector2<f64>) -> f64 {
        self.mode_at(anchor_m).1
    }

    /// `at` (the new ranges' normal equations at `anchor_m`) with the
    /// pass's added: its information, its gradient `J^T W r` and its cost.
    pub(crate) fn add_to(&self, anchor_m: Vector2<f64>, at: &mut NormalEquations) {
        let (mode, cost) = self.mode_at(anchor_m);
        let information = mode.information();
        at.jtwj += information;
        at.jtwr += Vector2::from(mode.gradient) + information * mode.offset_m(anchor_m);
        at.cost += cost;
    }

    /// Whether every number in it is one a pass could have left: finite,
    /// costs and weights not negative, information symmetric and positive
    /// semi-definite.
    pub fn is_valid(&self) -> bool {
        self.least.is_valid()
            && self.mirror.is_none_or(|m| m.is_valid())
            && self.weight_sum.is_finite()
            && self.weight_sum >= 0.0
            && self.path.is_valid()
            && self.weighted_observations <= self.observations
            && self.trust_m >= 0.0
    }
}
