//! The errors of this crate, one enum per operation.

/// Why a feed could not be serialised or written ([`to_json_bytes`](crate::to_json_bytes),
/// [`write_atomic`](crate::write_atomic)).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WzdxError {
    /// A feature's position is not a WGS84 longitude/latitude (non-finite or out of range),
    /// which GeoJSON forbids; serialising it would also turn NaN into `null`.
    #[error("feature {feature_id} (index {index}): [{lon_deg}, {lat_deg}] is not a WGS84 [longitude, latitude]")]
    InvalidCoordinate { index: usize, feature_id: String, lon_deg: f64, lat_deg: f64 },
    /// Two features share an id, e.g. the mapper reported one anchor twice.
    #[error("feature id {feature_id} is used by features {first_index} and {index}")]
    DuplicateFeatureId { feature_id: String, first_index: usize, index: usize },
    /// serde_json failed to serialise the feed.
    #[error("serialising the feed")]
    Serialize(#[source] serde_json::Error),
    /// The file could not be written whole: its path names no file (`/`,
    /// `..`), or creating, writing, syncing or renaming it failed.
    #[error(transparent)]
    Write(#[from] formats::staged::AtomicWriteError),
}

/// Why [`Validator::new`](crate::Validator::new) could not compile the bundled schemas.
///
/// Both variants mean the crate was built with broken schema files; a test guards against it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SchemaError {
    /// A bundled schema file is not valid JSON.
    #[error("bundled schema {url} is not valid JSON")]
    Json {
        url: &'static str,
        #[source]
        source: serde_json::Error,
    },
    /// jsonschema rejected the schema, or a `$ref` it needs is not bundled.
    #[error("compiling the bundled DeviceFeed schema")]
    Compile(#[source] Box<jsonschema::ValidationError<'static>>),
}
