//! A trained MLP as a [`Denoiser`], and its model directory.

use std::path::Path;

use formats::N_MAX_ANCHORS;
use ndarray::Array2;
use range_filters::{Denoiser, EpisodeInput, StepInput, StreamingDenoiser};

use super::weights::{Scratch, Weights};
use super::{MlpConfig, MlpError, ModelSpec, TrainHistory, decode_step, encode_step};
use crate::model_files::{FileError, create_dir, read_json, write_json};

/// Weight file in a model directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Model spec (`ModelSpec`: slots and `MlpConfig`) in a model directory.
pub const CONFIG_FILE: &str = "config.json";
/// Training history in a model directory (written when known, optional on load).
pub const HISTORY_FILE: &str = "history.json";

/// A trained MLP or PoseMLP.
///
/// Inference runs on plain `f32` copies of the weights (see the crate
/// docs), so this is `Send + Sync` without a lock. The model reads and
/// writes [`MlpDenoiser::slots`] slots: an episode with fewer slots is padded
/// with unobserved ones; slots beyond the model's width are not estimated
/// and come out as 0.
#[derive(Debug, Clone)]
pub struct MlpDenoiser {
    weights: Weights,
    history: Option<TrainHistory>,
}

impl MlpDenoiser {
    pub fn from_weights(weights: Weights, history: TrainHistory) -> Self {
        Self { weights, history: Some(history) }
    }

    /// How the model was built and trained.
    pub fn config(&self) -> &MlpConfig {
        &self.weights.spec.config
    }

    /// Slots per step the model was trained on.
    pub fn slots(&self) -> usize {
        self.weights.spec.slots
    }

    /// Training history, when the model came from training or its directory has one.
    pub fn history(&self) -> Option<&TrainHistory> {
        self.history.as_ref()
    }

    /// Write `dir/model.safetensors`, `dir/config.json` and (when known)
    /// `dir/history.json`, creating `dir` if needed and replacing old files.
    pub fn save(&self, dir: &Path) -> Result<(), MlpError> {
        create_dir(dir)?;
        write_json(&dir.join(CONFIG_FILE), &self.weights.spec)?;
        if let Some(history) = &self.history {
            write_json(&dir.join(HISTORY_FILE), history)?;
        }
        Ok(self.weights.save(&dir.join(WEIGHTS_FILE), self.name())?)
    }

    /// Read a model directory written by [`MlpDenoiser::save`].
    ///
    /// The shapes come from `config.json`; every tensor of the weight file
    /// must be there with exactly those shapes, and no other tensor.
    pub fn load(dir: &Path) -> Result<Self, MlpError> {
        let config_path = dir.join(CONFIG_FILE);
        let spec: ModelSpec = read_json(&config_path)?;
        spec.config.check()?;
        if spec.slots == 0 || spec.slots > N_MAX_ANCHORS {
            return Err(MlpError::Config { key: "slots", problem: "must be between 1 and 12" });
        }
        let history_path = dir.join(HISTORY_FILE);
        let history = if history_path.exists() { Some(read_json(&history_path)?) } else { None };

        let path = dir.join(WEIGHTS_FILE);
        if !path.exists() {
            return Err(FileError::Missing { path }.into());
        }
        Ok(Self { weights: Weights::load(&spec, &path)?, history })
    }
}

/// One step through the network: encode, forward, decode into `out`.
fn run_step(weights: &Weights, scratch: &mut Scratch, pose: [f32; 2], d_obs: &[f32], mask: &[u8], out: &mut [f32]) {
    encode_step(&weights.spec, pose, d_obs, mask, &mut scratch.input);
    weights.forward_row(scratch);
    decode_step(&scratch.residual, mask, out);
}

impl Denoiser for MlpDenoiser {
    fn name(&self) -> &str {
        self.config().method_name()
    }

    /// All steps of the episode through the row kernel, with one set of
    /// buffers; the same arithmetic as [`Denoiser::streaming`], so the same bits.
    fn denoise(&self, input: &EpisodeInput) -> Array2<f32> {
        let (steps, slots) = (input.steps(), input.slots());
        let mut out = Array2::zeros((steps, slots));
        let mut scratch = self.weights.scratch();
        let mut d_obs = vec![0.0f32; slots];
        let mut mask = vec![0u8; slots];
        let mut row = vec![0.0f32; slots];
        for t in 0..steps {
            d_obs.iter_mut().zip(input.d_obs.row(t)).for_each(|(o, v)| *o = *v);
            mask.iter_mut().zip(input.mask.row(t)).for_each(|(o, v)| *o = *v);
            let pose = [input.pose[[t, 0]], input.pose[[t, 1]]];
            run_step(&self.weights, &mut scratch, pose, &d_obs, &mask, &mut row);
            out.row_mut(t).iter_mut().zip(&row).for_each(|(o, v)| *o = *v);
        }
        out
    }

    fn streaming(&self, _slots: usize) -> Box<dyn StreamingDenoiser + '_> {
        Box::new(MlpStream { weights: &self.weights, scratch: self.weights.scratch() })
    }
}

/// Per-step form: stateless, buffers allocated once.
#[derive(Debug)]
struct MlpStream<'a> {
    weights: &'a Weights,
    scratch: Scratch,
}

impl StreamingDenoiser for MlpStream<'_> {
    fn reset_slot(&mut self, _slot: usize) {}

    fn step(&mut self, input: &StepInput, out: &mut [f32]) {
        let n = input.slots.min(input.d_obs.len());
        run_step(self.weights, &mut self.scratch, input.pose, &input.d_obs[..n], &input.mask[..n], out);
        // A fixed-width model has no output past its slots: a live pipeline's
        // further anchors keep their ranges as measured.
        let width = self.weights.spec.slots;
        for s in width..n.min(out.len()) {
            out[s] = if input.mask[s] == 1 { input.d_obs[s] } else { 0.0 };
        }
    }
}
