//! Inference of conemap's learned range denoisers on plain `f32` arrays,
//! their model directories, and the one method registry.
//!
//! * [`mlp`]: the paper's two learned baselines (section 4.3), MLP and
//!   PoseMLP: fixed-order per-step networks on the padded multi-anchor
//!   vector, run on plain `f32` weights, so a loaded model is `Send + Sync`,
//!   allocates nothing per step and gives the same numbers in batch and in
//!   streaming form.
//! * [`proposed`]: the paper's network: its weights, its packed streaming
//!   kernel (which the batch `denoise` runs too) and its model directory.
//! * [`method`]: every method by name, loaded from its method directory.
//!
//! Training, and the networks as burn modules, live in the `training` crate;
//! nothing here trains, plots or simulates, and weight files are read with
//! the `safetensors` crate alone ([`weights_file`]), so the live denoiser
//! service links no burn.

pub mod method;
pub mod mlp;
pub mod model_files;
pub mod proposed;
pub mod weights_file;

pub use method::{MethodError, MethodFile, MethodName};
pub use mlp::{EpochStats, MlpConfig, MlpDenoiser, MlpError, ModelSpec, TrainHistory};
