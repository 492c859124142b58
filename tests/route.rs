//! A day on the road, shortened: one `conemap run --sim route` past six
//! held-out work zones kilometres apart, out and back, through every
//! service and the fleet (`--serve`): every zone's cones are seen and
//! mapped, nothing is lost, each zone is one road event of the WZDx work
//! zone feed, and each pass the fleet fuses is one zone's.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;

#[test]
fn one_run_maps_every_zone_of_a_route() {
    let dir = out_dir("route");
    let out = dir.join("run");
    let port = free_port();
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "route", "--zones", "6", "--duration-s", "900", "--layout", "1000300"])
        .args(["--speed", "0", "--no-visualiser", "--serve", &format!("127.0.0.1:{port}")])
        .args(["--instance", &instance("route"), "--out"])
        .arg(&out);
    let (run, stdout) = start_serving(cmd, Duration::from_secs(300));
    assert!(stdout.contains("simulated route, 6 held-out zones (layouts 1000300..1000305)"), "{stdout}");
    assert!(stdout.contains("status: complete"), "{stdout}");
    let base = format!("http://127.0.0.1:{port}");
    let fleet_zones: serde_json::Value = serde_json::from_str(&http_get(&format!("{base}/wzdx/workzones"))).unwrap();
    let fleet_devices: serde_json::Value = serde_json::from_str(&http_get(&format!("{base}/wzdx"))).unwrap();
    let page: serde_json::Value = serde_json::from_str(&http_get(&format!("{base}/cones.json"))).unwrap();
    common::signal(u64::from(run.id()), "INT");
    let done = wait_run(run, Duration::from_secs(30));
    assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));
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
    // Each zone's direction is the lane its cones are beside: the outbound
    // lane's for a zone right of it, the return lane's for one left of that.
    let preset = sim_feeder::preset::FieldPreset::builtin().unwrap();
    let config =
        sim_feeder::route::RouteConfig { zones: 6, first_layout: 1000300, duration_s: 900.0, moved_share: 0.25 };
    let route = sim_feeder::route::Route::draw(&config, &preset).unwrap();
    assert!(route.zones.iter().any(|z| z.side == "left"), "a zone beside each lane");
    for zone in map["zones"].as_array().unwrap() {
        let key = zone["key_anchor_id"].as_u64().unwrap() as u32;
        let truth = route.zones.iter().find(|z| z.cones.iter().any(|c| c.anchor_id == key)).unwrap();
        let outbound = route.heading_at_deg(truth.station_m);
        let lane = if truth.side == "right" { outbound } else { (outbound + 180.0) % 360.0 };
        let heading = zone["heading_deg"].as_f64().unwrap();
        let off = (heading - lane + 540.0) % 360.0 - 180.0;
        assert!(off.abs() < 20.0, "zone {key} ({}): heading {heading}, its lane {lane}", truth.side);
    }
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

    // The fleet: a pass per zone passed, split where the vehicle left each
    // zone, not one pass of the whole run; its feeds valid, a road event a zone.
    let bridge = json(&out.join("reports/fleet-bridge.json"));
    let left = bridge["counters"]["zones_left"].as_u64().unwrap();
    assert!((6..=12).contains(&left), "six zones, most passed twice: left {left} times: {bridge}");
    assert_eq!(bridge["counters"]["passes_closed"].as_u64(), Some(left + 1), "and the rest of the drive: {bridge}");
    wzdx::Validator::work_zone_feed()
        .unwrap()
        .validate(&fleet_zones)
        .unwrap_or_else(|e| panic!("the fleet's work zone feed is invalid: {e:#?}"));
    wzdx::Validator::new()
        .unwrap()
        .validate(&fleet_devices)
        .unwrap_or_else(|e| panic!("the fleet's device feed is invalid: {e:#?}"));
    assert_eq!(fleet_zones["features"].as_array().map(Vec::len), Some(6), "{fleet_zones}");
    for zone in page["zones"].as_array().unwrap() {
        let passes = zone["passes"].as_u64().unwrap();
        assert!((1..=2).contains(&passes), "a zone passed once or twice is fused from as many passes: {zone}");
    }

    // The route's recording replayed as fast as it goes: complete (its
    // header line, a height per cone, is read whole) and the same map.
    let again = dir.join("replay");
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--instance", &instance("route-replay"), "--replay"])
        .arg(out.join("events.log"))
        .arg("--out")
        .arg(&again);
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(300)), &again);
    assert_eq!(json(&again.join("summary.json"))["status"], "complete");
    let map = |d: &std::path::Path| std::fs::read(d.join("map.json")).unwrap();
    assert!(map(&out) == map(&again), "the replay's map differs from the run's");
    std::fs::remove_dir_all(&dir).unwrap();
}
