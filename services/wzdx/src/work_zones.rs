//! The typed WZDx v4.2 work zone feed: one `RoadEventFeature` per mapped work zone.
//!
//! Road operators and navigation services consume the work zone feed: road events with a
//! geometry, a start and an end, and what they do to the traffic. conemap makes one road
//! event of every zone of cones it mapped ([`Zone`]): its geometry is the cone line in the
//! direction of travel, its vehicle impact the mapper's judgement of the cones against the
//! vehicle's path, its location method the channelising devices themselves. What conemap
//! cannot know it leaves out (cross streets, mileposts, the workers) or says it does not know
//! (`is_end_date_verified: false`). Field order is the JSON output's order.

use serde::{Deserialize, Serialize};

use crate::feature_id::feature_id;
use crate::feed::{FeatureCollectionType, FeatureType, FeedInfo, FeedSettings};
use crate::time::rfc3339_utc;
/// What a zone's cones do to the lanes: judged by the mapper ([`mapper::zones`]).
pub use mapper::zones::VehicleImpact;

/// How long a zone stays in the feed after the vehicle last saw it: its `end_date`, a
/// day later, not verified. A crew that cleared the zone is not seen clearing it; a zone
/// passed again is carried on.
pub const ZONE_EXPIRY_NANOS: u64 = 24 * 3600 * 1_000_000_000;

/// `road_names` when the deployment names no road: the schema wants at least one name.
pub const UNKNOWN_ROAD: &str = "unknown";

/// The direction of travel a road event applies to (WZDx `Direction`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    Northbound,
    Eastbound,
    Southbound,
    Westbound,
    Unknown,
}

impl Direction {
    /// The nearest of the four from a heading, degrees clockwise from north.
    pub fn from_heading_deg(heading_deg: f64) -> Self {
        if !heading_deg.is_finite() {
            return Self::Unknown;
        }
        match (heading_deg.rem_euclid(360.0) + 45.0) as u32 / 90 {
            1 => Self::Eastbound,
            2 => Self::Southbound,
            3 => Self::Westbound,
            _ => Self::Northbound,
        }
    }
}

/// WZDx `LocationMethod`, reduced to the one conemap uses: the zone's ends are where its
/// channelising devices (the cones) are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LocationMethod {
    ChannelDeviceMethod,
}

/// WZDx `EventType`, reduced to the one conemap publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventType {
    WorkZone,
}

/// One mapped work zone.
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    /// The radio id that names the zone (the mapper's choice, e.g. its lowest): makes the
    /// road event's id, so keep it while the zone lasts.
    pub key_anchor_id: u32,
    /// Its cones `(anchor id, lat, lon)` in the direction of travel.
    pub cones: Vec<(u32, f64, f64)>,
    /// The direction of travel the cones were mapped in.
    pub direction: Direction,
    /// What the cones do to the lanes.
    pub vehicle_impact: VehicleImpact,
    /// When the vehicle first and last saw it, Unix nanoseconds.
    pub first_seen_unix_nanos: u64,
    pub last_seen_unix_nanos: u64,
}

/// A WZDx v4.2 `WorkZoneFeed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkZoneFeed {
    pub feed_info: FeedInfo,
    #[serde(rename = "type")]
    pub geojson_type: FeatureCollectionType,
    pub features: Vec<RoadEventFeature>,
}

/// A `RoadEventFeature` holding a work zone road event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoadEventFeature {
    /// Stable across feeds: see [`road_event_id`].
    pub id: String,
    #[serde(rename = "type")]
    pub geojson_type: FeatureType,
    pub properties: WorkZoneRoadEvent,
    pub geometry: Geometry,
}

/// `WorkZoneRoadEvent`, with the members conemap fills in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkZoneRoadEvent {
    pub core_details: RoadEventCoreDetails,
    /// When the vehicle first saw the cones in place.
    pub start_date: String,
    /// [`ZONE_EXPIRY_NANOS`] after it last saw them.
    pub end_date: String,
    /// True: the cones, field devices, were measured in place.
    pub is_start_date_verified: bool,
    /// False: nobody saw the zone end.
    pub is_end_date_verified: bool,
    /// True: the first and last coordinates are measured cones.
    pub is_start_position_verified: bool,
    pub is_end_position_verified: bool,
    pub location_method: LocationMethod,
    pub vehicle_impact: VehicleImpact,
}

/// `RoadEventCoreDetails`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoadEventCoreDetails {
    pub event_type: EventType,
    pub data_source_id: String,
    /// At least one (the schema's `minItems`): the deployment's, else [`UNKNOWN_ROAD`].
    pub road_names: Vec<String>,
    pub direction: Direction,
    pub name: String,
    pub description: String,
    pub update_date: String,
}

/// A road event's GeoJSON geometry: the cone line, or the cone where there is one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type")]
pub enum Geometry {
    /// `[lon, lat]` pairs, in the direction of travel.
    LineString {
        coordinates: Vec<[f64; 2]>,
    },
    MultiPoint {
        coordinates: Vec<[f64; 2]>,
    },
}

/// The id of the road event of the zone named by `key_anchor_id`: a UUID of its own
/// namespace (the data source's, as road events), ending in the anchor id as a cone's does.
pub fn road_event_id(data_source_id: &str, key_anchor_id: u32) -> String {
    feature_id(&format!("{data_source_id}/road-event"), key_anchor_id)
}

/// The work zone feed of `zones` as of `update_time_unix_nanos`, zones sorted by their key.
pub fn work_zone_feed(settings: &FeedSettings, zones: &[Zone], update_time_unix_nanos: u64) -> WorkZoneFeed {
    let update_date = rfc3339_utc(update_time_unix_nanos);
    let mut sorted: Vec<&Zone> = zones.iter().collect();
    sorted.sort_by_key(|z| z.key_anchor_id);
    WorkZoneFeed {
        feed_info: crate::feed::feed_info(settings, &update_date),
        geojson_type: FeatureCollectionType::FeatureCollection,
        features: sorted.into_iter().map(|z| road_event(settings, z, &update_date)).collect(),
    }
}

fn road_event(settings: &FeedSettings, zone: &Zone, update_date: &str) -> RoadEventFeature {
    let coordinates: Vec<[f64; 2]> = zone
        .cones
        .iter()
        .map(|(_, lat, lon)| [crate::feed::round_coordinate(*lon), crate::feed::round_coordinate(*lat)])
        .collect();
    let geometry = if coordinates.len() >= 2 {
        Geometry::LineString { coordinates }
    } else {
        Geometry::MultiPoint { coordinates }
    };
    let road_names =
        if settings.road_names.is_empty() { vec![UNKNOWN_ROAD.to_owned()] } else { settings.road_names.clone() };
    RoadEventFeature {
        id: road_event_id(&settings.data_source_id, zone.key_anchor_id),
        geojson_type: FeatureType::Feature,
        properties: WorkZoneRoadEvent {
            core_details: RoadEventCoreDetails {
                event_type: EventType::WorkZone,
                data_source_id: settings.data_source_id.clone(),
                road_names,
                direction: zone.direction,
                name: format!("work zone {}", zone.key_anchor_id),
                description: format!("{} traffic cones located by UWB ranging", zone.cones.len()),
                update_date: update_date.to_owned(),
            },
            start_date: rfc3339_utc(zone.first_seen_unix_nanos),
            end_date: rfc3339_utc(zone.last_seen_unix_nanos.saturating_add(ZONE_EXPIRY_NANOS)),
            is_start_date_verified: true,
            is_end_date_verified: false,
            is_start_position_verified: true,
            is_end_position_verified: true,
            location_method: LocationMethod::ChannelDeviceMethod,
            vehicle_impact: zone.vehicle_impact,
        },
        geometry,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::Validator;

    fn settings(road_names: Vec<String>) -> FeedSettings {
        FeedSettings {
            publisher: "conemap".into(),
            data_source_id: "6f0e4c1a-2b7d-4e35-9a64-5c0f3e8b7d21".into(),
            organization_name: "org".into(),
            road_names,
        }
    }

    fn zone(key: u32, n: usize, impact: VehicleImpact) -> Zone {
        Zone {
            key_anchor_id: key,
            cones: (0..n).map(|i| (key + i as u32, 47.6 + 1e-5 * i as f64, -122.3)).collect(),
            direction: Direction::from_heading_deg(3.0),
            vehicle_impact: impact,
            first_seen_unix_nanos: 1_700_000_000_000_000_000,
            last_seen_unix_nanos: 1_700_000_060_000_000_000,
        }
    }

    #[test]
    fn a_feed_of_zones_is_a_valid_work_zone_feed() {
        let validator = Validator::work_zone_feed().unwrap();
        let zones = [
            zone(40, 5, VehicleImpact::SomeLanesClosedMergeLeft),
            zone(7, 1, VehicleImpact::Unknown),
            zone(90, 3, VehicleImpact::AllLanesOpen),
        ];
        for names in [vec![], vec!["I-5".to_string()]] {
            let feed = work_zone_feed(&settings(names), &zones, 1_700_000_100_000_000_000);
            let json = serde_json::to_value(&feed).unwrap();
            validator.validate(&json).unwrap_or_else(|e| panic!("invalid work zone feed: {e:#?}\n{json:#}"));
            let keys: Vec<&str> = feed.features.iter().map(|f| f.properties.core_details.name.as_str()).collect();
            assert_eq!(keys, ["work zone 7", "work zone 40", "work zone 90"]);
        }
        // A broken one is refused: an impact the schema does not know.
        let mut json = serde_json::to_value(work_zone_feed(&settings(vec![]), &zones, 0)).unwrap();
        json["features"][0]["properties"]["vehicle_impact"] = "lanes-everywhere".into();
        assert!(validator.validate(&json).is_err());
        // The device feed's validator refuses a work zone feed: each checks its own root.
        let device = Validator::new().unwrap();
        assert!(device.validate(&serde_json::to_value(work_zone_feed(&settings(vec![]), &zones, 0)).unwrap()).is_err());
    }

    #[test]
    fn a_zone_runs_from_its_first_sighting_to_a_day_after_its_last() {
        let feed = work_zone_feed(&settings(vec![]), &[zone(3, 2, VehicleImpact::AllLanesOpen)], 0);
        let p = &feed.features[0].properties;
        assert_eq!(p.start_date, "2023-11-14T22:13:20Z");
        assert_eq!(p.end_date, "2023-11-15T22:14:20Z");
        assert!(p.is_start_date_verified && !p.is_end_date_verified);
        assert_eq!(p.core_details.road_names, [UNKNOWN_ROAD]);
        assert_eq!(feed.features[0].id, road_event_id("6f0e4c1a-2b7d-4e35-9a64-5c0f3e8b7d21", 3));
        assert_ne!(feed.features[0].id, feature_id("6f0e4c1a-2b7d-4e35-9a64-5c0f3e8b7d21", 3), "not a cone's id");
        assert!(matches!(&feed.features[0].geometry, Geometry::LineString { coordinates } if coordinates.len() == 2));
    }

    #[test]
    fn headings_fall_to_the_nearest_direction() {
        use Direction::*;
        let got: Vec<Direction> =
            [0.0, 44.9, 45.0, 134.0, 180.0, 269.0, 316.0, -10.0, f64::NAN].map(Direction::from_heading_deg).to_vec();
        assert_eq!(
            got,
            [Northbound, Northbound, Eastbound, Eastbound, Southbound, Westbound, Northbound, Northbound, Unknown]
        );
    }
}
