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

use nalgebra::Vector2;

use crate::init::{self, Initial};
use crate::options::{Loss, SolverOptions};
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
#[derive(Debug, Clone, Copy, PartialEq)]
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
    weighted_observations: usize,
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
        Self {
            observations: Vec::with_capacity(capacity),
            weighted_observations: 0,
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
    pub fn update(&mut self) -> AnchorOutcome {
        let n = self.weighted_observations;
        if n < 3 {
            return AnchorOutcome::TooFewObservations { weighted_observations: n };
        }
        let obs = &self.observations;
        // The start, and its cost where the choice already computed it.
        let (start_m, start_cost) =
            match (self.warm_start_m, init::initial_point(obs, self.options.max_condition_number())) {
                (Some(warm), Initial::Point(fresh)) => {
                    let (warm_cost, fresh_cost) = (solver::cost(obs, warm), solver::cost(obs, fresh));
                    if warm_cost <= fresh_cost { (warm, Some(warm_cost)) } else { (fresh, Some(fresh_cost)) }
                }
                (Some(warm), Initial::Degenerate { .. }) => (warm, None),
                (None, Initial::Point(fresh)) => (fresh, None),
                (None, Initial::Degenerate { reciprocal_condition }) => {
                    return AnchorOutcome::IllConditioned { reciprocal_condition };
                }
            };
        // A fit that settled on one side of a straight stretch of the pass
        // stays there as the pass goes on, even once the path's bends or the
        // slant geometry say the other side fits better: the mirror image
        // across the pass is tried too, and the cheaper start kept.
        let start_m = match init::mirror_across_path(obs, start_m) {
            Some(mirror) if solver::cost(obs, mirror) < start_cost.unwrap_or_else(|| solver::cost(obs, start_m)) => {
                mirror
            }
            _ => start_m,
        };
        let max_iterations = WARM_START_MAX_ITERATIONS.min(self.options.max_iterations());
        let refined = solver::refine_robust(
            obs,
            start_m,
            n,
            &self.options,
            max_iterations,
            &mut self.scratch,
            solver::Reweighting::Once,
        );
        self.warm_start_m = Some(refined.last_m);
        refined.outcome
    }

    /// How far the stored ranges are from the last estimate: 1.4826 x the
    /// median absolute residual over the weighted observations (the noise sd
    /// of Gaussian ranges, blind to a minority of outliers), metres. `None`
    /// before a first update. Allocates nothing within the capacity.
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
    pub fn mirror_test(&self) -> Option<MirrorTest> {
        let at = self.warm_start_m?;
        let n = self.weighted_observations;
        if n < 3 {
            return None;
        }
        let line = init::path_line(&self.observations)?;
        let mirror = line.mirror(at)?;
        let fit = solver::cost(&self.observations, at);
        let rise = solver::cost(&self.observations, mirror) - fit;
        let mean_weight = init::weighted(&self.observations).map(|o| o.weight).sum::<f64>() / n as f64;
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
        self.warm_start_m = None;
    }

    /// The observations pushed so far.
    pub fn observations(&self) -> &[RangeObservation] {
        &self.observations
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
        observations.clear();
        Self {
            observations,
            weighted_observations: 0,
            warm_start_m: None,
            options,
            scratch: solver::Scratch::with_capacity(0),
        }
    }

    /// Become `other` with at most `at_most` of its observations, taken
    /// evenly over them where it has more (first and last kept, weights as
    /// they were), and its warm start.
    pub fn assign_thinned(&mut self, other: &Self, at_most: usize) {
        let n = other.observations.len();
        self.observations.clear();
        if n <= at_most || at_most < 2 {
            self.observations.extend(other.observations.iter().take(at_most));
        } else {
            self.observations.extend((0..at_most).map(|k| other.observations[k * (n - 1) / (at_most - 1)]));
        }
        self.weighted_observations = self.observations.iter().filter(|o| o.weight > 0.0).count();
        self.warm_start_m = other.warm_start_m;
        self.options = other.options;
    }

    /// Become `other` (all its observations and its warm start), in this
    /// anchor's storage: what an anchor kept in a [`Self::store`] resumes into.
    pub fn assign(&mut self, other: &Self) {
        self.assign_thinned(other, usize::MAX);
    }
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
}
