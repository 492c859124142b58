//! A lane closure with more cones in range than the old twelve slots: a
//! 40-cone taper passed at road speed through the real pipeline maps every
//! cone, as well as the same cones taken twelve at a time.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;
use formats::eventlog::{self, RunDescription};
use sim_feeder::sites::{SiteDrive, draw_long_taper};

/// A validation layout (the drive's vehicle, radios and noise): tests choose nothing on test layouts.
const LAYOUT: u64 = 1_000_100;

/// Write `drive`'s events as a recording that describes itself, replay it
/// through every service, and return each cone's error, metres.
fn map(dir: &Path, name: &str, drive: &SiteDrive) -> Vec<f64> {
    let log = dir.join(format!("{name}.log"));
    let description = RunDescription {
        source: format!("long taper of layout {LAYOUT}, {} cones", drive.cones.len()),
        lever_arm: drive.lever_arm,
        tag_height_m: drive.tag_height_m,
        cone_height_m: formats::survey::DEFAULT_HEIGHT_M,
        cone_heights_m: drive.cones.iter().map(|c| (c.anchor_id, c.height_m)).collect(),
        calibration: None,
        method: "proposed".into(),
        model: None,
    };
    let text = eventlog::to_text(&drive.simulate(1));
    let (header, events) = text.split_once('\n').unwrap();
    std::fs::write(&log, format!("{header}\n{}\n{events}", description.to_line())).unwrap();
    let out = dir.join(name);
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--instance", &instance(&format!("many-{name}")), "--replay"])
        .arg(&log)
        .arg("--out")
        .arg(&out);
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(600)), &out);
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["true_cones"].as_u64(), Some(drive.cones.len() as u64), "{summary}");
    let cones = summary["cones"].as_array().unwrap();
    assert_eq!(cones.len(), drive.cones.len(), "every cone in the map: {summary}");
    cones
        .iter()
        .map(|c| {
            assert_eq!(c["status"], "localised", "{c}");
            c["error_m"].as_f64().unwrap()
        })
        .collect()
}

fn median(v: Vec<f64>) -> f64 {
    formats::stats::median(&v)
}

#[test]
fn a_forty_cone_taper_at_road_speed_maps_every_cone_as_well_as_twelve_at_a_time() {
    let dir = out_dir("many-cones");
    let base = sim_feeder::preset::FieldPreset::builtin().unwrap();
    // 40 cones 3 m apart (117 m), passed at 15 m/s (54 km/h): with radios reaching 30-100 m,
    // far more than twelve are in range at once.
    let drive = draw_long_taper(LAYOUT, 40, 3.0, 15.0, &base);
    let all = map(&dir, "all", &drive);
    let ids: Vec<u32> = drive.cones.iter().map(|c| c.anchor_id).collect();
    let mut twelves = Vec::new();
    for (k, chunk) in ids.chunks(12).enumerate() {
        twelves.extend(map(&dir, &format!("twelve-{k}"), &drive.clone().only(chunk)));
    }
    let (m_all, m_twelves) = (median(all), median(twelves));
    eprintln!("median cone error: 40 at once {m_all:.3} m, twelve at a time {m_twelves:.3} m");
    assert!(m_all <= 1.1 * m_twelves, "40 at once {m_all:.3} m against {m_twelves:.3} m twelve at a time");
    std::fs::remove_dir_all(&dir).unwrap();
}
