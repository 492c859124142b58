//! The learned denoisers as burn modules, for training: their batch forward
//! passes with autodiff, initialised from and exported to the plain weights
//! that `denoisers` runs and saves.

mod mlp;
mod proposed;

pub use mlp::MlpNet;
pub use proposed::{Outputs, ProposedNet, Streams};
