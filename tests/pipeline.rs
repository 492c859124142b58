//! The whole pipeline as a user runs it: `conemap run --sim field`, every
//! service its own process over iceoryx2, then the files it leaves checked
//! against the simulator's truth, the WZDx schema and the rerun CLI.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;

fn run_sim(name: &str, extra: &[&str]) -> std::path::PathBuf {
    let dir = out_dir(name);
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "field", "--duration-s", "60", "--speed", "0", "--instance", &instance(name), "--out"])
        .arg(&dir)
        .args(extra);
    let out = run_with_watchdog(cmd, Duration::from_secs(600));
    assert_ok(&out, &dir);
    dir
}

/// Faster than real time the recording is a stage the pipeline waits for:
/// ten minutes of driving as fast as the pipeline goes, every message
/// recorded (status complete, a `.rrd` the rerun CLI accepts), and a replay
/// of the drive's own log, as fast, gives the same map bytes.
#[test]
fn a_drive_mapped_as_fast_as_it_goes_is_recorded_whole() {
    let dir = out_dir("lossless");
    let run = |name: &str, source: &[&str]| {
        let out = dir.join(name);
        let mut cmd = conemap();
        cmd.arg("run").args(source).args([
            "--speed",
            "0",
            "--instance",
            &instance(&format!("lossless-{name}")),
            "--out",
        ]);
        cmd.arg(&out);
        let done = run_with_watchdog(cmd, Duration::from_secs(600));
        assert_ok(&done, &out);
        let summary = json(&out.join("summary.json"));
        assert_eq!((summary["status"].as_str(), summary["recording"].as_str()), (Some("complete"), Some("lossless")));
        let stdout = String::from_utf8_lossy(&done.stdout);
        assert!(stdout.contains("recording: lossless"), "{stdout}");
        assert_rrd_valid(&out.join("run.rrd"));
        out
    };
    let first = run("sim", &["--sim", "field", "--duration-s", "600"]);
    let log = first.join("events.log").to_string_lossy().into_owned();
    let again = run("replay", &["--replay", &log]);
    let map = |d: &std::path::Path| std::fs::read(d.join("map.json")).unwrap();
    assert!(map(&first) == map(&again), "the replay's map differs");
    // At real time the recording never holds the pipeline up: an observer.
    let mut cmd = conemap();
    let out = dir.join("real-time");
    cmd.args(["run", "--sim", "field", "--duration-s", "2", "--speed", "1", "--instance", &instance("lossless-rt")])
        .arg("--out")
        .arg(&out);
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(120)), &out);
    assert_eq!(json(&out.join("summary.json"))["recording"], "observer");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_simulated_drive_maps_the_cones_and_loses_nothing() {
    let dir = run_sim("sim", &[]);
    let summary = json(&dir.join("summary.json"));

    // 60 s of driving at 0.1 s bins.
    let bins = summary["bins"].as_u64().unwrap();
    assert!((590..=601).contains(&bins), "{bins} bins");

    // Every cone of the site found, each within 0.75 m of the truth, the work zone within IoU 0.7
    // (the default, the sites model with best-fit ranges through the Huber mapper, on seed 7:
    // errors 0.18-0.46 m, IoU 0.87; raw ranges alone 0.18-0.61 m, IoU 0.80).
    assert_eq!(summary["true_cones"].as_u64(), Some(4));
    let cones = summary["cones"].as_array().unwrap();
    assert_eq!(cones.len(), 4, "{cones:?}");
    for c in cones {
        assert_eq!(c["status"], "localised", "{c}");
        let err = c["error_m"].as_f64().unwrap();
        assert!(err < 0.75, "cone {} is {err:.2} m off", c["anchor_id"]);
    }
    assert!(summary["polygon_iou"].as_f64().unwrap() > 0.7, "{summary}");

    // Nothing lost or discarded anywhere; every service stopped by itself.
    let stages = summary["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 5);
    for s in stages {
        assert_eq!(s["dropped"].as_u64(), Some(0), "{s}");
        assert_eq!(s["exit"], "finished", "{s}");
    }
    // Every bin reached the mapper, and every map the visualiser.
    let by = |name: &str| stages.iter().find(|s| s["service"] == name).unwrap().clone();
    assert_eq!(by("binner")["sent"].as_u64().unwrap(), bins + 1, "bins and the end of stream");
    assert_eq!(by("mapper")["received"].as_u64().unwrap(), bins + 1);

    // Latency measured on every bin.
    let latency = json(&dir.join("latency.json"));
    let e2e = &latency["end_to_end_bin_close_to_map_sent"];
    assert_eq!(e2e["count"].as_u64(), Some(bins), "{e2e}");
    assert!(e2e["p50_us"].as_f64().unwrap() > 0.0);

    // The WZDx feed validates against the official v4.2 schema and holds the four cones.
    let feed = json(&dir.join("wzdx.geojson"));
    let validator = wzdx::Validator::new().unwrap();
    validator.validate(&feed).unwrap_or_else(|e| panic!("WZDx feed invalid: {e:#?}"));
    assert_eq!(feed["features"].as_array().unwrap().len(), 4);

    // The recording is a valid .rrd holding the map entities (written without Rerun's chunk manifest, by default).
    let rrd = dir.join("run.rrd");
    assert_rrd_valid(&rrd);
    let stats = std::process::Command::new(rerun_cli()).args(["rrd", "stats"]).arg(&rrd).output().unwrap();
    assert!(stats.status.success());
}

#[test]
fn best_fit_solves_every_cone_from_both_ranges_and_says_which_it_kept() {
    let dir = out_dir("best-fit");
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "field", "--duration-s", "60", "--speed", "0", "--no-visualiser"])
        .args(["--method", "proposed", "--ranges", "best-fit", "--instance", &instance("best-fit"), "--out"])
        .arg(&dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(600));
    assert_ok(&out, &dir);
    assert!(String::from_utf8_lossy(&out.stdout).contains("huber loss, best-fit ranges"));
    let map = json(&dir.join("map.json"));
    let fits = map["fits"].as_array().unwrap();
    assert_eq!(fits.len(), 4, "{fits:?}");
    for (fit, cone) in fits.iter().zip(map["cones"].as_array().unwrap()) {
        assert_eq!(fit["anchor_id"], cone["anchor_id"]);
        let kept = if fit["raw_kept"].as_bool().unwrap() { "raw_position_m" } else { "denoised_position_m" };
        assert_eq!(fit[kept], cone["position_m"], "the published cone is the kept fit");
        assert!(fit["raw_scale_m"].as_f64().unwrap() > 0.0 && fit["denoised_scale_m"].as_f64().unwrap() > 0.0);
    }
    let mapper = json(&dir.join("reports/mapper.json"));
    let c = &mapper["counters"];
    let chosen = c["raw_fits_chosen"].as_u64().unwrap() + c["denoised_fits_chosen"].as_u64().unwrap();
    assert!(chosen > 0 && chosen <= c["observations"].as_u64().unwrap(), "{c}");
    // Each cone still within 0.75 m (the field preset's harsh noise).
    for cone in json(&dir.join("summary.json"))["cones"].as_array().unwrap() {
        assert!(cone["error_m"].as_f64().unwrap() < 0.75, "{cone}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_default_run_drives_a_held_out_site_and_says_which() {
    let dir = out_dir("default-site");
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--instance", &instance("default-site"), "--out"]).arg(&dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(600));
    assert_ok(&out, &dir);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("held-out layout 2000009 (never trained on): shoulder-taper, 8 cones"), "{stdout}");
    const { assert!(conemap::cli::DEFAULT_LAYOUT >= sim_feeder::sites::FINAL_TEST_LAYOUTS_FROM, "a final-test layout") };
    let summary = json(&dir.join("summary.json"));
    // Eight cones, every one found within 0.5 m, a polygon that overlaps the truth's
    // (reports/demo/summary.json: 0.02-0.39 m, IoU 0.74 on this site no choice was made on).
    assert_eq!(summary["true_cones"].as_u64(), Some(8));
    let cones = summary["cones"].as_array().unwrap();
    assert_eq!(cones.len(), 8, "{cones:?}");
    for c in cones {
        assert_eq!(c["status"], "localised", "{c}");
        assert!(c["error_m"].as_f64().unwrap() < 0.5, "{c}");
    }
    assert!(summary["polygon_iou"].as_f64().unwrap() > 0.5, "{summary}");
    // A training layout, or a duration for a drive that has its own, is refused by name.
    for (args, says) in [
        (&["--layout", "5"][..], "--layout 5 is a training layout"),
        (&["--duration-s", "30"][..], "--duration-s is for --sim field"),
    ] {
        let out =
            conemap().args(["run", "--no-visualiser", "--out"]).arg(dir.join("refused")).args(args).output().unwrap();
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains(says), "{}", String::from_utf8_lossy(&out.stderr));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Replay `log` as fast as the pipeline takes it, without a recording, into `out_dir(name)`.
fn replay(log: &std::path::Path, name: &str) -> (std::path::PathBuf, std::process::Output) {
    let dir = out_dir(name);
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--instance", &instance(name), "--replay"])
        .arg(log)
        .arg("--out")
        .arg(&dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(600));
    assert_ok(&out, &dir);
    (dir, out)
}

/// The two runs' `map.json` are the same bytes.
fn assert_same_map(a: &std::path::Path, b: &std::path::Path) {
    let a = std::fs::read(a.join("map.json")).unwrap();
    let b = std::fs::read(b.join("map.json")).unwrap();
    assert!(a == b, "maps differ:\n{}\n---\n{}", String::from_utf8_lossy(&a), String::from_utf8_lossy(&b));
}

#[test]
fn replaying_a_recorded_run_gives_the_same_map_bytes() {
    let live = run_sim("record", &[]);
    let log = live.join("events.log");
    let (replay_dir, _) = replay(&log, "replay");
    // Both ran as fast as the pipeline takes it: the merge never let an event go on timing alone.
    for dir in [&live, &replay_dir] {
        let binner = json(&dir.join("reports/binner.json"));
        assert_eq!(binner["counters"]["released_on_silence"].as_u64(), Some(0), "{binner}");
    }
    assert_same_map(&live, &replay_dir);
    // The replay recorded the same events again, under a description that says it is a replay.
    let events = |path: &std::path::Path| {
        let text = std::fs::read_to_string(path).unwrap();
        let description = text.lines().nth(1).unwrap().to_string();
        let rest: Vec<String> = text.lines().filter(|l| !l.starts_with("# conemap-run ")).map(str::to_string).collect();
        (description, rest)
    };
    let (original, recorded) = events(&log);
    let (replayed, again) = events(&replay_dir.join("events.log"));
    assert!(recorded == again, "the replay's record differs from the run's");
    assert!(original.starts_with("# conemap-run {\"source\":\"field simulator seed"), "{original}");
    assert!(replayed.contains("\"source\":\"replay of ") && replayed.contains("(field simulator seed"), "{replayed}");
}

#[test]
fn a_replay_of_the_default_drive_maps_it_byte_for_byte_from_its_own_description() {
    // The default drive's lever arm and per-cone heights are the simulated site's, not
    // the defaults: only the recording's own description can make its replay map the same.
    let live = out_dir("default-record");
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--instance", &instance("default-record"), "--out"]).arg(&live);
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(600)), &live);
    let log = live.join("events.log");
    let head = std::fs::read_to_string(&log).unwrap();
    let description = head.lines().nth(1).unwrap();
    for key in ["\"lever_arm\":{\"forward_m\":", "\"cone_heights_m\":{\"", "\"method\":", "\"model\":"] {
        assert!(description.contains(key), "{key} missing from {description}");
    }
    let (replay_dir, out) = replay(&log, "default-replay");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("as recorded in"),
        "the replay says where its settings came from"
    );
    assert_same_map(&live, &replay_dir);
    std::fs::remove_dir_all(&live).unwrap();
    std::fs::remove_dir_all(&replay_dir).unwrap();
}

#[test]
fn a_bad_config_is_refused_with_its_key_named() {
    let dir = out_dir("badconfig");
    let cfg = dir.join("pipeline.toml");
    std::fs::write(&cfg, "[binner]\nbin_width = 0.1\n").unwrap();
    let out = conemap().args(["run", "--config"]).arg(&cfg).arg("--out").arg(&dir).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bin_width") && err.contains("pipeline.toml"), "{err}");
    // A method is a name of the registry, checked as the flag is read.
    let out = conemap().args(["run", "--method", "kalmann", "--out"]).arg(&dir).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("kalmann") && err.contains("posekalman"), "{err}");
}

/// `--serve-web` starts Rerun's web viewer (the project's rerun CLI) and
/// streams the recording to it while `--save` puts the file where it is
/// told: the page is served, the run complete, the file valid, and the
/// viewer's process, detached, is still up after the run (stopped here).
#[test]
fn a_run_streams_to_the_web_viewer_it_serves_and_saves_its_recording_where_told() {
    let dir = out_dir("serve-web");
    let saved = dir.join("elsewhere").join("drive.rrd");
    std::fs::create_dir_all(saved.parent().unwrap()).unwrap();
    let web = free_port();
    let mut cmd = conemap();
    cmd.env("CONEMAP_RERUN", rerun_binary())
        .args(["run", "--sim", "field", "--duration-s", "20", "--speed", "0", "--instance", &instance("serve-web")])
        .args(["--serve-web", &web.to_string(), "--save"])
        .arg(&saved)
        .arg("--out")
        .arg(&dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let pid: Option<u64> =
        stdout.split("(pid ").nth(1).and_then(|t| t.split([')', ',']).next()).and_then(|p| p.parse().ok());
    let page = std::panic::catch_unwind(|| http_get(&format!("http://127.0.0.1:{web}/")));
    if let Some(pid) = pid {
        signal(pid, "TERM");
    }
    assert_ok(&out, &dir);
    assert!(pid.is_some(), "the viewer's process is named: {stdout}");
    assert!(stdout.contains(&format!("viewer: open http://127.0.0.1:{web}/?url=rerun%2Bhttp")), "{stdout}");
    assert!(page.unwrap().contains("Rerun"), "the web viewer's page is served");
    assert!(!dir.join("run.rrd").exists(), "the recording went where --save said");
    assert_rrd_valid(&saved);
    let report = json(&dir.join("reports").join("visualiser.json"));
    assert_eq!(report["counters"]["flush_failed"].as_u64().unwrap_or(0), 0, "the viewer took the stream: {report}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Thirty minutes driven in real time, then replayed from its own event log
/// as fast as the pipeline goes: the replay's recording is complete and
/// valid, and its map is the real-time run's, byte for byte. Half an hour
/// of wall time: `cargo test --release --test pipeline -- --ignored
/// thirty_minutes` (docs/performance.md has its last result).
#[test]
#[ignore = "half an hour of real time"]
fn thirty_minutes_in_real_time_replayed_as_fast_as_it_goes_give_the_same_map() {
    let dir = out_dir("thirty-minutes");
    let live = dir.join("real-time");
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "field", "--duration-s", "1800", "--speed", "1", "--instance", &instance("thirty-rt")])
        .arg("--out")
        .arg(&live);
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(2400)), &live);
    assert_eq!(json(&live.join("summary.json"))["recording"], "observer");
    let replayed = dir.join("replay");
    let log = live.join("events.log");
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--instance", &instance("thirty-replay"), "--replay"])
        .arg(&log)
        .arg("--out")
        .arg(&replayed);
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(900)), &replayed);
    let summary = json(&replayed.join("summary.json"));
    assert_eq!((summary["status"].as_str(), summary["recording"].as_str()), (Some("complete"), Some("lossless")));
    assert_rrd_valid(&replayed.join("run.rrd"));
    let map = |d: &std::path::Path| std::fs::read(d.join("map.json")).unwrap();
    assert!(map(&live) == map(&replayed), "the replay's map differs from the real-time run's");
    println!(
        "real time {:.0} s, replay {:.1} s, {} bins, map.json {} bytes, identical",
        json(&live.join("summary.json"))["wall_s"].as_f64().unwrap_or(0.0),
        summary["wall_s"].as_f64().unwrap_or(0.0),
        summary["bins"],
        map(&live).len()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
