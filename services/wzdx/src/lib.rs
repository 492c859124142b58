//! The WZDx v4.2 device feed of a mapped work zone, and its offline validation.
//!
//! conemap publishes its cones as a Work Zone Data Exchange (WZDx) v4.2 `DeviceFeed`: a GeoJSON
//! FeatureCollection with one `LocationMarker` field device per cone, marking a `delineator`,
//! at its WGS84 position.
//! - [`device_feed`] builds the typed feed from the mapped [`Cone`]s and the deployment's
//!   [`FeedSettings`];
//! - [`to_json_bytes`] serialises it deterministically, and [`write_atomic`] publishes it so
//!   that a reader never sees half a file;
//! - [`Validator`] checks any JSON document against the official schemas, bundled in
//!   `schemas/` and embedded in the binary, without network access.
//!
//! Pure library: no IPC, no clock (the caller passes the update time), no randomness.

mod error;
mod feature_id;
mod feed;
mod output;
mod schemas;
mod time;
mod validate;
mod work_zones;

pub use error::{SchemaError, WzdxError};
pub use feature_id::feature_id;
pub use feed::{
    Cone, DeviceFeed, FeatureCollectionType, FeatureType, FeedDataSource, FeedInfo, FeedSettings,
    FieldDeviceCoreDetails, FieldDeviceFeature, FieldDeviceStatus, FieldDeviceType, LocationMarker, MarkedLocation,
    MarkedLocationType, Point, PointType, WARNING_STD_M, WZDX_VERSION, device_feed, device_feed_in_zones,
    horizontal_sd_m,
};
pub use output::{Feed, to_json_bytes, write_atomic};
pub use time::rfc3339_utc;
pub use validate::Validator;
pub use work_zones::{
    Direction, EventType, Geometry, LocationMethod, RoadEventCoreDetails, RoadEventFeature, UNKNOWN_ROAD,
    VehicleImpact, WorkZoneFeed, WorkZoneRoadEvent, ZONE_EXPIRY_NANOS, Zone, road_event_id, work_zone_feed,
};
