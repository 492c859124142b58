//! Why training stopped.

/// Training could not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// The loss became NaN or infinite.
    #[error("stage {stage}, epoch {epoch}, batch {batch}: loss is {loss}")]
    NonFiniteLoss {
        /// 1 or 2.
        stage: u8,
        /// 1-based epoch within the stage.
        epoch: usize,
        /// 0-based batch.
        batch: usize,
        /// The value.
        loss: f32,
    },
    /// No stage-2 epoch ran, so there is no checkpoint.
    #[error("stage2_epochs must be at least 1")]
    NoStage2,
    /// `anchor_dropout` is not a probability below 1.
    #[error("anchor_dropout must be in [0, 1), got {0}")]
    AnchorDropout(f32),
    /// A setting out of its range (the learning-rate schedule, the forecast horizon), named.
    #[error("{0}")]
    Setting(String),
    /// A split has no episode.
    #[error("the {split} split is empty")]
    EmptySplit {
        /// `train` or `val`.
        split: &'static str,
    },
    /// The validation maps could not be made.
    #[error("mapping the validation split")]
    Mapping(#[from] mapper::EpisodeError),
    /// A checkpoint could not be written or read.
    #[error("checkpoint {path}: {problem}")]
    Checkpoint {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        problem: String,
    },
    /// Training stopped at `stop_after_epochs`; resume to go on.
    #[error("paused after {epochs_done} epochs; resume to go on")]
    Paused {
        /// Epochs finished so far.
        epochs_done: usize,
    },
    /// `--resume` found a checkpoint of other settings.
    #[error("{path} was written with other training settings: {key} is {found} there, {requested} now")]
    ResumeMismatch {
        /// The progress file.
        path: std::path::PathBuf,
        /// The first differing setting.
        key: String,
        /// Its value in the checkpoint.
        found: String,
        /// Its value now.
        requested: String,
    },
}
