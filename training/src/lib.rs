//! Training of conemap's learned denoisers (the models' weights, files and
//! inference are in the `denoisers` crate, which links no burn).
//!
//! * [`nets`]: the networks as burn modules, with their batch passes.
//! * [`fit`]: the one epoch loop both train with.
//! * [`mlp`]: the MLP and PoseMLP baselines, trained on every episode step.
//! * [`proposed`]: the paper's two-stage training, with data-parallel
//!   workers, checkpoints and `--resume`.
//! * [`plot`]: training-history plots.
//! * [`allocator`]: the binaries' allocator settings.

pub mod allocator;
pub mod fit;
pub mod mlp;
pub mod nets;
pub mod plot;
pub mod proposed;
