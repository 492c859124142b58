//! Two-stage training of the paper's network (section 3.2).
//!
//! * Stage 1, observed ranges only: `L_pred + lambda_obs L_obs`, where
//!   `L_pred` is the masked MSE of the predicted latents `hh_t` (made from
//!   steps before `t`) against the stop-gradient local features `h_t`, and
//!   `L_obs` the masked Huber loss of `d_hat` against `d_obs`.
//! * Stage 2, ground truth: the Huber loss of `d_hat` against `d_gt` weighted
//!   by `w = m [(1 - n) + alpha n]`, plus `lambda_pred L_pred`; a network
//!   with the uncertainty output adds the Gaussian negative log-likelihood of
//!   its (fixed) errors under its log-variances.
//!
//! Adam, seeded (weights and batch order from ChaCha8), its rate moved
//! within each stage by [`TrainConfig::lr_schedule`] (warm-up and cosine
//! decay by default). After every epoch the validation range MSE and IoU
//! are measured; the stage-2 epochs with the best of each are kept, and with
//! a [`TrainConfig::patience`] stage 2 ends once neither has improved for
//! that many epochs. A non-finite loss stops training with the
//! stage, epoch and batch named, and no model is returned.

use burn::module::Module;
use burn::tensor::Device;
use denoisers::proposed::{Diagnostics, EpochRecord, Pretext, TrainConfig};
use formats::dataset::Dataset;
use indicatif::ProgressBar;

use super::checkpoint::{
    BEST_IOU_FILE, BEST_RANGE_FILE, Checkpoints, NET_FILE, OPTIM_FILE, PROGRESS_FILE, Progress, checkpoint_error,
    checkpoint_file, first_difference, remove_stale, save_net, write_atomically,
};
use super::{TrainError, Trainer, validate};
use crate::fit::{Best, EpochAt, EpochEnd, Kept, Learner, Schedule, Scores, Start, StepAt, fit};
use crate::nets::ProposedNet;

/// What training returns: the two kept checkpoints and the record.
#[derive(Debug)]
pub struct Trained {
    /// The stage-2 epoch with the lowest validation range MSE.
    pub best_range: ProposedNet,
    /// The stage-2 epoch with the highest validation polygon IoU (the
    /// paper's choice); the best-range one when no epoch had a polygon.
    pub best_iou: ProposedNet,
    /// Every epoch, in order.
    pub history: Vec<EpochRecord>,
}

/// The paper's network's side of the shared loop ([`crate::fit`]): one Adam
/// step over the worker pool, validation by range MSE and polygon IoU, the
/// record and the checkpoints.
struct ProposedLearner<'a> {
    trainer: Trainer,
    train: &'a Dataset,
    val: &'a Dataset,
    plain: Device,
    checkpoints: Option<Checkpoints<'a>>,
    state: Progress,
    /// The last validation's stage-1 terms, for the epoch's record.
    diagnostics: Option<Diagnostics>,
}

impl Learner for ProposedLearner<'_> {
    type Model = ProposedNet;
    type Error = TrainError;

    fn start_epoch(&mut self, at: EpochAt) {
        self.trainer.start_epoch(at.index);
    }

    fn step(&mut self, at: StepAt, indices: &[usize]) -> Result<f32, TrainError> {
        let rate = self.trainer.config().learning_rate * self.trainer.config().lr_schedule.factor(at.step, at.steps);
        Ok(self.trainer.step(self.train, indices, at.epoch.stage, rate).unwrap_or_else(|loss| loss))
    }

    fn validate(&mut self, _at: EpochAt) -> Result<(ProposedNet, Scores), TrainError> {
        let frozen = self.trainer.net().ok_or(TrainError::NoStage2)?;
        let (mse_m2, iou) = validate(&frozen, self.trainer.config().model.pose_encoding, self.val, &self.plain)?;
        self.diagnostics = Some(super::validate::diagnose(&frozen, self.trainer.config(), self.val, &self.plain));
        Ok((frozen, Scores { mse_m2, iou }))
    }

    fn epoch_end(&mut self, end: &EpochEnd, best: &Best<ProposedNet>) -> Result<(), TrainError> {
        self.state.history.push(EpochRecord {
            stage: end.at.stage,
            epoch: end.at.epoch,
            train_loss: end.train_loss,
            val_mse_m2: end.scores.mse_m2,
            val_iou: end.scores.iou,
            train_secs: end.train_secs,
            diagnostics: self.diagnostics.take(),
        });
        self.state.best_range = best.mse.as_ref().map(|k| (k.index, k.score));
        self.state.best_iou = best.iou.as_ref().map(|k| (k.index, k.score));
        let Some(c) = self.checkpoints else { return Ok(()) };
        let done = self.state.history.len();
        self.trainer.save(c.dir, done)?;
        for (better, kept, kind) in
            [(end.best_mse, &best.mse, BEST_RANGE_FILE), (end.best_iou, &best.iou, BEST_IOU_FILE)]
        {
            if let (true, Some(kept)) = (better, kept) {
                save_net(&kept.model, &c.dir.join(checkpoint_file(kind, kept.index)))?;
            }
        }
        let text = serde_json::to_string_pretty(&self.state).map_err(|e| checkpoint_error(c.dir, e))?;
        write_atomically(&c.dir.join(PROGRESS_FILE), &(text + "\n"))?;
        let keep: Vec<String> = [Some((NET_FILE, done)), Some((OPTIM_FILE, done))]
            .into_iter()
            .chain([
                self.state.best_range.map(|(i, _)| (BEST_RANGE_FILE, i)),
                self.state.best_iou.map(|(i, _)| (BEST_IOU_FILE, i)),
            ])
            .flatten()
            .map(|(kind, epoch)| checkpoint_file(kind, epoch))
            .collect();
        remove_stale(c.dir, &keep);
        Ok(())
    }

    fn non_finite(&self, at: EpochAt, batch: usize, loss: f32) -> TrainError {
        TrainError::NonFiniteLoss { stage: at.stage, epoch: at.epoch, batch, loss }
    }

    fn paused(&self, epochs_done: usize) -> TrainError {
        TrainError::Paused { epochs_done }
    }
}

/// Train on `train`; validate on `val` after every epoch; keep the stage-2
/// epochs with the lowest validation MSE and the highest validation IoU.
pub fn train_proposed(
    train: &Dataset,
    val: &Dataset,
    cfg: &TrainConfig,
    checkpoints: Option<Checkpoints>,
    progress: &ProgressBar,
) -> Result<Trained, TrainError> {
    if cfg.stage2_epochs == 0 {
        return Err(TrainError::NoStage2);
    }
    if !(0.0..1.0).contains(&cfg.anchor_dropout) {
        return Err(TrainError::AnchorDropout(cfg.anchor_dropout));
    }
    cfg.lr_schedule.check().map_err(TrainError::Setting)?;
    let episodes = train.shape().episodes;
    if episodes == 0 {
        return Err(TrainError::EmptySplit { split: "train" });
    }
    if val.shape().episodes == 0 {
        return Err(TrainError::EmptySplit { split: "val" });
    }
    if let Pretext::Forecast { steps } = cfg.pretext
        && (steps == 0 || steps >= train.shape().steps)
    {
        return Err(TrainError::Setting(format!(
            "pretext forecast steps = {steps}: must be from 1 to the episodes' {} steps less one",
            train.shape().steps
        )));
    }
    let mut trainer = Trainer::new(cfg);
    let fresh = trainer.net().ok_or(TrainError::NoStage2)?;
    let mut state = Progress { config: *cfg, history: Vec::new(), best_range: None, best_iou: None };
    let mut start = Start { stop_after: checkpoints.and_then(|c| c.stop_after_epochs), ..Start::default() };
    if let Some(c) = checkpoints {
        std::fs::create_dir_all(c.dir).map_err(|e| checkpoint_error(c.dir, e))?;
        let path = c.dir.join(PROGRESS_FILE);
        if c.resume && path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| checkpoint_error(&path, e))?;
            let saved: Progress = serde_json::from_str(&text).map_err(|e| checkpoint_error(&path, e))?;
            if let Some((key, found, requested)) = first_difference(&saved.config, cfg) {
                return Err(TrainError::ResumeMismatch { path, key, found, requested });
            }
            trainer.load(c.dir, saved.history.len())?;
            let load_best = |kind: &str, (index, score): (usize, f64)| -> Result<Kept<ProposedNet>, TrainError> {
                let p = c.dir.join(checkpoint_file(kind, index));
                let model = fresh.clone().try_load_file(&p).map_err(|e| checkpoint_error(&p, e))?;
                Ok(Kept { index, score, model })
            };
            start.best = Best {
                mse: saved.best_range.map(|k| load_best(BEST_RANGE_FILE, k)).transpose()?,
                iou: saved.best_iou.map(|k| load_best(BEST_IOU_FILE, k)).transpose()?,
            };
            start.done = saved.history.len();
            state = saved;
        }
    }
    let mut learner =
        ProposedLearner { trainer, train, val, plain: Device::flex(), checkpoints, state, diagnostics: None };
    let stages = [cfg.stage1_epochs, cfg.stage2_epochs];
    let schedule = Schedule { stages: &stages, samples: episodes, batch: cfg.batch_episodes, patience: cfg.patience };
    let best = fit(&mut learner, schedule, &mut formats::rng_for(cfg.seed, 0), start, progress)?;
    let best_range = best.mse.ok_or(TrainError::NoStage2)?.model;
    let best_iou = best.iou.map_or_else(|| best_range.clone(), |k| k.model);
    Ok(Trained { best_range, best_iou, history: learner.state.history })
}
