/// Training, saving or loading an MLP failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MlpError {
    /// A configuration value cannot work.
    #[error("config `{key}` {problem}")]
    Config {
        /// The field.
        key: &'static str,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// A split has no rows to train or validate on.
    #[error("the {split} split has no episodes or no steps")]
    EmptySplit {
        /// `train` or `val`.
        split: &'static str,
    },
    /// Train and val disagree on the slot count.
    #[error("the train split has {train} slots per step, the val split {val}")]
    SlotMismatch {
        /// Slots in the train split.
        train: usize,
        /// Slots in the val split.
        val: usize,
    },
    /// The training loss became NaN or infinite; nothing was written.
    #[error("training loss is {loss} at epoch {epoch}, batch {batch}")]
    NonFiniteLoss {
        /// 1-based epoch.
        epoch: usize,
        /// 0-based batch within the epoch.
        batch: usize,
        /// The value.
        loss: f32,
    },
    /// The validation loss became NaN or infinite.
    #[error("validation masked MSE is {mse_m2} after epoch {epoch}")]
    NonFiniteValidation {
        /// 1-based epoch.
        epoch: usize,
        /// The value.
        mse_m2: f64,
    },
    /// A tensor could not be read back from the training engine.
    #[error("cannot read tensor `{tensor}` back from the training engine")]
    Readback {
        /// The tensor's name in the weight file.
        tensor: String,
        /// The engine's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A model file is not there, not readable, or not valid JSON
    /// (`config.json` or `history.json` with unknown or missing keys).
    #[error(transparent)]
    File(#[from] crate::model_files::FileError),
    /// The weight file could not be written or read, or does not fit `config.json`.
    #[error(transparent)]
    Weights(#[from] crate::weights_file::WeightsError),
}
