//! What the fleet serves: the fused map as the two WZDx v4.2 feeds, the
//! device feed (a cone a feature, naming its zone's road event) and the
//! work zone feed (a zone a road event), and the same cones and zones with
//! their uncertainty for the page.
//!
//! The feeds are rebuilt only when the cones or zones change, so that their
//! bytes, their `ETag`s (a hash of the bytes) and their `Last-Modified`
//! time stay the same between changes: a consumer polling with
//! `If-None-Match` gets `304 Not Modified` until there is something new.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Serialize;

use crate::error::FeedBuildError;
use crate::fusion::{FleetMap, FleetZone, FusedCone};

pub use crate::fusion::TRACK_ID_BIT;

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
    /// What the page colours it by: [`ConeStatus`].
    pub status: ConeStatus,
}

/// How sure the fleet is of a cone, as the page colours it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ConeStatus {
    /// Fused from two closed passes or more, within the feed's warning 1-sigma.
    Confirmed,
    /// One closed pass (or only an open one) so far.
    OnePass,
    /// Its 1-sigma is over [`wzdx::WARNING_STD_M`]: the device feed warns of it.
    Uncertain,
}

impl ConeStatus {
    /// The status of a cone of `passes` closed passes and covariance `cov_m2`.
    pub fn of(passes: u32, cov_m2: [f64; 3]) -> Self {
        let sd = wzdx::horizontal_sd_m(cov_m2);
        if sd.is_nan() || sd > wzdx::WARNING_STD_M {
            Self::Uncertain
        } else if passes >= 2 {
            Self::Confirmed
        } else {
            Self::OnePass
        }
    }
}

/// One work zone as the page lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PageZone {
    /// Its road event's id in the work zone feed.
    pub road_event_id: String,
    /// The radio id that names it.
    pub key_anchor_id: u32,
    /// Its cones' track ids, in the direction of travel.
    pub track_ids: Vec<u64>,
    /// The most closed passes any of its cones has fused.
    pub passes: u32,
    /// When a pass last reported one of its cones, Unix nanoseconds.
    pub last_seen_unix_nanos: u64,
    /// WZDx `vehicle_impact`.
    pub vehicle_impact: wzdx::VehicleImpact,
    /// WZDx `direction`.
    pub direction: wzdx::Direction,
    /// The convex hull of its cones, local `[east, north]` m (empty with
    /// fewer than three cones or a degenerate hull).
    pub polygon_m: Vec<[f64; 2]>,
    /// Where vehicles drove by it, local m ([`crate::fusion::FleetZone::paths_m`]).
    pub paths_m: Vec<Vec<[f64; 2]>>,
}

/// Everything the page shows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PageData {
    /// The current cones.
    pub cones: Vec<PageCone>,
    /// The work zones, by key.
    pub zones: Vec<PageZone>,
    /// The map's version.
    pub version: u64,
}

/// One served JSON document and its entity tag.
#[derive(Debug, Clone, PartialEq)]
pub struct Document {
    /// The JSON.
    pub bytes: Vec<u8>,
    /// Its entity tag, quoted.
    pub etag: String,
}

impl Document {
    fn of(bytes: Vec<u8>) -> Self {
        Self { etag: format!("\"{:016x}\"", hash(&bytes)), bytes }
    }
}

/// One built feed.
#[derive(Debug, Clone, PartialEq)]
pub struct Feed {
    /// The WZDx device feed.
    pub devices: Document,
    /// The WZDx work zone feed.
    pub work_zones: Document,
    /// When their content last changed, Unix nanoseconds.
    pub modified_unix_nanos: u64,
    /// The page's data.
    pub page: PageData,
}

/// The bundled schemas of both feeds.
#[derive(Debug)]
struct Schemas {
    devices: wzdx::Validator,
    work_zones: wzdx::Validator,
}

/// Builds feeds from the map, keeping the last one while nothing changes.
#[derive(Debug)]
pub struct FeedBuilder {
    settings: wzdx::FeedSettings,
    last: Option<(Vec<FusedCone>, Vec<FleetZone>, Arc<Feed>)>,
    schemas: Option<Schemas>,
}

impl FeedBuilder {
    /// A builder publishing as `settings`; with `validate`, every feed is
    /// checked against the bundled WZDx schemas before it is served.
    pub fn new(settings: wzdx::FeedSettings, validate: bool) -> Result<Self, FeedBuildError> {
        let schemas = if validate {
            Some(Schemas { devices: wzdx::Validator::new()?, work_zones: wzdx::Validator::work_zone_feed()? })
        } else {
            None
        };
        Ok(Self { settings, last: None, schemas })
    }

    /// The feeds of `map` as of `now_unix_nanos`: the last ones if the
    /// cones and their zones did not change.
    pub fn build(&mut self, map: &FleetMap, now_unix_nanos: u64) -> Result<Arc<Feed>, FeedBuildError> {
        let cones = map.cones();
        let zones = map.zones(&cones);
        if let Some((last_cones, last_zones, feed)) = &self.last
            && *last_cones == cones
            && *last_zones == zones
        {
            return Ok(Arc::clone(feed));
        }
        let feed = Arc::new(self.make(&cones, &zones, map.version(), now_unix_nanos)?);
        self.last = Some((cones, zones, Arc::clone(&feed)));
        Ok(feed)
    }

    fn make(&self, cones: &[FusedCone], zones: &[FleetZone], version: u64, now: u64) -> Result<Feed, FeedBuildError> {
        let source = &self.settings.data_source_id;
        let by_feed_id: BTreeMap<u32, &FusedCone> = cones.iter().map(|c| (c.feed_id(), c)).collect();
        let wzdx_zones: Vec<wzdx::Zone> = zones
            .iter()
            .map(|z| wzdx::Zone {
                key_anchor_id: z.zone.key_anchor_id,
                cones: z
                    .zone
                    .anchor_ids
                    .iter()
                    .filter_map(|id| by_feed_id.get(id).map(|c| (*id, c.lat_lon_deg[0], c.lat_lon_deg[1])))
                    .collect(),
                direction: z.zone.heading_deg.map_or(wzdx::Direction::Unknown, wzdx::Direction::from_heading_deg),
                vehicle_impact: z.zone.impact,
                first_seen_unix_nanos: z.first_seen_unix_nanos,
                last_seen_unix_nanos: z.last_seen_unix_nanos.max(z.first_seen_unix_nanos),
            })
            .collect();
        let road_events: BTreeMap<u32, String> = zones
            .iter()
            .flat_map(|z| {
                let id = wzdx::road_event_id(source, z.zone.key_anchor_id);
                z.zone.anchor_ids.iter().map(move |c| (*c, id.clone()))
            })
            .collect();
        let wzdx_cones: Vec<wzdx::Cone> = cones
            .iter()
            .map(|c| wzdx::Cone {
                anchor_id: c.feed_id(),
                lat_deg: c.lat_lon_deg[0],
                lon_deg: c.lat_lon_deg[1],
                std_m: Some(wzdx::horizontal_sd_m(c.cov_m2)),
            })
            .collect();
        let devices = wzdx::to_json_bytes(&wzdx::device_feed_in_zones(&self.settings, &wzdx_cones, &road_events, now))?;
        let work_zones = wzdx::to_json_bytes(&wzdx::work_zone_feed(&self.settings, &wzdx_zones, now))?;
        if let Some(schemas) = &self.schemas {
            for (what, validator, bytes) in
                [("device feed", &schemas.devices, &devices), ("work zone feed", &schemas.work_zones, &work_zones)]
            {
                let value: serde_json::Value =
                    serde_json::from_slice(bytes).map_err(|source| FeedBuildError::Json { what, source })?;
                validator.validate(&value).map_err(|errors| FeedBuildError::Schema { what, errors })?;
            }
        }
        let page_zones = zones
            .iter()
            .zip(&wzdx_zones)
            .map(|(z, w)| {
                let points: Vec<[f64; 2]> =
                    z.zone.anchor_ids.iter().filter_map(|id| by_feed_id.get(id).map(|c| c.position_m)).collect();
                PageZone {
                    road_event_id: wzdx::road_event_id(source, z.zone.key_anchor_id),
                    key_anchor_id: z.zone.key_anchor_id,
                    track_ids: z.track_ids.clone(),
                    passes: z.passes,
                    last_seen_unix_nanos: z.last_seen_unix_nanos,
                    vehicle_impact: z.zone.impact,
                    direction: w.direction,
                    polygon_m: mapper::ConvexPolygon::hull(&points).map(|p| p.vertices_m()).unwrap_or_default(),
                    paths_m: z.paths_m.clone(),
                }
            })
            .collect();
        Ok(Feed {
            devices: Document::of(devices),
            work_zones: Document::of(work_zones),
            modified_unix_nanos: now,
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
                        status: ConeStatus::of(c.passes, c.cov_m2),
                    })
                    .collect(),
                zones: page_zones,
                version,
            },
        })
    }
}

/// A hash of the feed's bytes for its entity tag: XXH3-64, specified and
/// stable, so the same bytes give the same tag in every process and release.
fn hash(bytes: &[u8]) -> u64 {
    xxhash_rust::xxh3::xxh3_64(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cone_is_confirmed_by_two_passes_and_uncertain_past_the_feeds_warning() {
        let tight = [0.01, 0.0, 0.01];
        assert_eq!(ConeStatus::of(1, tight), ConeStatus::OnePass);
        assert_eq!(ConeStatus::of(2, tight), ConeStatus::Confirmed);
        let loose = [1.2 * 1.2 * wzdx::WARNING_STD_M.powi(2), 0.0, 0.01];
        assert_eq!(ConeStatus::of(5, loose), ConeStatus::Uncertain);
        assert_eq!(ConeStatus::of(5, [f64::NAN, 0.0, 0.0]), ConeStatus::Uncertain);
    }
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
        let value: serde_json::Value = serde_json::from_slice(&first.devices.bytes)?;
        assert_eq!(value["features"].as_array().map(Vec::len), Some(3));
        assert_eq!(first.page.cones.len(), 3);
        assert_eq!(first.page.zones.len(), 1);
        assert_eq!(first.page.zones[0].polygon_m.len(), 3);
        // Nothing new: the same bytes, tag and time.
        assert_eq!(builder.build(&map, 9_000_000_000)?, first);
        // A new pass moves the fused estimates: a new tag and time.
        map.apply(&report(1, &[Some(4), Some(9), None]))?;
        let second = builder.build(&map, 9_000_000_000)?;
        assert_ne!(second.devices.etag, first.devices.etag);
        assert_eq!(second.modified_unix_nanos, 9_000_000_000);
        Ok(())
    }

    /// Pass `pass` of van `v` down a road east from the frame's origin past
    /// the cones at local `(east, north)` m, with radio ids from `first_id`.
    fn zone_pass(pass: u64, first_id: u32, cones: &[[f64; 2]], end: u64) -> PassReport {
        let frame = formats::LocalFrame::new(40.0, -3.0);
        let from = cones.iter().map(|c| c[0]).fold(f64::INFINITY, f64::min) - 100.0;
        PassReport {
            vehicle: "v".into(),
            pass,
            closed: true,
            start_unix_nanos: end - 50,
            end_unix_nanos: end,
            path: (0..60).map(|k| frame.to_geodetic([from + 5.0 * f64::from(k), 0.0])).collect(),
            range_limit_m: 40.0,
            cones: cones
                .iter()
                .zip(first_id..)
                .map(|(c, id)| ConeReport::at_local(&frame, Some(id), *c, [0.02, 0.0, 0.02], 10))
                .collect(),
        }
    }

    #[test]
    fn each_zone_is_a_road_event_and_each_cone_names_its_zone() -> anyhow::Result<()> {
        let mut map = FleetMap::new(FleetOptions::default());
        // A taper on the right closing the lane, then 2 km on a steady line on the left.
        let taper = [[0.0, -6.0], [15.0, -4.5], [30.0, -3.0], [45.0, -2.0]];
        let line: Vec<[f64; 2]> = (0..4).map(|k| [2000.0 + 15.0 * f64::from(k), 5.0]).collect();
        map.apply(&zone_pass(0, 10, &taper, 1_000))?;
        map.apply(&zone_pass(1, 20, &line, 2_000))?;
        map.apply(&zone_pass(2, 10, &taper, 3_000))?;
        let feed = FeedBuilder::new(settings(), true)?.build(&map, 5_000)?;
        let zones: serde_json::Value = serde_json::from_slice(&feed.work_zones.bytes)?;
        let events = zones["features"].as_array().expect("features");
        assert_eq!(events.len(), 2, "{zones}");
        let impact = |k: usize| events[k]["properties"]["vehicle_impact"].as_str().unwrap_or_default().to_owned();
        assert_eq!((impact(0), impact(1)), ("some-lanes-closed-merge-left".into(), "all-lanes-open".into()));
        assert_eq!(events[0]["properties"]["core_details"]["direction"], "eastbound");
        assert_eq!(events[0]["geometry"]["coordinates"].as_array().map(Vec::len), Some(4));
        let devices: serde_json::Value = serde_json::from_slice(&feed.devices.bytes)?;
        for cone in devices["features"].as_array().expect("features") {
            let name = cone["properties"]["core_details"]["name"].as_str().unwrap_or_default();
            let event = &cone["properties"]["marked_locations"][0]["road_event_id"];
            let zone = if name.starts_with('1') { &events[0] } else { &events[1] };
            assert_eq!(*event, zone["id"], "{name}");
        }
        let [first, second] = [&feed.page.zones[0], &feed.page.zones[1]];
        assert_eq!((first.key_anchor_id, first.passes, first.last_seen_unix_nanos), (10, 2, 3_000));
        assert_eq!((second.key_anchor_id, second.passes, second.last_seen_unix_nanos), (20, 1, 2_000));
        assert_eq!(first.polygon_m.len(), 3, "(15, -4.5) lies on the hull's edge");
        Ok(())
    }

    #[test]
    fn a_zone_passed_both_ways_takes_the_way_of_the_lane_beside_it() -> anyhow::Result<()> {
        // North of the road, beside the westbound lane (north 3.6 m): first
        // passed eastbound (north 0), then westbound, then eastbound again.
        let cones = [[0.0, 6.0], [15.0, 6.1], [30.0, 5.9]];
        let frame = formats::LocalFrame::new(40.0, -3.0);
        let mut back = zone_pass(1, 30, &cones, 2_000);
        back.path = (0..60).map(|k| frame.to_geodetic([195.0 - 5.0 * f64::from(k), 3.6])).collect();
        let direction = |map: &FleetMap| -> anyhow::Result<serde_json::Value> {
            let feed = FeedBuilder::new(settings(), true)?.build(map, 5_000)?;
            let zones: serde_json::Value = serde_json::from_slice(&feed.work_zones.bytes)?;
            Ok(zones["features"][0]["properties"]["core_details"]["direction"].clone())
        };
        let mut map = FleetMap::new(FleetOptions::default());
        map.apply(&zone_pass(0, 30, &cones, 1_000))?;
        assert_eq!(direction(&map)?, "eastbound", "one way only: that way");
        map.apply(&back)?;
        assert_eq!(direction(&map)?, "westbound", "the lane beside the cones");
        map.apply(&zone_pass(2, 30, &cones, 3_000))?;
        assert_eq!(direction(&map)?, "westbound", "kept however the next pass drives");
        Ok(())
    }
}
