//! `conemap-lab eval-drives`: a held-out simulated site through the live
//! pipeline, and the same drive handed in as a recorded log with a file of
//! surveyed cones, which must score the same.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::time::Duration;

use common::{conemap, json, out_dir, run_with_watchdog};

/// A short held-out drive (lane shift, five cones, 143 s).
const LAYOUT: &str = "1000004";

/// `eval-drives` of the one held-out site, raw ranges by least squares, into `dir/sim`.
fn held_out_drive(dir: &std::path::Path) -> std::path::PathBuf {
    let sim = dir.join("sim");
    let mut cmd = conemap();
    // `--ranges best-fit` alone: raw ranges still get their one row.
    cmd.args(["eval-drives", "--sites", "1", "--first-layout", LAYOUT, "--methods", "raw", "--losses", "squared"])
        .args(["--ranges", "best-fit"])
        .arg("--out")
        .arg(&sim);
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    sim
}

#[test]
fn a_held_out_site_and_the_same_drive_as_a_recorded_log_score_alike() {
    let dir = out_dir("drives");
    let sim = held_out_drive(&dir);
    let runs = json(&sim.join("runs.json"));
    let run = &runs[0];
    let errors: Vec<f64> = run["cone_errors_m"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).collect();
    assert_eq!(errors.len(), 5, "{run}");
    // Raw ranges of uncalibrated radios that read long by decimetres (each
    // radio's own bias and scale error), least squares: within 2 m.
    assert!(errors.iter().all(|e| *e < 2.0), "{errors:?}");
    // A lane shift's cones nearly in a line: their polygon may not overlap
    // the truth's at all from such ranges, but it is scored.
    assert!((0.0..=1.0).contains(&run["iou"].as_f64().unwrap()), "{run}");
    let md = std::fs::read_to_string(sim.join("report.md")).unwrap();
    assert!(md.contains("## lane-shift") && md.contains("| raw / squared | 1 |"), "{md}");
    // The ranges the mapper was given, scored against the slant reference:
    // with `raw` they are the raw ranges, at the tag where each was measured.
    let ranges = &run["range_error"];
    assert!(ranges["ranges"].as_u64().unwrap() > 1000 && ranges["unscored"] == 0, "{run}");
    assert_eq!(ranges["sum_sq_m2"], ranges["raw_sum_sq_m2"], "{run}");
    let mae = ranges["sum_abs_m"].as_f64().unwrap() / ranges["ranges"].as_f64().unwrap();
    // This site's radios read long by 1.56 m on average (a scale error of
    // a few per cent at tens of metres, uncalibrated).
    assert!(mae > 0.0 && mae < 2.5, "a noisy drive's uncalibrated ranges: MAE {mae}");
    assert!(md.contains("range MSE (m^2)"), "{md}");
    // Layout 1000004's noise severity is 0.27: a noisy drive, grouped as one.
    assert_eq!(run["noise"], "noisy", "{run}");
    assert!(md.contains("## noise: noisy"), "{md}");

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
    // The report names what it scored, so that its line reruns it.
    let md = std::fs::read_to_string(real.join("report.md")).unwrap();
    let written = format!("--log {} --truth {} --tag-height-m", recorded.display(), truth_file.display());
    assert!(md.contains(&written) && md.contains("--forward-m"), "{md}");
    assert_eq!(again["family"], "recorded");
    assert_eq!(again["noise"], "recorded");
    let redone: Vec<f64> = again["cone_errors_m"].as_array().unwrap().iter().map(|e| e.as_f64().unwrap()).collect();
    for (a, b) in errors.iter().zip(&redone) {
        assert!((a - b).abs() < 1e-6, "simulated {errors:?} vs recorded {redone:?}");
    }
    // The surveyed cones and the given heights make the same slant reference.
    for key in ["ranges", "sum_sq_m2", "sum_abs_m"] {
        let (a, b) = (ranges[key].as_f64().unwrap(), again["range_error"][key].as_f64().unwrap());
        // To the micrometres the survey file's coordinates round to, over
        // metre-sized errors.
        assert!((a - b).abs() <= 1e-5 * a, "{key}: simulated {a} vs recorded {b}");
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

/// A drive's events with the whole scene (vehicle path, headings and cones)
/// turned by `turn_deg` counter-clockwise about the first fix and then moved
/// by `shift_m` (east, north): the same ranges, somewhere else.
fn moved(events: &[formats::eventlog::Event], turn_deg: f64, shift_m: [f64; 2]) -> Vec<formats::eventlog::Event> {
    use formats::eventlog::Event;
    let frame = events
        .iter()
        .find_map(|e| match *e {
            Event::Origin { lat_deg, lon_deg } => Some(formats::LocalFrame::new(lat_deg, lon_deg)),
            _ => None,
        })
        .expect("origin record");
    let first = events
        .iter()
        .find_map(|e| match *e {
            Event::Pose { lat_deg, lon_deg, .. } => Some(frame.to_local(lat_deg, lon_deg)),
            _ => None,
        })
        .expect("a fix");
    let (s, c) = turn_deg.to_radians().sin_cos();
    let place = |lat: f64, lon: f64| {
        let p = frame.to_local(lat, lon);
        let (x, y) = (p[0] - first[0], p[1] - first[1]);
        frame.to_geodetic([c * x - s * y + first[0] + shift_m[0], s * x + c * y + first[1] + shift_m[1]])
    };
    events
        .iter()
        .map(|e| match *e {
            Event::Anchor { anchor_id, lat_deg, lon_deg } => {
                let [lat_deg, lon_deg] = place(lat_deg, lon_deg);
                Event::Anchor { anchor_id, lat_deg, lon_deg }
            }
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m } => {
                let [lat_deg, lon_deg] = place(lat_deg, lon_deg);
                // A navigation heading turns the other way (clockwise from north).
                Event::Pose {
                    t_nanos,
                    lat_deg,
                    lon_deg,
                    heading_deg: (heading_deg - turn_deg).rem_euclid(360.0),
                    sigma_m,
                }
            }
            other => other,
        })
        .collect()
}

#[test]
fn the_default_maps_a_site_moved_500_m_and_turned_90_degrees_as_it_maps_it_in_place() {
    use formats::eventlog::{Event, parse_text, to_text};
    let dir = out_dir("drives-moved");
    let sim = held_out_drive(&dir);
    let drive = sim.join(format!("drives/site-{LAYOUT}"));
    let site = json(&drive.join("site.json"));
    let events = parse_text(&std::fs::read_to_string(drive.join("events.log")).unwrap()).unwrap();
    let heights: std::collections::BTreeMap<u64, f64> = site["cones"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["anchor_id"].as_u64().unwrap(), c["height_m"].as_f64().unwrap()))
        .collect();
    // Each drive as a user would bring it: the log, and its cones surveyed in a file.
    let mut cmd = conemap();
    cmd.args(["eval-drives", "--methods", denoiser_service::DEFAULT_METHOD.as_str()]);
    cmd.arg(format!("--losses={}", mapper_service::default_solver().loss()));
    cmd.arg(format!("--ranges={}", mapper_service::MapperServiceConfig::default().ranges));
    for (name, events) in [("in-place", events.clone()), ("moved", moved(&events, 90.0, [300.0, 400.0]))] {
        let (log, truth) = (dir.join(format!("{name}.log")), dir.join(format!("{name}.json")));
        let cones: Vec<serde_json::Value> = events
            .iter()
            .filter_map(|e| match *e {
                Event::Anchor { anchor_id, lat_deg, lon_deg } => Some(serde_json::json!({
                    "anchor_id": anchor_id, "lat_deg": lat_deg, "lon_deg": lon_deg,
                    "height_m": heights[&u64::from(anchor_id)],
                })),
                _ => None,
            })
            .collect();
        let body: Vec<Event> = events.into_iter().filter(|e| !matches!(e, Event::Anchor { .. })).collect();
        std::fs::write(&log, to_text(&body)).unwrap();
        std::fs::write(&truth, serde_json::to_string(&cones).unwrap()).unwrap();
        cmd.arg("--log").arg(&log).arg("--truth").arg(&truth);
    }
    cmd.arg(format!("--tag-height-m={}", site["tag_height_m"]))
        .arg(format!("--forward-m={}", site["lever_arm"]["forward_m"]))
        .arg(format!("--right-m={}", site["lever_arm"]["right_m"]))
        .arg("--out")
        .arg(dir.join("both"));
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let runs = json(&dir.join("both/runs.json"));
    let scores = |drive: &str| {
        let run = runs.as_array().unwrap().iter().find(|r| r["drive"] == drive).expect(drive);
        let mut errors: Vec<f64> =
            run["cone_errors_m"].as_array().unwrap().iter().map(|e| e.as_f64().expect("every cone mapped")).collect();
        errors.sort_by(f64::total_cmp);
        (errors[errors.len() / 2], run["iou"].as_f64().unwrap())
    };
    let ((here, iou_here), (there, iou_there)) = (scores("log-0"), scores("log-1"));
    assert!(here < 0.5, "the drive in place maps: median cone error {here} m");
    assert!((there - here).abs() <= 0.1 * here, "median cone error {here} m in place, {there} m moved");
    assert!((iou_there - iou_here).abs() <= 0.1 * iou_here, "IoU {iou_here} in place, {iou_there} moved");
    std::fs::remove_dir_all(&dir).unwrap();
}
