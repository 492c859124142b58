//! The paper's pose-conditioned permutation-equivariant predictive denoiser
//! (section 3): the network's weights, its one-bin-at-a-time streaming form
//! and its model directory. Its batch pass (a burn module) and its two-stage
//! training are in the `training` crate.
//!
//! ```text
//! h_t,i    = phi([d_obs m / 50 m, m, p_t / 50 m (, s_t,i) (, k_i)])  shared MLP per anchor stream
//!                                           (p_t: the pose, or its encoding: see `PoseEncoding`;
//!                                            s: the optional range step, see `range_step`;
//!                                            k: the optional calibrated flag, see
//!                                            `ProposedConfig::calibration_input`)
//! hh_t+1,i = GRU(h_1..t,i)                                    shared GRU, state per stream
//! c_t+1    = rho(sum_i m hh_t+1,i / (sum_i m + eps))          masked mean over anchors
//! d_t+1,i  = softplus(d_obs + g([hh, c, p (, h)])) m          residual decoder, gated
//! ```
//!
//! Every per-anchor operator shares its weights across slots and the only
//! cross-slot path is a masked mean, so re-indexing the slots re-indexes the
//! output in the same way (eq. 7), and a slot whose mask is 0 outputs exactly
//! 0 and adds exactly nothing to the context. `same_step_feature` feeds the
//! same-step local feature `h` to the decoder too (the SPEC's open question);
//! both variants are built by the same code.

mod model;
mod pose;
mod record;
mod stream;
mod weights;

use serde::{Deserialize, Serialize};

pub use formats::RangeTarget;
pub use model::{CONFIG_FILE, Criterion, Kept, MAX_WIDTH, MethodTag, ModelError, ModelFile, ProposedDenoiser};
pub use pose::{POSE_ENCODINGS, PoseEncoder, PoseEncoding};
pub use record::{Diagnostics, EpochRecord, LrSchedule, Pretext, TrainConfig};
pub use stream::{Layer, StreamNet, StreamState};
pub use weights::{LAYER_NAMES, ProposedWeights};

/// Ranges and positions are divided by this before entering the network.
pub const SCALE_M: f32 = crate::mlp::SCALE_M;

/// The range step feature is the step from the stream's previous range in
/// units of this: a good range's few centimetres of jitter are then a
/// tenth, where `d / S` shows them as a thousandth.
pub const RANGE_STEP_M: f32 = 0.25;

/// The range step feature is clipped to this many [`RANGE_STEP_M`] (4 m).
pub const RANGE_STEP_CLIP: f32 = 16.0;

/// The range step feature of a range `d` observed after `previous` (the
/// stream's last observed range, `None` for its first): how far the range
/// moved, in [`RANGE_STEP_M`], clipped; 0 for a stream's first range. How
/// much a stream's ranges jitter beyond what the motion explains is what
/// tells near-clean ranges from noisy ones, and `d / S` alone hides it.
pub fn range_step(d: f32, previous: Option<f32>) -> f32 {
    previous.map_or(0.0, |p| ((d - p) / RANGE_STEP_M).clamp(-RANGE_STEP_CLIP, RANGE_STEP_CLIP))
}

/// Numerical-stability constant of the masked mean.
pub const CONTEXT_EPS: f32 = 1e-6;

/// Shapes of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProposedConfig {
    /// Width of the local feature, the GRU state and the context (H).
    pub hidden: usize,
    /// Width of the decoder's hidden layer.
    pub decoder_hidden: usize,
    /// Whether the decoder also sees the same-step local feature `h_t`.
    pub same_step_feature: bool,
    /// How the pose enters the network (absent in older files: the paper's absolute pose).
    #[serde(default)]
    pub pose_encoding: PoseEncoding,
    /// The instant its output is the range at: the bin's close (absent in
    /// older files) or where each range was measured ([`RangeTarget`]).
    #[serde(default)]
    pub target: RangeTarget,
    /// Whether the encoder also sees each range's step from the stream's
    /// previous range ([`range_step`]; absent in older files: no).
    #[serde(default)]
    pub range_step: bool,
    /// Whether the decoder also outputs each range's log-variance (a second
    /// output of its last layer, mask-gated like the range): the weight the
    /// mapper gives that range (absent in older files: no).
    #[serde(default)]
    pub uncertainty: bool,
    /// Whether the encoder also sees, per slot, whether its ranges were
    /// corrected by a range calibration (1) or are as measured (0): a model
    /// trained on radios with systematic errors removes what it learned of
    /// a typical radio's error only where no calibration did (absent in
    /// older files: no).
    #[serde(default)]
    pub calibration_input: bool,
}

impl ProposedConfig {
    /// The paper's configuration: H = 256, decoder hidden 256.
    pub fn paper() -> Self {
        Self {
            hidden: 256,
            decoder_hidden: 256,
            same_step_feature: false,
            pose_encoding: PoseEncoding::Absolute,
            target: RangeTarget::Close,
            range_step: false,
            uncertainty: false,
            calibration_input: false,
        }
    }

    /// The small default model: H = 64.
    pub fn small() -> Self {
        Self { hidden: 64, decoder_hidden: 64, ..Self::paper() }
    }

    /// Inputs of the encoder: `[d m / S, m, p / S]`, the range step, and the calibrated flag.
    pub fn encoder_inputs(&self) -> usize {
        4 + usize::from(self.range_step) + usize::from(self.calibration_input)
    }

    /// Outputs of the decoder's last layer: the range correction, and the log-variance.
    pub fn decoder_outputs(&self) -> usize {
        1 + usize::from(self.uncertainty)
    }

    /// Inputs of the decoder.
    pub fn decoder_inputs(&self) -> usize {
        2 * self.hidden + 2 + if self.same_step_feature { self.hidden } else { 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::{RANGE_STEP_CLIP, RANGE_STEP_M, range_step};

    #[test]
    fn the_range_step_is_the_move_since_the_last_range_in_quarter_metres_clipped() {
        assert_eq!(range_step(10.0, None), 0.0, "a stream's first range has no step");
        assert!((range_step(10.05, Some(10.0)) - 0.05 / RANGE_STEP_M).abs() < 1e-4);
        assert!((range_step(9.5, Some(10.0)) + 2.0).abs() < 1e-5);
        assert_eq!(range_step(100.0, Some(10.0)), RANGE_STEP_CLIP);
        assert_eq!(range_step(0.0, Some(50.0)), -RANGE_STEP_CLIP);
    }
}
