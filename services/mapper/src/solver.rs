//! Weighted nonlinear least squares for one anchor (paper section 4.4):
//! `a = argmin_a sum_t w_t (sqrt(|p_t - a|^2 + h_t^2) - d_t)^2`, with `d_t`
//! the measured (slant) range and `h_t` the height difference between the
//! tag's and the anchor's antennas (0 gives the paper's planar model),
//! started by the linearised initialiser ([`crate::init`]) and refined by
//! damped Gauss-Newton (Levenberg-Marquardt: a step is accepted only if it
//! lowers the cost).
//!
//! With a robust [`Loss`] the solve is iteratively reweighted least squares:
//! after each least-squares solve, every observation's weight is scaled by
//! the loss's weight function of its residual over a robust scale
//! (1.4826 x the median absolute residual), and the solve is repeated from
//! where it ended until the estimate stops moving.
//!
//! Observations with zero weight are absent: they are skipped before any
//! arithmetic, so their position and range may be anything (NaN padding of
//! masked steps included). Observations with positive weight must be finite.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::init::{self, Initial};
pub(crate) use crate::observation::NormalEquations;
pub use crate::observation::RangeObservation;
use crate::options::{Loss, SolverOptions};
use crate::prior::PassPrior;

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SolveStatus {
    /// A tolerance was met: the estimate is a local minimum.
    Converged,
    /// The iteration cap was hit first; the estimate is still the best found
    /// and usable (every accepted step lowered the cost).
    MaxIterations,
    /// Fewer than three observations with positive weight: two unknowns and a
    /// residual variance cannot be estimated.
    TooFewObservations,
    /// The geometry does not fix the anchor: the tag stood still, or the
    /// final normal matrix exceeds [`SolverOptions::max_condition_number`].
    IllConditioned,
}

/// A usable anchor estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnchorFit {
    /// Estimated anchor position [east, north], metres.
    pub position_m: [f64; 2],
    /// `sigma^2 (J^T W J)^-1` at the estimate, m^2, with the residual variance
    /// `sigma^2 = cost / (n - 2)` over the `n` weighted observations. It is
    /// the local (linearised) uncertainty: it says nothing about the mirror
    /// solution of a nearly straight tag path.
    pub covariance_m2: [[f64; 2]; 2],
    /// Final cost `sum w (|p - a| - d)^2`, weight times m^2.
    pub cost: f64,
    /// Gauss-Newton iterations taken (accepted and rejected steps).
    pub iterations: u32,
    /// Observations with positive weight.
    pub weighted_observations: usize,
}

/// The result of localising one anchor. Every number in it is finite.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum AnchorOutcome {
    /// See [`SolveStatus::Converged`].
    Converged(AnchorFit),
    /// See [`SolveStatus::MaxIterations`].
    MaxIterations(AnchorFit),
    /// See [`SolveStatus::TooFewObservations`].
    TooFewObservations {
        /// Observations with positive weight.
        weighted_observations: usize,
    },
    /// See [`SolveStatus::IllConditioned`].
    IllConditioned {
        /// `lambda_min / lambda_max` of the offending normal matrix, in [0, 1];
        /// 0 when it is singular.
        reciprocal_condition: f64,
    },
}

impl AnchorOutcome {
    /// How the solve ended.
    pub fn status(&self) -> SolveStatus {
        match self {
            Self::Converged(_) => SolveStatus::Converged,
            Self::MaxIterations(_) => SolveStatus::MaxIterations,
            Self::TooFewObservations { .. } => SolveStatus::TooFewObservations,
            Self::IllConditioned { .. } => SolveStatus::IllConditioned,
        }
    }

    /// The estimate, when the status is `Converged` or `MaxIterations`.
    pub fn fit(&self) -> Option<&AnchorFit> {
        match self {
            Self::Converged(fit) | Self::MaxIterations(fit) => Some(fit),
            Self::TooFewObservations { .. } | Self::IllConditioned { .. } => None,
        }
    }

    /// The estimated position, when usable; what the polygon metrics consume.
    pub fn position_m(&self) -> Option<[f64; 2]> {
        self.fit().map(|f| f.position_m)
    }
}

/// An observation that cannot enter the solve.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LocaliseError {
    /// The weight was NaN or infinite.
    #[error("observation {index}: weight {weight} is not finite")]
    NonFiniteWeight {
        /// Index of the observation (the time step, in an episode).
        index: usize,
        /// The weight.
        weight: f64,
    },
    /// The weight was negative: the cost would reward large residuals.
    #[error("observation {index}: weight {weight} is negative")]
    NegativeWeight {
        /// Index of the observation (the time step, in an episode).
        index: usize,
        /// The weight.
        weight: f64,
    },
    /// A weighted observation had a NaN or infinite tag position or range.
    #[error("observation {index}: tag position or range is not finite but its weight is {weight}")]
    NonFiniteObservation {
        /// Index of the observation (the time step, in an episode).
        index: usize,
        /// Its (positive) weight.
        weight: f64,
    },
}

/// Checks one observation; `index` only labels the error.
pub(crate) fn validate(index: usize, o: &RangeObservation) -> Result<(), LocaliseError> {
    let weight = o.weight;
    if !weight.is_finite() {
        return Err(LocaliseError::NonFiniteWeight { index, weight });
    }
    if weight < 0.0 {
        return Err(LocaliseError::NegativeWeight { index, weight });
    }
    let finite = o.tag_m.iter().all(|v| v.is_finite()) && o.range_m.is_finite() && o.height_m.is_finite();
    if weight > 0.0 && !finite {
        return Err(LocaliseError::NonFiniteObservation { index, weight });
    }
    Ok(())
}

/// Localises one anchor from a batch of observations.
///
/// Errors only on invalid input ([`LocaliseError`]); a well-formed but
/// degenerate problem is an [`AnchorOutcome`] status. The result depends only
/// on the observations and options (no randomness), so a nearly straight tag
/// path always resolves its mirror ambiguity the same way.
pub fn localise_anchor(
    observations: &[RangeObservation],
    options: &SolverOptions,
) -> Result<AnchorOutcome, LocaliseError> {
    let mut weighted_observations = 0;
    for (index, o) in observations.iter().enumerate() {
        validate(index, o)?;
        weighted_observations += usize::from(o.weight > 0.0);
    }
    if weighted_observations < 3 {
        return Ok(AnchorOutcome::TooFewObservations { weighted_observations });
    }
    let start = match init::initial_point(observations, options.max_condition_number()) {
        Initial::Point(p) => p,
        Initial::Degenerate { reciprocal_condition } => {
            return Ok(AnchorOutcome::IllConditioned { reciprocal_condition });
        }
    };
    let mut scratch = Scratch::default();
    let refined = refine_robust(
        observations,
        None,
        start,
        weighted_observations,
        options,
        options.max_iterations(),
        &mut scratch,
        Reweighting::ToConvergence,
    );
    Ok(refined.outcome)
}

/// Buffers of the robust reweighting, kept by the caller so that an online
/// update allocates nothing once they have grown to the observation count.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    reweighted: Vec<RangeObservation>,
    residuals: Vec<f64>,
}

impl Scratch {
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self { reweighted: Vec::with_capacity(capacity), residuals: Vec::with_capacity(capacity) }
    }

    /// Room for the residuals of `capacity` observations only (what a
    /// least-squares solve that reports its residual scale needs).
    pub(crate) fn for_residuals(capacity: usize) -> Self {
        Self { reweighted: Vec::new(), residuals: Vec::with_capacity(capacity) }
    }
}

/// Reweightings at most of a robust solve; each is a full refinement.
const MAX_REWEIGHTINGS: usize = 10;

/// Scale floor of the robust weights, metres: good LOS ranges are a few
/// centimetres apart from the truth, and a scale below that would turn
/// ordinary noise into outliers.
pub const MIN_ROBUST_SCALE_M: f64 = 0.02;

/// How a robust solve reweights.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Reweighting {
    /// A least-squares solve first, then up to [`MAX_REWEIGHTINGS`]
    /// reweighted ones until the estimate stops moving (a batch solve).
    ToConvergence,
    /// One reweighted solve, weights from the residuals at the start (an
    /// online update, warm started: successive updates carry the iteration
    /// on, so each costs about one least-squares update).
    Once,
}

/// [`refine`] under the options' [`Loss`]: a plain refinement for
/// [`Loss::Squared`], else reweighted refinements (see the module docs).
/// With a `prior` and the length of its record, `(prior, record)`, the
/// observations after the record are solved with the prior, and the
/// robust scale is every observation's, the record's among them (a
/// prior's pass keeps the weights its own solve gave it).
#[allow(clippy::too_many_arguments)]
pub(crate) fn refine_robust(
    observations: &[RangeObservation],
    prior: Option<(&PassPrior, usize)>,
    start_m: Vector2<f64>,
    weighted_observations: usize,
    options: &SolverOptions,
    max_iterations: u32,
    scratch: &mut Scratch,
    reweighting: Reweighting,
) -> Refined {
    let (solved, record_prior) = solved_with(observations, prior);
    if options.loss() == Loss::Squared {
        return refine(solved, record_prior, start_m, weighted_observations, options, max_iterations, |_| {});
    }
    let reweighted = |from_m: Vector2<f64>, scratch: &mut Scratch| {
        reweighted_refine(observations, prior, from_m, weighted_observations, options, max_iterations, scratch)
    };
    match reweighting {
        Reweighting::Once => reweighted(start_m, scratch),
        Reweighting::ToConvergence => {
            let mut refined =
                refine(solved, record_prior, start_m, weighted_observations, options, max_iterations, |_| {});
            for _ in 0..MAX_REWEIGHTINGS {
                let from_m = refined.last_m;
                refined = reweighted(from_m, scratch);
                if (refined.last_m - from_m).norm() <= options.step_tolerance_m().max(1e-6) {
                    break;
                }
            }
            refined
        }
    }
}

/// The observations a solve with `prior` (and the length of its record)
/// solves, those after the record, and the prior.
fn solved_with<'a>(
    observations: &'a [RangeObservation],
    prior: Option<(&'a PassPrior, usize)>,
) -> (&'a [RangeObservation], Option<&'a PassPrior>) {
    match prior {
        Some((p, record)) => (&observations[record.min(observations.len())..], Some(p)),
        None => (observations, None),
    }
}

/// One refinement from `from_m` with every weight scaled by the loss's
/// weight of its residual at `from_m` over the robust scale there.
fn reweighted_refine(
    observations: &[RangeObservation],
    prior: Option<(&PassPrior, usize)>,
    from_m: Vector2<f64>,
    weighted_observations: usize,
    options: &SolverOptions,
    max_iterations: u32,
    scratch: &mut Scratch,
) -> Refined {
    let scale_m = robust_scale(observations, from_m, &mut scratch.residuals);
    let (observations, prior) = solved_with(observations, prior);
    let Some(scale_m) = scale_m else {
        // No weighted observation to scale by (the callers count three): least squares.
        return refine(observations, prior, from_m, weighted_observations, options, max_iterations, |_| {});
    };
    let loss = options.loss();
    scratch.reweighted.clear();
    scratch.reweighted.extend(observations.iter().map(|o| {
        let r = residual(o, from_m).0;
        RangeObservation { weight: o.weight * loss.weight(r / scale_m), ..*o }
    }));
    refine(&scratch.reweighted, prior, from_m, weighted_observations, options, max_iterations, |_| {})
}

/// 1.4826 x the median absolute residual of the weighted observations at
/// `anchor_m`, at least [`MIN_ROBUST_SCALE_M`]; `None` without observations.
fn robust_scale(observations: &[RangeObservation], anchor_m: Vector2<f64>, buf: &mut Vec<f64>) -> Option<f64> {
    residual_scale(observations, anchor_m, buf).map(|s| s.max(MIN_ROBUST_SCALE_M))
}

/// 1.4826 x the median absolute residual of the weighted observations at
/// `anchor_m` (the standard deviation of Gaussian residuals, robust to
/// outliers), metres; `None` without observations.
pub(crate) fn residual_scale(
    observations: &[RangeObservation],
    anchor_m: Vector2<f64>,
    buf: &mut Vec<f64>,
) -> Option<f64> {
    buf.clear();
    buf.extend(init::weighted(observations).map(|o| residual(o, anchor_m).0.abs()));
    if buf.is_empty() {
        return None;
    }
    let mid = buf.len() / 2;
    let (_, median, _) = buf.select_nth_unstable_by(mid, f64::total_cmp);
    Some(1.4826 * *median)
}

impl Scratch {
    /// [`residual_scale`] in this scratch's residual buffer.
    pub(crate) fn residual_scale(&mut self, observations: &[RangeObservation], anchor_m: Vector2<f64>) -> Option<f64> {
        residual_scale(observations, anchor_m, &mut self.residuals)
    }
}

/// Residual `sqrt(|a - p|^2 + h^2) - d` of one observation and its gradient
/// with respect to the anchor position. Where the slant distance is 0 (the
/// anchor under the tag at equal height) the gradient is taken as 0 (a
/// subgradient) rather than NaN.
pub(crate) fn residual(o: &RangeObservation, anchor_m: Vector2<f64>) -> (f64, Vector2<f64>) {
    let dx = anchor_m.x - o.tag_m[0];
    let dy = anchor_m.y - o.tag_m[1];
    let slant = (dx * dx + dy * dy + o.height_m * o.height_m).sqrt();
    let gradient = if slant > 0.0 { Vector2::new(dx / slant, dy / slant) } else { Vector2::zeros() };
    (slant - o.range_m, gradient)
}

/// One pass over the weighted observations (see [`residual`] for the point
/// where the residual is not differentiable).
pub(crate) fn normal_equations(observations: &[RangeObservation], anchor_m: Vector2<f64>) -> NormalEquations {
    let (mut hxx, mut hxy, mut hyy, mut gx, mut gy, mut cost) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for o in init::weighted(observations) {
        let (r, j) = residual(o, anchor_m);
        let (jx, jy) = (j.x, j.y);
        let w = o.weight;
        hxx += w * jx * jx;
        hxy += w * jx * jy;
        hyy += w * jy * jy;
        gx += w * jx * r;
        gy += w * jy * r;
        cost += w * r * r;
    }
    NormalEquations { jtwj: Matrix2::new(hxx, hxy, hxy, hyy), jtwr: Vector2::new(gx, gy), cost }
}

/// Cost only, for comparing starting points.
pub(crate) fn cost(observations: &[RangeObservation], anchor_m: Vector2<f64>) -> f64 {
    init::weighted(observations)
        .map(|o| {
            let r = residual(o, anchor_m).0;
            o.weight * r * r
        })
        .sum()
}

/// Damping bounds: below the floor the step is plain Gauss-Newton to working
/// precision; above the ceiling the step is far below any tolerance, so no
/// descent is left to find.
const MIN_DAMPING: f64 = 1e-12;
const MAX_DAMPING: f64 = 1e12;

/// What [`refine`] returns: the outcome, and the last point reached even when
/// the outcome has none (the online solver warm-starts from it).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Refined {
    pub(crate) outcome: AnchorOutcome,
    pub(crate) last_m: Vector2<f64>,
}

/// [`normal_equations`] with a `prior`'s part added.
pub(crate) fn normal_equations_with(
    observations: &[RangeObservation],
    prior: Option<&PassPrior>,
    anchor_m: Vector2<f64>,
) -> NormalEquations {
    let mut at = normal_equations(observations, anchor_m);
    if let Some(prior) = prior {
        prior.add_to(anchor_m, &mut at);
    }
    at
}

/// [`cost`] with a `prior`'s part added.
pub(crate) fn cost_with(observations: &[RangeObservation], prior: Option<&PassPrior>, anchor_m: Vector2<f64>) -> f64 {
    match prior {
        None => cost(observations, anchor_m),
        Some(prior) => cost(observations, anchor_m) + prior.cost_at(anchor_m),
    }
}

/// Levenberg-Marquardt refinement from `start_m`, at most `max_iterations`
/// steps, of the observations' cost and a `prior`'s. `on_accept` sees the
/// cost after every accepted step (the property tests check it never
/// rises). The caller has validated the observations and counted
/// `weighted_observations >= 3`, the prior's among them.
pub(crate) fn refine(
    observations: &[RangeObservation],
    prior: Option<&PassPrior>,
    start_m: Vector2<f64>,
    weighted_observations: usize,
    options: &SolverOptions,
    max_iterations: u32,
    mut on_accept: impl FnMut(f64),
) -> Refined {
    debug_assert!(weighted_observations >= 3);
    let mut anchor_m = start_m;
    let mut at = normal_equations_with(observations, prior, anchor_m);
    let mut damping = options.initial_damping();
    let mut iterations = 0;
    let mut converged = at.cost == 0.0;
    while !converged && iterations < max_iterations {
        iterations += 1;
        let scale = 0.5 * at.jtwj.trace();
        if scale <= 0.0 {
            break; // no Jacobian at all: left to the conditioning check below
        }
        let damped = at.jtwj + Matrix2::identity() * (damping.max(MIN_DAMPING) * scale);
        let Some(step) = damped.cholesky().map(|c| c.solve(&-at.jtwr)) else {
            damping *= 10.0;
            continue;
        };
        let step_m = step.norm();
        if step_m <= options.step_tolerance_m() {
            converged = true;
            break;
        }
        let candidate_m = anchor_m + step;
        let next = normal_equations_with(observations, prior, candidate_m);
        if next.cost < at.cost {
            let relative_decrease = (at.cost - next.cost) / at.cost;
            anchor_m = candidate_m;
            at = next;
            on_accept(at.cost);
            damping = (damping * 0.1).max(MIN_DAMPING);
            converged = relative_decrease <= options.cost_tolerance() || at.cost == 0.0;
        } else {
            damping = damping.max(MIN_DAMPING) * 10.0;
            converged = damping > MAX_DAMPING;
        }
    }
    Refined { outcome: finish(anchor_m, &at, weighted_observations, iterations, converged, options), last_m: anchor_m }
}

/// Conditioning check and covariance at the final point.
fn finish(
    anchor_m: Vector2<f64>,
    at: &NormalEquations,
    weighted_observations: usize,
    iterations: u32,
    converged: bool,
    options: &SolverOptions,
) -> AnchorOutcome {
    let reciprocal_condition = init::reciprocal_condition2(&at.jtwj);
    let inverse = at.jtwj.try_inverse();
    let (Some(inverse), true) = (inverse, reciprocal_condition >= 1.0 / options.max_condition_number()) else {
        return AnchorOutcome::IllConditioned { reciprocal_condition };
    };
    // weighted_observations >= 3, so the divisor is at least 1.
    let sigma2 = at.cost / (weighted_observations - 2) as f64;
    let covariance = inverse * sigma2;
    let fit = AnchorFit {
        position_m: [anchor_m.x, anchor_m.y],
        covariance_m2: [[covariance[(0, 0)], covariance[(0, 1)]], [covariance[(1, 0)], covariance[(1, 1)]]],
        cost: at.cost,
        iterations,
        weighted_observations,
    };
    let finite = fit.position_m.iter().chain(fit.covariance_m2.iter().flatten()).all(|v| v.is_finite());
    if !(finite && fit.cost.is_finite()) {
        // Only reachable by overflow (coordinates near f64::MAX): never a silent NaN.
        return AnchorOutcome::IllConditioned { reciprocal_condition: 0.0 };
    }
    if converged { AnchorOutcome::Converged(fit) } else { AnchorOutcome::MaxIterations(fit) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tag on a circle of `radius_m` around `centre_m`, `n` samples.
    fn circle(centre_m: [f64; 2], radius_m: f64, n: usize) -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| {
                let phi = std::f64::consts::TAU * i as f64 / n as f64;
                [centre_m[0] + radius_m * phi.cos(), centre_m[1] + radius_m * phi.sin()]
            })
            .collect()
    }

    fn exact(tags_m: &[[f64; 2]], anchor_m: [f64; 2]) -> Vec<RangeObservation> {
        tags_m
            .iter()
            .map(|&tag_m| RangeObservation {
                tag_m,
                range_m: (tag_m[0] - anchor_m[0]).hypot(tag_m[1] - anchor_m[1]),
                height_m: 0.0,
                weight: 1.0,
            })
            .collect()
    }

    /// The tag on an arc passing the anchor, as a vehicle would, 200 samples.
    fn arc() -> Vec<[f64; 2]> {
        (0..200)
            .map(|t| {
                let phi = -1.2 + 2.4 * f64::from(t) / 200.0;
                [15.0 * phi.sin(), 25.0 - 15.0 * phi.cos()]
            })
            .collect()
    }

    /// Deterministic standard-normal-ish noise (sum of 12 uniforms) from a
    /// small LCG, so the tests need no RNG crate and never change.
    fn noise(seed: u64, n: usize) -> Vec<f64> {
        let mut state = seed;
        let mut uniform = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| (0..12).map(|_| uniform()).sum::<f64>() - 6.0).collect()
    }

    /// Exact ranges from `tags_m` to `anchor_m` plus `sd_m` times [`noise`] of `seed`.
    fn noisy(tags_m: &[[f64; 2]], anchor_m: [f64; 2], sd_m: f64, seed: u64) -> Vec<RangeObservation> {
        let mut o = exact(tags_m, anchor_m);
        for (ob, e) in o.iter_mut().zip(noise(seed, tags_m.len())) {
            ob.range_m += sd_m * e;
        }
        o
    }

    fn solve(o: &[RangeObservation]) -> AnchorOutcome {
        localise_anchor(o, &SolverOptions::default()).unwrap()
    }

    #[test]
    fn exact_ranges_around_the_anchor_are_recovered_exactly() {
        let anchor = [3.0, -2.0];
        let out = solve(&exact(&circle(anchor, 10.0, 36), anchor));
        assert_eq!(out.status(), SolveStatus::Converged);
        let fit = out.fit().unwrap();
        assert!((fit.position_m[0] - 3.0).abs() < 1e-9 && (fit.position_m[1] + 2.0).abs() < 1e-9);
        assert!(fit.cost < 1e-18);
        assert!(fit.covariance_m2.iter().flatten().all(|v| v.abs() < 1e-18), "{:?}", fit.covariance_m2);
    }

    #[test]
    fn noisy_ranges_land_within_a_few_sigma_and_the_covariance_matches() {
        let anchor = [20.0, 5.0];
        let sigma_m = 0.3;
        let tags = arc();
        let o = noisy(&tags, anchor, sigma_m, 7);
        let fit = *solve(&o).fit().unwrap();
        let c = fit.covariance_m2;
        let (ex, ey) = (fit.position_m[0] - anchor[0], fit.position_m[1] - anchor[1]);
        // Mahalanobis distance of the error under the reported covariance.
        let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
        let m2 = (c[1][1] * ex * ex - 2.0 * c[0][1] * ex * ey + c[0][0] * ey * ey) / det;
        assert!(m2.sqrt() < 4.0, "error ({ex}, {ey}) is {} sigma", m2.sqrt());
        // sigma^2 estimate ~ the true noise variance.
        let sigma2 = fit.cost / (fit.weighted_observations - 2) as f64;
        assert!((sigma2.sqrt() / sigma_m - 1.0).abs() < 0.2, "sigma {}", sigma2.sqrt());
    }

    #[test]
    fn zero_weight_observations_are_ignored_even_when_nan() {
        let anchor = [1.0, 1.0];
        let clean = exact(&circle([0.0, 0.0], 5.0, 12), anchor);
        let mut mixed = clean.clone();
        mixed.push(RangeObservation { tag_m: [f64::NAN, 0.0], range_m: f64::NAN, height_m: 0.0, weight: 0.0 });
        mixed.insert(3, RangeObservation { tag_m: [2.0, 2.0], range_m: 1000.0, height_m: 0.0, weight: 0.0 });
        assert_eq!(solve(&clean), solve(&mixed).clone());
    }

    #[test]
    fn weights_scale_out_of_the_estimate_and_covariance() {
        let anchor = [2.0, 7.0];
        let o = noisy(&circle([0.0, 0.0], 12.0, 40), anchor, 0.2, 3);
        let base = *solve(&o).fit().unwrap();
        let scaled: Vec<_> = o.iter().map(|ob| RangeObservation { weight: 8.0, ..*ob }).collect();
        let fit = *solve(&scaled).fit().unwrap();
        for (a, b) in base.covariance_m2.iter().flatten().zip(fit.covariance_m2.iter().flatten()) {
            assert!((a - b).abs() < 1e-9 * a.abs().max(1e-12));
        }
        assert!((base.position_m[0] - fit.position_m[0]).abs() < 1e-7);
    }

    #[test]
    fn slant_ranges_with_the_height_difference_are_recovered_exactly() {
        let anchor = [4.0, 9.0];
        let tags: Vec<[f64; 2]> =
            (0..60).map(|t| [f64::from(t) - 30.0, 0.05 * f64::from(t - 30).powi(2) / 10.0]).collect();
        let slant: Vec<RangeObservation> = exact(&tags, anchor)
            .into_iter()
            .map(|o| RangeObservation { range_m: o.range_m.hypot(1.5), height_m: 1.5, ..o })
            .collect();
        let p = solve(&slant).position_m().unwrap();
        assert!((p[0] - anchor[0]).hypot(p[1] - anchor[1]) < 1e-6, "{p:?}");
        // The same ranges read as planar put the anchor too far from the path.
        let planar: Vec<RangeObservation> = slant.iter().map(|o| RangeObservation { height_m: 0.0, ..*o }).collect();
        let q = solve(&planar).position_m().unwrap();
        assert!((q[0] - anchor[0]).hypot(q[1] - anchor[1]) > 0.05, "{q:?}");
    }

    #[test]
    fn a_robust_loss_resists_outliers_that_pull_least_squares_away() {
        let anchor = [20.0, 5.0];
        let tags = arc();
        let mut o = exact(&tags, anchor);
        for (i, (ob, e)) in o.iter_mut().zip(noise(3, 200)).enumerate() {
            // 3 cm noise; every fifth range 4 m long, as an NLOS burst reads.
            ob.range_m += 0.03 * e + if i % 5 == 0 { 4.0 } else { 0.0 };
        }
        let error = |loss: Loss| {
            let p = localise_anchor(&o, &SolverOptions::default().with_loss(loss)).unwrap().position_m().unwrap();
            (p[0] - anchor[0]).hypot(p[1] - anchor[1])
        };
        let (squared, huber, cauchy) = (error(Loss::Squared), error(Loss::Huber), error(Loss::Cauchy));
        assert!(squared > 0.5, "least squares is pulled: {squared}");
        assert!(huber < 0.5 * squared, "huber {huber} vs squared {squared}");
        assert!(cauchy < 0.05, "cauchy {cauchy}");
        // Without outliers the robust solve agrees with least squares.
        let clean = exact(&tags, anchor);
        let a = localise_anchor(&clean, &SolverOptions::default()).unwrap().position_m().unwrap();
        let b =
            localise_anchor(&clean, &SolverOptions::default().with_loss(Loss::Huber)).unwrap().position_m().unwrap();
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-6);
    }

    #[test]
    fn too_few_weighted_observations_is_a_status() {
        let mut o = exact(&circle([0.0, 0.0], 5.0, 4), [1.0, 1.0]);
        o[0].weight = 0.0;
        o[1].weight = 0.0;
        assert_eq!(solve(&o), AnchorOutcome::TooFewObservations { weighted_observations: 2 });
        assert_eq!(solve(&[]), AnchorOutcome::TooFewObservations { weighted_observations: 0 });
    }

    #[test]
    fn non_finite_or_negative_input_is_a_typed_error() {
        let mut o = exact(&circle([0.0, 0.0], 5.0, 6), [1.0, 1.0]);
        let opts = SolverOptions::default();
        o[2].range_m = f64::NAN;
        assert_eq!(localise_anchor(&o, &opts), Err(LocaliseError::NonFiniteObservation { index: 2, weight: 1.0 }));
        o[2].range_m = 1.0;
        o[4].tag_m[1] = f64::INFINITY;
        assert_eq!(localise_anchor(&o, &opts), Err(LocaliseError::NonFiniteObservation { index: 4, weight: 1.0 }));
        o[4].tag_m[1] = 0.0;
        o[5].weight = -0.5;
        assert_eq!(localise_anchor(&o, &opts), Err(LocaliseError::NegativeWeight { index: 5, weight: -0.5 }));
        o[5].weight = f64::NAN;
        assert!(matches!(localise_anchor(&o, &opts), Err(LocaliseError::NonFiniteWeight { index: 5, .. })));
    }

    #[test]
    fn a_straight_path_resolves_the_mirror_deterministically() {
        // Driving east along y = 0 past anchors 4 m either side.
        let tags: Vec<[f64; 2]> = (0..50).map(|t| [f64::from(t), 0.0]).collect();
        let left = solve(&exact(&tags, [25.0, 4.0]));
        let right = solve(&exact(&tags, [25.0, -4.0]));
        for out in [left, right] {
            let p = out.position_m().unwrap();
            assert!((p[0] - 25.0).abs() < 1e-6 && (p[1] - 4.0).abs() < 1e-6, "left of travel: {p:?}");
        }
        // Slightly noisy: still the same answer every time.
        let o = noisy(&tags, [25.0, -4.0], 0.1, 11);
        assert_eq!(solve(&o), solve(&o));
    }

    #[test]
    fn degenerate_geometry_is_ill_conditioned_without_nan() {
        // Tag standing still.
        let o = exact(&[[1.0, 1.0]; 10], [5.0, 0.0]);
        assert_eq!(solve(&o).status(), SolveStatus::IllConditioned);
        // Anchor on the (straight) tag path: its lateral position is unobservable.
        let tags: Vec<[f64; 2]> = (0..20).map(|t| [f64::from(t), 0.0]).collect();
        let out = solve(&exact(&tags, [30.0, 0.0]));
        let AnchorOutcome::IllConditioned { reciprocal_condition } = out else { panic!("{out:?}") };
        assert!(reciprocal_condition.is_finite() && (0.0..=1.0).contains(&reciprocal_condition));
    }

    #[test]
    fn an_iteration_cap_of_one_still_gives_a_usable_estimate() {
        let anchor = [2.0, 3.0];
        let o = noisy(&circle([0.0, 0.0], 8.0, 30), anchor, 0.5, 5);
        let opts = SolverOptions::default().with_max_iterations(1).unwrap();
        let out = localise_anchor(&o, &opts).unwrap();
        assert_eq!(out.status(), SolveStatus::MaxIterations);
        assert!(out.position_m().is_some());
    }

    #[test]
    fn anchor_on_a_tag_position_gets_a_subgradient_not_nan() {
        let tags = circle([0.0, 0.0], 5.0, 12);
        let o = exact(&tags, [0.0, 0.0]);
        let at = normal_equations(&o, Vector2::from(tags[0]));
        assert!(at.cost.is_finite() && at.jtwr.iter().chain(at.jtwj.iter()).all(|v| v.is_finite()));
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn accepted_steps_never_raise_the_cost(
                anchor in prop::array::uniform2(-30.0f64..30.0),
                start in prop::array::uniform2(-60.0f64..60.0),
                bend in -0.05f64..0.05,
                seed in any::<u64>(),
            ) {
                let tags: Vec<[f64; 2]> =
                    (0..40).map(|t| { let t = f64::from(t); [t - 20.0, bend * t * t] }).collect();
                let o = noisy(&tags, anchor, 0.5, seed);
                let start = Vector2::from(start);
                let mut costs = vec![cost(&o, start)];
                let refined = refine(&o, None, start, o.len(), &SolverOptions::default(), 50, |c| costs.push(c));
                prop_assert!(costs.windows(2).all(|w| w[1] <= w[0]), "{costs:?}");
                if let Some(fit) = refined.outcome.fit() {
                    prop_assert!(fit.cost <= costs[0]);
                }
            }

            #[test]
            fn exact_ranges_off_a_curved_path_are_recovered(
                anchor in prop::array::uniform2(-30.0f64..30.0),
                bend in prop_oneof![-0.05f64..-0.01, 0.01f64..0.05],
            ) {
                let tags: Vec<[f64; 2]> =
                    (0..40).map(|t| { let t = f64::from(t); [t - 20.0, bend * t * t] }).collect();
                let p = solve(&exact(&tags, anchor)).position_m();
                prop_assert!(p.is_some());
                let p = p.unwrap_or_default();
                prop_assert!((p[0] - anchor[0]).hypot(p[1] - anchor[1]) < 1e-6, "{p:?} vs {anchor:?}");
            }
        }
    }
}
