//! `conemap eval-drives`: a held-out simulated site through the live
//! pipeline, and the same drive handed in as a recorded log with a file of
//! surveyed cones, which must score the same.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::{conemap, json, out_dir, run_with_watchdog};

/// A short held-out drive (lane shift, five cones, 143 s).
const LAYOUT: &str = "1000004";

#[test]
fn a_held_out_site_and_the_same_drive_as_a_recorded_log_score_alike() {
    let dir = out_dir("drives");
    let sim = dir.join("sim");
    let mut cmd = conemap();
    cmd.args(["eval-drives", "--sites", "1", "--first-layout", LAYOUT, "--methods", "raw", "--losses", "squared"])
        .arg("--out")
        .arg(&sim);
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let runs = json(&sim.join("runs.json"));
    let run = &runs[0];
    let errors: Vec<f64> = run["cone_errors_m"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).collect();
    assert_eq!(errors.len(), 5, "{run}");
    assert!(errors.iter().all(|e| *e < 1.5), "{errors:?}");
    assert!(run["iou"].as_f64().unwrap() > 0.3, "{run}");
    let md = std::fs::read_to_string(sim.join("report.md")).unwrap();
    assert!(md.contains("## lane-shift") && md.contains("| raw / squared | 1 |"), "{md}");

    // The same drive as a user would bring it: the log without its truth
    // records, the surveyed cones in a file, heights and lever arm as flags.
    let drive = sim.join(format!("drives/site-{LAYOUT}"));
    let site = json(&drive.join("site.json"));
    let log: String = std::fs::read_to_string(drive.join("events.log"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("anchor,"))
        .map(|l| format!("{l}\n"))
        .collect();
    let recorded = dir.join("recorded.log");
    std::fs::write(&recorded, log).unwrap();
    let frame = formats::LocalFrame::new(
        site["origin_lat_lon_deg"][0].as_f64().unwrap(),
        site["origin_lat_lon_deg"][1].as_f64().unwrap(),
    );
    let truth: Vec<serde_json::Value> = site["cones"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let p = [c["position_m"][0].as_f64().unwrap(), c["position_m"][1].as_f64().unwrap()];
            let [lat, lon] = frame.to_geodetic(p);
            serde_json::json!({"anchor_id": c["anchor_id"], "lat_deg": lat, "lon_deg": lon, "height_m": c["height_m"]})
        })
        .collect();
    let truth_file = dir.join("truth.json");
    std::fs::write(&truth_file, serde_json::to_string(&truth).unwrap()).unwrap();
    let real = dir.join("real");
    let mut cmd = conemap();
    cmd.args(["eval-drives", "--methods", "raw", "--losses", "squared", "--log"])
        .arg(&recorded)
        .arg("--truth")
        .arg(&truth_file)
        .arg(format!("--tag-height-m={}", site["tag_height_m"]))
        .arg(format!("--forward-m={}", site["lever_arm"]["forward_m"]))
        .arg(format!("--right-m={}", site["lever_arm"]["right_m"]))
        .arg("--out")
        .arg(&real);
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let again = &json(&real.join("runs.json"))[0];
    assert_eq!(again["family"], "recorded");
    let redone: Vec<f64> = again["cone_errors_m"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).collect();
    for (a, b) in errors.iter().zip(&redone) {
        assert!((a - b).abs() < 1e-6, "simulated {errors:?} vs recorded {redone:?}");
    }

    // A truth file that is not one fails, naming it.
    std::fs::write(&truth_file, "{\"not\": \"a list\"}").unwrap();
    let mut cmd = conemap();
    cmd.args(["eval-drives", "--log"]).arg(&recorded).arg("--truth").arg(&truth_file).arg("--out").arg(dir.join("bad"));
    let bad = run_with_watchdog(cmd, Duration::from_secs(60));
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("truth.json"), "{}", String::from_utf8_lossy(&bad.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}
