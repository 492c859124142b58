//! Faults the pipeline must ride out without losing data or hanging: a
//! stage stopped and continued (a debugger, `strace -p`, a cgroup freeze,
//! Ctrl-Z and fg), a recording with one stamp from the far future, stray
//! ids, an unwritable feed, and a stalled visualiser.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::time::Duration;

use common::*;

/// A recording in `dir/rec`: `seconds` of the simulated field drive, as fast
/// as the pipeline takes it; its `events.log`.
fn record_field_drive(dir: &std::path::Path, seconds: &str, name: &str) -> String {
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "field", "--duration-s", seconds, "--speed", "0", "--no-visualiser"])
        .args(["--instance", &instance(name), "--out"])
        .arg(dir.join("rec"));
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(180)), &dir.join("rec"));
    std::fs::read_to_string(dir.join("rec/events.log")).unwrap()
}

#[test]
fn stages_stopped_and_continued_mid_run_lose_nothing() {
    let dir = out_dir("stop-continue");
    // Past the cones and back (a single straight pass holds its cones back).
    let run = ["--sim", "field", "--duration-s", "40", "--speed", "2", "--no-visualiser"];
    let child = start_run(&run, "stop-continue", &dir);
    let pids = json(&dir.join("pids.json"));
    // Every stage, twice: SIGSTOP, a pause, SIGCONT (which interrupts the
    // stage's wait or sleep without any handler).
    for _ in 0..2 {
        for stage in ["ingest", "binner", "denoiser", "mapper"] {
            let pid = pids[stage].as_u64().unwrap();
            signal(pid, "STOP");
            std::thread::sleep(Duration::from_millis(200));
            signal(pid, "CONT");
            std::thread::sleep(Duration::from_millis(300));
        }
    }
    let out = wait_run(child, Duration::from_secs(300));
    let summary = json(&dir.join("summary.json"));
    assert!(out.status.success(), "{}\n{summary}", String::from_utf8_lossy(&out.stderr));
    for s in summary["stages"].as_array().unwrap() {
        assert_eq!(s["exit"], "finished", "no stage took the continue for a stop: {s}");
        assert_eq!(s["dropped"], 0, "{s}");
    }
    // 40 s of driving: 400 bins, the whole drive mapped.
    assert!(summary["bins"].as_u64().unwrap() >= 399, "{summary}");
    let localised = summary["cones"].as_array().unwrap().iter().filter(|c| c["status"] == "localised").count();
    assert_eq!(localised, 4, "{summary}");
}

#[test]
fn one_range_from_the_far_future_is_refused_and_the_replay_maps_as_without_it() {
    let dir = out_dir("future-stamp");
    let log = record_field_drive(&dir, "20", "future-rec");

    // The same recording with one range stamped 1e18 ns (31 years) halfway through.
    let lines: Vec<&str> = log.lines().collect();
    let half = lines.len() / 2;
    let anchor = lines[half..].iter().find(|l| l.starts_with("range,")).unwrap().split(',').nth(2).unwrap();
    let mut glitched: Vec<String> = lines.iter().map(|l| (*l).to_string()).collect();
    glitched.insert(half, format!("range,1000000000000000000,{anchor},12.5,0,0"));
    let bad = dir.join("glitched.log");
    std::fs::write(&bad, glitched.join("\n") + "\n").unwrap();

    let replay = |log: &std::path::Path, name: &str| {
        let mut cmd = conemap();
        // Paced (speed 4): a replay that waited for the stamp would never end.
        cmd.args(["run", "--speed", "4", "--no-visualiser", "--replay"])
            .arg(log)
            .args(["--instance", &instance(name), "--out"])
            .arg(dir.join(name));
        let out = run_with_watchdog(cmd, Duration::from_secs(120));
        if name == "glitched" {
            // The refused stamp makes the run incomplete, and it says which.
            assert_incomplete(&out, &dir.join(name), "range_time_jump=1");
        } else {
            assert_ok(&out, &dir.join(name));
        }
        (json(&dir.join(name).join("summary.json")), json(&dir.join(name).join("map.json")))
    };
    // A user's files in the output directory are theirs: a run removes only what it writes.
    for sub in ["config", "reports", "logs"] {
        std::fs::create_dir_all(dir.join("clean").join(sub)).unwrap();
        std::fs::write(dir.join("clean").join(sub).join("notes.txt"), "mine").unwrap();
    }
    let (clean, clean_map) = replay(&dir.join("rec/events.log"), "clean");
    for sub in ["config", "reports", "logs"] {
        assert!(dir.join("clean").join(sub).join("notes.txt").is_file(), "{sub}/notes.txt was removed");
    }
    // Replaying a run's own recording into the same directory is refused, and the recording kept.
    let mut cmd = conemap();
    cmd.args(["run", "--no-visualiser", "--replay"]).arg(dir.join("rec/events.log")).arg("--out").arg(dir.join("rec"));
    let refused = run_with_watchdog(cmd, Duration::from_secs(60));
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("overwrite the recording"), "{refused:?}");
    assert_eq!(std::fs::read_to_string(dir.join("rec/events.log")).unwrap(), log);
    let (summary, map) = replay(&bad, "glitched");
    let ingest = summary["stages"].as_array().unwrap().iter().find(|s| s["service"] == "ingest").unwrap().clone();
    assert_eq!(ingest["rejected"]["range_time_jump"], 1, "the stamp is refused and counted: {ingest}");
    assert!(ingest["rejected"].get("range_time_backwards").is_none(), "and the ranges after it are not: {ingest}");
    assert_eq!(summary["bins"], clean["bins"], "no bin emitted for the future");
    assert_eq!(map["timeline_digest"], clean_map["timeline_digest"], "the same map, update for update");
}

/// Replay `lines` from `dir/NAME.log` into `dir/NAME`; the binner's report
/// and the mapped cones whose ids are not in `strays`.
fn replay_real_cones(
    dir: &std::path::Path,
    lines: &[String],
    name: &str,
    strays: std::ops::Range<u64>,
) -> (serde_json::Value, Vec<serde_json::Value>) {
    let log = dir.join(format!("{name}.log"));
    std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    let mut cmd = conemap();
    cmd.args(["run", "--speed", "0", "--no-visualiser", "--replay"])
        .arg(&log)
        .args(["--instance", &instance(name), "--out"])
        .arg(dir.join(name));
    let out = run_with_watchdog(cmd, Duration::from_secs(180));
    // The strays' ranges that found no slot are refused: counted, and the run says so.
    let summary = assert_incomplete(&out, &dir.join(name), "slots_full=");
    let binner = json(&dir.join(name).join("reports/binner.json"));
    let real = summary["cones"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| !strays.contains(&c["anchor_id"].as_u64().unwrap()))
        .cloned()
        .collect();
    (binner, real)
}

#[test]
fn stray_ids_do_not_keep_the_real_cones_out_of_the_map() {
    let dir = out_dir("stray-ids");
    let log = record_field_drive(&dir, "70", "stray-rec");
    let lines: Vec<String> = log.lines().map(str::to_string).collect();
    let well_mapped = |real: &[serde_json::Value]| {
        assert_eq!(real.len(), 4, "{real:?}");
        for c in real {
            assert!(c["error_m"].as_f64().is_some_and(|e| e < 1.5), "{c}");
        }
    };

    // As many ids as there are slots, each heard once just before the first real range: they take every slot.
    let first = lines.iter().position(|l| l.starts_with("range,")).unwrap();
    let t: u64 = lines[first].split(',').nth(1).unwrap().parse().unwrap();
    let n = ipc_types::MAX_SLOTS as u64;
    let mut every_slot = lines.clone();
    every_slot.splice(first..first, (0..n).map(|k| format!("range,{},{},40.0,0,0", t - n + k, 900 + k)));
    let (binner, real) = replay_real_cones(&dir, &every_slot, "every-slot", 900..900 + n);
    // Each heard once, their slots go to the real cones after 2 s of silence.
    assert!(binner["counters"]["slots_reassigned"].as_u64().unwrap() >= 4, "{binner}");
    well_mapped(&real);

    // A flood: twenty new ids beside every real range, over 20 000 in all.
    let mut next = 100_000u64;
    let mut flood = Vec::new();
    for l in &lines {
        flood.push(l.clone());
        if let Some(t) = l.strip_prefix("range,").and_then(|r| r.split(',').next()) {
            for _ in 0..20 {
                flood.push(format!("range,{t},{next},15.0,0,0"));
                next += 1;
            }
        }
    }
    let (binner, real) = replay_real_cones(&dir, &flood, "flood", 100_000..next);
    assert!(binner["rejected"]["slots_full"].as_u64().unwrap() > 0, "{binner}");
    well_mapped(&real);
}

#[test]
fn a_feed_that_cannot_be_written_fails_the_run_and_the_map_is_still_written() {
    let dir = out_dir("feed-unwritable");
    // Something in the feed's way that no rename can replace.
    std::fs::create_dir_all(dir.join("wzdx.geojson/in-the-way")).unwrap();
    let mut cmd = conemap();
    cmd.args(["run", "--sim", "field", "--duration-s", "10", "--speed", "0", "--no-visualiser"])
        .args(["--instance", &instance("feed-unwritable"), "--out"])
        .arg(&dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(120));
    assert!(!out.status.success(), "a run whose feed was never written is not a success");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("output not written: mapper: wzdx_feed_writes_failed"), "{stderr}");
    let summary = json(&dir.join("summary.json"));
    assert_eq!(summary["cones"].as_array().unwrap().len(), 4, "the map went on: {summary}");
    assert!(dir.join("map.json").is_file());
    // The summary says what failed by kind, as the lab's fault table reads it.
    let failures = summary["failures"].as_array().unwrap();
    assert!(
        failures.iter().any(|f| f["kind"] == "output_not_written"
            && f["what"].as_str().is_some_and(|w| w.starts_with("mapper: wzdx_feed_writes_failed"))),
        "{failures:?}"
    );
    assert!(failures.iter().all(|f| f["kind"] != "panicked"), "{failures:?}");
}

#[test]
fn a_stalled_visualiser_never_holds_the_pipeline_up_and_what_it_missed_is_named() {
    let dir = out_dir("visualiser-stall");
    // 120 s of driving at 10x: the visualiser's buffers (512 bins, 4096
    // ranges) fill in about 5 s of its 7 s stop.
    let run = ["--sim", "field", "--duration-s", "120", "--speed", "10", "--recording", "observer"];
    let child = start_run(&run, "visualiser-stall", &dir);
    let pids = json(&dir.join("pids.json"));
    let visualiser = pids["visualiser"].as_u64().unwrap();
    std::thread::sleep(Duration::from_secs(1));
    signal(visualiser, "STOP");
    std::thread::sleep(Duration::from_secs(7));
    signal(visualiser, "CONT");
    let out = wait_run(child, Duration::from_secs(300));
    // The map is whole, the recording is not: incomplete, and it says what the visualiser missed.
    let summary = assert_incomplete(&out, &dir, "visualiser: ");
    assert!(summary["bins"].as_u64().unwrap() >= 1199, "the whole drive mapped: {summary}");
    let localised = summary["cones"].as_array().unwrap().iter().filter(|c| c["status"] == "localised").count();
    assert_eq!(localised, 4, "{summary}");

    // No stage of the pipeline waited for the visualiser or discarded
    // anything; what the visualiser missed was discarded for it alone.
    let mut discarded_for_it = std::collections::BTreeMap::<String, u64>::new();
    for stage in ["ingest", "binner", "denoiser", "mapper"] {
        let report = json(&dir.join("reports").join(format!("{stage}.json")));
        for o in report["outputs"].as_array().unwrap() {
            assert_eq!(o["discarded"], 0, "{stage}: {o}");
            *discarded_for_it.entry(o["topic"].as_str().unwrap().to_string()).or_default() +=
                o["observer_discarded"].as_u64().unwrap();
        }
    }
    let report = json(&dir.join("reports/visualiser.json"));
    let mut lost_by_it = std::collections::BTreeMap::<String, u64>::new();
    for i in report["inputs"].as_array().unwrap() {
        assert_eq!(i["observer"], true, "{i}");
        lost_by_it.insert(i["topic"].as_str().unwrap().to_string(), i["lost"].as_u64().unwrap());
    }
    lost_by_it.retain(|_, n| *n > 0);
    discarded_for_it.retain(|_, n| *n > 0);
    assert!(!lost_by_it.is_empty(), "a 7 s stop at 10x fills its buffers: {report}");
    assert_eq!(lost_by_it, discarded_for_it, "both ends count the same samples");
    let stages = summary["stages"].as_array().unwrap();
    let row = stages.iter().find(|s| s["service"] == "visualiser").unwrap();
    assert_eq!(row["dropped"], 0, "{row}");
    assert_eq!(row["not_recorded"].as_u64().unwrap(), lost_by_it.values().sum::<u64>(), "{row}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("messages not recorded"));
    // Held up a second at a time, the p99 was about 1 s; free of it, milliseconds.
    let p99 = summary["latency"]["end_to_end_bin_close_to_map_sent"]["p99_us"].as_f64().unwrap();
    assert!(p99 < 300_000.0, "bin close to map p99 {p99} us");
    assert!(dir.join("run.rrd").is_file());
}

/// `conemap-lab faults` with `args` on a 40 s drive at 8x (past the cones and back: a single
/// straight pass holds its cones back) into `dir`: its JSON report.
fn fault_table(dir: &std::path::Path, args: &[&str]) -> serde_json::Value {
    let mut cmd = conemap();
    cmd.arg("faults").args(args).args(["--duration-s", "40", "--speed", "8", "--work"]);
    cmd.arg(dir.join("work")).arg("--report").arg(dir.join("reliability.md"));
    let out = run_with_watchdog(cmd, Duration::from_secs(600));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    json(&dir.join("reliability.json"))
}

#[test]
fn the_fault_table_is_written_from_real_runs() {
    let dir = out_dir("fault-table");
    let only = "kill -9 mapper,stop/continue ingest,hostile log";
    let report = fault_table(&dir, &["--kills", "1", "--stops", "1", "--only", only]);
    let trials = report["trials"].as_array().unwrap();
    let verdict = |fault: &str| trials.iter().find(|t| t["fault"] == fault).map(|t| t["verdict"].clone());
    assert_eq!(verdict("none (reference)"), Some("complete".into()), "{report}");
    // A killed mapper rebuilds from its journal, a stopped ingest goes on: the same map.
    assert_eq!(verdict("kill -9 mapper"), Some("complete".into()), "{report}");
    assert_eq!(verdict("stop/continue ingest"), Some("complete".into()), "{report}");
    // Hostile lines are refused and counted: incomplete, and it says so.
    assert_eq!(verdict("hostile log"), Some("incomplete".into()), "{report}");
    let table = std::fs::read_to_string(dir.join("reliability.md")).unwrap();
    assert!(table.contains("| kill -9 mapper | 1 | 1 |"), "{table}");
    assert!(table.contains("malformed_log_line"), "{table}");
}

#[test]
fn an_unplugged_device_is_counted_and_the_run_goes_on_when_it_is_back() {
    let dir = out_dir("fault-unplug");
    let report = fault_table(&dir, &["--unplugs", "1", "--only", "unplug"]);
    let trials = report["trials"].as_array().unwrap();
    let trial = |fault: &str| trials.iter().find(|t| t["fault"] == fault).cloned().unwrap_or_default();
    // The drive from the devices over ptys, nothing unplugged: complete.
    assert_eq!(trial("live devices (reference)")["verdict"], "complete", "{report}");
    for fault in ["unplug UWB", "unplug GNSS"] {
        let t = trial(fault);
        // What the device sent while unplugged is gone: the run says so, and maps on.
        assert_eq!(t["verdict"], "incomplete", "{fault}: {t}");
        let said = t["incomplete"].to_string();
        assert!(said.contains("port_outage=1"), "{fault}: {said}");
        assert!(t["bins"].as_u64().unwrap() > 150, "{fault}: {t}");
    }
}

#[test]
fn a_visualiser_stopped_across_the_end_of_the_drive_neither_hangs_the_run_nor_lets_it_say_complete() {
    // The audit's repro, long enough to fill the visualiser's buffers: 120 s of
    // driving at 10x (12 s), the visualiser stopped from 1.5 s to 14 s. Its ends
    // of stream were discarded for it; before, the run hung for minutes and
    // then said "complete".
    let dir = out_dir("visualiser-stop-end");
    let run = ["--sim", "field", "--duration-s", "120", "--speed", "10", "--recording", "observer"];
    let started = std::time::Instant::now();
    let child = start_run(&run, "visualiser-stop-end", &dir);
    let visualiser = json(&dir.join("pids.json"))["visualiser"].as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    signal(visualiser, "STOP");
    std::thread::sleep(Duration::from_millis(12_500));
    signal(visualiser, "CONT");
    let out = wait_run(child, Duration::from_secs(120));
    assert!(started.elapsed() < Duration::from_secs(45), "the run ended {:?} after it began", started.elapsed());
    // What the publishers discarded for it (its buffers fill in about 5 s of
    // the stop: on a loaded machine the drive may outlast the stop).
    let discarded: u64 = ["ingest", "binner", "denoiser", "mapper"]
        .iter()
        .flat_map(|stage| {
            json(&dir.join("reports").join(format!("{stage}.json")))["outputs"].as_array().unwrap().clone()
        })
        .map(|o| o["observer_discarded"].as_u64().unwrap())
        .sum();
    if discarded > 0 {
        let summary = assert_incomplete(&out, &dir, "visualiser: ");
        assert_eq!(summary["status"], "incomplete", "{summary}");
    } else {
        assert_ok(&out, &dir);
    }
    // The visualiser got its ends of stream (late, where they were discarded for it).
    let report = json(&dir.join("reports/visualiser.json"));
    assert!(report["inputs"].as_array().unwrap().iter().all(|i| i["ended"] == true), "{report}");
}

#[test]
fn a_killed_visualiser_is_restarted_and_the_gap_in_the_recording_is_said() {
    let dir = out_dir("visualiser-kill");
    let run = ["--sim", "field", "--duration-s", "60", "--speed", "10", "--recording", "observer"];
    let child = start_run(&run, "visualiser-kill", &dir);
    let visualiser = json(&dir.join("pids.json"))["visualiser"].as_u64().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    signal(visualiser, "KILL");
    let out = wait_run(child, Duration::from_secs(120));
    let summary = assert_incomplete(&out, &dir, "visualiser: restarted");
    assert_eq!(summary["restarts"]["visualiser"].as_u64(), Some(1), "{summary}");
    // The restarted visualiser names its gap from what the killed one had flushed.
    let counters = &json(&dir.join("reports/visualiser.json"))["counters"];
    let count = |k: &str| counters[k].as_u64().unwrap_or(0);
    assert_eq!(count("restarted"), 1, "{counters}");
    assert!(count("restart_missed") > 0 && count("restart_missed_mapper_map") > 0, "{counters}");
    let (from, to) = (count("restart_gap_from_ms"), count("restart_gap_to_ms"));
    assert!(from < to && to - from < 20_000, "a gap of sensor time {from}..{to} ms in a 60 s drive: {counters}");
    let said =
        summary["incomplete"].as_array().unwrap().iter().filter_map(|v| v.as_str()).collect::<Vec<_>>().join("\n");
    assert!(said.contains("are not in the recording") && said.contains("sensor time"), "{said}");
}

/// A drive whose GNSS unit was unplugged for 2.94 s (data/drives/README.md):
/// cone 8913 lost its close pass, and its raw and denoised fits lie a metre
/// apart. Best-fit kept the raw fit for 70 bins, then, its residual scale a
/// hair less than 10 % better in the last 18 bins, swapped to the denoised
/// one; best-fit-held keeps the fit it had until the other is better by the
/// margin.
#[test]
fn a_held_best_fit_keeps_a_cone_on_its_fit_after_a_gnss_outage() {
    let log = common::root().join("data/drives/gnss-unplug.events.log");
    let cone = |ranges: &str| {
        let dir = out_dir(&format!("unplug-{ranges}"));
        let mut cmd = conemap();
        cmd.arg("run")
            .arg("--replay")
            .arg(&log)
            .args(["--speed", "20", "--no-visualiser", "--ranges", ranges])
            .args(["--instance", &instance(&format!("unplug-{ranges}")), "--out"])
            .arg(&dir);
        assert_ok(&run_with_watchdog(cmd, Duration::from_secs(180)), &dir);
        let map = json(&dir.join("map.json"));
        let fit = map["fits"].as_array().unwrap().iter().find(|f| f["anchor_id"] == 8913).unwrap().clone();
        let at =
            map["cones"].as_array().unwrap().iter().find(|c| c["anchor_id"] == 8913).unwrap()["position_m"].clone();
        let xy = |v: &serde_json::Value| [v[0].as_f64().unwrap(), v[1].as_f64().unwrap()];
        (fit["raw_kept"].as_bool().unwrap(), xy(&at), xy(&fit["raw_position_m"]), xy(&fit["denoised_position_m"]))
    };
    let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let (raw_kept, at, raw, denoised) = cone("best-fit");
    assert!(
        !raw_kept && at == denoised && dist(raw, denoised) > 0.8,
        "best-fit: {at:?}, raw {raw:?}, denoised {denoised:?}"
    );
    let (held_raw_kept, held_at, held_raw, _) = cone("best-fit-held");
    assert!(held_raw_kept && held_at == held_raw, "best-fit-held: {held_at:?}");
    assert!(dist(held_at, raw) < 0.05, "held on the raw fit: {held_at:?} against {raw:?}");
}

/// The audit's mirror flip: a single straight pass (20 s of the field drive)
/// cannot tell which side of the road a cone is on, and ungated the mapper
/// published two of its four cones 9-19 m off, in the mirror image of the
/// truth across the path (a GNSS outage then moved one to the other side).
/// Gated, every such fit is held back (`side_unknown`), out of the feed and
/// the polygon; once the drive turns back past the cones (40 s) every cone
/// is published, on its own side.
#[test]
fn a_single_straight_pass_holds_its_cones_back_instead_of_guessing_a_side() {
    let dir = out_dir("side-gate");
    let drive = |name: &str, seconds: &str, gate: &[&str]| {
        let out = dir.join(name);
        let mut cmd = conemap();
        cmd.args(["run", "--sim", "field", "--duration-s", seconds, "--speed", "0", "--no-visualiser"])
            .args(gate)
            .args(["--instance", &instance(&format!("side-{name}")), "--out"])
            .arg(&out);
        assert_ok(&run_with_watchdog(cmd, Duration::from_secs(180)), &out);
        let summary = json(&out.join("summary.json"));
        let feed = json(&out.join("wzdx.geojson"));
        let map = json(&out.join("map.json"));
        let cones: Vec<(String, f64)> = summary["cones"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| (c["status"].as_str().unwrap().to_string(), c["error_m"].as_f64().unwrap()))
            .collect();
        (cones, feed["features"].as_array().unwrap().len(), map["polygon_m"].as_array().unwrap().len())
    };
    let (ungated, ungated_feed, _) = drive("ungated", "20", &["--side-min-chi2", "0"]);
    assert!(ungated.iter().all(|(s, _)| s == "localised"), "{ungated:?}");
    assert!(ungated.iter().any(|(_, e)| *e > 5.0), "the single pass put no cone on the wrong side: {ungated:?}");
    assert_eq!(ungated_feed, 4);
    let (gated, feed, polygon) = drive("gated", "20", &[]);
    assert_eq!(gated.len(), 4, "{gated:?}");
    assert!(gated.iter().all(|(s, _)| s == "side_unknown"), "{gated:?}");
    assert_eq!((feed, polygon), (0, 0), "held-back cones are published nowhere");
    let (both_ways, feed, polygon) = drive("both-ways", "40", &[]);
    assert!(both_ways.iter().all(|(s, e)| s == "localised" && *e < 1.0), "{both_ways:?}");
    assert_eq!((feed, polygon), (4, 4));
    std::fs::remove_dir_all(&dir).unwrap();
}
