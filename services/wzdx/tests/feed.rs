//! End-to-end: build feeds from cones, validate them against the real WZDx v4.2 schema,
//! break them on purpose, write and read them back.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::sync::OnceLock;

use serde_json::{Value, json};
use wzdx::{Cone, DeviceFeed, FeedSettings, Validator, WzdxError, device_feed, to_json_bytes, write_atomic};

/// 2024-02-29T12:34:56.789Z
const UPDATE_NANOS: u64 = 1_709_210_096_789_000_000;

fn validator() -> &'static Validator {
    static VALIDATOR: OnceLock<Validator> = OnceLock::new();
    VALIDATOR.get_or_init(|| Validator::new().unwrap())
}

fn settings() -> FeedSettings {
    FeedSettings {
        publisher: "conemap test".into(),
        data_source_id: "0d4f9a52-6c1e-4e7b-9a55-3f0c2b8d7e61".into(),
        organization_name: "conemap".into(),
        road_names: vec!["I-5".into()],
    }
}

/// `count` cones in a taper: 10 m apart along the road, drifting 0.5 m per cone to the side,
/// anchors listed in a scrambled order.
fn cones(count: u32) -> Vec<Cone> {
    let (lat0_deg, lon0_deg): (f64, f64) = (47.606_2, -122.332_1);
    let metres_per_deg_lat = 111_132.0;
    let metres_per_deg_lon = metres_per_deg_lat * lat0_deg.to_radians().cos();
    (0..count)
        .map(|i| {
            let k = (i * 7) % count.max(1); // a permutation of 0..count when gcd(7, count) = 1
            let along_m = 10.0 * f64::from(k);
            let across_m = 0.5 * f64::from(k);
            Cone {
                anchor_id: 100 + k,
                lat_deg: lat0_deg + along_m / metres_per_deg_lat,
                lon_deg: lon0_deg + across_m / metres_per_deg_lon,
                std_m: if k.is_multiple_of(3) { None } else { Some(0.05 * f64::from(k)) },
            }
        })
        .collect()
}

fn feed_value(count: u32) -> Value {
    let bytes = to_json_bytes(&device_feed(&settings(), &cones(count), UPDATE_NANOS)).unwrap();
    serde_json::from_slice(&bytes).unwrap()
}

fn assert_valid(feed: &Value) {
    if let Err(errors) = validator().validate(feed) {
        panic!("feed should validate:\n{}\n{feed:#}", errors.join("\n"));
    }
}

fn assert_rejected_at(feed: &Value, path: &str, mentions: &str) -> Vec<String> {
    let errors = validator().validate(feed).expect_err("the broken feed validated");
    assert!(
        errors.iter().any(|e| e.starts_with(&format!("{path}: ")) && e.contains(mentions)),
        "no error at {path} mentioning {mentions:?}:\n{}",
        errors.join("\n")
    );
    errors
}

#[test]
fn four_cones_validate() {
    let feed = feed_value(4);
    assert_valid(&feed);
    assert_eq!(feed["features"].as_array().unwrap().len(), 4);
    assert_eq!(feed["feed_info"]["version"], "4.2");
    assert_eq!(feed["feed_info"]["update_date"], "2024-02-29T12:34:56Z");
    let core = &feed["features"][0]["properties"]["core_details"];
    assert_eq!(core["device_type"], "location-marker");
    assert_eq!(core["name"], "100");
    assert_eq!(core["has_automatic_location"], true);
    assert_eq!(feed["features"][0]["properties"]["marked_locations"], json!([{"type": "delineator"}]));
}

#[test]
fn empty_and_twelve_cone_feeds_validate() {
    let empty = feed_value(0);
    assert_valid(&empty);
    assert_eq!(empty["features"], json!([]));
    let twelve = feed_value(12);
    assert_valid(&twelve);
    let ids: std::collections::BTreeSet<_> =
        twelve["features"].as_array().unwrap().iter().map(|f| f["id"].as_str().unwrap()).collect();
    assert_eq!(ids.len(), 12);
}

#[test]
fn uncertain_cones_and_missing_road_names_validate() {
    let mut no_roads = settings();
    no_roads.road_names.clear();
    let cones = [Cone { anchor_id: 1, lat_deg: 0.0, lon_deg: 0.0, std_m: Some(2.5) }];
    let feed: Value = serde_json::from_slice(&to_json_bytes(&device_feed(&no_roads, &cones, 0)).unwrap()).unwrap();
    assert_valid(&feed);
    let core = &feed["features"][0]["properties"]["core_details"];
    assert_eq!(core["device_status"], "warning");
    assert!(core.get("road_names").is_none());
}

#[test]
fn same_input_gives_the_same_bytes_whatever_the_cone_order() {
    let cones = cones(12);
    let first = to_json_bytes(&device_feed(&settings(), &cones, UPDATE_NANOS)).unwrap();
    let again = to_json_bytes(&device_feed(&settings(), &cones, UPDATE_NANOS)).unwrap();
    assert_eq!(first, again);
    let mut reversed = cones.clone();
    reversed.reverse();
    assert_eq!(first, to_json_bytes(&device_feed(&settings(), &reversed, UPDATE_NANOS)).unwrap());
    assert!(first.ends_with(b"}\n"));
}

#[test]
fn output_matches_the_golden_file() {
    // The golden file is `tests/snapshots/feed__four_cones.snap`; `cargo insta review`
    // (or INSTA_UPDATE=always) takes an intended change.
    let bytes = to_json_bytes(&device_feed(&settings(), &cones(4), UPDATE_NANOS)).unwrap();
    insta::assert_snapshot!("four_cones", String::from_utf8(bytes).unwrap());
}

#[test]
fn wrong_device_type_is_rejected() {
    let mut feed = feed_value(4);
    feed["features"][2]["properties"]["core_details"]["device_type"] = json!("traffic-cone");
    assert_rejected_at(&feed, "/features/2/properties/core_details/device_type", "traffic-cone");
    // A real device type that does not match the LocationMarker properties fails the oneOf.
    let mut feed = feed_value(4);
    feed["features"][1]["properties"]["core_details"]["device_type"] = json!("arrow-board");
    let errors = assert_rejected_at(&feed, "/features/1/properties", "oneOf");
    assert!(errors.iter().any(|e| e.contains("\"pattern\" is a required property")), "{errors:?}");
}

#[test]
fn missing_marked_locations_is_explained() {
    let mut feed = feed_value(4);
    feed["features"][0]["properties"].as_object_mut().unwrap().remove("marked_locations");
    assert_rejected_at(&feed, "/features/0/properties", "\"marked_locations\" is a required property");
}

#[test]
fn latitude_out_of_range_is_rejected() {
    let mut feed = feed_value(4);
    feed["features"][3]["geometry"]["coordinates"][1] = json!(91.5);
    assert_rejected_at(&feed, "/features/3/geometry/coordinates/1", "latitude 91.5");
    // Lat/lon swapped, the classic GeoJSON mistake: longitude -122 is a fine latitude-sized
    // number only for the longitude slot.
    let mut feed = feed_value(4);
    feed["features"][0]["geometry"]["coordinates"] = json!([47.6, -122.3]);
    assert_rejected_at(&feed, "/features/0/geometry/coordinates/1", "latitude -122.3");
}

#[test]
fn missing_feed_info_is_rejected() {
    let mut feed = feed_value(4);
    feed.as_object_mut().unwrap().remove("feed_info");
    assert_rejected_at(&feed, "(root)", "\"feed_info\" is a required property");
}

#[test]
fn other_schema_rules_are_enforced() {
    let cases: [(&str, Value, &str, &str); 6] = [
        ("/feed_info/update_date", json!("29 Feb 2024"), "/feed_info/update_date", "date-time"),
        ("/feed_info/version", json!("4.2.0"), "/feed_info/version", "4.2.0"),
        ("/feed_info/data_sources", json!([]), "/feed_info/data_sources", "less than 1 item"),
        (
            "/features/0/properties/core_details/device_status",
            json!("fine"),
            "/features/0/properties/core_details/device_status",
            "fine",
        ),
        ("/features/0/geometry/type", json!("LineString"), "/features/0/geometry/type", "LineString"),
        ("/features/0/id", json!(7), "/features/0/id", "string"),
    ];
    for (pointer, value, path, mentions) in cases {
        let mut feed = feed_value(4);
        *feed.pointer_mut(pointer).unwrap() = value;
        assert_rejected_at(&feed, path, mentions);
    }
}

#[test]
fn duplicate_feature_ids_are_rejected() {
    let mut feed = feed_value(4);
    feed["features"][3]["id"] = feed["features"][1]["id"].clone();
    assert_rejected_at(&feed, "/features/3/id", "/features/1");
}

#[test]
fn unpublishable_feeds_are_refused_before_serialising() {
    let mut cones = cones(4);
    cones[2].lat_deg = f64::NAN;
    let feed = device_feed(&settings(), &cones, UPDATE_NANOS);
    assert!(matches!(to_json_bytes(&feed), Err(WzdxError::InvalidCoordinate { index: 2, .. })));

    let mut cones = self::cones(4);
    cones[3].anchor_id = cones[0].anchor_id;
    let feed = device_feed(&settings(), &cones, UPDATE_NANOS);
    assert!(matches!(to_json_bytes(&feed), Err(WzdxError::DuplicateFeatureId { .. })));
}

/// A directory of its own per test, so tests run in parallel.
fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wzdx-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn written_file_round_trips_and_validates() {
    let dir = scratch_dir("round-trip");
    let path = dir.join("wzdx-devices.json");
    let feed = device_feed(&settings(), &cones(12), UPDATE_NANOS);
    write_atomic(&path, &feed).unwrap();
    // Overwrite with a newer feed: the rename replaces the old file in place.
    let newer = device_feed(&settings(), &cones(4), UPDATE_NANOS + 1_000_000_000);
    write_atomic(&path, &newer).unwrap();

    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes, to_json_bytes(&newer).unwrap());
    let parsed: DeviceFeed = serde_json::from_slice(&bytes).unwrap();
    assert_eq!(parsed, newer);
    assert_valid(&serde_json::from_slice(&bytes).unwrap());
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers, [std::ffi::OsString::from("wzdx-devices.json")], "temporary files left behind");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn failed_write_leaves_nothing_behind() {
    let dir = scratch_dir("failed-write");
    let feed = device_feed(&settings(), &cones(4), UPDATE_NANOS);
    let missing_dir = dir.join("no-such-dir").join("feed.json");
    assert!(matches!(write_atomic(&missing_dir, &feed), Err(WzdxError::Write(_))));
    assert!(matches!(
        write_atomic(&dir.join(".."), &feed),
        Err(WzdxError::Write(formats::staged::AtomicWriteError::NoFileName { .. }))
    ));
    // Renaming a file over a directory fails after the temporary file was written.
    std::fs::create_dir(dir.join("taken")).unwrap();
    assert!(matches!(write_atomic(&dir.join("taken"), &feed), Err(WzdxError::Write(_))));
    let entries: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(entries, [std::ffi::OsString::from("taken")]);
    std::fs::remove_dir_all(&dir).unwrap();
}
