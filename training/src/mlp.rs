//! Training of the MLP and PoseMLP baselines: every (episode, step) row of
//! the train split is a sample.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use formats::dataset::Dataset;
use indicatif::ProgressBar;

use crate::fit::{Best, EpochAt, EpochEnd, Learner, Schedule, Scores, Start, StepAt, fit};
use crate::nets::MlpNet;
use denoisers::mlp::{EpochStats, MlpConfig, MlpDenoiser, MlpError, ModelSpec, TrainHistory, encode_step};

/// Rows per validation forward pass (bounds memory, not results).
const VAL_CHUNK_ROWS: usize = 8192;

/// A split flattened to encoded rows.
struct Rows {
    len: usize,
    inputs: usize,
    slots: usize,
    /// `[len, inputs]`.
    x: Vec<f32>,
    /// `[len, slots]`, 0 where masked.
    d_obs: Vec<f32>,
    /// `[len, slots]`, 0 or 1.
    mask: Vec<f32>,
    /// `[len, slots]`.
    d_gt: Vec<f32>,
}

impl Rows {
    fn new(data: &Dataset, spec: &ModelSpec) -> Self {
        let shape = data.shape();
        let (inputs, slots) = (spec.inputs(), spec.slots);
        let len = shape.episodes * shape.steps;
        let mut rows = Rows {
            len,
            inputs,
            slots,
            x: vec![0.0; len * inputs],
            d_obs: Vec::with_capacity(len * slots),
            mask: Vec::with_capacity(len * slots),
            d_gt: Vec::with_capacity(len * slots),
        };
        let mut d_obs = vec![0.0f32; slots];
        let mut mask = vec![0u8; slots];
        let mut row = 0;
        for e in 0..shape.episodes {
            for t in 0..shape.steps {
                d_obs.iter_mut().zip(data.d_obs.slice(ndarray::s![e, t, ..])).for_each(|(o, v)| *o = *v);
                mask.iter_mut().zip(data.mask.slice(ndarray::s![e, t, ..])).for_each(|(o, v)| *o = *v);
                let pose = [data.pose[[e, t, 0]], data.pose[[e, t, 1]]];
                encode_step(spec, pose, &d_obs, &mask, &mut rows.x[row * inputs..(row + 1) * inputs]);
                for (slot, (d, m)) in d_obs.iter().zip(&mask).enumerate() {
                    let observed = *m == 1;
                    rows.d_obs.push(if observed { *d } else { 0.0 });
                    rows.mask.push(if observed { 1.0 } else { 0.0 });
                    rows.d_gt.push(data.d_gt[[e, t, slot]]);
                }
                row += 1;
            }
        }
        rows
    }

    /// Masked MSE of `d_obs` itself.
    fn raw_mse_m2(&self) -> f64 {
        let (mut sum, mut count) = (0.0f64, 0.0f64);
        for ((d, g), m) in self.d_obs.iter().zip(&self.d_gt).zip(&self.mask) {
            sum += f64::from(m * (d - g) * (d - g));
            count += f64::from(*m);
        }
        sum / count.max(1.0)
    }

    /// Tensors `(x, mask, d_gt)` of the rows `range` on `device`, and
    /// the observed-entry count.
    fn tensors(&self, range: std::ops::Range<usize>, device: &Device) -> (Batch, f32) {
        let b = range.len();
        let cut = |v: &[f32], width: usize| v[range.start * width..range.end * width].to_vec();
        let mask = cut(&self.mask, self.slots);
        let count = mask.iter().sum::<f32>();
        let batch = Batch {
            x: tensor(cut(&self.x, self.inputs), [b, self.inputs], device),
            mask: tensor(mask, [b, self.slots], device),
            d_gt: tensor(cut(&self.d_gt, self.slots), [b, self.slots], device),
        };
        (batch, count)
    }

    /// Tensors of the rows at `indices`, gathered into the reusable `buf`.
    fn gather(&self, indices: &[usize], buf: &mut GatherBuf, device: &Device) -> (Batch, f32) {
        buf.clear();
        for &r in indices {
            buf.x.extend_from_slice(&self.x[r * self.inputs..(r + 1) * self.inputs]);
            let cells = r * self.slots..(r + 1) * self.slots;
            buf.mask.extend_from_slice(&self.mask[cells.clone()]);
            buf.d_gt.extend_from_slice(&self.d_gt[cells]);
        }
        let b = indices.len();
        let count = buf.mask.iter().sum::<f32>();
        let batch = Batch {
            x: tensor(buf.x.clone(), [b, self.inputs], device),
            mask: tensor(buf.mask.clone(), [b, self.slots], device),
            d_gt: tensor(buf.d_gt.clone(), [b, self.slots], device),
        };
        (batch, count)
    }
}

#[derive(Default)]
struct GatherBuf {
    x: Vec<f32>,
    mask: Vec<f32>,
    d_gt: Vec<f32>,
}

impl GatherBuf {
    fn clear(&mut self) {
        self.x.clear();
        self.mask.clear();
        self.d_gt.clear();
    }
}

struct Batch {
    x: Tensor<2>,
    mask: Tensor<2>,
    d_gt: Tensor<2>,
}

fn tensor(values: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Sum over observed entries of the squared range error, square metres.
fn squared_error_sum(net: &MlpNet, batch: Batch) -> Tensor<1> {
    let d_hat = net.ranges(batch.x, batch.mask.clone());
    ((d_hat - batch.d_gt) * batch.mask).square().sum()
}

/// Masked MSE of `net` on `rows`, square metres, without gradients.
fn validate(net: &MlpNet, rows: &Rows, device: &Device) -> f64 {
    let (mut sum, mut count) = (0.0f64, 0.0f64);
    let mut start = 0;
    while start < rows.len {
        let end = (start + VAL_CHUNK_ROWS).min(rows.len);
        let (batch, n) = rows.tensors(start..end, device);
        sum += f64::from(squared_error_sum(net, batch).into_scalar::<f32>());
        count += f64::from(n);
        start = end;
    }
    sum / count.max(1.0)
}

/// The MLP's side of the shared loop: one Adam step on a batch of rows.
struct MlpLearner<'a> {
    net: Option<MlpNet>,
    optim: burn::optim::ModuleOptimizer,
    learning_rate: f64,
    train: &'a Rows,
    val: &'a Rows,
    buf: GatherBuf,
    device: Device,
    plain: Device,
    epochs: Vec<EpochStats>,
}

impl Learner for MlpLearner<'_> {
    type Model = MlpNet;
    type Error = MlpError;

    fn step(&mut self, _at: StepAt, indices: &[usize]) -> Result<f32, MlpError> {
        let Some(net) = self.net.take() else { return Ok(f32::NAN) };
        let (batch, count) = self.train.gather(indices, &mut self.buf, &self.device);
        let loss = squared_error_sum(&net, batch).div_scalar(count.max(1.0));
        let value = loss.clone().into_scalar::<f32>();
        self.net = Some(if value.is_finite() {
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            self.optim.step(self.learning_rate, net, grads)
        } else {
            net
        });
        Ok(value)
    }

    fn validate(&mut self, at: EpochAt) -> Result<(MlpNet, Scores), MlpError> {
        let Some(net) = &self.net else {
            return Err(MlpError::Config { key: "epochs", problem: "must be at least 1" });
        };
        let frozen = net.valid();
        let mse_m2 = validate(&frozen, self.val, &self.plain);
        if !mse_m2.is_finite() {
            return Err(MlpError::NonFiniteValidation { epoch: at.epoch, mse_m2 });
        }
        Ok((frozen, Scores { mse_m2, iou: None }))
    }

    fn epoch_end(&mut self, end: &EpochEnd, _best: &Best<MlpNet>) -> Result<(), MlpError> {
        self.epochs.push(EpochStats {
            epoch: end.at.epoch,
            train_mse_m2: end.train_loss,
            val_mse_m2: end.scores.mse_m2,
            train_secs: end.train_secs,
            val_secs: end.val_secs,
        });
        Ok(())
    }

    fn non_finite(&self, at: EpochAt, batch: usize, loss: f32) -> MlpError {
        MlpError::NonFiniteLoss { epoch: at.epoch, batch, loss }
    }

    fn paused(&self, _epochs_done: usize) -> MlpError {
        MlpError::Config { key: "epochs", problem: "stopped before the last epoch" }
    }
}

/// Train an MLP (or PoseMLP, per `cfg.with_pose`) on `train`, keeping the
/// epoch with the lowest masked MSE on `val`.
///
/// Runs on burn's flex CPU backend with autodiff, through the shared epoch
/// loop ([`crate::fit`]). Weight initialisation and the per-epoch row
/// shuffle come from a ChaCha8 generator seeded with `cfg.seed`, so a seed
/// gives the same model. `progress` advances once per batch (its length is
/// set here). A NaN or infinite loss stops training with
/// [`MlpError::NonFiniteLoss`] and returns no model.
pub fn train_mlp(
    train: &Dataset,
    val: &Dataset,
    cfg: &MlpConfig,
    progress: &ProgressBar,
) -> Result<(MlpDenoiser, TrainHistory), MlpError> {
    cfg.check()?;
    let (train_shape, val_shape) = (train.shape(), val.shape());
    if train_shape.episodes * train_shape.steps == 0 {
        return Err(MlpError::EmptySplit { split: "train" });
    }
    if val_shape.episodes * val_shape.steps == 0 {
        return Err(MlpError::EmptySplit { split: "val" });
    }
    if train_shape.slots != val_shape.slots {
        return Err(MlpError::SlotMismatch { train: train_shape.slots, val: val_shape.slots });
    }
    let spec = ModelSpec { slots: train_shape.slots, config: *cfg };
    let train_rows = Rows::new(train, &spec);
    let val_rows = Rows::new(val, &spec);

    let plain = Device::flex();
    let device = plain.clone().autodiff();
    device.seed(cfg.seed);
    // One generator: the weights first, then every epoch's shuffle.
    let mut rng = formats::rng_for(cfg.seed, 0);
    let net = MlpNet::init(&spec, &mut rng, &device);
    let mut learner = MlpLearner {
        net: Some(net),
        optim: AdamConfig::new().init(),
        learning_rate: cfg.learning_rate,
        train: &train_rows,
        val: &val_rows,
        buf: GatherBuf::default(),
        device,
        plain,
        epochs: Vec::with_capacity(cfg.epochs),
    };
    let schedule = Schedule { stages: &[cfg.epochs], samples: train_rows.len, batch: cfg.batch_size, patience: None };
    let best = fit(&mut learner, schedule, &mut rng, Start::default(), progress)?;
    let Some(kept) = best.mse else {
        return Err(MlpError::Config { key: "epochs", problem: "must be at least 1" });
    };
    let history = TrainHistory {
        raw_val_mse_m2: val_rows.raw_mse_m2(),
        train_rows: train_rows.len,
        epochs: learner.epochs,
        best_epoch: kept.index + 1,
        best_val_mse_m2: kept.score,
    };
    let weights = kept.model.to_weights(&spec)?;
    Ok((MlpDenoiser::from_weights(weights, history.clone()), history))
}
