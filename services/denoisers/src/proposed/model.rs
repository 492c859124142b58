//! A trained network as a denoiser: batch and streaming forms behind the
//! shared `denoise` interface, and its model directory (`config.json`,
//! `model.safetensors`, `history.json`).

use std::path::{Path, PathBuf};

use formats::MAX_SLOTS;
use ndarray::Array2;
use range_filters::{Denoiser, EpisodeInput, StepInput, StreamingDenoiser};
use serde::{Deserialize, Serialize};

use super::{EpochRecord, PoseEncoder, ProposedConfig, ProposedWeights, StreamNet, StreamState, TrainConfig};
use crate::model_files::{read_json, read_text, write_json};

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

/// The paper's model as a denoiser. Batch and streaming inference both run
/// the packed kernel ([`StreamNet`]), one step at a time, so the two give
/// the same bits and a loaded model is `Send + Sync` without a lock.
#[derive(Debug)]
pub struct ProposedDenoiser {
    weights: ProposedWeights,
    stream: StreamNet,
    file: ModelFile,
    history: Vec<EpochRecord>,
}

impl ProposedDenoiser {
    /// Wrap a network's weights (trained: `training::nets::ProposedNet::export`).
    pub fn new(
        weights: ProposedWeights,
        model: ProposedConfig,
        training: Option<TrainConfig>,
        history: Vec<EpochRecord>,
    ) -> Self {
        Self {
            stream: StreamNet::new(&weights, &model),
            weights,
            file: ModelFile { method: MethodTag::Proposed, model, training, kept: None },
            history,
        }
    }

    /// An untrained network of `model` with weights drawn from `seed`
    /// ([`ProposedWeights::seeded`]): for tests and benchmarks.
    pub fn seeded(model: ProposedConfig, seed: u64) -> Self {
        Self::new(ProposedWeights::seeded(&model, seed), model, None, Vec::new())
    }

    /// Record which checkpoint this is.
    pub fn with_kept(mut self, kept: Kept) -> Self {
        self.file.kept = Some(kept);
        self
    }

    /// A copy whose set context is switched off (rho's weights and bias
    /// zeroed, so c = relu(0) = 0): the paper's "w/o context (runtime)".
    pub fn without_context(&self) -> Self {
        let weights = self.weights.without_context();
        Self {
            stream: StreamNet::new(&weights, &self.file.model),
            weights,
            file: self.file,
            history: self.history.clone(),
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

    /// The network's weights.
    pub fn weights(&self) -> &ProposedWeights {
        &self.weights
    }

    /// Write the model directory.
    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        crate::model_files::create_dir(dir)?;
        write_json(&dir.join(CONFIG_FILE), &self.file)?;
        write_json(&dir.join(HISTORY_FILE), &self.history)?;
        Ok(self.weights.save(&dir.join(WEIGHTS_FILE))?)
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
        let weights = ProposedWeights::load(&file.model, &path)?;
        Ok(Self { stream: StreamNet::new(&weights, &file.model), weights, file, history })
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
        self.episode(input, false).0
    }

    fn log_variance(&self, input: &EpisodeInput) -> Option<Array2<f32>> {
        if !self.file.model.uncertainty {
            return None;
        }
        self.episode(input, true).1
    }

    fn streaming(&self, slots: usize) -> Box<dyn StreamingDenoiser + '_> {
        Box::new(self.stream_state(slots))
    }
}

impl ProposedDenoiser {
    fn stream_state(&self, slots: usize) -> ProposedStream<'_> {
        ProposedStream {
            net: &self.stream,
            state: self.stream.state(slots),
            mask: [0.0; MAX_SLOTS],
            pose: PoseEncoder::new(self.file.model.pose_encoding),
        }
    }

    /// One episode step by step through the kernel: its ranges [T,N] and,
    /// where `with_log_var` and the network has the uncertainty output,
    /// their log-variances [T,N].
    fn episode(&self, input: &EpisodeInput, with_log_var: bool) -> (Array2<f32>, Option<Array2<f32>>) {
        let (t, n) = (input.steps(), input.slots().min(MAX_SLOTS));
        let mut stream = self.stream_state(n);
        let mut ranges = Array2::zeros((t, input.slots()));
        let mut log_var = (with_log_var && self.file.model.uncertainty).then(|| ranges.clone());
        let mut row = [0.0f32; MAX_SLOTS];
        for k in 0..t {
            stream.step(&input.step(k), &mut row[..n]);
            ranges.row_mut(k).iter_mut().zip(&row[..n]).for_each(|(o, r)| *o = *r);
            if let (Some(out), Some(v)) = (&mut log_var, stream.log_variance()) {
                out.row_mut(k).iter_mut().zip(v).for_each(|(o, v)| *o = *v);
            }
        }
        (ranges, log_var)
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
