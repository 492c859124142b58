//! A day on the road, shortened: one `conemap run --sim route` past six
//! held-out work zones kilometres apart, out and back, through every
//! service: every zone's cones are seen and mapped, nothing is lost, and
//! each zone is one road event of the WZDx work zone feed.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;

#[test]
fn one_run_maps_every_zone_of_a_route() {
    let dir = out_dir("route");
    let out = dir.join("run");
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "route", "--zones", "6", "--duration-s", "900", "--layout", "1000300"])
        .args(["--speed", "0", "--no-visualiser", "--instance", &instance("route"), "--out"])
        .arg(&out);
    let done = run_with_watchdog(cmd, Duration::from_secs(300));
    assert_ok(&done, &out);
    let stdout = String::from_utf8_lossy(&done.stdout);
    assert!(stdout.contains("simulated route, 6 held-out zones (layouts 1000300..1000305)"), "{stdout}");
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["status"], "complete", "{summary}");
    let cones = summary["cones"].as_array().unwrap();
    let true_cones = summary["true_cones"].as_u64().unwrap();
    assert!(true_cones >= 24, "six zones of four cones or more: {summary}");
    assert_eq!(cones.len() as u64, true_cones, "every cone of every zone in the map: {summary}");
    let mut errors: Vec<f64> =
        cones.iter().filter(|c| c["status"] == "localised").map(|c| c["error_m"].as_f64().unwrap()).collect();
    errors.sort_by(f64::total_cmp);
    assert!(errors.len() * 2 > cones.len(), "most cones published: {summary}");
    let median = errors[errors.len() / 2];
    assert!(median < 0.5, "median error {median} m: {summary}");
    // One work zone, one road event, per zone of the route, none split or merged.
    let map = json(&out.join("map.json"));
    assert_eq!(map["zones"].as_array().unwrap().len(), 6, "{}", map["zones"]);
    let zones = json(&out.join("wzdx-workzones.geojson"));
    wzdx::Validator::work_zone_feed()
        .unwrap()
        .validate(&zones)
        .unwrap_or_else(|e| panic!("work zone feed invalid: {e:#?}"));
    let events: Vec<&str> = zones["features"].as_array().unwrap().iter().map(|f| f["id"].as_str().unwrap()).collect();
    assert_eq!(events.len(), 6);
    // Every cone of the device feed names its zone's road event.
    let devices = json(&out.join("wzdx.geojson"));
    wzdx::Validator::new().unwrap().validate(&devices).unwrap_or_else(|e| panic!("device feed invalid: {e:#?}"));
    let cones = devices["features"].as_array().unwrap();
    assert_eq!(cones.len(), errors.len(), "the published cones");
    for c in cones {
        let event = c["properties"]["marked_locations"][0]["road_event_id"].as_str().unwrap_or_default();
        assert!(
            events.contains(&event),
            "cone {} names no road event of the feed",
            c["properties"]["core_details"]["name"]
        );
    }
    // Both feeds were checked against the schemas at every write of the
    // run, not only the last (the mapper validates before it writes).
    let mapper = json(&out.join("reports/mapper.json"));
    let counters = &mapper["counters"];
    let written = counters["wzdx_feeds_written"].as_u64().unwrap();
    assert!(written >= 5, "the feeds are written as the run goes: {counters}");
    assert_eq!(counters["wzdx_feeds_validated"].as_u64(), Some(written), "{counters}");
    assert_eq!(counters["wzdx_feeds_invalid"].as_u64(), Some(0), "{counters}");
    std::fs::remove_dir_all(&dir).unwrap();
}
