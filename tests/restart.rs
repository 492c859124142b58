//! A service killed mid-run (SIGKILL: no chance to clean up) is started
//! again by the launcher and rejoins the running pipeline: iceoryx2 cleans
//! the dead node's resources, the other services keep running, and any
//! bins that died with it are counted, not lost silently.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::time::Duration;

use common::*;

/// A 40 s field drive at 4x into `dir` whose `stage` is killed (SIGKILL)
/// once bins flow, and restarted once as a new process: the run's output
/// and its summary.
fn kill_mid_run(stage: &str, name: &str, dir: &std::path::Path) -> (std::process::Output, serde_json::Value) {
    kill_mid_run_with(stage, name, dir, &[])
}

/// [`kill_mid_run`] with `extra` flags.
fn kill_mid_run_with(
    stage: &str,
    name: &str,
    dir: &std::path::Path,
    extra: &[&str],
) -> (std::process::Output, serde_json::Value) {
    let mut args = vec!["--sim", "field", "--duration-s", "40", "--speed", "4", "--no-visualiser"];
    args.extend_from_slice(extra);
    let child = start_run(&args, name, dir);
    std::thread::sleep(Duration::from_secs(2));
    let pid = json(&dir.join("pids.json"))[stage].as_u64().unwrap();
    signal(pid, "KILL");
    let out = wait_run(child, Duration::from_secs(300));
    let summary = json(&dir.join("summary.json"));
    assert_eq!(summary["restarts"][stage].as_u64(), Some(1), "{summary}");
    assert_ne!(json(&dir.join("pids.json"))[stage].as_u64(), Some(pid), "{stage} runs as a new process");
    (out, summary)
}

#[test]
fn a_killed_denoiser_is_restarted_and_the_run_completes() {
    let dir = out_dir("restart");
    let (out, summary) = kill_mid_run("denoiser", "restart", &dir);
    let status = out.status;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stages = summary["stages"].as_array().unwrap();
    for s in stages {
        assert_eq!(s["exit"], "finished", "every service, the restarted one included, ran to the end: {s}");
    }
    let by = |name: &str| stages.iter().find(|s| s["service"] == name).unwrap().clone();
    // The upstream stages lost nothing; what the mapper missed is counted.
    assert_eq!(by("ingest")["dropped"].as_u64(), Some(0));
    assert_eq!(by("binner")["dropped"].as_u64(), Some(0));
    let mapped = summary["bins"].as_u64().unwrap();
    let missing = by("mapper")["dropped"].as_u64().unwrap();
    assert!(mapped > 300, "the pipeline kept mapping after the restart: {mapped} bins");
    assert!(mapped + missing >= 395, "every bin is mapped or counted missing: {mapped} + {missing}");
    // Bins that died with the denoiser (it may die between bins, then none do) make the run report a problem.
    let lost: u64 = stages.iter().map(|s| s["dropped"].as_u64().unwrap()).sum();
    assert_eq!(status.success(), lost == 0, "a run reports success exactly when nothing was lost:\n{stdout}");
    // The map still holds the cones.
    let cones = summary["cones"].as_array().unwrap();
    assert_eq!(cones.iter().filter(|c| c["status"] == "localised").count(), 4, "{summary}");
}

#[test]
fn a_restarted_binner_bins_again_what_it_missed_and_the_map_is_the_uninterrupted_one() {
    let dir = out_dir("restart-binner");
    let (out, _) = kill_mid_run("binner", "restart-b", &dir);
    // Ingest's history handed it what was sent while it was down: nothing
    // missing; what the denoiser and the mapper had already was skipped.
    let mapper = json(&dir.join("reports/mapper.json"));
    assert_eq!(mapper["counters"]["bins_missing"], 0, "{mapper}");
    let denoiser = json(&dir.join("reports/denoiser.json"));
    assert!(denoiser["counters"]["bins_resent"].as_u64().unwrap() > 0, "{denoiser}");
    // Ingest hands a new subscriber its history within a tick, quiet topic
    // or not: the restarted binner refuses nothing as late, and the run is complete.
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let binner = json(&dir.join("reports/binner.json"));
    assert_eq!(binner["rejected"]["late"].as_u64().unwrap_or(0), 0, "{binner}");
    // Its frame is the map's, or moved into it (`bins_reframed`): every cone where the uninterrupted run put it.
    let reference = uninterrupted(&dir, "restart-b-ref");
    let frame = |m: &serde_json::Value| {
        (m["origin_lat_lon_deg"][0].as_f64().unwrap(), m["origin_lat_lon_deg"][1].as_f64().unwrap())
    };
    let map = json(&dir.join("map.json"));
    assert_eq!(frame(&map), frame(&reference));
    for b in reference["cones"].as_array().unwrap() {
        let a = map["cones"].as_array().unwrap().iter().find(|a| a["anchor_id"] == b["anchor_id"]).unwrap();
        let at = |c: &serde_json::Value, k: usize| c["position_m"][k].as_f64().unwrap();
        let d = (at(a, 0) - at(b, 0)).hypot(at(a, 1) - at(b, 1));
        assert!(d < 0.05, "cone {} {d} m from the uninterrupted run's", a["anchor_id"]);
    }
}

/// The same drive as [`kill_mid_run`]'s without a kill, into `dir/ref`: its map.
fn uninterrupted(dir: &std::path::Path, name: &str) -> serde_json::Value {
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "field", "--duration-s", "40", "--speed", "4", "--no-visualiser"])
        .args(["--instance", &instance(name), "--out"])
        .arg(dir.join("ref"));
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(180)), &dir.join("ref"));
    json(&dir.join("ref/map.json"))
}

#[test]
fn a_killed_ingest_goes_on_after_what_it_recorded_and_nothing_is_lost_or_sent_twice() {
    let dir = out_dir("restart-ingest");
    let (out, summary) = kill_mid_run("ingest", "restart-i", &dir);
    assert!(out.status.success(), "{}\n{summary}", String::from_utf8_lossy(&out.stderr));
    let report = json(&dir.join("reports/ingest.json"));
    assert!(report["counters"]["events_resumed_after"].as_u64().unwrap() > 100, "{report}");
    let reference = uninterrupted(&dir, "restart-i-ref");
    // Every event recorded once, in order: the log is the uninterrupted run's, byte for byte.
    assert_eq!(
        std::fs::read_to_string(dir.join("events.log")).unwrap(),
        std::fs::read_to_string(dir.join("ref/events.log")).unwrap()
    );
    assert_eq!(json(&dir.join("map.json")), reference, "the map of the killed run is the uninterrupted one's");
}

#[test]
fn a_killed_mapper_rebuilds_its_map_from_its_journal_and_misses_nothing() {
    let dir = out_dir("restart-mapper");
    let (out, _) = kill_mid_run("mapper", "restart-m", &dir);
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The restarted mapper rebuilt the map it had and took the bins sent
    // while it was down from the input's history: nothing lost, so success.
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let report = json(&dir.join("reports/mapper.json"));
    assert!(report["counters"]["bins_recovered"].as_u64().unwrap() > 10, "{report}");
    assert_eq!(report["counters"]["bins_missing"], 0, "{report}");

    // The same drive without the kill: the same map, update for update.
    let reference = uninterrupted(&dir, "restart-m-ref");
    assert_eq!(json(&dir.join("map.json")), reference, "the map of the killed run is the uninterrupted one's");

    // A mapper started again after its input had ended (the journal holds
    // the end): it rebuilds and writes the map, and stops at once.
    std::fs::remove_file(dir.join("map.json")).unwrap();
    let mut cmd = conemap();
    cmd.args(["service", "mapper", "--config"]).arg(dir.join("config/mapper.toml"));
    let out = run_with_watchdog(cmd, Duration::from_secs(60));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(json(&dir.join("map.json")), reference);
}

#[test]
fn a_mapper_whose_journal_was_compacted_into_snapshots_rebuilds_the_same_map() {
    let dir = out_dir("restart-snapshot");
    // A journal cap of about 40 bins: a snapshot every few seconds of the drive.
    let config = dir.with_extension("toml");
    std::fs::write(&config, "[mapper]\njournal_compact_bytes = 20000\n").unwrap();
    let (out, _) = kill_mid_run_with("mapper", "restart-s", &dir, &["--config", config.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report = json(&dir.join("reports/mapper.json"));
    let counters = &report["counters"];
    // The restarted mapper started from a snapshot and the journal's tail, and went on compacting.
    assert!(counters["bins_from_snapshot"].as_u64().unwrap() > 10, "{report}");
    assert!(counters["snapshots_written"].as_u64().unwrap() > 1, "{report}");
    assert_eq!(counters["bins_missing"], 0, "{report}");
    let journal = std::fs::metadata(dir.join("state/mapper.journal")).unwrap().len();
    assert!(journal < 22_000, "the journal stays under its cap: {journal} bytes");
    assert!(dir.join("state/mapper.snapshot").is_file());
    // The map is the uninterrupted run's, update for update (timeline digest included).
    let reference = uninterrupted(&dir, "restart-s-ref");
    assert_eq!(json(&dir.join("map.json")), reference, "the map of the killed run is the uninterrupted one's");
}
