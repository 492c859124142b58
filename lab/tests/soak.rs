//! The soak: an hour of driving at 50x real time (about 72 s), every
//! service its own process. Ignored by default (minutes of both cores);
//! run it with `cargo test --release -p conemap-lab --test soak -- --ignored`. And
//! `conemap-lab soak`, the hours-long soak's command, run for half a minute.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::time::Duration;

use common::*;

#[test]
#[ignore = "an hour of driving at 50x: run explicitly"]
fn an_hour_at_speed_50_drops_nothing_and_memory_stays_flat() {
    let dir = out_dir("soak");
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "field", "--duration-s", "3600", "--speed", "50", "--instance", &instance("soak")])
        .arg("--out")
        .arg(&dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(900));
    assert_ok(&out, &dir);
    println!("{}", String::from_utf8_lossy(&out.stdout));
    let summary = json(&dir.join("summary.json"));
    assert!(summary["bins"].as_u64().unwrap() >= 35_990);
    for s in summary["stages"].as_array().unwrap() {
        assert_eq!(s["dropped"].as_u64(), Some(0), "{s}");
        let [start, end] = [s["rss_kib"][0].as_u64().unwrap(), s["rss_kib"][1].as_u64().unwrap()];
        let half = s["rss_half_kib"].as_u64().unwrap();
        println!("{}: RSS {start} KiB at start, {half} KiB halfway, {end} KiB at the end", s["service"]);
        // Flat: warm-up fills caches and windows; the second half of the hour must not grow.
        assert!(end <= half + half / 50 + 1024, "{}: RSS {start} -> {half} -> {end} KiB", s["service"]);
    }
}

#[test]
fn the_soak_command_samples_every_process_and_output_and_writes_its_report() {
    let dir = out_dir("soak-command");
    let mut cmd = conemap();
    // 36 s of wall time at 10x: six minutes of driving, a sample a second.
    cmd.args(["soak", "--hours", "0.01", "--speed", "10", "--every-s", "1", "--max-growth-pct", "1000", "--work"])
        .arg(dir.join("work"))
        .arg("--report")
        .arg(dir.join("soak.md"));
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let report = json(&dir.join("soak.json"));
    assert_eq!(report["exit_code"].as_i64(), Some(0), "{report}");
    assert_eq!(report["status"].as_str(), Some("complete"), "{report}");
    // About 3600 bins of 0.1 s in six minutes of driving.
    assert!(report["bins"].as_u64().unwrap() > 3000, "{report}");
    let processes: Vec<&str> =
        report["processes"].as_array().unwrap().iter().map(|p| p["process"].as_str().unwrap()).collect();
    for p in ["launcher", "ingest", "binner", "denoiser", "mapper", "visualiser"] {
        assert!(processes.contains(&p), "{p} was never sampled: {processes:?}");
    }
    for p in report["processes"].as_array().unwrap() {
        assert!(p["samples"].as_u64().unwrap() >= 20, "{p}");
        assert!(p["rss_end_kib"].as_u64().unwrap() > 1000 && p["fds"][1].as_u64().unwrap() >= 3, "{p}");
    }
    let outputs: Vec<&str> =
        report["outputs"].as_array().unwrap().iter().map(|o| o["kind"].as_str().unwrap()).collect();
    for o in ["events.log", "run.rrd", "logs", "mapper journal", "total"] {
        assert!(outputs.contains(&o), "{o} never measured: {outputs:?}");
    }
    let samples = std::fs::read_to_string(dir.join("work/samples.jsonl")).unwrap();
    assert!(samples.lines().count() >= 30, "{} samples", samples.lines().count());
    let md = std::fs::read_to_string(dir.join("soak.md")).unwrap();
    assert!(md.contains("| mapper |") && md.contains("soak.png"), "{md}");
    assert!(dir.join("soak.png").is_file());
}

#[test]
fn a_soak_whose_memory_grows_past_the_bar_fails_and_says_which() {
    let dir = out_dir("soak-bar");
    let work = dir.join("work");
    std::fs::create_dir_all(&work).unwrap();
    // A leaking mapper, as samples: 100 MiB growing 1 MiB a minute for an hour.
    let mut lines = String::new();
    for m in 0..=60u64 {
        let p = |rss: u64| format!("{{\"pid\":7,\"rss_kib\":{rss},\"fds\":9,\"cpu_s\":1.0}}");
        lines.push_str(&format!(
            "{{\"t_s\":{},\"processes\":{{\"mapper\":{},\"binner\":{}}},\"outputs\":{{\"total\":{}}}}}\n",
            m * 60,
            p(102_400 + m * 1024),
            p(50_000),
            m * 1000
        ));
    }
    std::fs::write(work.join("samples.jsonl"), lines).unwrap();
    std::fs::write(work.join("exit_code"), "0\n").unwrap();
    let mut cmd = conemap();
    cmd.args(["soak", "--report-only", "--hours", "1", "--work"]).arg(&work).arg("--report").arg(dir.join("soak.md"));
    let out = run_with_watchdog(cmd, Duration::from_secs(60));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("mapper +") && !err.contains("binner +"), "{err}");
    let md = std::fs::read_to_string(dir.join("soak.md")).unwrap();
    assert!(md.contains("did not hold") && md.contains("**no**"), "{md}");
}
