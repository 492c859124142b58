//! Weights files whose bytes depend on the weights alone.

use std::path::Path;

use burn::store::SafetensorsStore;

/// A store that writes `path` (over any earlier file) with a single metadata
/// entry, `method`. burn's default metadata (format, producer, version) is
/// handed to the safetensors writer as a `HashMap`, so with it the header's
/// key order, and so the file's bytes, change from one save to the next.
pub(crate) fn safetensors_writer(path: &Path, method: &str) -> SafetensorsStore {
    SafetensorsStore::from_file(path).overwrite(true).clear_metadata().metadata("method", method)
}
