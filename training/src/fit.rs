//! The one epoch loop that every learned denoiser trains with: the MLP
//! baselines ([`crate::mlp`]) and the paper's network ([`crate::proposed`]).
//!
//! The loop owns what is the same for both: the stages and their epochs, one
//! seeded shuffle of the samples per epoch (drawn also for epochs a resumed
//! run skips, so a resume sees the same batches), the batches, the progress
//! bar, the non-finite-loss stop, validation after every epoch, and keeping
//! the best epochs of the last stage (lowest validation MSE; highest
//! validation IoU where the learner measures one). A [`Learner`] supplies
//! one optimiser step, the validation and what to do at an epoch's end
//! (record it, write checkpoints).

use std::time::Instant;

use indicatif::ProgressBar;
use rand::seq::SliceRandom;

/// Where the loop is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpochAt {
    /// 0-based over all stages.
    pub index: usize,
    /// 1-based stage.
    pub stage: u8,
    /// 1-based epoch within the stage.
    pub epoch: usize,
}

/// Where the loop is within a stage, at one optimiser step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepAt {
    /// The epoch.
    pub epoch: EpochAt,
    /// 0-based step within the stage (over all its epochs).
    pub step: usize,
    /// Steps in the whole stage.
    pub steps: usize,
}

/// What validation measured after an epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scores {
    /// Masked range MSE on the validation split, square metres.
    pub mse_m2: f64,
    /// Mean polygon IoU on the validation split, where the learner maps it
    /// and there was a polygon.
    pub iou: Option<f64>,
}

/// A finished epoch, as the loop hands it to [`Learner::epoch_end`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochEnd {
    /// Which epoch.
    pub at: EpochAt,
    /// Mean of the batch losses.
    pub train_loss: f64,
    /// Validation after the epoch.
    pub scores: Scores,
    /// Wall time of the training pass, seconds.
    pub train_secs: f64,
    /// Wall time of the validation, seconds.
    pub val_secs: f64,
    /// This epoch is the new lowest-MSE one.
    pub best_mse: bool,
    /// This epoch is the new highest-IoU one.
    pub best_iou: bool,
}

/// A kept epoch: its index (0-based over all stages), its score, its model.
#[derive(Debug, Clone)]
pub struct Kept<M> {
    /// 0-based over all stages.
    pub index: usize,
    /// Validation MSE (square metres) or IoU.
    pub score: f64,
    /// The model after that epoch.
    pub model: M,
}

/// The best epochs of the last stage so far.
#[derive(Debug, Clone)]
pub struct Best<M> {
    /// Lowest validation MSE.
    pub mse: Option<Kept<M>>,
    /// Highest validation IoU.
    pub iou: Option<Kept<M>>,
}

impl<M> Default for Best<M> {
    fn default() -> Self {
        Self { mse: None, iou: None }
    }
}

/// How many epochs each stage runs, over how many samples, in batches of
/// how many.
#[derive(Debug, Clone, Copy)]
pub struct Schedule<'a> {
    /// Epochs per stage, in order; only the last stage's epochs are kept.
    pub stages: &'a [usize],
    /// Samples (rows or episodes) per epoch.
    pub samples: usize,
    /// Samples per optimiser step.
    pub batch: usize,
    /// End the last stage once this many epochs in a row have improved
    /// neither its best MSE nor its best IoU (`None`: every epoch runs).
    pub patience: Option<usize>,
}

impl Schedule<'_> {
    fn epochs(&self) -> usize {
        self.stages.iter().sum()
    }

    fn at(&self, index: usize) -> EpochAt {
        let mut first = 0;
        for (s, &n) in self.stages.iter().enumerate() {
            if index < first + n {
                return EpochAt { index, stage: s as u8 + 1, epoch: index - first + 1 };
            }
            first += n;
        }
        EpochAt { index, stage: self.stages.len() as u8, epoch: index + 1 - first }
    }

    /// Where step `batch` of epoch `at` is within its stage of `batches`-step epochs.
    fn step_at(&self, at: EpochAt, batch: usize, batches: usize) -> StepAt {
        let of = self.stages.get(usize::from(at.stage) - 1).copied().unwrap_or(0);
        StepAt { epoch: at, step: (at.epoch - 1) * batches + batch, steps: of * batches }
    }

    /// Whether epoch `index` of the last stage starts after `patience`
    /// epochs without a new best: the same answer on a resume, since it
    /// depends on the kept epochs only.
    fn stopped_early<M>(&self, at: EpochAt, best: &Best<M>) -> bool {
        let (Some(patience), true) = (self.patience, at.stage == self.stages.len() as u8) else { return false };
        let last = [best.mse.as_ref().map(|k| k.index), best.iou.as_ref().map(|k| k.index)].into_iter().flatten().max();
        last.is_some_and(|last| at.index > last + patience)
    }

    fn label(&self, at: EpochAt) -> String {
        let of = self.stages.get(usize::from(at.stage) - 1).copied().unwrap_or(0);
        if self.stages.len() == 1 {
            format!("epoch {}/{of}", at.epoch)
        } else {
            format!("stage {} epoch {}/{of}", at.stage, at.epoch)
        }
    }
}

/// Where a run starts: from scratch ([`Start::default`]) or after `done`
/// epochs of an earlier run with the best epochs it kept.
#[derive(Debug, Clone)]
pub struct Start<M> {
    /// Epochs already finished.
    pub done: usize,
    /// What they kept.
    pub best: Best<M>,
    /// Stop with [`Learner::paused`] once this many epochs are done.
    pub stop_after: Option<usize>,
}

impl<M> Default for Start<M> {
    fn default() -> Self {
        Self { done: 0, best: Best::default(), stop_after: None }
    }
}

/// One model's side of training.
pub trait Learner {
    /// The model validation freezes (no autodiff) and the loop keeps.
    type Model: Clone;
    /// Why training stopped.
    type Error;

    /// Called before the first step of every epoch that runs.
    fn start_epoch(&mut self, _at: EpochAt) {}

    /// One optimiser step on the samples `indices`: the loss before the
    /// step. A non-finite loss must leave the model as it was; the loop then
    /// stops with [`Learner::non_finite`].
    fn step(&mut self, at: StepAt, indices: &[usize]) -> Result<f32, Self::Error>;

    /// The current model without autodiff, and its validation scores.
    fn validate(&mut self, at: EpochAt) -> Result<(Self::Model, Scores), Self::Error>;

    /// After validation and the best-keeping: record the epoch, write
    /// checkpoints.
    fn epoch_end(&mut self, _end: &EpochEnd, _best: &Best<Self::Model>) -> Result<(), Self::Error> {
        Ok(())
    }

    /// The error for a non-finite loss at `batch` (0-based) of `at`.
    fn non_finite(&self, at: EpochAt, batch: usize, loss: f32) -> Self::Error;

    /// The error for a run stopped at [`Start::stop_after`].
    fn paused(&self, epochs_done: usize) -> Self::Error;
}

/// Run `schedule` on `learner` from `start`, shuffling with `rng`; returns
/// the best epochs of the last stage. `progress` advances once per batch
/// (its length is set here). With a patience, the last stage ends early
/// (a resume of a run that ended so runs nothing more).
pub fn fit<L: Learner>(
    learner: &mut L,
    schedule: Schedule<'_>,
    rng: &mut impl rand::Rng,
    start: Start<L::Model>,
    progress: &ProgressBar,
) -> Result<Best<L::Model>, L::Error> {
    let epochs = schedule.epochs();
    let last_stage = schedule.stages.len() as u8;
    let batches = schedule.samples.div_ceil(schedule.batch.max(1));
    progress.set_length((epochs * batches) as u64);
    progress.set_position((start.done.min(epochs) * batches) as u64);
    let mut best = start.best;
    let mut order: Vec<usize> = (0..schedule.samples).collect();
    for index in 0..epochs {
        let at = schedule.at(index);
        // The same shuffles as an uninterrupted run, also after a resume.
        order.shuffle(rng);
        if index < start.done {
            continue;
        }
        if schedule.stopped_early(at, &best) {
            progress.set_message(format!("{}: stopped early", schedule.label(at)));
            break;
        }
        if start.stop_after.is_some_and(|limit| index >= limit) {
            return Err(learner.paused(index));
        }
        let label = schedule.label(at);
        let started = Instant::now();
        learner.start_epoch(at);
        let mut loss_sum = 0.0f64;
        for (batch, indices) in order.chunks(schedule.batch.max(1)).enumerate() {
            let loss = learner.step(schedule.step_at(at, batch, batches), indices)?;
            if !loss.is_finite() {
                return Err(learner.non_finite(at, batch, loss));
            }
            loss_sum += f64::from(loss);
            progress.inc(1);
            if batch % 64 == 0 {
                progress.set_message(format!("{label}: loss {loss:.3}"));
            }
        }
        let train_secs = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let (model, scores) = learner.validate(at)?;
        let val_secs = started.elapsed().as_secs_f64();
        let keepable = at.stage == last_stage;
        let best_mse =
            keepable && scores.mse_m2.is_finite() && best.mse.as_ref().is_none_or(|k| scores.mse_m2 < k.score);
        let best_iou = keepable
            && scores.iou.is_some_and(|iou| iou.is_finite() && best.iou.as_ref().is_none_or(|k| iou > k.score));
        if best_mse {
            best.mse = Some(Kept { index, score: scores.mse_m2, model: model.clone() });
        }
        if let (true, Some(iou)) = (best_iou, scores.iou) {
            best.iou = Some(Kept { index, score: iou, model });
        }
        let end =
            EpochEnd { at, train_loss: loss_sum / batches as f64, scores, train_secs, val_secs, best_mse, best_iou };
        learner.epoch_end(&end, &best)?;
        progress.set_message(format!(
            "{label}: val {:.3} m^2{}",
            scores.mse_m2,
            scores.iou.map_or(String::new(), |v| format!(", IoU {v:.3}"))
        ));
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A learner whose "model" is the sum of the samples it stepped on;
    /// validation MSE falls then rises, IoU is the epoch index.
    struct Counting {
        seen: Vec<Vec<usize>>,
        mse: Vec<f64>,
        ends: Vec<EpochEnd>,
        nan_at: Option<(usize, usize)>,
        steps_in_epoch: usize,
        steps: Vec<StepAt>,
        /// IoU the same every epoch (only the first is a best).
        iou_flat: bool,
    }

    impl Learner for Counting {
        type Model = usize;
        type Error = String;
        fn start_epoch(&mut self, _at: EpochAt) {
            self.steps_in_epoch = 0;
            self.seen.push(Vec::new());
        }
        fn step(&mut self, at: StepAt, indices: &[usize]) -> Result<f32, String> {
            let batch = self.steps_in_epoch;
            self.steps_in_epoch += 1;
            self.steps.push(at);
            if self.nan_at == Some((at.epoch.index, batch)) {
                return Ok(f32::NAN);
            }
            self.seen.last_mut().ok_or("no epoch")?.extend_from_slice(indices);
            Ok(indices.len() as f32)
        }
        fn validate(&mut self, at: EpochAt) -> Result<(usize, Scores), String> {
            let iou = if self.iou_flat { 0.5 } else { at.index as f64 };
            Ok((at.index, Scores { mse_m2: self.mse[at.index], iou: Some(iou) }))
        }
        fn epoch_end(&mut self, end: &EpochEnd, _best: &Best<usize>) -> Result<(), String> {
            self.ends.push(*end);
            Ok(())
        }
        fn non_finite(&self, at: EpochAt, batch: usize, loss: f32) -> String {
            format!("stage {} epoch {} batch {batch}: {loss}", at.stage, at.epoch)
        }
        fn paused(&self, epochs_done: usize) -> String {
            format!("paused after {epochs_done}")
        }
    }

    fn counting(mse: &[f64]) -> Counting {
        Counting {
            seen: Vec::new(),
            mse: mse.to_vec(),
            ends: Vec::new(),
            nan_at: None,
            steps_in_epoch: 0,
            steps: Vec::new(),
            iou_flat: false,
        }
    }

    const SCHEDULE: Schedule<'static> = Schedule { stages: &[2, 3], samples: 7, batch: 3, patience: None };

    #[test]
    fn keeps_the_best_epochs_of_the_last_stage_only() {
        // Epoch 0 (stage 1) has the lowest MSE but is not keepable.
        let mut l = counting(&[0.1, 0.5, 0.4, 0.2, 0.3]);
        let best =
            fit(&mut l, SCHEDULE, &mut formats::rng_for(1, 0), Start::default(), &ProgressBar::hidden()).expect("fit");
        let mse = best.mse.expect("an MSE epoch");
        assert_eq!((mse.index, mse.model), (3, 3));
        assert_eq!(best.iou.expect("an IoU epoch").index, 4);
        let stages: Vec<(u8, usize)> = l.ends.iter().map(|e| (e.at.stage, e.at.epoch)).collect();
        assert_eq!(stages, [(1, 1), (1, 2), (2, 1), (2, 2), (2, 3)]);
        assert!(l.ends.iter().all(|e| (e.train_loss - 7.0 / 3.0).abs() < 1e-12), "mean batch loss");
        // Every epoch visits every sample once, in a new order.
        for epoch in &l.seen {
            let mut sorted = epoch.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..7).collect::<Vec<_>>());
        }
        assert_ne!(l.seen[0], l.seen[1]);
    }

    #[test]
    fn a_resumed_run_sees_the_same_batches_as_an_uninterrupted_one() {
        let mse = [0.5, 0.4, 0.3, 0.2, 0.1];
        let mut whole = counting(&mse);
        fit(&mut whole, SCHEDULE, &mut formats::rng_for(9, 0), Start::default(), &ProgressBar::hidden()).expect("fit");

        let mut first = counting(&mse);
        let paused = fit(
            &mut first,
            SCHEDULE,
            &mut formats::rng_for(9, 0),
            Start { stop_after: Some(3), ..Start::default() },
            &ProgressBar::hidden(),
        );
        assert_eq!(paused.expect_err("paused"), "paused after 3");
        let mut second = counting(&mse);
        let start = Start { done: 3, best: Best::default(), stop_after: None };
        fit(&mut second, SCHEDULE, &mut formats::rng_for(9, 0), start, &ProgressBar::hidden()).expect("resume");
        let resumed: Vec<Vec<usize>> = first.seen.into_iter().chain(second.seen).collect();
        assert_eq!(resumed, whole.seen);
    }

    #[test]
    fn a_non_finite_loss_stops_with_the_stage_epoch_and_batch() {
        let mut l = counting(&[0.5; 5]);
        l.nan_at = Some((3, 2));
        let err = fit(&mut l, SCHEDULE, &mut formats::rng_for(1, 0), Start::default(), &ProgressBar::hidden())
            .expect_err("NaN");
        assert_eq!(err, "stage 2 epoch 2 batch 2: NaN");
        assert_eq!(l.ends.len(), 3, "no epoch ends after the NaN");
    }

    #[test]
    fn steps_count_through_each_stage() {
        let mut l = counting(&[0.5; 5]);
        fit(&mut l, SCHEDULE, &mut formats::rng_for(1, 0), Start::default(), &ProgressBar::hidden()).expect("fit");
        let within: Vec<(u8, usize, usize)> = l.steps.iter().map(|s| (s.epoch.stage, s.step, s.steps)).collect();
        let stage1 = (0..6).map(|k| (1, k, 6));
        let stage2 = (0..9).map(|k| (2, k, 9));
        assert_eq!(within, stage1.chain(stage2).collect::<Vec<_>>());
    }

    #[test]
    fn patience_ends_the_last_stage_after_epochs_without_a_new_best() {
        // Stage 2 is epochs 2..8; its MSE is best at 3; IoU (the epoch index) improves every epoch.
        let schedule = Schedule { stages: &[2, 6], samples: 7, batch: 3, patience: Some(2) };
        let mse = [0.1, 0.1, 0.5, 0.2, 0.3, 0.4, 0.5, 0.6];
        let mut l = counting(&mse);
        fit(&mut l, schedule, &mut formats::rng_for(1, 0), Start::default(), &ProgressBar::hidden()).expect("fit");
        assert_eq!(l.ends.len(), 8, "IoU keeps improving: every epoch runs");

        let mut l = counting(&mse);
        l.iou_flat = true;
        let best =
            fit(&mut l, schedule, &mut formats::rng_for(1, 0), Start::default(), &ProgressBar::hidden()).expect("fit");
        // Best at 3 (MSE) and 2 (IoU): epochs 4 and 5 have no new best, 6 does not start.
        assert_eq!(l.ends.len(), 6);
        assert_eq!(best.mse.as_ref().map(|k| k.index), Some(3));
        // A resume of the stopped run runs nothing more.
        let mut again = counting(&mse);
        again.iou_flat = true;
        let start = Start { done: 6, best, stop_after: None };
        fit(&mut again, schedule, &mut formats::rng_for(1, 0), start, &ProgressBar::hidden()).expect("resume");
        assert!(again.ends.is_empty());
    }
}
