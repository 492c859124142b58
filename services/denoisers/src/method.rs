//! The one method registry: every denoising method by name, parsed once,
//! and loaded with the parameters the evaluation chose for it, so that the
//! evaluation (`eval`) and the live denoiser service run the same filter.
//!
//! A *method directory* holds what a method needs:
//! * `raw`: nothing (no directory);
//! * `kalman`, `posekalman`: `method.json`, the tuned parameters, written by
//!   `eval` into `MODELS/kalman/` and `MODELS/posekalman/`;
//! * `mlp`, `posemlp`: the directory `train-mlp` or `eval` wrote;
//! * `proposed`: a model directory written by `train`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use range_filters::Denoiser;
use range_filters::kalman::Kalman;
use range_filters::posekalman::PoseKalman;
use serde::{Deserialize, Serialize};

use crate::mlp::{MlpDenoiser, MlpError};
use crate::proposed::{ModelError, ProposedDenoiser};

/// The file of a tuned classical method's parameters.
pub const METHOD_FILE: &str = "method.json";

/// Every method, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MethodName {
    /// Observed ranges unchanged.
    Raw,
    /// The 1D constant-position Kalman filter.
    Kalman,
    /// The pose-aware Kalman filter (RTS smoother in batch, forward filter live).
    PoseKalman,
    /// The fixed-order MLP baseline.
    Mlp,
    /// The fixed-order MLP baseline with the pose.
    PoseMlp,
    /// The paper's model.
    Proposed,
}

impl MethodName {
    /// Every method, in report order.
    pub const ALL: [MethodName; 6] =
        [Self::Raw, Self::Kalman, Self::PoseKalman, Self::Mlp, Self::PoseMlp, Self::Proposed];

    /// The name on the command line, in configs and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Kalman => "kalman",
            Self::PoseKalman => "posekalman",
            Self::Mlp => "mlp",
            Self::PoseMlp => "posemlp",
            Self::Proposed => "proposed",
        }
    }

    /// Every name, comma-separated (for messages).
    pub fn known() -> String {
        Self::ALL.map(Self::as_str).join(", ")
    }

    /// A comma-separated list, checked before any work starts.
    pub fn parse_list(list: &str) -> Result<Vec<Self>, MethodError> {
        list.split(',').map(str::trim).filter(|s| !s.is_empty()).map(str::parse).collect()
    }
}

impl fmt::Display for MethodName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for MethodName {
    type Err = MethodError;

    fn from_str(s: &str) -> Result<Self, MethodError> {
        Self::ALL.into_iter().find(|m| m.as_str() == s).ok_or_else(|| MethodError::Unknown { name: s.into() })
    }
}

/// What `method.json` holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "lowercase", deny_unknown_fields)]
pub enum MethodFile {
    /// Tuned Kalman parameters.
    Kalman {
        /// The filter.
        params: Kalman,
    },
    /// Tuned PoseKalman parameters.
    PoseKalman {
        /// The filter.
        params: PoseKalman,
    },
}

/// A method could not be parsed or loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MethodError {
    /// The name is not a method.
    #[error("unknown method `{name}`; known methods: {}", MethodName::known())]
    Unknown {
        /// The name given.
        name: String,
    },
    /// The method needs a directory and none was given.
    #[error("method `{method}` needs a method directory ({what})")]
    NeedsDirectory {
        /// The method.
        method: MethodName,
        /// What the directory holds and what writes it.
        what: &'static str,
    },
    /// `method.json` could not be read.
    #[error("{path}: cannot read the method file")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `method.json` is not a valid method file.
    #[error("{path}: not a method file")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// `method.json` is for another method.
    #[error("{path} holds method `{found}`, not `{expected}`")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The method asked for.
        expected: MethodName,
        /// The method in the file.
        found: MethodName,
    },
    /// The method directory could not be made.
    #[error("{path}: cannot create the method directory")]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `method.json` could not be written.
    #[error("cannot write the method file")]
    Write(#[from] formats::staged::AtomicWriteError),
    /// An MLP model directory did not load.
    #[error("method `{method}`: loading {dir}")]
    Mlp {
        /// `mlp` or `posemlp`.
        method: MethodName,
        /// The directory.
        dir: PathBuf,
        /// Why.
        source: Box<MlpError>,
    },
    /// The paper's model did not load.
    #[error("method `proposed`: no usable model in {dir}")]
    Proposed {
        /// The directory.
        dir: PathBuf,
        /// Why.
        source: Box<ModelError>,
    },
}

impl MethodFile {
    /// The method this file is for.
    pub fn name(&self) -> MethodName {
        match self {
            Self::Kalman { .. } => MethodName::Kalman,
            Self::PoseKalman { .. } => MethodName::PoseKalman,
        }
    }

    /// Write `dir/method.json` (the directory is created).
    pub fn save(&self, dir: &Path) -> Result<(), MethodError> {
        std::fs::create_dir_all(dir).map_err(|source| MethodError::CreateDir { path: dir.into(), source })?;
        // Serialising plain numbers into a String cannot fail.
        let text = serde_json::to_string_pretty(self).unwrap_or_default();
        Ok(formats::staged::write_atomically(&dir.join(METHOD_FILE), text.as_bytes())?)
    }

    /// Read `dir/method.json`.
    pub fn load(dir: &Path) -> Result<Self, MethodError> {
        let path = dir.join(METHOD_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| MethodError::Read { path: path.clone(), source })?;
        serde_json::from_str(&text).map_err(|source| MethodError::Parse { path, source })
    }
}

/// Load `name` from `dir` (a method directory; `raw` needs none).
pub fn load(name: MethodName, dir: Option<&Path>) -> Result<Box<dyn Denoiser>, MethodError> {
    let need = |what| dir.ok_or(MethodError::NeedsDirectory { method: name, what });
    Ok(match name {
        MethodName::Raw => Box::new(range_filters::Raw),
        MethodName::Kalman | MethodName::PoseKalman => {
            let dir = need("method.json with the parameters `eval` tuned: its MODELS/<method>/")?;
            let file = MethodFile::load(dir)?;
            if file.name() != name {
                return Err(MethodError::Mismatch { path: dir.join(METHOD_FILE), expected: name, found: file.name() });
            }
            match file {
                MethodFile::Kalman { params } => Box::new(params),
                MethodFile::PoseKalman { params } => Box::new(params),
            }
        }
        MethodName::Mlp | MethodName::PoseMlp => {
            let dir = need("a model directory written by train-mlp or eval")?;
            let model = MlpDenoiser::load(dir).map_err(|e| MethodError::Mlp {
                method: name,
                dir: dir.into(),
                source: Box::new(e),
            })?;
            Box::new(model)
        }
        MethodName::Proposed => {
            let dir = need("a model directory written by train")?;
            let model = ProposedDenoiser::load(dir)
                .map_err(|e| MethodError::Proposed { dir: dir.into(), source: Box::new(e) })?;
            Box::new(model)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_typos_are_named() {
        for m in MethodName::ALL {
            assert_eq!(m.as_str().parse::<MethodName>().unwrap(), m);
        }
        let err = MethodName::parse_list("raw,kalmn").unwrap_err().to_string();
        assert!(err.contains("`kalmn`") && err.contains("posekalman"), "{err}");
        assert_eq!(MethodName::parse_list("raw, kalman").unwrap(), vec![MethodName::Raw, MethodName::Kalman]);
    }

    #[test]
    fn a_tuned_filter_comes_back_from_its_file() {
        let dir = std::env::temp_dir().join(format!("conemap-method-{}", std::process::id()));
        let tuned = Kalman { q_m2: 0.0316, r_m2: 1.0 };
        MethodFile::Kalman { params: tuned }.save(&dir).unwrap();
        assert_eq!(MethodFile::load(&dir).unwrap(), MethodFile::Kalman { params: tuned });
        assert_eq!(load(MethodName::Kalman, Some(&dir)).unwrap().name(), "kalman");
        let err = load(MethodName::PoseKalman, Some(&dir)).err().unwrap().to_string();
        assert!(err.contains("holds method `kalman`, not `posekalman`"), "{err}");
        assert!(matches!(load(MethodName::Kalman, None).err(), Some(MethodError::NeedsDirectory { .. })));
        std::fs::remove_dir_all(dir).unwrap();
    }
}
