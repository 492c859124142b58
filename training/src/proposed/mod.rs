//! The paper's two-stage training (section 3.2); see [`train`].
//!
//! * [`train`]: the epoch loop, [`train_proposed`];
//! * `trainer`: one Adam step at a time ([`Trainer`]);
//! * `batch`, `loss`: a batch's rows and the two stages' losses;
//! * `pool`: the data-parallel worker threads;
//! * `validate`: range MSE and polygon IoU after every epoch;
//! * `checkpoint`: checkpoint files and `--resume`;
//! * `save`: a finished training written as a model directory.

mod batch;
mod checkpoint;
mod error;
mod loss;
mod pool;
mod save;
pub mod train;
mod trainer;
mod validate;

pub use checkpoint::Checkpoints;
pub use error::TrainError;
pub use save::{CHECKPOINT_DIR, SaveError, finished, save_trained};
pub use train::{Trained, train_proposed};
pub use trainer::Trainer;
pub use validate::{denoise_split, validate, validation_mse};
