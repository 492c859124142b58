//! The solver as the live mapper runs it: observations arrive one bin at a
//! time, and each update re-solves the same cost as the batch solve, warm
//! started from the previous estimate.
//!
//! Storage is reserved up front and an update allocates nothing, so the
//! real-time path stays allocation-free while the capacity suffices. An
//! update costs a few passes over the stored observations: one for the
//! linearised initialiser, two to compare it with the warm start, and at most
//! [`WARM_START_MAX_ITERATIONS`] Gauss-Newton steps. With a robust [`Loss`]
//! an update reweights once, from the residuals at its start, and solves
//! the reweighted problem: successive updates carry the reweighting on.
//!
//! A pass let go ([`OnlineAnchor::assign_marginalised`]: the cone left
//! behind) is kept as a [`PassPrior`] in place of its ranges, and the
//! ranges of a later pass are solved with it: an update costs the
//! observations since, not every pass's.

use nalgebra::{Matrix2, Vector2};

use crate::init::{self, Initial, PathLine, PathMoments};
use crate::options::{Loss, SolverOptions};
use crate::prior::{PassPrior, PriorMode};
use crate::solver::{self, AnchorOutcome, LocaliseError, RangeObservation};

/// Gauss-Newton steps per update. From a warm start one new bin moves the
/// minimum very little, and two or three steps reach it; the cap bounds the
/// latency of an update when the estimate jumps (e.g. to the mirror side).
/// An update that hits it reports [`crate::SolveStatus::MaxIterations`], and
/// the next one carries on from there.
pub const WARM_START_MAX_ITERATIONS: u32 = 5;

/// The least range noise [`OnlineAnchor::mirror_delta_chi2`] measures a
/// cost rise against, metres: no UWB range is better than a centimetre.
pub const MIRROR_NOISE_FLOOR_M: f64 = 0.01;

/// [`OnlineAnchor::mirror_test`]: the estimate against its mirror image
/// across the tag path.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MirrorTest {
    /// The rise in cost from the estimate to its mirror, in units of the
    /// ranges' noise (a chi-square difference).
    pub delta_chi2: f64,
    /// How far the mirror image is from the estimate, metres.
    pub flip_m: f64,
    /// How far the tag positions spread along the line mirrored about
    /// (RMS from their centre, metres).
    pub along_m: f64,
    /// How far they spread across it (RMS, metres): near 0 on a straight
    /// pass, near `along_m` on a loop.
    pub across_m: f64,
}

/// One anchor's observations so far and its latest estimate.
#[derive(Debug, Clone)]
pub struct OnlineAnchor {
    observations: Vec<RangeObservation>,
    /// Weighted observations after the record (`observations[record..]`).
    weighted_observations: usize,
    /// The passes let go, in place of their ranges.
    prior: Option<PassPrior>,
    /// Leading observations the prior stands for: kept as the record of
    /// where the cone was ranged from, solved again only where the
    /// estimate leaves the prior's trust radius.
    record: usize,
    /// [`Self::reexpanded`].
    reexpanded: u64,
    /// Where the last update ended, usable or not: the next warm start.
    warm_start_m: Option<Vector2<f64>>,
    options: SolverOptions,
    scratch: solver::Scratch,
}

impl OnlineAnchor {
    /// An empty anchor with room for `capacity` observations (e.g. the bins
    /// of the longest expected pass).
    pub fn with_capacity(capacity: usize, options: SolverOptions) -> Self {
        let scratch = if options.loss() == Loss::Squared {
            solver::Scratch::for_residuals(capacity)
        } else {
            solver::Scratch::with_capacity(capacity)
        };
        Self::holding(Vec::with_capacity(capacity), options, scratch)
    }

    /// An empty anchor with `observations`' storage (emptied) and `scratch`.
    fn holding(mut observations: Vec<RangeObservation>, options: SolverOptions, scratch: solver::Scratch) -> Self {
        observations.clear();
        Self {
            observations,
            weighted_observations: 0,
            prior: None,
            record: 0,
            reexpanded: 0,
            warm_start_m: None,
            options,
            scratch,
        }
    }

    /// Adds one observation. Zero-weight observations are accepted (and
    /// ignored by the solve) so that indices stay aligned with bins. Past the
    /// reserved capacity the storage grows, which allocates.
    pub fn push(&mut self, observation: RangeObservation) -> Result<(), LocaliseError> {
        solver::validate(self.observations.len(), &observation)?;
        self.weighted_observations += usize::from(observation.weight > 0.0);
        self.observations.push(observation);
        Ok(())
    }

    /// Adds a bin's worth of observations; all or none (the first invalid one
    /// rejects the batch).
    pub fn extend(&mut self, observations: &[RangeObservation]) -> Result<(), LocaliseError> {
        let base = self.observations.len();
        for (i, o) in observations.iter().enumerate() {
            solver::validate(base + i, o)?;
        }
        self.weighted_observations += observations.iter().filter(|o| o.weight > 0.0).count();
        self.observations.extend_from_slice(observations);
        Ok(())
    }

    /// Re-solves with everything pushed so far.
    ///
    /// Starts from whichever of the previous estimate and the linearised
    /// initialiser has the lower cost (so the first update, or a previous
    /// estimate on the wrong mirror side, falls back to the initialiser), or
    /// from that start's mirror image across the tag path where that costs
    /// less still, then takes at most [`WARM_START_MAX_ITERATIONS`]
    /// Gauss-Newton steps.
    /// With a prior ([`Self::assign_marginalised`]) the cost is the new
    /// observations' and the prior's, the linearised initialiser sees the
    /// new ones only (and is skipped below three), and the path mirrored
    /// across is the line of every pass's tag positions.
    pub fn update(&mut self) -> AnchorOutcome {
        let n = self.total_weighted();
        if n < 3 {
            return AnchorOutcome::TooFewObservations { weighted_observations: n };
        }
        let obs = &self.observations[self.record..];
        let prior = self.prior.as_ref();
        let cost = |at: Vector2<f64>| solver::cost_with(obs, prior, at);
        let fresh = if prior.is_none() || self.weighted_observations >= 3 {
            init::initial_point(obs, self.options.max_condition_number())
        } else {
            Initial::Degenerate { reciprocal_condition: 0.0 }
        };
        // The start, and its cost where the choice already computed it.
        let (start_m, start_cost) = match (self.warm_start_m, fresh) {
            (Some(warm), Initial::Point(fresh)) => {
                let (warm_cost, fresh_cost) = (cost(warm), cost(fresh));
                if warm_cost <= fresh_cost { (warm, Some(warm_cost)) } else { (fresh, Some(fresh_cost)) }
            }
            (Some(warm), Initial::Degenerate { .. }) => (warm, None),
            (None, Initial::Point(fresh)) => (fresh, None),
            (None, Initial::Degenerate { reciprocal_condition }) => match prior {
                Some(prior) => (Vector2::from(prior.least.position_m), None),
                None => return AnchorOutcome::IllConditioned { reciprocal_condition },
            },
        };
        // A fit that settled on one side of a straight stretch of the pass
        // stays there as the pass goes on, even once the path's bends or the
        // slant geometry say the other side fits better: the mirror image
        // across the pass is tried too, and the cheaper start kept.
        let start_m = match self.path_line().and_then(|line| line.mirror(start_m)) {
            Some(mirror) if cost(mirror) < start_cost.unwrap_or_else(|| cost(start_m)) => mirror,
            _ => start_m,
        };
        let max_iterations = WARM_START_MAX_ITERATIONS.min(self.options.max_iterations());
        let mut refined = solver::refine_robust(
            &self.observations,
            prior.map(|p| (p, self.record)),
            start_m,
            n,
            &self.options,
            max_iterations,
            &mut self.scratch,
            solver::Reweighting::Once,
        );
        if let Some(prior) = self.prior
            && !prior.trusts(refined.last_m)
            && let all_weighted = self.weighted_observations + init::weighted(&self.observations[..self.record]).count()
            && all_weighted >= 3
        {
            // Further from where the prior was expanded than its quadratic
            // is trusted: every pass's ranges (the record's and the new)
            // solved together, as without a prior, and the record expanded
            // again where that ends.
            refined = solver::refine_robust(
                &self.observations,
                None,
                start_m,
                all_weighted,
                &self.options,
                max_iterations,
                &mut self.scratch,
                solver::Reweighting::Once,
            );
            self.reexpanded += 1;
            let at = refined.last_m;
            // The scales as that solve's reweighting took them: over every
            // pass's ranges for the weights, over the record for the prior's own.
            let all_m = self.scratch.residual_scale(&self.observations, at);
            if let Some((least, mirror)) = self.record_modes(&prior, at, all_m) {
                self.prior = Some(PassPrior { least, mirror, ..prior });
            }
        }
        self.warm_start_m = Some(refined.last_m);
        refined.outcome
    }

    /// How many updates solved every pass's ranges together, the estimate
    /// having left the prior's trust radius ([`PassPrior::trust_m`]).
    pub fn reexpanded(&self) -> u64 {
        self.reexpanded
    }

    /// The record's cost expanded about `at` and its mirror image across
    /// the record's path, its weights scaled to the prior's whole weight
    /// (a record thinned from more ranges), under a robust loss with the
    /// residual scale `scale_m`.
    fn record_modes(
        &self,
        prior: &PassPrior,
        at: Vector2<f64>,
        scale_m: Option<f64>,
    ) -> Option<(PriorMode, Option<PriorMode>)> {
        let record = &self.observations[..self.record];
        let kept: f64 = init::weighted(record).map(|o| o.weight).sum();
        if kept <= 0.0 {
            return None;
        }
        let scale = prior.weight_sum / kept;
        let robust = self.robust_scale_m(scale_m);
        let min_rcond = 1.0 / self.options.max_condition_number();
        let mode = |point| expand(record, None, point, robust, self.options.loss(), scale, min_rcond, true);
        let least = mode(at)?;
        let mirror = init::path_line(record).and_then(|l| l.mirror(at)).and_then(mode);
        Some((least, mirror))
    }

    /// The scale robust weights take from a residual scale `scale_m`, at
    /// least [`solver::MIN_ROBUST_SCALE_M`]; `None` under a squared loss.
    fn robust_scale_m(&self, scale_m: Option<f64>) -> Option<f64> {
        (self.options.loss() != Loss::Squared).then_some(scale_m?.max(solver::MIN_ROBUST_SCALE_M))
    }

    /// How far the stored ranges are from the last estimate: 1.4826 x the
    /// median absolute residual over the weighted observations (the noise sd
    /// of Gaussian ranges, blind to a minority of outliers), metres. `None`
    /// before a first update. Allocates nothing within the capacity.
    ///
    /// With a prior, over the kept record of its ranges and the new ones
    /// (a median no summary gives): one pass over them.
    pub fn residual_scale_m(&mut self) -> Option<f64> {
        let at = self.warm_start_m?;
        self.scratch.residual_scale(&self.observations, at)
    }

    /// How much worse the last estimate's mirror image across the tag path
    /// fits the stored ranges, in units of their own noise: the rise in
    /// weighted squared cost from the estimate to its mirror, over the
    /// estimate's cost per degree of freedom (a chi-square difference).
    /// Near 0 the ranges cannot tell the two sides of a straight pass
    /// apart; a bend in the path or a second pass makes it large. The noise
    /// is taken as at least [`MIRROR_NOISE_FLOOR_M`], so that ranges the
    /// estimate fits to rounding error do not make a rounding-sized rise
    /// look decisive. `None` before a first update or with too few
    /// observations.
    pub fn mirror_delta_chi2(&self) -> Option<f64> {
        self.mirror_test().map(|t| t.delta_chi2)
    }

    /// [`Self::mirror_delta_chi2`] with how far the mirror image lies from
    /// the estimate (twice the estimate's distance from the path's line).
    ///
    /// With a prior the costs are the new observations' and the prior's,
    /// the line is every pass's, and the noise is over every pass's
    /// observations.
    pub fn mirror_test(&self) -> Option<MirrorTest> {
        let at = self.warm_start_m?;
        let n = self.total_weighted();
        if n < 3 {
            return None;
        }
        let line = self.path_line()?;
        let mirror = line.mirror(at)?;
        let (obs, prior) = (self.live(), self.prior.as_ref());
        let fit = solver::cost_with(obs, prior, at);
        let rise = solver::cost_with(obs, prior, mirror) - fit;
        let weight_sum = init::weighted(obs).map(|o| o.weight).sum::<f64>() + prior.map_or(0.0, |p| p.weight_sum);
        let mean_weight = weight_sum / n as f64;
        let per_dof = (fit / (n - 2) as f64).max(MIRROR_NOISE_FLOOR_M * MIRROR_NOISE_FLOOR_M * mean_weight);
        (per_dof > 0.0).then(|| MirrorTest {
            delta_chi2: rise / per_dof,
            flip_m: (mirror - at).norm(),
            along_m: line.along_rms_m,
            across_m: line.across_rms_m,
        })
    }

    /// Forgets all observations and the estimate (a new anchor took the
    /// slot), keeping the storage.
    pub fn reset(&mut self) {
        self.observations.clear();
        self.weighted_observations = 0;
        self.prior = None;
        self.record = 0;
        self.warm_start_m = None;
    }

    /// The observations pushed so far: the record of the passes let go
    /// ([`Self::record`]) first, then those solved.
    pub fn observations(&self) -> &[RangeObservation] {
        &self.observations
    }

    /// How many leading [`Self::observations`] the prior stands for: kept
    /// as the record of where the cone was ranged from, not solved.
    pub fn record(&self) -> usize {
        self.record
    }

    /// The passes let go, if any ([`Self::assign_marginalised`]).
    pub fn prior(&self) -> Option<&PassPrior> {
        self.prior.as_ref()
    }

    /// Observations the estimate rests on: those solved and those the
    /// prior stands for (all of them, not the record's sample).
    pub fn observation_count(&self) -> usize {
        self.observations.len() - self.record + self.prior.map_or(0, |p| p.observations)
    }

    /// The observations solved: those after the record.
    fn live(&self) -> &[RangeObservation] {
        &self.observations[self.record..]
    }

    /// Weighted observations solved and those the prior stands for.
    fn total_weighted(&self) -> usize {
        self.weighted_observations + self.prior.map_or(0, |p| p.weighted_observations)
    }

    /// The tag path's line over every pass: the observations' own, or with
    /// a prior the line of their moments and the prior's.
    fn path_line(&self) -> Option<PathLine> {
        match &self.prior {
            None => init::path_line(&self.observations),
            Some(prior) => PathMoments::of(self.live()).plus(&prior.path).line(),
        }
    }

    /// The observations and the prior so far as one prior, expanded about
    /// the last estimate and about its mirror image across the path, each
    /// taken as a low point (its gradient left out); under a robust loss
    /// with the weights the solve gives the observations there.
    ///
    /// Not a Newton step to the quadratic's own least point: along a
    /// direction the pass hardly fixes (across a straight pass by a cone
    /// near its line, where the cost is quartic, not quadratic) a small
    /// gradient, such as a robust reweighting leaves at a fix, sends that
    /// point metres away, and the next pass would be drawn there.
    /// `None` before a first estimate, with too few observations, or where
    /// the information does not fix the cone
    /// ([`SolverOptions::max_condition_number`]).
    pub fn marginalised(&mut self, trust_m: f64) -> Option<PassPrior> {
        let at = self.warm_start_m?;
        let n = self.total_weighted();
        if n < 3 {
            return None;
        }
        let scale_m = self.residual_scale_m();
        let robust = self.robust_scale_m(scale_m);
        let (obs, prior, loss) = (self.live(), self.prior.as_ref(), self.options.loss());
        let min_rcond = 1.0 / self.options.max_condition_number();
        let mode = |point| expand(obs, prior, point, robust, loss, 1.0, min_rcond, false);
        let least = mode(at)?;
        let mirror = self.path_line().and_then(|l| l.mirror(at)).and_then(mode);
        let live_path = PathMoments::of(obs);
        let live_weight: f64 = init::weighted(obs).map(|o| o.weight).sum();
        let merged = PassPrior {
            least,
            mirror,
            trust_m,
            weighted_observations: n,
            observations: self.observation_count(),
            weight_sum: live_weight + prior.map_or(0.0, |p| p.weight_sum),
            path: prior.map_or(live_path, |p| live_path.plus(&p.path)),
        };
        merged.is_valid().then_some(merged)
    }

    /// Become `other` let go: its observations and prior as one prior
    /// ([`Self::marginalised`]), with at most `at_most` of its observations
    /// kept as the record ([`Self::assign_thinned`]'s choice), and its warm
    /// start; the prior trusted within `trust_m` of where it was expanded
    /// ([`PassPrior::trust_m`]). Where `other` makes no prior, its
    /// observations are kept to be solved as they are
    /// ([`Self::assign_thinned`]). Allocates nothing within this anchor's
    /// capacity and `other`'s scratch.
    pub fn assign_marginalised(&mut self, other: &mut Self, at_most: usize, trust_m: f64) {
        let prior = other.marginalised(trust_m);
        self.assign_thinned(other, at_most);
        if let Some(prior) = prior {
            self.prior = Some(prior);
            self.record = self.observations.len();
            self.weighted_observations = 0;
        }
    }

    /// This anchor with `prior` in place of its first `record`
    /// observations (a saved [`Self::prior`] and [`Self::record`]).
    pub fn with_prior(mut self, prior: PassPrior, record: usize) -> Result<Self, PriorError> {
        if record > self.observations.len() {
            return Err(PriorError::Record { record, observations: self.observations.len() });
        }
        if !prior.is_valid() {
            return Err(PriorError::Invalid);
        }
        self.weighted_observations = init::weighted(&self.observations[record..]).count();
        self.prior = Some(prior);
        self.record = record;
        Ok(self)
    }

    /// Where the last update ended: the next update's warm start.
    pub fn warm_start_m(&self) -> Option<[f64; 2]> {
        self.warm_start_m.map(|p| [p.x, p.y])
    }

    /// An anchor as [`Self::observations`] and [`Self::warm_start_m`] give
    /// it (a saved state): its next update is the one the saved anchor
    /// would have made. Refuses an observation the solver would have.
    pub fn restore(
        capacity: usize,
        options: SolverOptions,
        observations: &[RangeObservation],
        warm_start_m: Option<[f64; 2]>,
    ) -> Result<Self, LocaliseError> {
        let mut anchor = Self::with_capacity(capacity.max(observations.len()), options);
        anchor.extend(observations)?;
        anchor.warm_start_m = warm_start_m.map(|[x, y]| Vector2::new(x, y));
        Ok(anchor)
    }

    /// How it solves.
    pub fn options(&self) -> SolverOptions {
        self.options
    }

    /// Observations that fit without reallocating.
    pub fn capacity(&self) -> usize {
        self.observations.capacity()
    }

    /// An empty anchor to keep observations in, not to solve with: room
    /// for `capacity` of them, its memory written now so that filling it
    /// later takes no new pages (a store allocated whole at start), and no
    /// solver scratch (an update on it allocates what it lacks).
    pub fn store(capacity: usize, options: SolverOptions) -> Self {
        let empty = RangeObservation { tag_m: [0.0; 2], range_m: 0.0, height_m: 0.0, weight: 0.0 };
        let mut observations = vec![empty; capacity];
        std::hint::black_box(&mut observations);
        Self::holding(observations, options, solver::Scratch::with_capacity(0))
    }

    /// Become `other` with at most `at_most` of its observations, taken
    /// evenly over them where it has more (first and last kept, weights as
    /// they were), its prior, and its warm start. The record is the kept
    /// observations that were `other`'s record.
    pub fn assign_thinned(&mut self, other: &Self, at_most: usize) {
        let n = other.observations.len();
        self.observations.clear();
        if n <= at_most || at_most < 2 {
            self.observations.extend(other.observations.iter().take(at_most));
            self.record = other.record.min(self.observations.len());
        } else {
            let index = |k: usize| k * (n - 1) / (at_most - 1);
            self.observations.extend((0..at_most).map(|k| other.observations[index(k)]));
            self.record = (0..at_most).take_while(|&k| index(k) < other.record).count();
        }
        self.prior = other.prior;
        self.weighted_observations = init::weighted(&self.observations[self.record..]).count();
        self.warm_start_m = other.warm_start_m;
        self.options = other.options;
    }

    /// Become `other` (all its observations and its warm start), in this
    /// anchor's storage: what an anchor kept in a [`Self::store`] resumes into.
    pub fn assign(&mut self, other: &Self) {
        self.assign_thinned(other, usize::MAX);
    }
}

/// The cost of `obs` (and `prior`) about `point` as a [`PriorMode`]: the
/// Gauss-Newton information and the cost there, and `with_gradient` its
/// gradient (else 0: `point` taken as the low point it is meant to be),
/// weights scaled by `scale` and, with a robust `scale_m`, by the loss's
/// weight of each residual. `None` where the information is conditioned
/// worse than `min_rcond` or a number is not finite.
#[allow(clippy::too_many_arguments)]
fn expand(
    obs: &[RangeObservation],
    prior: Option<&PassPrior>,
    point: Vector2<f64>,
    robust: Option<f64>,
    loss: Loss,
    scale: f64,
    min_rcond: f64,
    with_gradient: bool,
) -> Option<PriorMode> {
    let mut ne = solver::NormalEquations { jtwj: Matrix2::zeros(), jtwr: Vector2::zeros(), cost: 0.0 };
    for o in init::weighted(obs) {
        let (r, j) = solver::residual(o, point);
        let w = scale * o.weight * robust.map_or(1.0, |s| loss.weight(r / s));
        ne.jtwj += w * j * j.transpose();
        ne.jtwr += w * r * j;
        ne.cost += w * r * r;
    }
    if let Some(prior) = prior {
        prior.add_to(point, &mut ne);
    }
    if init::reciprocal_condition2(&ne.jtwj) < min_rcond {
        return None;
    }
    let h = 0.5 * (ne.jtwj + ne.jtwj.transpose());
    let m = PriorMode {
        position_m: [point.x, point.y],
        gradient: if with_gradient { [ne.jtwr.x, ne.jtwr.y] } else { [0.0; 2] },
        information: [[h[(0, 0)], h[(0, 1)]], [h[(1, 0)], h[(1, 1)]]],
        cost: ne.cost,
    };
    let numbers = m.position_m.iter().chain(&m.gradient).chain(m.information.iter().flatten());
    numbers.chain([&m.cost]).all(|v| v.is_finite()).then_some(m)
}

/// Why a saved prior cannot be an anchor's ([`OnlineAnchor::with_prior`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PriorError {
    /// The record is longer than the observations.
    #[error("a record of {record} observations, but only {observations} are kept")]
    Record {
        /// The record's length saved.
        record: usize,
        /// The observations saved.
        observations: usize,
    },
    /// A number no pass leaves (not finite, negative, or information that
    /// is not symmetric positive semi-definite).
    #[error("a prior with numbers no pass leaves (not finite, negative or not positive semi-definite)")]
    Invalid,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{SolveStatus, localise_anchor};

    /// A curving pass with deterministic, bounded pseudo-noise on the ranges.
    fn pass(anchor_m: [f64; 2], n: usize) -> Vec<RangeObservation> {
        (0..n)
            .map(|t| {
                let s = t as f64 / n as f64;
                let tag_m = [-40.0 + 80.0 * s, 8.0 * (3.0 * s).sin()];
                let wobble = 0.3 * (1.7 * t as f64).sin() * (0.31 * t as f64).cos();
                let range_m = (tag_m[0] - anchor_m[0]).hypot(tag_m[1] - anchor_m[1]) + wobble;
                // Every seventh bin is masked, as an outage would be.
                let weight = if t % 7 == 3 { 0.0 } else { 1.0 };
                RangeObservation { tag_m, range_m, height_m: 0.0, weight }
            })
            .collect()
    }

    /// Every observation pushed and solved in turn: the anchor and its last outcome.
    fn one_bin_at_a_time(obs: &[RangeObservation], opts: SolverOptions) -> (OnlineAnchor, AnchorOutcome) {
        let mut online = OnlineAnchor::with_capacity(obs.len(), opts);
        let mut last = online.update();
        for o in obs {
            online.push(*o).unwrap();
            last = online.update();
        }
        (online, last)
    }

    #[test]
    fn incremental_updates_reach_the_batch_minimum() {
        let opts = SolverOptions::default();
        for anchor in [[5.0, 12.0], [-20.0, -6.0], [33.0, 3.0]] {
            let obs = pass(anchor, 250);
            let batch = localise_anchor(&obs, &opts).unwrap();
            let (_, last) = one_bin_at_a_time(&obs, opts);
            let (b, o) = (batch.fit().unwrap(), last.fit().unwrap());
            assert_eq!(last.status(), SolveStatus::Converged);
            let gap_m = (b.position_m[0] - o.position_m[0]).hypot(b.position_m[1] - o.position_m[1]);
            assert!(gap_m < 1e-6, "anchor {anchor:?}: online {o:?} vs batch {b:?}");
            assert!((b.cost - o.cost).abs() <= 1e-9 * b.cost);
        }
    }

    #[test]
    fn robust_updates_reach_the_robust_batch_minimum() {
        let opts = SolverOptions::default().with_loss(Loss::Huber);
        let mut obs = pass([5.0, 12.0], 400);
        for o in obs.iter_mut().step_by(6) {
            o.range_m += 3.0;
        }
        let batch = localise_anchor(&obs, &opts).unwrap();
        let (mut online, mut last) = one_bin_at_a_time(&obs, opts);
        // A few more updates without new data carry the reweighting on.
        for _ in 0..20 {
            last = online.update();
        }
        let (b, o) = (batch.fit().unwrap(), last.fit().unwrap());
        let gap_m = (b.position_m[0] - o.position_m[0]).hypot(b.position_m[1] - o.position_m[1]);
        assert!(gap_m < 1e-3, "online {o:?} vs batch {b:?}");
        let squared = localise_anchor(&obs, &SolverOptions::default()).unwrap();
        let ls = squared.position_m().unwrap();
        let err = |p: [f64; 2]| (p[0] - 5.0).hypot(p[1] - 12.0);
        assert!(err(o.position_m) < err(ls), "robust {:?} vs least squares {ls:?}", o.position_m);
    }

    #[test]
    fn updates_do_not_reallocate_within_capacity() {
        let obs = pass([5.0, 12.0], 100);
        let mut online = OnlineAnchor::with_capacity(100, SolverOptions::default());
        let before = online.observations.as_ptr();
        for chunk in obs.chunks(10) {
            online.extend(chunk).unwrap();
            online.update();
        }
        assert_eq!(online.observations.as_ptr(), before);
        assert_eq!(online.capacity(), 100);
    }

    #[test]
    fn a_straight_pass_cannot_tell_a_cone_from_its_mirror_and_a_bend_can() {
        let noisy = |obs: &mut Vec<RangeObservation>| {
            for (t, o) in obs.iter_mut().enumerate() {
                o.range_m += 0.05 * (1.7 * t as f64).sin();
            }
        };
        let truth = [5.0, 12.0];
        let mut curved = pass(truth, 250);
        noisy(&mut curved);
        let (bent, _) = one_bin_at_a_time(&curved, SolverOptions::default());
        let bent = bent.mirror_delta_chi2().unwrap();
        let mut straight: Vec<RangeObservation> = (0..250)
            .map(|t| {
                let tag_m = [-40.0 + 0.32 * t as f64, 0.0];
                let range_m = (tag_m[0] - truth[0]).hypot(tag_m[1] - truth[1]);
                RangeObservation { tag_m, range_m, height_m: 0.0, weight: 1.0 }
            })
            .collect();
        noisy(&mut straight);
        let (line, _) = one_bin_at_a_time(&straight, SolverOptions::default());
        let line = line.mirror_delta_chi2().unwrap();
        assert!(bent > 1000.0 && line.abs() < 1.0, "bent {bent}, straight {line}");
        assert_eq!(OnlineAnchor::with_capacity(4, SolverOptions::default()).mirror_delta_chi2(), None);
        // Exact ranges on the line: a rounding-sized rise over a rounding-sized fit is no evidence.
        for o in &mut straight {
            o.range_m = (o.tag_m[0] - truth[0]).hypot(o.tag_m[1] - truth[1]);
        }
        let (exact, _) = one_bin_at_a_time(&straight, SolverOptions::default());
        let exact = exact.mirror_delta_chi2().unwrap();
        assert!(exact.abs() < 1e-6, "exact straight {exact}");
    }

    #[test]
    fn the_residual_scale_is_the_noise_of_the_ranges() {
        let truth = [3.0, 4.0];
        let mut exact = pass(truth, 200);
        for o in &mut exact {
            o.range_m = (o.tag_m[0] - truth[0]).hypot(o.tag_m[1] - truth[1]);
        }
        let (mut anchor, _) = one_bin_at_a_time(&exact, SolverOptions::default());
        assert!(anchor.residual_scale_m().unwrap() < 1e-6);
        // Alternating +-5 cm: a median absolute residual of about 5 cm, whatever 10 % of outliers do.
        for (i, o) in exact.iter_mut().enumerate() {
            o.range_m += if i % 10 == 0 {
                3.0
            } else if i % 2 == 0 {
                0.05
            } else {
                -0.05
            };
        }
        let (mut noisy, _) = one_bin_at_a_time(&exact, SolverOptions::default().with_loss(Loss::Huber));
        let scale = noisy.residual_scale_m().unwrap();
        assert!((0.05..0.1).contains(&scale), "{scale}");
        let mut fresh = OnlineAnchor::with_capacity(8, SolverOptions::default());
        assert_eq!(fresh.residual_scale_m(), None, "no estimate yet");
    }

    #[test]
    fn early_updates_report_too_few_and_reset_forgets() {
        let obs = pass([5.0, 12.0], 20);
        let mut online = OnlineAnchor::with_capacity(20, SolverOptions::default());
        online.push(obs[0]).unwrap();
        online.push(obs[1]).unwrap();
        assert_eq!(online.update(), AnchorOutcome::TooFewObservations { weighted_observations: 2 });
        online.extend(&obs[2..]).unwrap();
        assert!(online.update().position_m().is_some());
        online.reset();
        assert!(online.observations().is_empty());
        assert_eq!(online.update().status(), SolveStatus::TooFewObservations);
    }

    #[test]
    fn a_bad_bin_is_rejected_whole_with_its_index() {
        let mut obs = pass([5.0, 12.0], 10);
        let mut online = OnlineAnchor::with_capacity(20, SolverOptions::default());
        online.extend(&obs[..4]).unwrap();
        obs[6].range_m = f64::NAN;
        obs[6].weight = 1.0;
        assert_eq!(online.extend(&obs[4..]), Err(LocaliseError::NonFiniteObservation { index: 6, weight: 1.0 }));
        assert_eq!(online.observations().len(), 4);
    }

    #[test]
    fn a_thinned_copy_keeps_the_ends_and_an_even_share_between() {
        let obs: Vec<RangeObservation> = (0..1000)
            .map(|k| RangeObservation { tag_m: [k as f64, 0.0], range_m: 1.0, height_m: 0.0, weight: f64::from(k % 2) })
            .collect();
        let mut full = OnlineAnchor::with_capacity(1000, SolverOptions::default());
        full.extend(&obs).unwrap();
        let mut kept = OnlineAnchor::store(10, SolverOptions::default());
        assert_eq!((kept.capacity(), kept.observations().len()), (10, 0));
        kept.assign_thinned(&full, 10);
        let xs: Vec<f64> = kept.observations().iter().map(|o| o.tag_m[0]).collect();
        assert_eq!(xs, [0.0, 111.0, 222.0, 333.0, 444.0, 555.0, 666.0, 777.0, 888.0, 999.0]);
        assert_eq!(kept.capacity(), 10, "filled in its own storage");
        // Fewer than the limit: copied whole, weights as they were.
        kept.assign_thinned(&full, 2000);
        assert_eq!(kept.observations(), full.observations());
        assert_eq!(kept.update(), full.update());
    }

    /// A second pass after `first`, one bin at a time: solved with every
    /// observation (`full`), and with the first pass let go (a prior).
    fn second_pass(first: &[RangeObservation], second: &[RangeObservation], opts: SolverOptions) -> [OnlineAnchor; 2] {
        second_pass_trusting(first, second, opts, f64::INFINITY)
    }

    /// [`second_pass`] with the prior trusted within `trust_m`.
    fn second_pass_trusting(
        first: &[RangeObservation],
        second: &[RangeObservation],
        opts: SolverOptions,
        trust_m: f64,
    ) -> [OnlineAnchor; 2] {
        let (mut full, _) = one_bin_at_a_time(first, opts);
        full.observations.reserve(second.len());
        let mut gone = full.clone();
        let mut kept = OnlineAnchor::store(512, opts);
        kept.assign_marginalised(&mut gone, 512, trust_m);
        let mut resumed = OnlineAnchor::with_capacity(first.len() + second.len(), opts);
        resumed.assign(&kept);
        for o in second {
            full.push(*o).unwrap();
            full.update();
            resumed.push(*o).unwrap();
            resumed.update();
        }
        [full, resumed]
    }

    fn gap_m(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// `pass` driven back the other way, `shift_m` further north.
    fn back(anchor_m: [f64; 2], n: usize, shift_m: f64) -> Vec<RangeObservation> {
        let mut obs = pass([anchor_m[0], anchor_m[1] - shift_m], n);
        obs.reverse();
        for o in &mut obs {
            o.tag_m[1] += shift_m;
        }
        obs
    }

    #[test]
    fn a_second_pass_solved_with_the_first_let_go_lands_where_both_passes_do() {
        let truth = [5.0, 12.0];
        let (first, second) = (pass(truth, 250), back(truth, 250, 3.0));
        for opts in [SolverOptions::default(), SolverOptions::default().with_loss(Loss::Huber)] {
            let [mut full, mut resumed] = second_pass(&first, &second, opts);
            // What the resumed anchor solves: the second pass only, the first kept as its record.
            assert_eq!((resumed.record(), resumed.observations().len()), (250, 500));
            assert_eq!(resumed.observation_count(), 500);
            assert_eq!(resumed.prior().map(|p| (p.observations, p.weighted_observations)), Some((250, 214)));
            let (f, r) = (full.update(), resumed.update());
            let (f, r) = (f.fit().unwrap(), r.fit().unwrap());
            let gap = gap_m(f.position_m, r.position_m);
            assert!(gap < 0.01, "{opts:?}: {gap} m apart: full {f:?}, with the first pass let go {r:?}");
            assert_eq!(r.weighted_observations, f.weighted_observations);
            for (a, b) in f.covariance_m2.iter().flatten().zip(r.covariance_m2.iter().flatten()) {
                assert!((a - b).abs() <= 0.1 * f.covariance_m2[0][0].max(f.covariance_m2[1][1]), "{f:?} vs {r:?}");
            }
            let (fs, rs) = (full.residual_scale_m().unwrap(), resumed.residual_scale_m().unwrap());
            assert!((fs - rs).abs() < 0.25 * fs, "residual scale {fs} vs {rs}");
            let (fm, rm) = (full.mirror_delta_chi2().unwrap(), resumed.mirror_delta_chi2().unwrap());
            assert!(fm > 1000.0 && rm > 1000.0, "both tell the sides apart: {fm} vs {rm}");
        }
    }

    #[test]
    fn a_straight_pass_let_go_stays_two_sided_until_a_bend_tells_them_apart() {
        let truth = [5.0, 12.0];
        let straight = |n: usize, reverse: bool| -> Vec<RangeObservation> {
            let mut obs: Vec<RangeObservation> = (0..n)
                .map(|t| {
                    let tag_m = [-40.0 + 80.0 * t as f64 / n as f64, 0.0];
                    let range_m = (tag_m[0] - truth[0]).hypot(tag_m[1] - truth[1]) + 0.05 * (1.7 * t as f64).sin();
                    RangeObservation { tag_m, range_m, height_m: 0.0, weight: 1.0 }
                })
                .collect();
            if reverse {
                obs.reverse();
            }
            obs
        };
        let first = straight(250, false);
        // A second straight pass on the same line: still two-sided, as with every range kept.
        let [full, resumed] = second_pass(&first, &straight(250, true), SolverOptions::default());
        let prior = resumed.prior().expect("a prior");
        let mirror = prior.mirror.expect("a straight pass has a mirror low point");
        assert!(mirror.cost < 1.01 * prior.least.cost + 1e-6, "{prior:?}");
        assert!(gap_m(mirror.position_m, [prior.least.position_m[0], -prior.least.position_m[1]]) < 1e-6);
        let (f, r) = (full.mirror_delta_chi2().unwrap(), resumed.mirror_delta_chi2().unwrap());
        assert!(f.abs() < 1.0 && r.abs() < 1.0, "neither can tell: {f} vs {r}");
        // A bending second pass tells them apart, on the same side as every range kept.
        let [full, resumed] = second_pass(&first, &back(truth, 250, 3.0), SolverOptions::default());
        let (f, r) = (full.mirror_delta_chi2().unwrap(), resumed.mirror_delta_chi2().unwrap());
        assert!(f > 100.0 && r > 100.0, "both tell: {f} vs {r}");
        let (f, r) = (full.warm_start_m().unwrap(), resumed.warm_start_m().unwrap());
        assert!(gap_m(f, r) < 0.01 && gap_m(r, truth) < 0.05, "full {f:?}, resumed {r:?}, truth {truth:?}");
    }

    #[test]
    fn a_prior_gives_way_to_every_range_where_the_estimate_leaves_its_trust() {
        // A straight pass by a cone near its line; between the passes the
        // crew moved the cone 2 m, and the way back is a lane over.
        let lane = |truth: [f64; 2], y: f64, reverse: bool| -> Vec<RangeObservation> {
            let mut obs: Vec<RangeObservation> = (0..40)
                .map(|t| {
                    let tag_m = [-45.0 + 90.0 * f64::from(t) / 39.0, y];
                    let d = (tag_m[0] - truth[0]).hypot(tag_m[1] - truth[1]).hypot(0.7);
                    let range_m = d + 0.1 * (1.7 * f64::from(t)).sin();
                    RangeObservation { tag_m, range_m, height_m: 0.7, weight: 1.0 }
                })
                .collect();
            if reverse {
                obs.reverse();
            }
            obs
        };
        let (first, second) = (lane([5.0, 2.0], 0.0, false), lane([6.6, 3.2], 3.5, true));
        for opts in [SolverOptions::default(), SolverOptions::default().with_loss(Loss::Huber)] {
            let [full, trusted] = second_pass_trusting(&first, &second, opts, 0.5);
            let [_, everywhere] = second_pass_trusting(&first, &second, opts, f64::INFINITY);
            let (f, t) = (full.warm_start_m().unwrap(), trusted.warm_start_m().unwrap());
            assert!(trusted.reexpanded() > 0, "{opts:?}: the estimate left the trust radius");
            assert_eq!(everywhere.reexpanded(), 0);
            assert!(gap_m(f, t) < 0.05, "{opts:?}: trusted within 0.5 m {t:?}, every range solved {f:?}");
            assert!(gap_m(t, [5.0, 2.0]) > 0.5, "{opts:?}: the second pass moved it: {t:?}");
            // Solved again, the prior is expanded again where the estimate went.
            let prior = trusted.prior().expect("still a prior");
            assert!(prior.trusts(Vector2::from(t)), "{opts:?}: {prior:?} at {t:?}");
        }
    }

    #[test]
    fn a_prior_is_taken_back_only_as_a_pass_could_leave_it() {
        let (mut first, _) = one_bin_at_a_time(&pass([5.0, 12.0], 100), SolverOptions::default());
        let prior = first.marginalised(f64::INFINITY).expect("a fix to expand about");
        let obs = first.observations().to_vec();
        let restored = OnlineAnchor::restore(200, SolverOptions::default(), &obs, first.warm_start_m()).unwrap();
        let mut back = restored.clone().with_prior(prior, 100).unwrap();
        assert_eq!((back.record(), back.observation_count()), (100, 100));
        // Nothing solved since: the fix the prior was expanded about.
        let again = back.update().position_m().unwrap();
        assert!(gap_m(again, first.warm_start_m().unwrap()) < 1e-6, "{again:?}");
        assert_eq!(
            restored.clone().with_prior(prior, 101).unwrap_err(),
            PriorError::Record { record: 101, observations: 100 }
        );
        let mut broken = prior;
        broken.least.information[0][1] = f64::NAN;
        assert_eq!(restored.clone().with_prior(broken, 100).unwrap_err(), PriorError::Invalid);
        let mut negative = prior;
        negative.least.information = [[1.0, 2.0], [2.0, 1.0]];
        assert_eq!(restored.with_prior(negative, 100).unwrap_err(), PriorError::Invalid);
        // No fix yet: nothing to expand about.
        assert!(OnlineAnchor::with_capacity(4, SolverOptions::default()).marginalised(1.0).is_none());
    }
}
