//! Learned range denoisers on burn.
//!
//! [`mlp`] holds the paper's two learned baselines (section 4.3), MLP and
//! PoseMLP: fixed-order per-step networks on the padded multi-anchor vector.
//! They are trained here with burn (flex CPU backend, autodiff, Adam) and run
//! for inference on plain `f32` weights, so a trained model is `Send + Sync`,
//! allocates nothing per step and gives the same numbers in batch and in
//! streaming form.

pub mod allocator;
pub mod mlp;
pub mod proposed;
mod weights_file;

pub use mlp::{EpochStats, MlpConfig, MlpDenoiser, MlpError, ModelSpec, TrainHistory, masked_mse, train_mlp};
