//! Weights files whose bytes depend on the weights alone.

use std::path::{Path, PathBuf};

use burn::store::{ApplyError, ApplyResult, SafetensorsStore, SafetensorsStoreError};

/// A store that writes `path` (over any earlier file) with a single metadata
/// entry, `method`. burn's default metadata (format, producer, version) is
/// handed to the safetensors writer as a `HashMap`, so with it the header's
/// key order, and so the file's bytes, change from one save to the next.
pub(crate) fn safetensors_writer(path: &Path, method: &str) -> SafetensorsStore {
    SafetensorsStore::from_file(path).overwrite(true).clear_metadata().metadata("method", method)
}

/// A store that reads `path`, every tensor checked by [`check_applied`].
pub(crate) fn safetensors_reader(path: &Path) -> SafetensorsStore {
    SafetensorsStore::from_file(path).allow_partial(true).validate(false)
}

/// A weight file that could not be written or read, or does not fit the
/// network its `config.json` describes.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WeightsError {
    /// The safetensors file could not be written or read.
    #[error("{path}: safetensors error")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// burn-store's error.
        #[source]
        source: SafetensorsStoreError,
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
        #[source]
        source: Box<ApplyError>,
    },
}

/// What loading `path` into a network gave, as an error where the file and
/// the network disagree: every tensor the network has must be in the file
/// with its shape, and no other.
pub(crate) fn check_applied(
    path: &Path,
    loaded: Result<ApplyResult, SafetensorsStoreError>,
) -> Result<(), WeightsError> {
    let path = path.to_path_buf();
    let applied = loaded.map_err(|source| WeightsError::Safetensors { path: path.clone(), source })?;
    if let Some(error) = applied.errors.into_iter().next() {
        return Err(match error {
            ApplyError::ShapeMismatch { path: tensor, expected, found } => {
                WeightsError::TensorShape { path, tensor, expected: expected.to_vec(), found: found.to_vec() }
            }
            other => {
                let tensor = match &other {
                    ApplyError::ShapeMismatch { path, .. }
                    | ApplyError::DTypeMismatch { path, .. }
                    | ApplyError::AdapterError { path, .. }
                    | ApplyError::LoadError { path, .. } => path.clone(),
                };
                WeightsError::TensorLoad { path, tensor, source: Box::new(other) }
            }
        });
    }
    if let Some((tensor, _)) = applied.missing.into_iter().next() {
        return Err(WeightsError::MissingTensor { path, tensor });
    }
    if let Some(tensor) = applied.unused.into_iter().next() {
        return Err(WeightsError::UnexpectedTensor { path, tensor });
    }
    Ok(())
}
