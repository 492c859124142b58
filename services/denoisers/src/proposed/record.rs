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
}
