//! MLP and PoseMLP: fixed-order per-step denoisers (paper section 4.3).
//!
//! One step is one sample. The network sees the padded slot vector in
//! dataset order, which is what makes this baseline collapse under slot
//! permutation and anchor dropout in the stress tests:
//!
//! ```text
//! input  = [ d_obs * m / 50 m  (N) | m  (N) | pose / 50 m  (2, PoseMLP only) ]
//! hidden = `layers` x (Linear `hidden` + ReLU)
//! r      = Linear N                                  (ranges, in 50 m units)
//! d_hat  = m * 50 m * r
//! ```
//!
//! The network predicts the ranges themselves, each output slot from the
//! whole padded vector, as the paper's baseline does. A residual form
//! (`d_hat = m (d_obs + 50 m r)`) was measured too: it reached a slightly
//! lower test MSE (3.44 against 3.54 m^2 on the seed-7 challenging split) but
//! stayed close to the identity on every slot, so it barely noticed a slot
//! permutation (3.52 m^2) and was no longer the fixed-order baseline the
//! paper stresses. Training minimises the
//! masked MSE to `d_gt` over observed entries, in square metres, with Adam;
//! the epoch with the lowest validation masked MSE is kept (the paper's rule
//! for the learned baselines).

mod denoiser;
mod error;
mod history;
mod weights;

use serde::{Deserialize, Serialize};

pub use denoiser::MlpDenoiser;
pub use error::MlpError;
pub use history::{EpochStats, TrainHistory};
pub use weights::{Dense, Scratch, Weights};

/// Ranges and tag positions are divided by this before they enter the
/// network, and the residual it predicts is in these units. 50 m is about
/// the largest range on the 60 m x 60 m simulated site.
pub const SCALE_M: f32 = 50.0;

/// How to build and train an MLP or PoseMLP.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpConfig {
    /// Feed the tag pose too (PoseMLP) or not (MLP).
    pub with_pose: bool,
    /// Width of every hidden layer.
    pub hidden: usize,
    /// Number of hidden layers.
    pub layers: usize,
    /// Passes over the training rows.
    pub epochs: usize,
    /// Rows (episode steps) per Adam step.
    pub batch_size: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Seeds weight initialisation and the row shuffle.
    pub seed: u64,
}

impl Default for MlpConfig {
    /// 256-256 ReLU, 20 epochs of batches of 512 rows at learning rate 1e-4:
    /// about a minute per model on 2 cores for the challenging train split.
    /// Predicting ranges directly (not a residual) needs more epochs than a
    /// residual would; the kept checkpoint is the best validation epoch.
    fn default() -> Self {
        Self { with_pose: false, hidden: 256, layers: 2, epochs: 20, batch_size: 512, learning_rate: 1e-4, seed: 0 }
    }
}

impl MlpConfig {
    /// The PoseMLP variant of the default.
    pub fn pose() -> Self {
        Self { with_pose: true, ..Self::default() }
    }

    /// The method's name as the evaluation knows it.
    pub fn method_name(&self) -> &'static str {
        if self.with_pose { "posemlp" } else { "mlp" }
    }

    /// Reject settings that cannot train, naming the field.
    pub fn check(&self) -> Result<(), MlpError> {
        let positive = |key: &'static str, value: usize| {
            if value == 0 { Err(MlpError::Config { key, problem: "must be at least 1" }) } else { Ok(()) }
        };
        positive("hidden", self.hidden)?;
        positive("layers", self.layers)?;
        positive("epochs", self.epochs)?;
        positive("batch_size", self.batch_size)?;
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(MlpError::Config { key: "learning_rate", problem: "must be a positive finite number" });
        }
        Ok(())
    }
}

/// What fixes a trained model's shapes: its configuration and the slot
/// count it was trained on. Saved as `config.json` beside the weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Anchor slots per step (N) the model reads and writes.
    pub slots: usize,
    /// How it was built and trained.
    pub config: MlpConfig,
}

impl ModelSpec {
    /// Values per input row.
    pub fn inputs(&self) -> usize {
        2 * self.slots + if self.config.with_pose { 2 } else { 0 }
    }

    /// `(inputs, outputs)` of every linear layer, input side first.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        let hidden = self.config.hidden;
        let mut dims = Vec::with_capacity(self.config.layers + 1);
        dims.push((self.inputs(), hidden));
        dims.extend(std::iter::repeat_n((hidden, hidden), self.config.layers - 1));
        dims.push((hidden, self.slots));
        dims
    }
}

/// Write one step's network input into `out` (length [`ModelSpec::inputs`]).
///
/// `d_obs` and `mask` may be shorter than the model's slot count (the rest
/// reads as unobserved) or longer (the extra slots are not seen).
pub fn encode_step(spec: &ModelSpec, pose: [f32; 2], d_obs: &[f32], mask: &[u8], out: &mut [f32]) {
    debug_assert_eq!(out.len(), spec.inputs());
    let n = spec.slots;
    let (ranges, rest) = out.split_at_mut(n);
    let (observed, pose_out) = rest.split_at_mut(n);
    ranges.fill(0.0);
    observed.fill(0.0);
    for (slot, (d, m)) in d_obs.iter().zip(mask).take(n).enumerate() {
        if *m == 1 {
            ranges[slot] = d / SCALE_M;
            observed[slot] = 1.0;
        }
    }
    if spec.config.with_pose {
        pose_out[0] = pose[0] / SCALE_M;
        pose_out[1] = pose[1] / SCALE_M;
    }
}

/// Turn the network's output into gated ranges: `m * 50 m * r`.
pub fn decode_step(output: &[f32], mask: &[u8], out: &mut [f32]) {
    for (slot, o) in out.iter_mut().enumerate() {
        let observed = mask.get(slot) == Some(&1);
        *o = match (observed, output.get(slot)) {
            (true, Some(r)) => SCALE_M * r,
            _ => 0.0,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_scales_gates_and_pads() {
        let spec = ModelSpec { slots: 4, config: MlpConfig::pose() };
        let mut x = vec![9.0; spec.inputs()];
        encode_step(&spec, [25.0, -50.0], &[10.0, 99.0, 5.0], &[1, 0, 1], &mut x);
        assert_eq!(x, [0.2, 0.0, 0.1, 0.0, 1.0, 0.0, 1.0, 0.0, 0.5, -1.0]);
        let spec = ModelSpec { slots: 2, config: MlpConfig::default() };
        let mut x = vec![9.0; spec.inputs()];
        encode_step(&spec, [25.0, -50.0], &[10.0, 20.0, 5.0], &[1, 1, 1], &mut x);
        assert_eq!(x, [0.2, 0.4, 1.0, 1.0]);
    }

    #[test]
    fn decoding_scales_observed_slots_only() {
        let mut out = [7.0; 4];
        decode_step(&[0.125, 0.125, 0.03125], &[1, 0, 1, 1], &mut out);
        assert_eq!(out, [6.25, 0.0, 1.5625, 0.0]);
    }

    #[test]
    fn configs_are_checked_and_round_trip_through_json() {
        assert!(MlpConfig::default().check().is_ok());
        let bad = MlpConfig { hidden: 0, ..MlpConfig::default() };
        assert!(matches!(bad.check(), Err(MlpError::Config { key: "hidden", .. })));
        let spec = ModelSpec { slots: 12, config: MlpConfig::pose() };
        let text = serde_json::to_string(&spec).unwrap();
        assert_eq!(serde_json::from_str::<ModelSpec>(&text).unwrap(), spec);
        assert_eq!(spec.inputs(), 26);
        assert_eq!(spec.layer_dims(), [(26, 256), (256, 256), (256, 12)]);
    }
}
