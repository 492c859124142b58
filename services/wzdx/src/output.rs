//! Serialising a feed and publishing it to a file.

use std::collections::HashMap;
use std::path::Path;

use formats::staged::AtomicWriteError;

use crate::error::WzdxError;
use crate::feed::{DeviceFeed, is_wgs84};

/// The feed as pretty-printed JSON with a trailing newline.
///
/// Deterministic: the same feed gives the same bytes (struct fields serialise in declaration
/// order, floats in shortest round-trip form). Refuses a feed that no consumer could use: a
/// position outside WGS84 or a repeated feature id.
pub fn to_json_bytes(feed: &DeviceFeed) -> Result<Vec<u8>, WzdxError> {
    check_publishable(feed)?;
    let mut bytes = serde_json::to_vec_pretty(feed).map_err(WzdxError::Serialize)?;
    bytes.push(b'\n');
    Ok(bytes)
}

fn check_publishable(feed: &DeviceFeed) -> Result<(), WzdxError> {
    let mut first_index_of_id: HashMap<&str, usize> = HashMap::with_capacity(feed.features.len());
    for (index, feature) in feed.features.iter().enumerate() {
        let [lon_deg, lat_deg] = feature.geometry.coordinates;
        if !is_wgs84(lon_deg, lat_deg) {
            return Err(WzdxError::InvalidCoordinate { index, feature_id: feature.id.clone(), lon_deg, lat_deg });
        }
        if let Some(&first_index) = first_index_of_id.get(feature.id.as_str()) {
            return Err(WzdxError::DuplicateFeatureId { feature_id: feature.id.clone(), first_index, index });
        }
        first_index_of_id.insert(&feature.id, index);
    }
    Ok(())
}

/// Writes the feed to `path` so that a reader sees either the old file or the new one whole
/// (see [`formats::staged::write_atomically`]).
pub fn write_atomic(path: &Path, feed: &DeviceFeed) -> Result<(), WzdxError> {
    let bytes = to_json_bytes(feed)?;
    formats::staged::write_atomically(path, &bytes).map_err(|e| match e {
        AtomicWriteError::NoFileName { path } => WzdxError::NoFileName { path },
        AtomicWriteError::Io { operation, path, source } => WzdxError::Io { operation, path, source },
        other => WzdxError::Io { operation: "writing", path: path.to_owned(), source: std::io::Error::other(other) },
    })
}
