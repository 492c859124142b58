//! What stops the mapper service, or one of its feeds.

use std::path::PathBuf;

use mapper::map;

use crate::{SettingError, snapshot};

/// What stops the mapper service, or one of its files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapperServiceError {
    /// A setting is out of its range.
    #[error(transparent)]
    Setting(#[from] SettingError),
    /// The antenna heights are unusable.
    #[error("[mapper] heights: {0}")]
    Heights(String),
    /// A file could not be created, read, written or cut.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// The journal could not be read back.
    #[error("reading the journal {path} at byte {byte}")]
    JournalRead {
        /// The journal.
        path: PathBuf,
        /// Where the read failed.
        byte: u64,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The mapper snapshot does not encode.
    #[error("encoding the mapper snapshot")]
    SnapshotEncode(#[source] postcard::Error),
    /// The mapper snapshot could not be written whole.
    #[error("writing the mapper snapshot")]
    SnapshotWrite(#[from] formats::staged::AtomicWriteError),
    /// The file is not a mapper snapshot of this format.
    #[error("{path} is not a mapper snapshot (its first bytes are not {:?})", snapshot::MAGIC)]
    NotASnapshot {
        /// The file.
        path: PathBuf,
    },
    /// The file starts as a mapper snapshot but does not decode as one.
    #[error("{path} does not decode as a mapper snapshot")]
    SnapshotDecode {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: postcard::Error,
    },
    /// The snapshot does not fit this mapper.
    #[error("restoring {path}: the mapper snapshot does not fit this mapper")]
    Restore {
        /// The snapshot.
        path: PathBuf,
        /// Why.
        #[source]
        source: map::RestoreError,
    },
    /// A row of a range record does not read.
    #[error("{path}: not a range record")]
    RangeRecord {
        /// The file.
        path: PathBuf,
        /// What and where.
        #[source]
        source: csv::Error,
    },
    /// The bundled WZDx schemas do not load.
    #[error(transparent)]
    Schemas(#[from] wzdx::SchemaError),
    /// The thread that writes the WZDx feeds failed.
    #[error("the WZDx writer thread {0}")]
    FeedWriter(&'static str),
    /// A JSON output does not encode.
    #[error("encoding {path}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The runtime failed (a topic, a node, a setting of every stage, the report).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
}

/// A feed that cannot be published as it is.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    /// It does not serialise to JSON.
    #[error("the {what} does not serialise: {source}")]
    Encode {
        /// Which feed.
        what: &'static str,
        /// Why.
        source: serde_json::Error,
    },
    /// It fails its official schema.
    #[error("the {what} fails its schema: {}", .errors.join("; "))]
    Schema {
        /// Which feed.
        what: &'static str,
        /// The schema's complaints.
        errors: Vec<String>,
    },
}
