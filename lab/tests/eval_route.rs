//! `conemap-lab eval-route`: each zone of a short route against the same
//! zone alone, at its own speeds and at the route's.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::time::Duration;

use common::*;

#[test]
fn each_zone_of_a_route_is_scored_against_the_same_zone_alone() {
    let dir = out_dir("eval-route");
    let mut cmd = conemap();
    cmd.args(["eval-route", "--zones", "3", "--duration-s", "400", "--layout", "1000310", "--out"]).arg(&dir);
    let done = run_with_watchdog(cmd, Duration::from_secs(600));
    assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));
    let report = json(&dir.join("report.json"));
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3, "{report}");
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row["layout"].as_u64(), Some(1000310 + k as u64));
        let speeds = row["route_speeds_mps"].as_array().unwrap();
        assert!(!speeds.is_empty() && speeds.iter().all(|v| (15.0..=30.0).contains(&v.as_f64().unwrap())), "{row}");
        for figure in ["alone_m", "alone_at_route_speed_m", "route_m"] {
            assert!(row[figure].as_f64().is_some_and(|v| (0.0..10.0).contains(&v)), "{figure}: {row}");
        }
    }
    // Each zone alone ran at its own speeds and at the route's: two summaries a zone, and one route.
    for layout in 1000310..1000313 {
        for kind in ["alone", "alone-at-route-speed"] {
            let summary = json(&dir.join(format!("{kind}/{layout}/summary.json")));
            assert_eq!(summary["status"], "complete", "{kind} {layout}");
        }
    }
    assert_eq!(report["incomplete_runs"].as_array().map(Vec::len), Some(0), "{report}");
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("| 1000312 |") && md.contains("conemap-lab eval-route --zones 3"), "{md}");
    std::fs::remove_dir_all(&dir).unwrap();
}
