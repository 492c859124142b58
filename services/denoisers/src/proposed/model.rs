//! A trained network as a denoiser: batch and streaming forms behind the
//! shared `denoise` interface, and its model directory (`config.json`,
//! `model.safetensors`, `history.json`).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use burn::store::ModuleSnapshot;
use burn::tensor::Device;
use formats::MAX_SLOTS;
use ndarray::Array2;
use range_filters::{Denoiser, EpisodeInput, StepInput, StreamingDenoiser};
use serde::{Deserialize, Serialize};

use super::{EpochRecord, PoseEncoder, ProposedConfig, ProposedNet, StreamNet, StreamState, TrainConfig};
use crate::model_files::{read_json, read_text, write_json};
use crate::weights_file::WeightsError;

/// A model directory's settings file ([`ModelFile`]): a directory holds a
/// model when it holds this.
pub const CONFIG_FILE: &str = "config.json";
const WEIGHTS_FILE: &str = "model.safetensors";
const HISTORY_FILE: &str = "history.json";

/// A model directory could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A model file is not there, not readable, or not valid JSON (an
    /// unknown or missing key, a wrong type).
    #[error(transparent)]
    File(#[from] crate::model_files::FileError),
    /// `config.json` parses but describes no network this build makes.
    #[error("{path}: {problem}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The weight file could not be written or read, or does not fit `config.json`.
    #[error(transparent)]
    Weights(#[from] crate::weights_file::WeightsError),
}

/// What `config.json` holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always `proposed`.
    pub method: MethodTag,
    /// The network's shapes.
    pub model: ProposedConfig,
    /// How it was trained, when known.
    pub training: Option<TrainConfig>,
    /// Which epoch of training this is and why it was kept, when known.
    #[serde(default)]
    pub kept: Option<Kept>,
}

/// The widest layer a model file may ask for: the paper's H is 256; a
/// wider one would be a typo or a hostile file (a width of 10^12 would ask
/// for terabytes before any weight is read).
pub const MAX_WIDTH: usize = 4096;

impl ModelFile {
    /// Parse `config.json`'s text and check that it describes a network
    /// this build can make: widths from 1 to [`MAX_WIDTH`]. `path` names
    /// the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ModelError> {
        let file: Self = crate::model_files::parse_json(text, path)?;
        let widths = [("hidden", file.model.hidden), ("decoder_hidden", file.model.decoder_hidden)];
        for (key, width) in widths {
            if !(1..=MAX_WIDTH).contains(&width) {
                return Err(ModelError::Config {
                    path: path.into(),
                    problem: format!("model.{key} = {width}: give a width from 1 to {MAX_WIDTH}"),
                });
            }
        }
        if let Some(t) = &file.training
            && t.model != file.model
        {
            return Err(ModelError::Config {
                path: path.into(),
                problem: "training.model disagrees with model: the file was edited by hand or is corrupt".into(),
            });
        }
        Ok(file)
    }
}

/// Which checkpoint a model directory holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kept {
    /// The selection rule.
    pub criterion: Criterion,
    /// Its stage-2 epoch (1-based).
    pub epoch: usize,
    /// Validation range MSE of that epoch, m^2.
    pub val_mse_m2: f64,
    /// Validation polygon IoU of that epoch.
    pub val_iou: Option<f64>,
}

impl Kept {
    /// The stage-2 epoch of `history` that `criterion` keeps (by IoU, falling
    /// back to range MSE when no epoch had a polygon).
    pub fn select(history: &[EpochRecord], criterion: Criterion) -> Option<Self> {
        let by_mse = || history.iter().filter(|e| e.stage == 2).min_by(|a, b| a.val_mse_m2.total_cmp(&b.val_mse_m2));
        let best = match criterion {
            Criterion::Range => by_mse(),
            Criterion::Iou => history
                .iter()
                .filter(|e| e.stage == 2 && e.val_iou.is_some())
                .max_by(|a, b| a.val_iou.unwrap_or(0.0).total_cmp(&b.val_iou.unwrap_or(0.0)))
                .or_else(by_mse),
        }?;
        Some(Self { criterion, epoch: best.epoch, val_mse_m2: best.val_mse_m2, val_iou: best.val_iou })
    }
}

/// How the kept checkpoint was chosen among the stage-2 epochs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Criterion {
    /// Highest validation polygon IoU (the paper's choice).
    Iou,
    /// Lowest validation range MSE.
    Range,
}

/// The method tag in `config.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MethodTag {
    /// The paper's model.
    Proposed,
}

/// The paper's model as a denoiser.
#[derive(Debug)]
pub struct ProposedDenoiser {
    net: Mutex<ProposedNet>,
    stream: StreamNet,
    file: ModelFile,
    history: Vec<EpochRecord>,
    device: Device,
}

impl ProposedDenoiser {
    /// Wrap a trained network.
    pub fn new(
        net: ProposedNet,
        model: ProposedConfig,
        training: Option<TrainConfig>,
        history: Vec<EpochRecord>,
    ) -> Self {
        Self {
            stream: StreamNet::from_net(&net),
            net: Mutex::new(net),
            file: ModelFile { method: MethodTag::Proposed, model, training, kept: None },
            history,
            device: Device::flex(),
        }
    }

    /// An untrained network of `model` with weights drawn from `seed`
    /// ([`ProposedNet::seeded`]): for tests and benchmarks.
    pub fn seeded(model: ProposedConfig, seed: u64) -> Self {
        Self::new(ProposedNet::seeded(&model, &Device::flex(), seed), model, None, Vec::new())
    }

    /// Record which checkpoint this is.
    pub fn with_kept(mut self, kept: Kept) -> Self {
        self.file.kept = Some(kept);
        self
    }

    /// A copy whose set context is switched off (rho's weights and bias
    /// zeroed, so c = relu(0) = 0): the paper's "w/o context (runtime)".
    pub fn without_context(&self) -> Self {
        let net = self.net.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone().without_context();
        Self {
            stream: StreamNet::from_net(&net),
            net: Mutex::new(net),
            file: self.file,
            history: self.history.clone(),
            device: self.device.clone(),
        }
    }

    /// Shapes and training settings.
    pub fn file(&self) -> &ModelFile {
        &self.file
    }

    /// Per-epoch training record (empty when loaded without one).
    pub fn history(&self) -> &[EpochRecord] {
        &self.history
    }

    /// Write the model directory.
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        crate::model_files::create_dir(dir)?;
        write_json(&dir.join(CONFIG_FILE), &self.file)?;
        write_json(&dir.join(HISTORY_FILE), &self.history)?;
        let path = dir.join(WEIGHTS_FILE);
        let mut store = crate::weights_file::safetensors_writer(&path, "proposed");
        let net = self.net.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        Ok(net.save_into(&mut store).map_err(|source| WeightsError::Safetensors { path, source })?)
    }

    /// Read a model directory written by [`Self::save`]; every tensor must be
    /// there with the shapes `config.json` implies, and no other.
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        let config_path = dir.join(CONFIG_FILE);
        let file = ModelFile::parse(&read_text(&config_path)?, &config_path)?;
        let history_path = dir.join(HISTORY_FILE);
        let history = if history_path.exists() { read_json(&history_path)? } else { Vec::new() };
        let path = dir.join(WEIGHTS_FILE);
        if !path.exists() {
            return Err(crate::model_files::FileError::Missing { path }.into());
        }
        let device = Device::flex();
        let mut net = ProposedNet::init(&file.model, &device);
        let mut store = crate::weights_file::safetensors_reader(&path);
        crate::weights_file::check_applied(&path, net.load_from(&mut store))?;
        Ok(Self { stream: StreamNet::from_net(&net), net: Mutex::new(net), file, history, device })
    }
}

impl Denoiser for ProposedDenoiser {
    fn name(&self) -> &str {
        "proposed"
    }

    fn target(&self) -> formats::RangeTarget {
        self.file.model.target
    }

    fn denoise(&self, input: &EpisodeInput) -> Array2<f32> {
        self.batch_pass(input).0.unwrap_or_else(|| Array2::zeros((input.steps(), input.slots())))
    }

    fn log_variance(&self, input: &EpisodeInput) -> Option<Array2<f32>> {
        if !self.file.model.uncertainty {
            return None;
        }
        self.batch_pass(input).1
    }

    fn streaming(&self, slots: usize) -> Box<dyn StreamingDenoiser + '_> {
        Box::new(ProposedStream {
            net: &self.stream,
            state: self.stream.state(slots),
            mask: [0.0; MAX_SLOTS],
            pose: PoseEncoder::new(self.file.model.pose_encoding),
        })
    }
}

impl ProposedDenoiser {
    /// One episode through the batch network: its ranges and, with the
    /// uncertainty output, their log-variances, each [T,N] (`None` when the
    /// network's output does not have the episode's shape).
    fn batch_pass(&self, input: &EpisodeInput) -> (Option<Array2<f32>>, Option<Array2<f32>>) {
        let (t, n) = (input.steps(), input.slots());
        let pose = self.file.model.pose_encoding.encode_episodes(input.pose.insert_axis(ndarray::Axis(0)));
        let d_obs = input.d_obs.insert_axis(ndarray::Axis(0));
        let mask = input.mask.mapv(f32::from).insert_axis(ndarray::Axis(0));
        let calibrated = input.calibrated.map(|c| c.mapv(f32::from).insert_axis(ndarray::Axis(0)));
        let net = self.net.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let (d_hat, log_var) = net.denoise_with_log_var(
            pose.view(),
            d_obs,
            mask.view(),
            calibrated.as_ref().map(|c| c.view()),
            &self.device,
        );
        let episode =
            |a: ndarray::Array3<f32>| Some(a.index_axis_move(ndarray::Axis(0), 0)).filter(|a| a.dim() == (t, n));
        (episode(d_hat), log_var.and_then(episode))
    }

    /// The plain-array streaming form (no allocation per step).
    pub fn stream_net(&self) -> &StreamNet {
        &self.stream
    }
}

/// Per-slot GRU state carried from bin to bin.
#[derive(Debug)]
struct ProposedStream<'a> {
    net: &'a StreamNet,
    state: StreamState,
    mask: [f32; MAX_SLOTS],
    pose: PoseEncoder,
}

impl StreamingDenoiser for ProposedStream<'_> {
    fn reset_slot(&mut self, slot: usize) {
        self.net.reset_slot(&mut self.state, slot);
    }

    fn step(&mut self, input: &StepInput, out: &mut [f32]) {
        let n = input.slots.min(MAX_SLOTS);
        for (m, &v) in self.mask.iter_mut().zip(&input.mask[..n]) {
            *m = f32::from(v);
        }
        let pose = self.pose.next(input.pose);
        for (s, &c) in input.calibrated[..n].iter().enumerate() {
            self.net.set_calibrated(&mut self.state, s, c == 1);
        }
        self.net.step(&mut self.state, pose, &input.d_obs[..n], &self.mask[..n], out);
    }

    fn log_variance(&self) -> Option<&[f32]> {
        self.state.log_var()
    }
}
