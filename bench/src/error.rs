//! What can stop an evaluation: a file, a dataset, a method, a map or a plot.

use std::path::{Path, PathBuf};

/// An evaluation's failure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// A file or directory could not be created, read or written.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// A file written whole could not be.
    #[error(transparent)]
    Write(#[from] formats::staged::AtomicWriteError),
    /// A JSON file does not parse, or a report does not encode.
    #[error("{operation} {path}")]
    Json {
        /// Parsing or encoding.
        operation: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// A report read back lacks what it should hold.
    #[error("{path}: {problem}")]
    Report {
        /// The report.
        path: PathBuf,
        /// What is missing or wrong.
        problem: String,
    },
    /// Arrays whose shapes do not fit together.
    #[error("{0}")]
    Shape(String),
    /// An npz file does not read.
    #[error("reading {path}")]
    NpzRead {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: ndarray_npy::ReadNpzError,
    },
    /// An npz file could not be written.
    #[error("writing {path}")]
    NpzWrite {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: ndarray_npy::WriteNpzError,
    },
    /// A dataset.
    #[error(transparent)]
    Dataset(#[from] formats::dataset::DatasetError),
    /// A method could not be prepared.
    #[error(transparent)]
    Method(#[from] crate::methods::MethodError),
    /// The paper's model could not be loaded.
    #[error("loading the proposed model {path}")]
    Model {
        /// Its directory.
        path: PathBuf,
        /// Why.
        #[source]
        source: denoisers::proposed::ModelError,
    },
    /// An episode could not be mapped.
    #[error(transparent)]
    Episode(#[from] mapper::EpisodeError),
    /// A plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] crate::plots::PlotError),
    /// A progress bar's template.
    #[error(transparent)]
    Template(#[from] indicatif::style::TemplateError),
    /// A dataset could not be generated.
    #[error(transparent)]
    Generate(#[from] sim_feeder::generate::GenerateError),
    /// A simulated field drive could not be binned.
    #[error(transparent)]
    Field(#[from] sim_feeder::field::FieldError),
    /// The simulator's preset.
    #[error(transparent)]
    Preset(#[from] sim_feeder::preset::PresetError),
}

impl BenchError {
    /// A JSON failure `operation` on `path`, for `map_err`.
    pub fn json<'a>(operation: &'static str, path: &'a Path) -> impl FnOnce(serde_json::Error) -> Self + 'a {
        move |source| Self::Json { operation, path: path.to_path_buf(), source }
    }
}
