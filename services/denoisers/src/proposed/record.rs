//! How a model was trained, recorded in its model directory: the training
//! settings (`config.json`) and one record per epoch (`history.json`).

use serde::{Deserialize, Serialize};

use super::ProposedConfig;

/// How to train.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The network.
    pub model: ProposedConfig,
    /// Epochs of stage 1 (0 skips pretraining: the "w/o pretraining" ablation).
    pub stage1_epochs: usize,
    /// Epochs of stage 2.
    pub stage2_epochs: usize,
    /// Episodes per Adam step.
    pub batch_episodes: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Weight of the observation Huber term in stage 1.
    pub lambda_obs: f32,
    /// Weight of the prediction term in stage 2 (the paper keeps 0).
    pub lambda_pred: f32,
    /// Weight of NLOS samples in the stage-2 loss, in (0, 1).
    pub alpha: f32,
    /// Huber transition, metres.
    pub huber_delta_m: f32,
    /// Threads that share each batch (data parallel, gradients summed).
    pub workers: usize,
    /// Seed of weights and batch order.
    pub seed: u64,
    /// Probability that each anchor of a training episode is removed for the
    /// whole episode, drawn afresh every epoch from `seed` (0: none, as in
    /// the paper). Teaches the set context to do with fewer anchors.
    #[serde(default)]
    pub anchor_dropout: f32,
    /// How the learning rate moves within each stage. Absent from the
    /// records of models trained before it existed: those ran at a constant
    /// rate, which is what the default reads back as.
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// What stage 1 learns to do (absent from older records: the paper's
    /// objective, which they were trained with).
    #[serde(default)]
    pub pretext: Pretext,
    /// Weight of the anti-collapse term in stage 1: the mean over feature
    /// dimensions of `max(0, 1 - std)` of the local features h_t over the
    /// batch's observed samples (VICReg's variance term). 0: none.
    #[serde(default)]
    pub lambda_var: f32,
    /// Early stopping: end stage 2 once this many epochs in a row have
    /// improved neither the validation MSE nor the validation IoU (`None`:
    /// run every epoch).
    #[serde(default)]
    pub patience: Option<usize>,
}

/// Stage 1's self-supervised objective, beside `L_pred`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Pretext {
    /// The paper's: the Huber loss of the denoised range against the
    /// observed one. The decoder adds its output to `d_obs`, so a zero
    /// output already minimises it, and `L_pred` against a stop-gradient
    /// target is minimised by features that collapse to a constant: stage 1
    /// then learns nothing (docs/results-notes.md).
    #[default]
    Reconstruct,
    /// Forecast each observed range `steps` steps ahead: from the stream's
    /// last range observed at least `steps` before, the latent that has
    /// consumed the steps up to then (with its set context), and the pose
    /// at the forecast step; the same decoder, residual on that earlier
    /// range instead of the current one (the same-step feature, if any,
    /// zeroed). Over a horizon in which the vehicle moves metres, only a
    /// network that knows where the anchor is can do it.
    Forecast {
        /// The horizon, in steps (at least 1).
        steps: usize,
    },
}

impl Pretext {
    /// The default of new trainings: half a second ahead at 50 Hz.
    pub const FORECAST: Self = Self::Forecast { steps: 25 };
}

/// The learning rate as a share of [`TrainConfig::learning_rate`] over one
/// stage, each stage on its own (stage 2 warms up afresh from the
/// pretrained network).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LrSchedule {
    /// The same rate throughout (how the paper's numbers were first reproduced).
    #[default]
    Constant,
    /// A linear warm-up over the stage's first `warmup_share` of steps, then
    /// a half cosine from the full rate down to `final_share` of it at the
    /// stage's last step.
    WarmupCosine {
        /// Share of the stage's steps spent warming up, in [0, 1).
        warmup_share: f64,
        /// The rate at the stage's end as a share of the full rate, in [0, 1].
        final_share: f64,
    },
}

impl LrSchedule {
    /// The default of new trainings: 5 % warm-up, down to 5 % of the rate.
    pub const WARMUP_COSINE: Self = Self::WarmupCosine { warmup_share: 0.05, final_share: 0.05 };

    /// The share of the full rate at step `step` (0-based) of a stage of
    /// `steps` steps: the first warm-up step already moves (1 / warm-up
    /// steps), the last step is at `final_share`.
    pub fn factor(&self, step: usize, steps: usize) -> f64 {
        match *self {
            Self::Constant => 1.0,
            Self::WarmupCosine { warmup_share, final_share } => {
                let steps = steps.max(1);
                let step = step.min(steps - 1);
                let warmup = ((warmup_share * steps as f64).ceil() as usize).min(steps - 1);
                if step < warmup {
                    return (step + 1) as f64 / warmup as f64;
                }
                let span = (steps - 1 - warmup).max(1) as f64;
                let q = (step - warmup) as f64 / span;
                final_share + (1.0 - final_share) * 0.5 * (1.0 + (std::f64::consts::PI * q).cos())
            }
        }
    }

    /// `Err` naming the bad value when a share is out of its range.
    pub fn check(&self) -> Result<(), String> {
        match *self {
            Self::Constant => Ok(()),
            Self::WarmupCosine { warmup_share, final_share } => {
                if !(0.0..1.0).contains(&warmup_share) {
                    return Err(format!("lr_schedule warmup_share = {warmup_share}: must be in [0, 1)"));
                }
                if !(0.0..=1.0).contains(&final_share) {
                    return Err(format!("lr_schedule final_share = {final_share}: must be in [0, 1]"));
                }
                Ok(())
            }
        }
    }
}

impl TrainConfig {
    /// Defaults for the small model.
    pub fn small() -> Self {
        Self {
            model: ProposedConfig::small(),
            stage1_epochs: 2,
            stage2_epochs: 6,
            batch_episodes: 16,
            learning_rate: 1e-3,
            lambda_obs: 1.0,
            lambda_pred: 0.0,
            alpha: 0.3,
            huber_delta_m: 1.0,
            workers: 2,
            seed: 0,
            anchor_dropout: 0.0,
            lr_schedule: LrSchedule::WARMUP_COSINE,
            // The paper's stage 1 until a full-size comparison says otherwise
            // (the forecast pretext is there to be compared against it).
            pretext: Pretext::Reconstruct,
            lambda_var: 0.0,
            patience: None,
        }
    }
}

/// One epoch's record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// 1 or 2.
    pub stage: u8,
    /// 1-based epoch within the stage.
    pub epoch: usize,
    /// Mean training loss of the epoch.
    pub train_loss: f64,
    /// Validation range MSE against `d_gt`, m^2.
    pub val_mse_m2: f64,
    /// Validation polygon IoU (mean over non-degenerate episodes; `None`
    /// when every episode is degenerate).
    pub val_iou: Option<f64>,
    /// Wall time of the epoch's training, seconds.
    pub train_secs: f64,
    /// Stage 1's terms measured on the validation split (absent from older records).
    #[serde(default)]
    pub diagnostics: Option<Diagnostics>,
}

/// What stage 1 is doing, measured on the validation split after an epoch
/// (every stage), so that curves show whether pretraining learns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    /// `L_pred`: masked MSE of the predicted latents against the local
    /// features, per sample and dimension.
    pub l_pred: f64,
    /// The paper's `L_obs`: Huber of the denoised range against the observed one, per sample.
    pub l_reconstruct: f64,
    /// The forecast pretext's Huber loss, per forecast sample.
    pub l_forecast: f64,
    /// Mean over feature dimensions of the standard deviation of h_t over
    /// the observed samples.
    pub feature_std: f64,
    /// Share of feature dimensions whose standard deviation is above 0.01
    /// (the rest have collapsed to a constant).
    pub live_dims: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warm_up_then_a_cosine_down_to_the_final_share() {
        let schedule = LrSchedule::WarmupCosine { warmup_share: 0.1, final_share: 0.05 };
        let steps = 100;
        let f: Vec<f64> = (0..steps).map(|s| schedule.factor(s, steps)).collect();
        assert!((f[0] - 0.1).abs() < 1e-12, "the first step moves: {}", f[0]);
        assert!(f[..10].windows(2).all(|w| w[1] > w[0]), "warm-up rises");
        assert!((f[10] - 1.0).abs() < 1e-12, "full rate after warm-up: {}", f[10]);
        assert!(f[10..].windows(2).all(|w| w[1] < w[0]), "then falls every step");
        assert!((f[99] - 0.05).abs() < 1e-12, "the last step at the final share: {}", f[99]);
        assert!((f[10 + 89 / 2] - 0.525).abs() < 0.02, "half way down at the middle: {}", f[10 + 89 / 2]);
        assert!((0..7).all(|s| LrSchedule::Constant.factor(s, 7) == 1.0));
        // Degenerate stages never divide by zero.
        assert!(schedule.factor(0, 1).is_finite() && schedule.factor(5, 0).is_finite());
    }

    #[test]
    fn a_record_from_before_schedules_reads_as_a_constant_rate() -> Result<(), serde_json::Error> {
        let mut value = serde_json::to_value(TrainConfig::small())?;
        let object = value.as_object_mut().expect("an object");
        object.remove("lr_schedule");
        object.remove("patience");
        let old: TrainConfig = serde_json::from_value(value)?;
        assert_eq!(old.lr_schedule, LrSchedule::Constant);
        assert_eq!(old.patience, None);
        let text = serde_json::to_string(&LrSchedule::WARMUP_COSINE)?;
        assert_eq!(text, r#"{"kind":"warmup_cosine","warmup_share":0.05,"final_share":0.05}"#);
        assert!(LrSchedule::WarmupCosine { warmup_share: 1.0, final_share: 0.1 }.check().is_err());
        assert!(LrSchedule::WarmupCosine { warmup_share: 0.1, final_share: -0.1 }.check().is_err());
        Ok(())
    }
}
