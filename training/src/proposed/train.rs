//! Two-stage training of the paper's network (section 3.2).
//!
//! * Stage 1, observed ranges only: `L_pred + lambda_obs L_obs`, where
//!   `L_pred` is the masked MSE of the predicted latents `hh_t` (made from
//!   steps before `t`) against the stop-gradient local features `h_t`, and
//!   `L_obs` the masked Huber loss of `d_hat` against `d_obs`.
//! * Stage 2, ground truth: the Huber loss of `d_hat` against `d_gt` weighted
//!   by `w = m [(1 - n) + alpha n]`, plus `lambda_pred L_pred`.
//!
//! Adam, seeded (weights and batch order from ChaCha8).
//! After every epoch the validation range MSE is measured; the stage-2 epoch
//! with the lowest one is kept. A non-finite loss stops training with the
//! stage, epoch and batch named, and no model is returned.

use std::time::Instant;

use burn::module::Module;
use burn::tensor::Device;
use denoisers::proposed::{EpochRecord, ProposedNet, TrainConfig};
use formats::dataset::Dataset;
use indicatif::ProgressBar;
use rand::seq::SliceRandom;

use super::checkpoint::{
    BEST_IOU_FILE, BEST_RANGE_FILE, Checkpoints, NET_FILE, OPTIM_FILE, PROGRESS_FILE, Progress, checkpoint_error,
    checkpoint_file, first_difference, remove_stale, save_net, write_atomically,
};
use super::{TrainError, Trainer, validate};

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
    let episodes = train.shape().episodes;
    if episodes == 0 {
        return Err(TrainError::EmptySplit { split: "train" });
    }
    if val.shape().episodes == 0 {
        return Err(TrainError::EmptySplit { split: "val" });
    }
    let plain = Device::flex();
    let mut trainer = Trainer::new(cfg);
    let fresh = trainer.net().ok_or(TrainError::NoStage2)?;
    let mut state = Progress { config: *cfg, history: Vec::new(), best_range: None, best_iou: None };
    let mut best_range_net: Option<ProposedNet> = None;
    let mut best_iou_net: Option<ProposedNet> = None;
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
            let load_best = |kind: &str, index: usize| -> Result<ProposedNet, TrainError> {
                let p = c.dir.join(checkpoint_file(kind, index));
                fresh.clone().try_load_file(&p).map_err(|e| checkpoint_error(&p, e))
            };
            best_range_net = saved.best_range.map(|(i, _)| load_best(BEST_RANGE_FILE, i)).transpose()?;
            best_iou_net = saved.best_iou.map(|(i, _)| load_best(BEST_IOU_FILE, i)).transpose()?;
            state = saved;
        }
    }
    let mut rng = formats::rng_for(cfg.seed, 0);
    let mut order: Vec<usize> = (0..episodes).collect();
    let batches = episodes.div_ceil(cfg.batch_episodes);
    let epochs = cfg.stage1_epochs + cfg.stage2_epochs;
    progress.set_length((epochs * batches) as u64);
    progress.set_position((state.history.len() * batches) as u64);
    for index in 0..epochs {
        let (stage, epoch) =
            if index < cfg.stage1_epochs { (1u8, index + 1) } else { (2u8, index + 1 - cfg.stage1_epochs) };
        // The same shuffles as an uninterrupted run, also after a resume.
        order.shuffle(&mut rng);
        if index < state.history.len() {
            continue;
        }
        if let Some(limit) = checkpoints.and_then(|c| c.stop_after_epochs)
            && index >= limit
        {
            return Err(TrainError::Paused { epochs_done: index });
        }
        let started = Instant::now();
        let mut loss_sum = 0.0f64;
        trainer.start_epoch(index);
        for (batch, chunk) in order.chunks(cfg.batch_episodes).enumerate() {
            let value = trainer.step(train, chunk, stage).map_err(|loss| TrainError::NonFiniteLoss {
                stage,
                epoch,
                batch,
                loss,
            })?;
            loss_sum += f64::from(value);
            progress.inc(1);
        }
        let train_secs = started.elapsed().as_secs_f64();
        let Some(frozen) = trainer.net() else { return Err(TrainError::NoStage2) };
        let (val_mse_m2, val_iou) = validate(&frozen, val, &plain)?;
        state.history.push(EpochRecord {
            stage,
            epoch,
            train_loss: loss_sum / batches as f64,
            val_mse_m2,
            val_iou,
            train_secs,
        });
        let at = state.history.len() - 1;
        progress.set_message(format!(
            "stage {stage} epoch {epoch}: val {val_mse_m2:.3} m^2, IoU {}",
            val_iou.map_or("-".into(), |v| format!("{v:.3}"))
        ));
        let mut improved = (false, false);
        if stage == 2 && val_mse_m2.is_finite() && state.best_range.is_none_or(|(_, b)| val_mse_m2 < b) {
            state.best_range = Some((at, val_mse_m2));
            best_range_net = Some(frozen.clone());
            improved.0 = true;
        }
        if stage == 2
            && let Some(iou) = val_iou
            && state.best_iou.is_none_or(|(_, b)| iou > b)
        {
            state.best_iou = Some((at, iou));
            best_iou_net = Some(frozen.clone());
            improved.1 = true;
        }
        if let Some(c) = checkpoints {
            let done = state.history.len();
            trainer.save(c.dir, done)?;
            for (better, net, kind) in
                [(improved.0, &best_range_net, BEST_RANGE_FILE), (improved.1, &best_iou_net, BEST_IOU_FILE)]
            {
                if let (true, Some(net)) = (better, net) {
                    save_net(net, &c.dir.join(checkpoint_file(kind, at)))?;
                }
            }
            let text = serde_json::to_string_pretty(&state).map_err(|e| checkpoint_error(c.dir, e))?;
            write_atomically(&c.dir.join(PROGRESS_FILE), &(text + "\n"))?;
            let keep: Vec<String> = [Some((NET_FILE, done)), Some((OPTIM_FILE, done))]
                .into_iter()
                .chain([
                    state.best_range.map(|(i, _)| (BEST_RANGE_FILE, i)),
                    state.best_iou.map(|(i, _)| (BEST_IOU_FILE, i)),
                ])
                .flatten()
                .map(|(kind, epoch)| checkpoint_file(kind, epoch))
                .collect();
            remove_stale(c.dir, &keep);
        }
    }
    let best_range = best_range_net.ok_or(TrainError::NoStage2)?;
    let best_iou = best_iou_net.unwrap_or_else(|| best_range.clone());
    Ok(Trained { best_range, best_iou, history: state.history })
}
