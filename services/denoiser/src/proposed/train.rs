//! Two-stage training of the paper's network (section 3.2).
//!
//! * Stage 1, observed ranges only: `L_pred + lambda_obs L_obs`, where
//!   `L_pred` is the masked MSE of the predicted latents `hh_t` (made from
//!   steps before `t`) against the stop-gradient local features `h_t`, and
//!   `L_obs` the masked Huber loss of `d_hat` against `d_obs`.
//! * Stage 2, ground truth: the Huber loss of `d_hat` against `d_gt` weighted
//!   by `w = m [(1 - n) + alpha n]`, plus `lambda_pred L_pred`.
//!
//! Adam, seeded (weights from the device seed, batch order from ChaCha8).
//! After every epoch the validation range MSE is measured; the stage-2 epoch
//! with the lowest one is kept. A non-finite loss stops training with the
//! stage, epoch and batch named, and no model is returned.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use indicatif::ProgressBar;
use ndarray::ArrayView3;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_feeder::dataset::Dataset;

use super::{Outputs, ProposedConfig, ProposedNet};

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
    /// Seed of weights and batch order.
    pub seed: u64,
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
            seed: 0,
        }
    }
}

/// Training could not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// The loss became NaN or infinite.
    #[error("stage {stage}, epoch {epoch}, batch {batch}: loss is {loss}")]
    NonFiniteLoss {
        /// 1 or 2.
        stage: u8,
        /// 1-based epoch within the stage.
        epoch: usize,
        /// 0-based batch.
        batch: usize,
        /// The value.
        loss: f32,
    },
    /// No stage-2 epoch ran, so there is no checkpoint.
    #[error("stage2_epochs must be at least 1")]
    NoStage2,
    /// A split has no episode.
    #[error("the {split} split is empty")]
    EmptySplit {
        /// `train` or `val`.
        split: &'static str,
    },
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
    /// Wall time of the epoch's training, seconds.
    pub train_secs: f64,
}

/// Inputs and targets of a set of episodes as tensors.
struct Batch {
    pose: Tensor<3>,
    d_obs: Tensor<3>,
    mask: Tensor<3>,
    d_gt: Tensor<3>,
    sup_weight: Tensor<3>,
}

fn tensor3(a: ArrayView3<f32>, device: &Device) -> Tensor<3> {
    let shape = a.dim();
    Tensor::from_data(TensorData::new(a.iter().copied().collect::<Vec<f32>>(), [shape.0, shape.1, shape.2]), device)
}

fn batch(data: &Dataset, episodes: &[usize], alpha: f32, device: &Device) -> Batch {
    let mask = data.mask.select(ndarray::Axis(0), episodes).mapv(f32::from);
    let nlos = data.nlos.select(ndarray::Axis(0), episodes).mapv(f32::from);
    let sup = &mask * &nlos.mapv(|n| (1.0 - n) + alpha * n);
    Batch {
        pose: tensor3(data.pose.select(ndarray::Axis(0), episodes).view(), device),
        d_obs: tensor3(data.d_obs.select(ndarray::Axis(0), episodes).view(), device),
        mask: tensor3(mask.view(), device),
        d_gt: tensor3(data.d_gt.select(ndarray::Axis(0), episodes).view(), device),
        sup_weight: tensor3(sup.view(), device),
    }
}

/// Weighted Huber loss, averaged over the weights.
fn huber(pred: Tensor<3>, target: Tensor<3>, weight: Tensor<3>, delta: f32) -> Tensor<1> {
    let r = (pred - target).abs();
    let q = r.clone().clamp_max(delta);
    let per = q.clone().powf_scalar(2.0).mul_scalar(0.5) + (r - q).mul_scalar(delta);
    (per * weight.clone()).sum() / weight.sum().add_scalar(1e-6)
}

/// Masked MSE of the predicted latents against the stop-gradient local features.
fn prediction_loss(out: &Outputs, mask: Tensor<3>) -> Tensor<1> {
    let [_, t, _, h] = out.h_pred.dims();
    let predicted = out.h_pred.clone().narrow(1, 1, t - 1);
    let target = out.h_local.clone().detach().narrow(1, 1, t - 1);
    let m = mask.narrow(1, 1, t - 1).unsqueeze_dim::<4>(3);
    ((predicted - target).powf_scalar(2.0) * m.clone()).sum() / m.sum().mul_scalar(h as f32).add_scalar(1e-6)
}

/// Validation range MSE of `net` against `d_gt` over observed samples, m^2.
pub fn validation_mse(net: &ProposedNet, data: &Dataset, device: &Device) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0.0f64);
    let episodes: Vec<usize> = (0..data.shape().episodes).collect();
    for chunk in episodes.chunks(16) {
        let b = batch(data, chunk, 1.0, device);
        let out = net.forward(b.pose, b.d_obs, b.mask.clone());
        let err = ((out.d_hat - b.d_gt).powf_scalar(2.0) * b.mask.clone()).sum().into_scalar::<f32>();
        sum += f64::from(err);
        count += f64::from(b.mask.sum().into_scalar::<f32>());
    }
    sum / count.max(1.0)
}

/// Train on `train`, keep the stage-2 epoch with the lowest validation MSE.
pub fn train_proposed(
    train: &Dataset,
    val: &Dataset,
    cfg: &TrainConfig,
    progress: &ProgressBar,
) -> Result<(ProposedNet, Vec<EpochRecord>), TrainError> {
    if cfg.stage2_epochs == 0 {
        return Err(TrainError::NoStage2);
    }
    let episodes = train.shape().episodes;
    if episodes == 0 {
        return Err(TrainError::EmptySplit { split: "train" });
    }
    if val.shape().episodes == 0 {
        return Err(TrainError::EmptySplit { split: "val" });
    }
    let plain = Device::flex();
    let device = plain.clone().autodiff();
    device.seed(cfg.seed);
    let mut net = ProposedNet::init(&cfg.model, &device);
    let mut optim = AdamConfig::new().init();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut order: Vec<usize> = (0..episodes).collect();
    let batches = episodes.div_ceil(cfg.batch_episodes);
    progress.set_length(((cfg.stage1_epochs + cfg.stage2_epochs) * batches) as u64);
    let mut history = Vec::new();
    let mut best: Option<(f64, ProposedNet)> = None;
    let stages = std::iter::repeat_n(1u8, cfg.stage1_epochs).chain(std::iter::repeat_n(2u8, cfg.stage2_epochs));
    let mut epoch_in_stage = 0;
    let mut last_stage = 0;
    for stage in stages {
        epoch_in_stage = if stage == last_stage { epoch_in_stage + 1 } else { 1 };
        last_stage = stage;
        let started = Instant::now();
        order.shuffle(&mut rng);
        let mut loss_sum = 0.0f64;
        for (index, chunk) in order.chunks(cfg.batch_episodes).enumerate() {
            let b = batch(train, chunk, cfg.alpha, &device);
            let out = net.forward(b.pose, b.d_obs.clone(), b.mask.clone());
            let pred = prediction_loss(&out, b.mask.clone());
            let loss = if stage == 1 {
                pred + huber(out.d_hat, b.d_obs, b.mask, cfg.huber_delta_m).mul_scalar(cfg.lambda_obs)
            } else {
                huber(out.d_hat, b.d_gt, b.sup_weight, cfg.huber_delta_m) + pred.mul_scalar(cfg.lambda_pred)
            };
            let value = loss.clone().into_scalar::<f32>();
            if !value.is_finite() {
                return Err(TrainError::NonFiniteLoss { stage, epoch: epoch_in_stage, batch: index, loss: value });
            }
            loss_sum += f64::from(value);
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(cfg.learning_rate, net, grads);
            progress.inc(1);
        }
        let train_secs = started.elapsed().as_secs_f64();
        let frozen = net.valid();
        let val_mse_m2 = validation_mse(&frozen, val, &plain);
        history.push(EpochRecord {
            stage,
            epoch: epoch_in_stage,
            train_loss: loss_sum / batches as f64,
            val_mse_m2,
            train_secs,
        });
        progress.set_message(format!("stage {stage} epoch {epoch_in_stage}: val {val_mse_m2:.3} m^2"));
        if stage == 2 && best.as_ref().is_none_or(|(b, _)| val_mse_m2 < *b) && val_mse_m2.is_finite() {
            best = Some((val_mse_m2, frozen));
        }
    }
    let Some((_, model)) = best else { return Err(TrainError::NoStage2) };
    Ok((model, history))
}
