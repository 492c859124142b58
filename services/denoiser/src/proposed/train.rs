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
    /// `anchor_dropout` is not a probability below 1.
    #[error("anchor_dropout must be in [0, 1), got {0}")]
    AnchorDropout(f32),
    /// A split has no episode.
    #[error("the {split} split is empty")]
    EmptySplit {
        /// `train` or `val`.
        split: &'static str,
    },
    /// The validation maps could not be made.
    #[error("mapping the validation split")]
    Mapping(#[from] mapper::EpisodeError),
    /// A checkpoint could not be written or read.
    #[error("checkpoint {path}: {problem}")]
    Checkpoint {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        problem: String,
    },
    /// Training stopped at `stop_after_epochs`; resume to go on.
    #[error("paused after {epochs_done} epochs; resume to go on")]
    Paused {
        /// Epochs finished so far.
        epochs_done: usize,
    },
    /// `--resume` found a checkpoint of other settings.
    #[error("{path} was written with other training settings: {key} is {found} there, {requested} now")]
    ResumeMismatch {
        /// The progress file.
        path: std::path::PathBuf,
        /// The first differing setting.
        key: String,
        /// Its value in the checkpoint.
        found: String,
        /// Its value now.
        requested: String,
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
    /// Validation polygon IoU (mean over non-degenerate episodes; `None`
    /// when every episode is degenerate).
    pub val_iou: Option<f64>,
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

/// Anchor dropout: zero the whole mask column of each slot it removes from
/// `mask`'s episodes (dataset indices `episodes`) in the epoch `salt`.
fn drop_anchors(mask: &mut ndarray::Array3<f32>, episodes: &[usize], cfg: &TrainConfig, salt: u64) {
    use rand::RngExt;
    if cfg.anchor_dropout <= 0.0 {
        return;
    }
    for (mut episode, &e) in mask.outer_iter_mut().zip(episodes) {
        let key = cfg.seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (e as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
        let mut rng = ChaCha8Rng::seed_from_u64(key);
        for mut slot in episode.axis_iter_mut(Axis(1)) {
            if rng.random::<f32>() < cfg.anchor_dropout {
                slot.fill(0.0);
            }
        }
    }
}

fn batch(data: &Dataset, episodes: &[usize], cfg: &TrainConfig, salt: u64, device: &Device) -> Batch {
    let pick = |a: &ndarray::Array3<f32>| a.select(Axis(0), episodes);
    let mut mask = data.mask.select(Axis(0), episodes).mapv(f32::from);
    drop_anchors(&mut mask, episodes, cfg, salt);
    let nlos = data.nlos.select(Axis(0), episodes).mapv(f32::from);
    let sup = &mask * &nlos.mapv(|n| (1.0 - n) + cfg.alpha * n);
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

/// Denoised ranges [E,T,N] of a whole split, 16 episodes at a time.
pub fn denoise_split(net: &ProposedNet, data: &Dataset, device: &Device) -> ndarray::Array3<f32> {
    let shape = data.shape();
    let mut out = ndarray::Array3::zeros((shape.episodes, shape.steps, shape.slots));
    let mask = data.mask.mapv(f32::from);
    let episodes: Vec<usize> = (0..shape.episodes).collect();
    for chunk in episodes.chunks(16) {
        let range = chunk[0]..chunk[0] + chunk.len();
        let part = net.denoise(
            data.pose.slice(ndarray::s![range.clone(), .., ..]),
            data.d_obs.slice(ndarray::s![range.clone(), .., ..]),
            mask.slice(ndarray::s![range.clone(), .., ..]),
            device,
        );
        out.slice_mut(ndarray::s![range, .., ..]).assign(&part);
    }
    out
}

/// Range MSE of `d_hat` against `d_gt` over observed samples, m^2.
fn range_mse(data: &Dataset, d_hat: &ndarray::Array3<f32>) -> f64 {
    let (sum, count) = d_hat
        .iter()
        .zip(&data.d_gt)
        .zip(&data.mask)
        .filter(|(_, m)| **m == 1)
        .fold((0.0f64, 0usize), |(s, n), ((h, g), _)| (s + f64::from(h - g).powi(2), n + 1));
    sum / count.max(1) as f64
}

/// Validation range MSE of `net` against `d_gt` over observed samples, m^2.
pub fn validation_mse(net: &ProposedNet, data: &Dataset, device: &Device) -> f64 {
    range_mse(data, &denoise_split(net, data, device))
}

/// Validation range MSE (m^2) and polygon IoU: the denoised ranges through
/// the shared cone solver with the simulator's NLOS weights, as the
/// evaluation maps them.
pub fn validate(net: &ProposedNet, data: &Dataset, device: &Device) -> Result<(f64, Option<f64>), TrainError> {
    let d_hat = denoise_split(net, data, device);
    let iou = mapper::split::map_split(data, &d_hat, true)?.summary().iou_mean;
    Ok((range_mse(data, &d_hat), iou.is_finite().then_some(iou)))
}

/// The network, its optimiser and the settings: one Adam step at a time.
pub struct Trainer {
    net: Option<ProposedNet>,
    pool: Pool,
    optim: ModuleOptimizer,
    cfg: TrainConfig,
    device: Device,
    /// Keys anchor dropout's draws: the epoch's index + 1, 0 before any.
    epoch_salt: u64,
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
        let net = ProposedNet::seeded(&cfg.model, &device, cfg.seed);
        Self {
            net: Some(net),
            pool: Pool::new(cfg.workers),
            optim: AdamConfig::new().init(),
            cfg: *cfg,
            device,
            epoch_salt: 0,
        }
    }

    /// Steps from here on belong to epoch `index` (0-based over both
    /// stages): anchor dropout draws anew for each epoch.
    pub fn start_epoch(&mut self, index: usize) {
        self.epoch_salt = index as u64 + 1;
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
            .map(|part| batch(data, part, &cfg, self.epoch_salt, &self.device))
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
type Request = Box<(Job, Reply)>;

/// Long-lived worker threads (fresh threads every step would start from cold
/// allocator heaps and page-fault their memory back in).
struct Pool {
    senders: Vec<std::sync::mpsc::Sender<Request>>,
}

impl Pool {
    fn new(workers: usize) -> Self {
        let senders = (0..workers.max(1))
            .map(|_| {
                let (tx, rx) = std::sync::mpsc::channel::<Request>();
                std::thread::spawn(move || {
                    for request in rx {
                        let (job, reply) = *request;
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
        let sent = self.senders.get(k % self.senders.len().max(1)).map(|s| s.send(Box::new((job, tx))));
        if let Some(Err(std::sync::mpsc::SendError(request))) = sent {
            // A dead worker: run the part here.
            let (job, tx) = *request;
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

/// Where training keeps its checkpoints: after every epoch the network,
/// the optimiser state and `progress.json` are written under `dir`, so a
/// run stopped at any point goes on with `resume` from the last finished
/// epoch and ends with the same weights as an uninterrupted run.
#[derive(Debug, Clone, Copy)]
pub struct Checkpoints<'a> {
    /// The directory (created).
    pub dir: &'a std::path::Path,
    /// Go on from the checkpoint in `dir` if there is one.
    pub resume: bool,
    /// Stop (with [`TrainError::Paused`]) once this many epochs are done in
    /// all, to spread a long run over several sittings.
    pub stop_after_epochs: Option<usize>,
}

const NET_FILE: &str = "net";
const OPTIM_FILE: &str = "optimizer";
const BEST_RANGE_FILE: &str = "best-range";
const BEST_IOU_FILE: &str = "best-iou";

/// A checkpoint file's name: its kind and the epoch (history length or
/// index) it belongs to. `progress.json` is written after the files it names
/// and older files are deleted after it, so a run killed at any point leaves
/// a consistent checkpoint.
fn checkpoint_file(kind: &str, epoch: usize) -> String {
    format!("{kind}-{epoch}.bpk")
}
const PROGRESS_FILE: &str = "progress.json";

/// `progress.json`: how far training got.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Progress {
    config: TrainConfig,
    history: Vec<EpochRecord>,
    /// (index into history, val MSE) of the best-range epoch.
    best_range: Option<(usize, f64)>,
    /// (index into history, val IoU) of the best-IoU epoch.
    best_iou: Option<(usize, f64)>,
}

fn checkpoint_error(path: &std::path::Path, problem: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint { path: path.into(), problem: problem.to_string() }
}

/// The first setting in which `a` and `b` differ, as (key, a, b).
fn first_difference(a: &TrainConfig, b: &TrainConfig) -> Option<(String, String, String)> {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return None;
    };
    a.iter()
        .find(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| (k.clone(), v.to_string(), b.get(k).map(ToString::to_string).unwrap_or_default()))
}

impl Trainer {
    fn save(&self, dir: &std::path::Path, epochs: usize) -> Result<(), TrainError> {
        if let Some(net) = &self.net {
            save_net(net, &dir.join(checkpoint_file(NET_FILE, epochs)))?;
        }
        let path = dir.join(checkpoint_file(OPTIM_FILE, epochs));
        let tmp = path.with_extension("tmp");
        self.optim.save(&tmp).map_err(|e| checkpoint_error(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| checkpoint_error(&path, e))
    }

    fn load(&mut self, dir: &std::path::Path, epochs: usize) -> Result<(), TrainError> {
        let path = dir.join(checkpoint_file(NET_FILE, epochs));
        let net = self.net.take().ok_or_else(|| checkpoint_error(&path, "no network"))?;
        self.net = Some(net.try_load_file(&path).map_err(|e| checkpoint_error(&path, e))?);
        let path = dir.join(checkpoint_file(OPTIM_FILE, epochs));
        let optim = std::mem::replace(&mut self.optim, AdamConfig::new().init());
        self.optim = optim.load(&path).map_err(|e| checkpoint_error(&path, e))?;
        Ok(())
    }
}

/// Delete the `.bpk` files of `dir` that `keep` does not name (older epochs).
/// Failing to delete one only costs disk space, so it is not an error.
fn remove_stale(dir: &std::path::Path, keep: &[String]) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.ends_with(".bpk") && !keep.contains(&name) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Write a network to `path` through a temporary file, so that a run killed
/// mid-write leaves the previous checkpoint whole.
fn save_net(net: &ProposedNet, path: &std::path::Path) -> Result<(), TrainError> {
    let tmp = path.with_extension("tmp");
    net.clone().save_file(&tmp).map_err(|e| checkpoint_error(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| checkpoint_error(path, e))
}

fn write_atomically(path: &std::path::Path, text: &str) -> Result<(), TrainError> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text).map_err(|e| checkpoint_error(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| checkpoint_error(path, e))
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
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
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
