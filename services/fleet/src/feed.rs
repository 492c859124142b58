//! What the fleet serves: the fused map as a WZDx v4.2 device feed, and
//! the same cones with their uncertainty for the page.
//!
//! A feed is rebuilt only when the cones change, so that its bytes, its
//! `ETag` (a hash of the bytes) and its `Last-Modified` time stay the same
//! between changes: a consumer polling with `If-None-Match` gets `304 Not
//! Modified` until there is something new.

use std::sync::Arc;

use serde::Serialize;

use crate::fusion::{FleetMap, FusedCone};

/// A cone without a radio id is published under its fleet track id with
/// this bit set, so that it cannot take a radio's id.
pub const TRACK_ID_BIT: u32 = 1 << 31;

/// One cone as the page draws it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PageCone {
    /// Fleet track id.
    pub track_id: u64,
    /// The anchor's radio id, where known.
    pub anchor_id: Option<u32>,
    /// Local east, m.
    pub east_m: f64,
    /// Local north, m.
    pub north_m: f64,
    /// WGS84 latitude, degrees.
    pub lat_deg: f64,
    /// WGS84 longitude, degrees.
    pub lon_deg: f64,
    /// Covariance `[ee, en, nn]`, m^2.
    pub cov_m2: [f64; 3],
    /// Closed passes fused.
    pub passes: u32,
}

/// Everything the page shows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PageData {
    /// The current cones.
    pub cones: Vec<PageCone>,
    /// The work zone: the convex hull of the cones, local `[east, north]` m
    /// (empty with fewer than three cones or a degenerate hull).
    pub polygon_m: Vec<[f64; 2]>,
    /// The map's version.
    pub version: u64,
}

/// One built feed.
#[derive(Debug, Clone, PartialEq)]
pub struct Feed {
    /// The WZDx device feed, JSON.
    pub wzdx: Vec<u8>,
    /// Its entity tag, quoted.
    pub etag: String,
    /// When its content last changed, Unix nanoseconds.
    pub modified_unix_nanos: u64,
    /// The page's data.
    pub page: PageData,
}

/// Builds feeds from the map, keeping the last one while nothing changes.
#[derive(Debug)]
pub struct FeedBuilder {
    settings: wzdx::FeedSettings,
    last: Option<(Vec<FusedCone>, Arc<Feed>)>,
    validator: Option<wzdx::Validator>,
}

impl FeedBuilder {
    /// A builder publishing as `settings`; with `validate`, every feed is
    /// checked against the bundled WZDx schemas before it is served.
    pub fn new(settings: wzdx::FeedSettings, validate: bool) -> anyhow::Result<Self> {
        let validator = if validate { Some(wzdx::Validator::new()?) } else { None };
        Ok(Self { settings, last: None, validator })
    }

    /// The feed of `map` as of `now_unix_nanos`: the last one if the cones
    /// did not change.
    pub fn build(&mut self, map: &FleetMap, now_unix_nanos: u64) -> anyhow::Result<Arc<Feed>> {
        let cones = map.cones();
        if let Some((last, feed)) = &self.last
            && *last == cones
        {
            return Ok(Arc::clone(feed));
        }
        let feed = Arc::new(self.make(&cones, map.version(), now_unix_nanos)?);
        self.last = Some((cones, Arc::clone(&feed)));
        Ok(feed)
    }

    fn make(&self, cones: &[FusedCone], version: u64, now_unix_nanos: u64) -> anyhow::Result<Feed> {
        let wzdx_cones: Vec<wzdx::Cone> = cones
            .iter()
            .map(|c| wzdx::Cone {
                anchor_id: c.anchor_id.unwrap_or(TRACK_ID_BIT | (c.track_id as u32 & !TRACK_ID_BIT)),
                lat_deg: c.lat_lon_deg[0],
                lon_deg: c.lat_lon_deg[1],
                std_m: Some(largest_sd_m(c.cov_m2)),
            })
            .collect();
        let feed = wzdx::device_feed(&self.settings, &wzdx_cones, now_unix_nanos);
        let bytes = wzdx::to_json_bytes(&feed)?;
        if let Some(v) = &self.validator {
            let value: serde_json::Value = serde_json::from_slice(&bytes)?;
            v.validate(&value)
                .map_err(|errors| anyhow::anyhow!("the fleet's feed fails the WZDx schema: {errors:?}"))?;
        }
        let points: Vec<[f64; 2]> = cones.iter().map(|c| c.position_m).collect();
        let polygon_m = mapper::ConvexPolygon::hull(&points).map(|p| p.vertices_m()).unwrap_or_default();
        Ok(Feed {
            etag: format!("\"{:016x}\"", hash(&bytes)),
            wzdx: bytes,
            modified_unix_nanos: now_unix_nanos,
            page: PageData {
                cones: cones
                    .iter()
                    .map(|c| PageCone {
                        track_id: c.track_id,
                        anchor_id: c.anchor_id,
                        east_m: c.position_m[0],
                        north_m: c.position_m[1],
                        lat_deg: c.lat_lon_deg[0],
                        lon_deg: c.lat_lon_deg[1],
                        cov_m2: c.cov_m2,
                        passes: c.passes,
                    })
                    .collect(),
                polygon_m,
                version,
            },
        })
    }
}

/// The square root of a covariance's largest eigenvalue, m.
pub fn largest_sd_m([ee, en, nn]: [f64; 3]) -> f64 {
    let mean = 0.5 * (ee + nn);
    let spread = (0.25 * (ee - nn).powi(2) + en * en).sqrt();
    (mean + spread).max(0.0).sqrt()
}

/// A hash of the feed's bytes for its entity tag (the standard library's,
/// with fixed keys: the same bytes give the same tag in every process).
fn hash(bytes: &[u8]) -> u64 {
    use std::hash::{BuildHasher, BuildHasherDefault, DefaultHasher};
    BuildHasherDefault::<DefaultHasher>::default().hash_one(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::FleetOptions;
    use crate::report::{ConeReport, PassReport};

    fn settings() -> wzdx::FeedSettings {
        wzdx::FeedSettings {
            publisher: "conemap tests".into(),
            data_source_id: "6c0d5e4e-1b8f-4a55-9d6e-0f4a8b1f2c3d".into(),
            organization_name: "conemap".into(),
            road_names: vec![],
        }
    }

    fn report(pass: u64, ids: &[Option<u32>]) -> PassReport {
        PassReport {
            vehicle: "v".into(),
            pass,
            closed: true,
            start_unix_nanos: 0,
            end_unix_nanos: 1,
            path: vec![[40.0, -3.0], [40.0, -2.999]],
            range_limit_m: 60.0,
            cones: ids
                .iter()
                .enumerate()
                .map(|(k, id)| ConeReport {
                    anchor_id: *id,
                    lat_deg: 40.0 + 2e-5 * k as f64,
                    lon_deg: -3.0 + 3e-5 * (k % 2) as f64,
                    cov_m2: [0.02, 0.005, 0.03],
                    observations: 10,
                })
                .collect(),
        }
    }

    #[test]
    fn the_feed_is_valid_wzdx_and_keeps_its_tag_while_the_cones_do_not_change() -> anyhow::Result<()> {
        let mut map = FleetMap::new(FleetOptions::default());
        map.apply(&report(0, &[Some(4), Some(9), None]))?;
        let mut builder = FeedBuilder::new(settings(), true)?;
        let first = builder.build(&map, 1_000_000_000)?;
        let value: serde_json::Value = serde_json::from_slice(&first.wzdx)?;
        assert_eq!(value["features"].as_array().map(Vec::len), Some(3));
        assert_eq!(first.page.cones.len(), 3);
        assert_eq!(first.page.polygon_m.len(), 3);
        // Nothing new: the same bytes, tag and time.
        assert_eq!(builder.build(&map, 9_000_000_000)?, first);
        // A new pass moves the fused estimates: a new tag and time.
        map.apply(&report(1, &[Some(4), Some(9), None]))?;
        let second = builder.build(&map, 9_000_000_000)?;
        assert_ne!(second.etag, first.etag);
        assert_eq!(second.modified_unix_nanos, 9_000_000_000);
        Ok(())
    }

    #[test]
    fn the_largest_sd_is_the_major_axis() {
        assert!((largest_sd_m([4.0, 0.0, 1.0]) - 2.0).abs() < 1e-12);
        assert!((largest_sd_m([1.0, 0.0, 9.0]) - 3.0).abs() < 1e-12);
        assert!((largest_sd_m([2.0, 1.0, 2.0]) - 3f64.sqrt()).abs() < 1e-12);
    }
}
