//! Serialising a feed and publishing it to a file.

use std::collections::HashMap;
use std::path::Path;

use crate::error::WzdxError;
use crate::feed::{DeviceFeed, is_wgs84};
use crate::work_zones::{Geometry, WorkZoneFeed};

/// A feed conemap publishes: its features' ids and positions, to check before it goes out.
pub trait Feed: serde::Serialize {
    /// Every feature's index and id with each of its `[lon, lat]` positions.
    fn positions(&self) -> Vec<(usize, &str, [f64; 2])>;
}

impl Feed for DeviceFeed {
    fn positions(&self) -> Vec<(usize, &str, [f64; 2])> {
        self.features.iter().enumerate().map(|(i, f)| (i, f.id.as_str(), f.geometry.coordinates)).collect()
    }
}

impl Feed for WorkZoneFeed {
    fn positions(&self) -> Vec<(usize, &str, [f64; 2])> {
        self.features
            .iter()
            .enumerate()
            .flat_map(|(i, f)| {
                let (Geometry::LineString { coordinates } | Geometry::MultiPoint { coordinates }) = &f.geometry;
                coordinates.iter().map(move |c| (i, f.id.as_str(), *c))
            })
            .collect()
    }
}

/// The feed as pretty-printed JSON with a trailing newline.
///
/// Deterministic: the same feed gives the same bytes (struct fields serialise in declaration
/// order, floats in shortest round-trip form). Refuses a feed that no consumer could use: a
/// position outside WGS84 or a repeated feature id.
pub fn to_json_bytes(feed: &impl Feed) -> Result<Vec<u8>, WzdxError> {
    check_publishable(feed)?;
    let mut bytes = serde_json::to_vec_pretty(feed).map_err(WzdxError::Serialize)?;
    bytes.push(b'\n');
    Ok(bytes)
}

fn check_publishable(feed: &impl Feed) -> Result<(), WzdxError> {
    let positions = feed.positions();
    let mut first_index_of_id: HashMap<&str, usize> = HashMap::with_capacity(positions.len());
    for (index, id, [lon_deg, lat_deg]) in positions {
        if !is_wgs84(lon_deg, lat_deg) {
            return Err(WzdxError::InvalidCoordinate { index, feature_id: id.to_owned(), lon_deg, lat_deg });
        }
        match first_index_of_id.get(id) {
            Some(&first_index) if first_index != index => {
                return Err(WzdxError::DuplicateFeatureId { feature_id: id.to_owned(), first_index, index });
            }
            Some(_) => {}
            None => {
                first_index_of_id.insert(id, index);
            }
        }
    }
    Ok(())
}

/// Writes the feed to `path` so that a reader sees either the old file or the new one whole
/// (see [`formats::staged::write_atomically`]).
pub fn write_atomic(path: &Path, feed: &impl Feed) -> Result<(), WzdxError> {
    let bytes = to_json_bytes(feed)?;
    Ok(formats::staged::write_atomically(path, &bytes)?)
}
