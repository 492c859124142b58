//! The JSON files beside a learned model's weights (`config.json`,
//! `history.json`): read and written one way for every method, with one
//! error that names the file.

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

/// A model's JSON file (or its folder) could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileError {
    /// A file of the model is not there.
    #[error("{path} does not exist")]
    Missing {
        /// The file.
        path: PathBuf,
    },
    /// The OS refused.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// The file does not parse (an unknown or missing key, a wrong type),
    /// or the value does not encode.
    #[error("{path}: invalid JSON")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message names the key and line.
        #[source]
        source: serde_json::Error,
    },
}

/// `dir`, created if missing.
pub(crate) fn create_dir(dir: &Path) -> Result<(), FileError> {
    Ok(std::fs::create_dir_all(dir).map_err(formats::IoError::at("creating", dir))?)
}

/// `value` as pretty JSON at `path`, over any earlier file.
pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), FileError> {
    let text = serde_json::to_string_pretty(value).map_err(|source| FileError::Json { path: path.into(), source })?;
    Ok(std::fs::write(path, text + "\n").map_err(formats::IoError::at("writing", path))?)
}

/// The text of `path`; a file that is not there is [`FileError::Missing`].
pub(crate) fn read_text(path: &Path) -> Result<String, FileError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(text),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(FileError::Missing { path: path.into() }),
        Err(e) => Err(formats::IoError::at("reading", path)(e).into()),
    }
}

/// `text` (of `path`) parsed as `T`.
pub(crate) fn parse_json<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T, FileError> {
    serde_json::from_str(text).map_err(|source| FileError::Json { path: path.into(), source })
}

/// The JSON file at `path` parsed as `T`.
pub(crate) fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, FileError> {
    parse_json(&read_text(path)?, path)
}
