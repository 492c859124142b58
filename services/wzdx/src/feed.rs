//! The typed WZDx v4.2 device feed that conemap publishes, and how cones become one.
//!
//! Only the parts of `DeviceFeed.json` that conemap emits are modelled: every feature is a
//! `LocationMarker` field device with a GeoJSON Point. Field order here is the order in the
//! JSON output, so the same feed always serialises to the same bytes.

use serde::{Deserialize, Serialize};

use crate::feature_id::feature_id;
use crate::time::rfc3339_utc;

/// The WZDx specification version of the feed, `feed_info.version`.
pub const WZDX_VERSION: &str = "4.2";

/// Horizontal 1-sigma above which a cone is published with `device_status` `warning`.
///
/// At 1 m the 95 % circle (2.45 sigma) is about two thirds of a 3.6 m lane wide, so a consumer
/// can no longer tell which lane the cone closes.
pub const WARNING_STD_M: f64 = 1.0;

/// A cone's horizontal 1-sigma as every feed gives it, m: the square root
/// of the largest eigenvalue of its position covariance `[east-east,
/// east-north, north-north]` (m^2), the spread along the direction the map
/// is least sure of. The mapper's device feed and the fleet's use this one
/// definition, so that a cone warns ([`WARNING_STD_M`]) in every feed or in
/// none. NaN where a term is not finite (a feed warns of it).
pub fn horizontal_sd_m([ee, en, nn]: [f64; 3]) -> f64 {
    if !(ee.is_finite() && en.is_finite() && nn.is_finite()) {
        return f64::NAN;
    }
    let mean = 0.5 * (ee + nn);
    let spread = (0.25 * (ee - nn).powi(2) + en * en).sqrt();
    (mean + spread).max(0.0).sqrt()
}

/// Coordinates are rounded to 1e-7 degree (about 1 cm): finer digits are noise for a UWB-mapped
/// cone, and shortest-representation floats would otherwise print 15 digits.
const COORDINATE_SCALE: f64 = 1e7;

/// One mapped cone, in WGS84.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cone {
    /// The UWB anchor mounted on the cone; names the device and makes its feature id.
    pub anchor_id: u32,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Horizontal position 1-sigma, when the mapper has one.
    pub std_m: Option<f64>,
}

/// What identifies the publisher and the work zone; the same for every feed of a deployment.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedSettings {
    /// `feed_info.publisher`: the organisation publishing the feed.
    pub publisher: String,
    /// `feed_info.data_sources[0].data_source_id` and every device's `data_source_id`;
    /// WZDx recommends a UUID. Also seeds the feature ids, so keep it fixed per deployment.
    pub data_source_id: String,
    /// `feed_info.data_sources[0].organization_name`.
    pub organization_name: String,
    /// The road(s) the cones stand on, e.g. `["I-5"]`; left out of the feed when empty.
    pub road_names: Vec<String>,
}

/// A WZDx v4.2 `DeviceFeed`: a GeoJSON FeatureCollection with a `feed_info` header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceFeed {
    #[serde(rename = "type")]
    pub geojson_type: FeatureCollectionType,
    pub feed_info: FeedInfo,
    pub features: Vec<FieldDeviceFeature>,
}

/// The GeoJSON `type` of a [`DeviceFeed`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FeatureCollectionType {
    FeatureCollection,
}

/// `feed_info`: who publishes the feed, when, and from which data sources.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeedInfo {
    pub publisher: String,
    /// `major.minor`, always [`WZDX_VERSION`] here.
    pub version: String,
    /// RFC 3339 UTC time the feed was generated.
    pub update_date: String,
    /// At least one (the schema's `minItems`).
    pub data_sources: Vec<FeedDataSource>,
}

/// One entry of `feed_info.data_sources`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeedDataSource {
    pub data_source_id: String,
    pub organization_name: String,
    /// RFC 3339 UTC time the data source was last updated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub update_date: Option<String>,
}

/// A `FieldDeviceFeature`: one cone as a GeoJSON Feature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldDeviceFeature {
    /// Unique in the feed and stable across feeds; see [`feature_id`](crate::feature_id()).
    pub id: String,
    #[serde(rename = "type")]
    pub geojson_type: FeatureType,
    pub properties: LocationMarker,
    pub geometry: Point,
}

/// The GeoJSON `type` of a [`FieldDeviceFeature`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FeatureType {
    Feature,
}

/// A `LocationMarker` field device: "any GPS-enabled ITS device placed at a point on a roadway".
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LocationMarker {
    pub core_details: FieldDeviceCoreDetails,
    /// What the device marks; the schema requires at least one.
    pub marked_locations: Vec<MarkedLocation>,
}

/// `FieldDeviceCoreDetails`, with the optional members conemap fills in.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldDeviceCoreDetails {
    pub device_type: FieldDeviceType,
    pub data_source_id: String,
    pub device_status: FieldDeviceStatus,
    /// RFC 3339 UTC time this feature was last updated or confirmed.
    pub update_date: String,
    /// True: the position comes from the UWB map, not from a person.
    pub has_automatic_location: bool,
    /// Omitted when empty: the schema wants at least one name if the member is there.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub road_names: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Why the status is not `ok`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub status_messages: Vec<String>,
}

/// `FieldDeviceType`, reduced to the one type conemap emits, so that a typed feed cannot pair
/// `LocationMarker` properties with another device type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FieldDeviceType {
    LocationMarker,
}

/// `FieldDeviceStatus`: the operational status of a field device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FieldDeviceStatus {
    Ok,
    Warning,
    Error,
    Unknown,
}

/// A `MarkedLocation`: what a location marker marks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MarkedLocation {
    #[serde(rename = "type")]
    pub location_type: MarkedLocationType,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub road_event_id: Option<String>,
}

/// `MarkedLocationType`, reduced to the value conemap emits.
///
/// The enum has no `cone`; WZDx defines `delineator` as "a generic delineation point in a work
/// zone", for marked locations that match none of the other values, which is what one
/// channelising cone is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MarkedLocationType {
    Delineator,
}

/// A GeoJSON Point in WGS84.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point {
    #[serde(rename = "type")]
    pub geojson_type: PointType,
    /// `[longitude, latitude]` in degrees: GeoJSON's order, not the usual lat/lon.
    pub coordinates: [f64; 2],
}

/// The GeoJSON `type` of a [`Point`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PointType {
    Point,
}

/// The device feed of `cones` as of `update_time_unix_nanos`.
///
/// Features come sorted by anchor id, so the feed does not depend on the order the mapper
/// listed the cones in. Every cone becomes a feature, even one with unusable coordinates or a
/// repeated anchor id: [`to_json_bytes`](crate::to_json_bytes) refuses to publish such a feed,
/// so the problem is reported once, where the feed would leave the process.
pub fn device_feed(settings: &FeedSettings, cones: &[Cone], update_time_unix_nanos: u64) -> DeviceFeed {
    device_feed_in_zones(settings, cones, &std::collections::BTreeMap::new(), update_time_unix_nanos)
}

/// [`device_feed`] with each cone's `road_event_id`: the road event of its
/// work zone in `road_events` (by anchor id), where it has one.
pub fn device_feed_in_zones(
    settings: &FeedSettings,
    cones: &[Cone],
    road_events: &std::collections::BTreeMap<u32, String>,
    update_time_unix_nanos: u64,
) -> DeviceFeed {
    let update_date = rfc3339_utc(update_time_unix_nanos);
    let mut sorted = cones.to_vec();
    sorted.sort_by_key(|cone| cone.anchor_id);
    DeviceFeed {
        geojson_type: FeatureCollectionType::FeatureCollection,
        feed_info: feed_info(settings, &update_date),
        features: sorted
            .iter()
            .map(|cone| cone_feature(settings, cone, road_events.get(&cone.anchor_id).cloned(), &update_date))
            .collect(),
    }
}

/// A feed's `feed_info`: `settings`' publisher and data source, updated at `update_date`.
pub(crate) fn feed_info(settings: &FeedSettings, update_date: &str) -> FeedInfo {
    FeedInfo {
        publisher: settings.publisher.clone(),
        version: WZDX_VERSION.to_owned(),
        update_date: update_date.to_owned(),
        data_sources: vec![FeedDataSource {
            data_source_id: settings.data_source_id.clone(),
            organization_name: settings.organization_name.clone(),
            update_date: Some(update_date.to_owned()),
        }],
    }
}

fn cone_feature(
    settings: &FeedSettings,
    cone: &Cone,
    road_event_id: Option<String>,
    update_date: &str,
) -> FieldDeviceFeature {
    let (device_status, status_messages) = match cone.std_m {
        // NaN counts as too uncertain.
        Some(std_m) if std_m.is_nan() || std_m > WARNING_STD_M => {
            (FieldDeviceStatus::Warning, vec![format!("position 1-sigma {std_m:.2} m exceeds {WARNING_STD_M:.2} m")])
        }
        _ => (FieldDeviceStatus::Ok, Vec::new()),
    };
    let description = match cone.std_m {
        Some(std_m) => format!("Traffic cone located by UWB ranging; horizontal 1-sigma {std_m:.2} m"),
        None => "Traffic cone located by UWB ranging".to_owned(),
    };
    FieldDeviceFeature {
        id: feature_id(&settings.data_source_id, cone.anchor_id),
        geojson_type: FeatureType::Feature,
        properties: LocationMarker {
            core_details: FieldDeviceCoreDetails {
                device_type: FieldDeviceType::LocationMarker,
                data_source_id: settings.data_source_id.clone(),
                device_status,
                update_date: update_date.to_owned(),
                has_automatic_location: true,
                road_names: settings.road_names.clone(),
                name: Some(cone.anchor_id.to_string()),
                description: Some(description),
                status_messages,
            },
            marked_locations: vec![MarkedLocation { location_type: MarkedLocationType::Delineator, road_event_id }],
        },
        geometry: Point {
            geojson_type: PointType::Point,
            coordinates: [round_coordinate(cone.lon_deg), round_coordinate(cone.lat_deg)],
        },
    }
}

pub(crate) fn round_coordinate(deg: f64) -> f64 {
    (deg * COORDINATE_SCALE).round() / COORDINATE_SCALE
}

/// Whether `[lon, lat]` is a WGS84 position, the only one GeoJSON (RFC 7946) allows.
pub(crate) fn is_wgs84(lon_deg: f64, lat_deg: f64) -> bool {
    (-180.0..=180.0).contains(&lon_deg) && (-90.0..=90.0).contains(&lat_deg)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn the_horizontal_sd_is_the_major_axis_and_a_broken_covariance_is_nan() {
        assert!((horizontal_sd_m([4.0, 0.0, 1.0]) - 2.0).abs() < 1e-12);
        assert!((horizontal_sd_m([1.0, 0.0, 9.0]) - 3.0).abs() < 1e-12);
        assert!((horizontal_sd_m([2.0, 1.0, 2.0]) - 3f64.sqrt()).abs() < 1e-12);
        // A long thin ellipse: the mean of the diagonal would say 0.72 m and no warning.
        assert!(horizontal_sd_m([1.02, 0.0, 0.02]) > WARNING_STD_M);
        assert!(horizontal_sd_m([f64::NAN, 0.0, 1.0]).is_nan());
        assert!(horizontal_sd_m([1.0, f64::INFINITY, 1.0]).is_nan());
    }

    fn settings() -> FeedSettings {
        FeedSettings {
            publisher: "conemap".into(),
            data_source_id: "ds".into(),
            organization_name: "org".into(),
            road_names: vec!["I-5".into()],
        }
    }

    fn cone(anchor_id: u32, std_m: Option<f64>) -> Cone {
        Cone { anchor_id, lat_deg: 47.6062, lon_deg: -122.3321, std_m }
    }

    #[test]
    fn status_follows_the_position_uncertainty() {
        let cones = [
            cone(1, None),
            cone(2, Some(0.2)),
            cone(3, Some(WARNING_STD_M)),
            cone(4, Some(1.5)),
            cone(5, Some(f64::NAN)),
        ];
        let feed = device_feed(&settings(), &cones, 0);
        let statuses: Vec<_> = feed.features.iter().map(|f| f.properties.core_details.device_status).collect();
        use FieldDeviceStatus::{Ok, Warning};
        assert_eq!(statuses, [Ok, Ok, Ok, Warning, Warning]);
        assert!(feed.features[0].properties.core_details.status_messages.is_empty());
        assert_eq!(
            feed.features[3].properties.core_details.status_messages,
            ["position 1-sigma 1.50 m exceeds 1.00 m"]
        );
    }

    #[test]
    fn features_are_sorted_by_anchor_and_named_by_it() {
        let feed = device_feed(&settings(), &[cone(30, None), cone(4, None), cone(17, None)], 0);
        let names: Vec<_> = feed.features.iter().map(|f| f.properties.core_details.name.clone().unwrap()).collect();
        assert_eq!(names, ["4", "17", "30"]);
        assert_eq!(feed.features[1].id, feature_id("ds", 17));
    }

    #[test]
    fn geometry_is_lon_lat_rounded_to_a_centimetre() {
        let cone = Cone { anchor_id: 1, lat_deg: 47.606_212_345_6, lon_deg: -122.332_187_654_3, std_m: None };
        let feed = device_feed(&settings(), &[cone], 0);
        assert_eq!(feed.features[0].geometry.coordinates, [-122.332_187_7, 47.606_212_3]);
    }

    #[test]
    fn wgs84_bounds_are_inclusive() {
        assert!(is_wgs84(180.0, -90.0));
        assert!(is_wgs84(-180.0, 90.0));
        assert!(!is_wgs84(180.000_001, 0.0));
        assert!(!is_wgs84(0.0, -90.5));
        assert!(!is_wgs84(f64::NAN, 0.0));
        assert!(!is_wgs84(0.0, f64::INFINITY));
    }
}
