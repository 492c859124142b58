use std::path::PathBuf;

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
    /// A tensor could not be read back from burn.
    #[error("cannot read tensor `{tensor}` back from burn")]
    Readback {
        /// The tensor's name in the weight file.
        tensor: String,
        /// burn's error.
        source: burn::tensor::DataError,
    },
    /// A model file is not there.
    #[error("{path} does not exist")]
    MissingFile {
        /// The file.
        path: PathBuf,
    },
    /// Reading or writing a file failed.
    #[error("cannot access {path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// `config.json` or `history.json` is not valid, or has unknown or missing keys.
    #[error("{path}: invalid JSON")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message names the key and line.
        source: serde_json::Error,
    },
    /// The safetensors file could not be written or read.
    #[error("{path}: safetensors error")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// burn-store's error.
        source: burn::store::SafetensorsStoreError,
    },
    /// The weight file lacks a tensor that `config.json` implies.
    #[error("{path}: no tensor `{tensor}`, which config.json implies")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
    },
    /// The weight file has a tensor that `config.json` does not imply.
    #[error("{path}: tensor `{tensor}` is not part of the model config.json describes")]
    UnexpectedTensor {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
    },
    /// A tensor's shape disagrees with `config.json`.
    #[error("{path}: tensor `{tensor}` has shape {found:?}, config.json implies {expected:?}")]
    TensorShape {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
        /// Shape the config implies.
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
    },
    /// A tensor could not be applied for another reason (dtype, adapter).
    #[error("{path}: cannot load tensor `{tensor}`")]
    TensorLoad {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
        /// burn-store's error.
        source: Box<burn::store::ApplyError>,
    },
}
