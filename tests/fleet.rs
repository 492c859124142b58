//! Two vehicles and the fleet, all real processes: each vehicle a whole
//! `conemap run` pipeline with its fleet bridge, Zenoh on localhost between
//! them and `conemap fleet`. The first vehicle drives a whole pass before
//! the fleet is up (no link): the pass waits in its outbox and arrives with
//! its next run. The feed is fetched over HTTP and
//! validated against the WZDx schemas, and the page is loaded in a real
//! headless Chromium.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::io::BufRead;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use common::{assert_ok, conemap, free_port, http_get as get, instance, out_dir, start_serving, wait_run};

/// `conemap fleet` on `zenoh`, and the base URL it prints.
fn start_fleet(dir: &std::path::Path, zenoh: &str) -> (Child, String) {
    let mut child = conemap()
        .args(["fleet", "--http", "127.0.0.1:0", "--listen", zenoh, "--store"])
        .arg(dir.join("store"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    std::io::BufReader::new(stdout).read_line(&mut line).unwrap();
    let url = line.split("feeds ").nth(1).and_then(|s| s.split("/wzdx").next()).unwrap_or_else(|| {
        panic!("the fleet did not say where it serves: {line:?}");
    });
    (child, url.to_string())
}

fn start_vehicle(name: &str, run: &str, seed: &str, zenoh: &str, dir: &std::path::Path) -> Child {
    let out = dir.join(run);
    conemap()
        .args(["run", "--sim", "site", "--speed", "0", "--seed", seed])
        .args(["--no-visualiser", "--no-event-log", "--fleet", zenoh, "--vehicle", name])
        .args(["--instance", &instance(run), "--fleet-state"])
        .arg(dir.join(format!("{name}-outbox.json")))
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn two_vehicles_one_started_without_a_link_make_one_valid_fleet_feed() {
    let dir = out_dir("fleet");
    let zenoh = format!("tcp/127.0.0.1:{}", free_port());
    // The first vehicle drives a whole pass before the fleet exists.
    let offline = wait_run(start_vehicle("van-a", "van-a-0", "7", &zenoh, &dir), Duration::from_secs(600));
    assert_ok(&offline, &dir.join("van-a-0"));
    let bridge = common::json(&dir.join("van-a-0/reports/fleet-bridge.json"));
    assert_eq!(bridge["counters"]["passes_closed"], 1, "{bridge}");
    assert_eq!(bridge["counters"]["unacked"], 1, "no fleet, no acknowledgement: the pass stays owed: {bridge}");
    let (mut fleet, base) = start_fleet(&dir, &zenoh);
    // Its next pass, and another vehicle's, with the fleet up.
    let again = start_vehicle("van-a", "van-a-1", "9", &zenoh, &dir);
    let other = start_vehicle("van-b", "van-b-0", "8", &zenoh, &dir);
    for (run, child) in [("van-a-1", again), ("van-b-0", other)] {
        let out = wait_run(child, Duration::from_secs(600));
        assert_ok(&out, &dir.join(run));
        let bridge = common::json(&dir.join(run).join("reports/fleet-bridge.json"));
        assert_eq!(bridge["counters"]["passes_closed"], 1, "{run}: {bridge}");
        assert_eq!(bridge["counters"]["unacked"], 0, "{run}: the fleet acknowledged every pass owed: {bridge}");
    }
    let health: serde_json::Value = serde_json::from_str(&get(&format!("{base}/health"))).unwrap();
    assert_eq!(health["counters"]["passes_closed"], 3, "van-a's two passes and van-b's: {health}");
    assert_eq!(health["undecodable"], 0);
    assert_eq!(health["counters"]["refused"], 0);

    let feed: serde_json::Value = serde_json::from_str(&get(&format!("{base}/wzdx"))).unwrap();
    wzdx::Validator::new().unwrap().validate(&feed).expect("a valid WZDx v4.2 device feed");
    let cones: serde_json::Value = serde_json::from_str(&get(&format!("{base}/cones.json"))).unwrap();
    let cones = cones["cones"].as_array().unwrap().clone();
    assert_eq!(cones.len(), 8, "the default held-out site's eight cones, each one track: {cones:?}");
    for c in &cones {
        assert_eq!(c["passes"], 3, "each cone fused from all three passes: {c}");
    }

    let browser = fleet::browser::chromium().unwrap();
    let dom = fleet::browser::dump_dom(&browser, &format!("{base}/"), &dir.join("browser-profile")).unwrap();
    // Each fused from three closed passes: drawn as confirmed.
    assert_eq!(dom.matches("class=\"cone confirmed\"").count(), 8, "{dom}");
    assert_eq!(dom.matches("class=\"ellipse\"").count(), 8, "{dom}");
    for c in &cones {
        assert!(dom.contains(&format!("data-anchor=\"{}\"", c["anchor_id"])), "cone {} drawn", c["anchor_id"]);
    }

    let started = Instant::now();
    common::signal(u64::from(fleet.id()), "TERM");
    while fleet.try_wait().unwrap().is_none() {
        assert!(started.elapsed() < Duration::from_secs(30), "the fleet did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(fleet.wait().unwrap().success());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_single_run_serves_its_own_feed_until_ctrl_c() {
    let dir = out_dir("serve");
    let port = free_port();
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--no-event-log", "--serve", &format!("127.0.0.1:{port}")])
        .args(["--instance", &instance("serve"), "--out"])
        .arg(&dir);
    let (run, _) = start_serving(cmd, Duration::from_secs(600));
    let base = format!("http://127.0.0.1:{port}");
    let feed: serde_json::Value = serde_json::from_str(&get(&format!("{base}/wzdx"))).unwrap();
    wzdx::Validator::new().unwrap().validate(&feed).expect("a valid WZDx v4.2 device feed");
    let cones: serde_json::Value = serde_json::from_str(&get(&format!("{base}/cones.json"))).unwrap();
    let cones = cones["cones"].as_array().unwrap().clone();
    assert_eq!(cones.len(), 8, "the default drive's eight cones: {cones:?}");
    assert!(cones.iter().all(|c| c["passes"] == 1), "the run's one closed pass: {cones:?}");
    let zones: serde_json::Value = serde_json::from_str(&get(&format!("{base}/wzdx/workzones"))).unwrap();
    wzdx::Validator::work_zone_feed().unwrap().validate(&zones).expect("a valid WZDx v4.2 work zone feed");
    assert_eq!(zones["features"].as_array().map(Vec::len), Some(1), "the default drive's one zone: {zones}");
    common::signal(u64::from(run.id()), "INT");
    let out = wait_run(run, Duration::from_secs(30));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}
