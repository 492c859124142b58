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
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor};
use indicatif::ProgressBar;
use ndarray::Axis;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_feeder::dataset::Dataset;

use super::{Outputs, ProposedConfig, ProposedNet, Streams};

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

/// Inputs and targets of a set of episodes, as anchor-stream rows.
struct Batch {
    streams: Streams,
    d_obs: Tensor<2>,
    d_gt: Tensor<2>,
    sup_weight: Tensor<2>,
    /// Sums that normalise the losses: observed samples, supervision
    /// weight, and observed samples after the first step.
    sums: Sums,
}

/// Normalisers of the losses, summed over every part of a batch so that the
/// parts' gradients add up to the whole batch's.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    observed: f64,
    supervised: f64,
    predicted: f64,
}

impl std::ops::Add for Sums {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            observed: self.observed + o.observed,
            supervised: self.supervised + o.supervised,
            predicted: self.predicted + o.predicted,
        }
    }
}

fn batch(data: &Dataset, episodes: &[usize], alpha: f32, device: &Device) -> Batch {
    let pick = |a: &ndarray::Array3<f32>| a.select(Axis(0), episodes);
    let mask = data.mask.select(Axis(0), episodes).mapv(f32::from);
    let nlos = data.nlos.select(Axis(0), episodes).mapv(f32::from);
    let sup = &mask * &nlos.mapv(|n| (1.0 - n) + alpha * n);
    let sums = Sums {
        observed: mask.iter().map(|&m| f64::from(m)).sum(),
        supervised: sup.iter().map(|&w| f64::from(w)).sum(),
        predicted: mask.slice(ndarray::s![.., 1.., ..]).iter().map(|&m| f64::from(m)).sum(),
    };
    let d_obs = pick(&data.d_obs);
    let streams = Streams::new(pick(&data.pose).view(), d_obs.view(), mask.view(), device);
    Batch {
        d_obs: streams.gather(d_obs.view()),
        d_gt: streams.gather(pick(&data.d_gt).view()),
        sup_weight: streams.gather(sup.view()),
        streams,
        sums,
    }
}

/// Weighted Huber loss, summed and divided by `norm`.
fn huber(pred: Tensor<2>, target: Tensor<2>, weight: Tensor<2>, delta: f32, norm: f64) -> Tensor<1> {
    let r = (pred - target).abs();
    let q = r.clone().clamp_max(delta);
    let per = q.clone().powf_scalar(2.0).mul_scalar(0.5) + (r - q).mul_scalar(delta);
    (per * weight).sum().div_scalar(norm.max(1e-6) as f32)
}

/// Masked squared error of the predicted latents against the stop-gradient
/// local features, summed and divided by `norm` samples times H.
fn prediction_loss(out: &Outputs, mask: Tensor<2>, norm: f64) -> Tensor<1> {
    let [t, _, h] = out.h_pred.dims();
    let predicted = out.h_pred.clone().narrow(0, 1, t - 1);
    let target = out.h_local.clone().detach().narrow(0, 1, t - 1);
    let m = mask.narrow(0, 1, t - 1).unsqueeze_dim::<3>(2);
    ((predicted - target).powf_scalar(2.0) * m).sum().div_scalar((norm * h as f64).max(1e-6) as f32)
}

/// The training loss of `stage` on one part of a batch, normalised by the
/// whole batch's sums.
fn part_loss(net: &ProposedNet, b: &Batch, stage: u8, cfg: &TrainConfig, sums: Sums) -> Tensor<1> {
    let mask = b.streams.mask();
    let out = net.forward(&b.streams);
    let pred = prediction_loss(&out, mask.clone(), sums.predicted);
    if stage == 1 {
        pred + huber(out.d_hat, b.d_obs.clone(), mask, cfg.huber_delta_m, sums.observed).mul_scalar(cfg.lambda_obs)
    } else {
        huber(out.d_hat, b.d_gt.clone(), b.sup_weight.clone(), cfg.huber_delta_m, sums.supervised)
            + pred.mul_scalar(cfg.lambda_pred)
    }
}

/// Validation range MSE of `net` against `d_gt` over observed samples, m^2.
pub fn validation_mse(net: &ProposedNet, data: &Dataset, device: &Device) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0.0f64);
    let episodes: Vec<usize> = (0..data.shape().episodes).collect();
    for chunk in episodes.chunks(16) {
        let b = batch(data, chunk, 1.0, device);
        if b.streams.rows.is_empty() {
            continue;
        }
        let mask = b.streams.mask();
        let out = net.forward(&b.streams);
        let err = ((out.d_hat - b.d_gt).powf_scalar(2.0) * mask.clone()).sum().into_scalar::<f32>();
        sum += f64::from(err);
        count += f64::from(mask.sum().into_scalar::<f32>());
    }
    sum / count.max(1.0)
}

/// The network, its optimiser and the settings: one Adam step at a time.
pub struct Trainer {
    net: Option<ProposedNet>,
    pool: Pool,
    optim: ModuleOptimizer,
    cfg: TrainConfig,
    device: Device,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer").field("cfg", &self.cfg).finish_non_exhaustive()
    }
}

impl Trainer {
    /// A fresh network (weights from `cfg.seed`) and optimiser.
    pub fn new(cfg: &TrainConfig) -> Self {
        let device = Device::flex().autodiff();
        device.seed(cfg.seed);
        let net = ProposedNet::init(&cfg.model, &device);
        Self { net: Some(net), pool: Pool::new(cfg.workers), optim: AdamConfig::new().init(), cfg: *cfg, device }
    }

    /// One Adam step of `stage` (1 or 2) on the episodes `chunk` of `data`;
    /// returns the loss before the step, or the non-finite loss untouched
    /// (the network is then left as it was). A chunk without any observed
    /// sample changes nothing and returns 0.
    ///
    /// The chunk is cut into `cfg.workers` parts whose forward and backward
    /// passes run on their own threads; each part's loss is normalised by
    /// the whole chunk's sums, so the summed gradients are the chunk's.
    pub fn step(&mut self, data: &Dataset, chunk: &[usize], stage: u8) -> Result<f32, f32> {
        let cfg = self.cfg;
        let parts: Vec<Batch> = chunk
            .chunks(chunk.len().div_ceil(cfg.workers.max(1)).max(1))
            .map(|part| batch(data, part, cfg.alpha, &self.device))
            .filter(|b| !b.streams.rows.is_empty())
            .collect();
        let Some(net) = self.net.take() else { return Ok(0.0) };
        if parts.is_empty() {
            self.net = Some(net);
            return Ok(0.0);
        }
        let sums = parts.iter().fold(Sums::default(), |acc, b| acc + b.sums);
        // Each part gets its own leaves: parts that shared them would share
        // one autodiff graph, whose lock serialises their backward passes.
        let mut pending = Vec::with_capacity(parts.len());
        for (k, part) in parts.into_iter().enumerate() {
            let job = Job { net: net.clone().fork(&self.device), part, stage, cfg, sums };
            pending.push(self.pool.submit(k, job));
        }
        let results: Vec<(f32, GradientsParams)> =
            pending.into_iter().map(|rx| rx.recv().unwrap_or((f32::NAN, GradientsParams::new()))).collect();
        let value: f32 = results.iter().map(|(v, _)| v).sum();
        if !value.is_finite() {
            self.net = Some(net);
            return Err(value);
        }
        let mut all = results.into_iter().map(|(_, g)| g);
        let mut grads = all.next().unwrap_or_default();
        for mut other in all {
            for (id, rank) in net.param_ids() {
                if rank == 2 {
                    merge::<2>(&mut grads, &mut other, id);
                } else {
                    merge::<1>(&mut grads, &mut other, id);
                }
            }
        }
        self.net = Some(self.optim.step(cfg.learning_rate, net, grads));
        Ok(value)
    }

    /// The current network without autodiff, for evaluation.
    pub fn net(&self) -> Option<ProposedNet> {
        self.net.as_ref().map(Module::valid)
    }
}

/// One part's forward and backward pass.
struct Job {
    net: ProposedNet,
    part: Batch,
    stage: u8,
    cfg: TrainConfig,
    sums: Sums,
}

impl Job {
    fn run(self) -> (f32, GradientsParams) {
        let loss = part_loss(&self.net, &self.part, self.stage, &self.cfg, self.sums);
        let value = loss.clone().into_scalar::<f32>();
        let grads = if value.is_finite() {
            GradientsParams::from_grads(loss.backward(), &self.net)
        } else {
            GradientsParams::new()
        };
        (value, grads)
    }
}

type Reply = std::sync::mpsc::Sender<(f32, GradientsParams)>;

/// Long-lived worker threads (fresh threads every step would start from cold
/// allocator heaps and page-fault their memory back in).
struct Pool {
    senders: Vec<std::sync::mpsc::Sender<(Job, Reply)>>,
}

impl Pool {
    fn new(workers: usize) -> Self {
        let senders = (0..workers.max(1))
            .map(|_| {
                let (tx, rx) = std::sync::mpsc::channel::<(Job, Reply)>();
                std::thread::spawn(move || {
                    for (job, reply) in rx {
                        // The trainer may have gone; then nobody needs the answer.
                        let _ = reply.send(job.run());
                    }
                });
                tx
            })
            .collect();
        Self { senders }
    }

    /// Run `job` on worker `k` (mod the pool size); the answer comes on the receiver.
    fn submit(&self, k: usize, job: Job) -> std::sync::mpsc::Receiver<(f32, GradientsParams)> {
        let (tx, rx) = std::sync::mpsc::channel();
        let sent = self.senders.get(k % self.senders.len().max(1)).map(|s| s.send((job, tx)));
        if let Some(Err(std::sync::mpsc::SendError((job, tx)))) = sent {
            // A dead worker: run the part here.
            let _ = tx.send(job.run());
        }
        rx
    }
}

/// Add `other`'s gradient of `id` into `into`'s.
fn merge<const D: usize>(into: &mut GradientsParams, other: &mut GradientsParams, id: burn::module::ParamId) {
    if let Some(g) = other.remove::<D>(id) {
        let sum = match into.remove::<D>(id) {
            Some(mine) => mine + g,
            None => g,
        };
        into.register(id, sum);
    }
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
    let mut trainer = Trainer::new(cfg);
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
            let value = trainer.step(train, chunk, stage).map_err(|loss| TrainError::NonFiniteLoss {
                stage,
                epoch: epoch_in_stage,
                batch: index,
                loss,
            })?;
            loss_sum += f64::from(value);
            progress.inc(1);
        }
        let train_secs = started.elapsed().as_secs_f64();
        let Some(frozen) = trainer.net() else { return Err(TrainError::NoStage2) };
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
