//! What stops the ingest service.

use crate::source::SourceError;

/// What stops the ingest service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IngestError {
    /// A setting is out of its range (named, with what it may be).
    #[error("{0}")]
    Setting(String),
    /// The GNSS gates are unusable.
    #[error(transparent)]
    Gates(#[from] crate::parse::decode::GatesError),
    /// The source (a log, the simulator) could not be opened.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The range calibration could not be read.
    #[error(transparent)]
    Calibration(#[from] calibration::CalibrationError),
    /// The record of the events read could not be opened or read back.
    #[error(transparent)]
    Record(#[from] formats::IoError),
    /// The runtime failed (a topic, a node, the report).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
}
