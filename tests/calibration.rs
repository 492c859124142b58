//! Range calibration end to end: a drive whose radios each have a bias and a
//! scale error, calibrated by `conemap calibrate` from its survey, then
//! replayed through the real pipeline with `--calibration`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;
use formats::eventlog::{Event, to_text};
use formats::survey::{SurveyedCone, to_json};
use rand::RngExt;

/// Cones `(id, east, north)`, and each radio's `(bias_m, scale)`.
const CONES: [(u32, f64, f64); 4] = [(11, -6.0, 4.0), (12, 0.0, 7.0), (13, 6.0, 4.5), (14, 12.0, 6.0)];
const ERRORS: [(f64, f64); 4] = [(0.12, 1.02), (0.25, 1.0), (0.18, 1.03), (0.08, 1.01)];

/// A 40 s drive east from x = -30 m at 1.5 m/s, bending 3 m to the south
/// half way (so no cone has a mirror image), fixes and ranges at 10 Hz,
/// every radio off by its own bias and scale, 3 cm noise. Tag and cones at
/// 1 m (the planar model), lever arm 0.
fn write_drive(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let (lat0, lon0) = (40.4237, -86.9212);
    let frame = formats::LocalFrame::new(lat0, lon0);
    let mut rng = formats::rng_for(5, 0);
    let mut events = vec![Event::Origin { lat_deg: lat0, lon_deg: lon0 }];
    let mut survey = Vec::new();
    for &(id, x, y) in &CONES {
        let [lat_deg, lon_deg] = frame.to_geodetic([x, y]);
        events.push(Event::Anchor { anchor_id: id, lat_deg, lon_deg });
        survey.push(SurveyedCone { anchor_id: id, lat_deg, lon_deg, height_m: 1.0 });
    }
    // Where the tag is `s` seconds into the drive, and its heading (clockwise from north).
    let at = |s: f64| {
        let phase = std::f64::consts::PI * s / 40.0;
        let (x, y) = (-30.0 + 1.5 * s, -3.0 * phase.sin());
        let heading_deg = 1.5f64.atan2(-3.0 * std::f64::consts::PI / 40.0 * phase.cos()).to_degrees();
        (x, y, heading_deg)
    };
    for k in 0..400u64 {
        let t_nanos = 1_000_000_000 + k * 100_000_000;
        let (x, y, heading_deg) = at(k as f64 * 0.1);
        let [lat_deg, lon_deg] = frame.to_geodetic([x, y]);
        events.push(Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m: None });
        for (j, (&(id, cx, cy), &(bias, scale))) in CONES.iter().zip(&ERRORS).enumerate() {
            // Each radio ranges 10 ms after the last, from where the tag is then.
            let (x, y, _) = at(k as f64 * 0.1 + 0.01 * (j as f64 + 1.0));
            let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
            let noise: f64 = (0..3).map(|_| rng.random::<f64>() - 0.5).sum::<f64>() * 0.06;
            let range_m = (scale * d + bias + noise) as f32;
            events.push(Event::Range {
                t_nanos: t_nanos + 10_000_000 * (j as u64 + 1),
                anchor_id: id,
                range_m,
                labels: None,
            });
        }
    }
    let log = dir.join("biased.log");
    let truth = dir.join("survey.json");
    std::fs::write(&log, to_text(&events)).unwrap();
    std::fs::write(&truth, to_json(&survey)).unwrap();
    (log, truth)
}

fn replay(dir: &Path, name: &str, log: &Path, extra: &[&str]) -> serde_json::Value {
    let out_dir = dir.join(name);
    // The tag is where the fixes are, as `calibrate` was told (its flags' defaults).
    let config = dir.join("pipeline.toml");
    std::fs::write(&config, "[binner.lever_arm]\nforward_m = 0.0\nright_m = 0.0\n").unwrap();
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--record-ranges", "--method", "raw", "--config"])
        .arg(&config)
        .args(["--instance", &instance(&format!("cal-{name}")), "--replay"])
        .arg(log)
        .arg("--out")
        .arg(&out_dir)
        .args(extra);
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert_ok(&out, &out_dir);
    json(&out_dir.join("summary.json"))
}

fn range_bias_m(summary: &serde_json::Value) -> f64 {
    let e = &summary["range_error"];
    e["sum_m"].as_f64().unwrap() / e["ranges"].as_f64().unwrap()
}

#[test]
fn a_calibration_fitted_on_a_drive_removes_its_radios_bias() {
    let dir = out_dir("calibration");
    let (log, truth) = write_drive(&dir);
    let cal = dir.join("calibration.toml");
    let out = conemap()
        .arg("calibrate")
        .arg("--log")
        .arg(&log)
        .arg("--truth")
        .arg(&truth)
        .arg("--out")
        .arg(&cal)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c = calibration::Calibration::load(&cal).unwrap();
    for (&(id, ..), &(bias, scale)) in CONES.iter().zip(&ERRORS) {
        let a = c.anchor(id).unwrap_or_else(|| panic!("anchor {id} fitted: {c:?}"));
        // Within four of its own standard errors (a far cone's bias and scale trade off: its errors are larger).
        assert!(a.bias_se_m < 0.02 && a.scale_se < 0.002, "anchor {id}: {a:?}");
        assert!((a.bias_m - bias).abs() < 4.0 * a.bias_se_m + 0.005, "anchor {id}: {a:?}");
        assert!((a.scale - scale).abs() < 4.0 * a.scale_se + 0.001, "anchor {id}: {a:?}");
        // Each radio's last range comes after the last fix: no tag place, no reference.
        assert_eq!(a.ranges, 399);
    }
    assert_eq!(c.prior.map(|p| p.anchors), Some(4), "four fitted anchors pool into a prior");

    let raw = replay(&dir, "uncalibrated", &log, &[]);
    let calibrated = replay(&dir, "calibrated", &log, &["--calibration", cal.to_str().unwrap()]);
    assert_eq!(raw["calibration"]["uncalibrated"].as_u64(), Some(4), "{}", raw["calibration"]);
    assert_eq!(calibrated["calibration"]["calibrated"].as_u64(), Some(4), "{}", calibrated["calibration"]);
    let (before, after) = (range_bias_m(&raw), range_bias_m(&calibrated));
    assert!(before > 0.1, "the radios read long: {before}");
    assert!(after.abs() < 0.02, "calibrated ranges are unbiased: {after}");
    let worst = |s: &serde_json::Value| {
        s["cones"].as_array().unwrap().iter().map(|c| c["error_m"].as_f64().unwrap()).fold(0.0, f64::max)
    };
    assert!(worst(&calibrated) < worst(&raw), "calibrated {} vs raw {}", worst(&calibrated), worst(&raw));

    // Radios without their own fit take the prior, and are counted so.
    let mut partial = c.clone();
    partial.anchors.retain(|a| a.id != 14);
    let partial_file = dir.join("partial.toml");
    std::fs::write(&partial_file, partial.to_toml()).unwrap();
    let on_prior = replay(&dir, "prior", &log, &["--calibration", partial_file.to_str().unwrap()]);
    assert_eq!(on_prior["calibration"]["calibrated"].as_u64(), Some(3));
    assert_eq!(on_prior["calibration"]["on_prior"].as_u64(), Some(1));

    // A file that cannot be used stops the run before it starts, named.
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, c.to_toml().replacen("scale = 1.0", "scale = 3.0", 1)).unwrap();
    let out = conemap()
        .args(["run", "--no-visualiser", "--calibration"])
        .arg(&bad)
        .arg("--replay")
        .arg(&log)
        .arg("--out")
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains(".scale"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
