//! The binner service over iceoryx2: a test publishes two seconds of
//! ranges and poses on its own instance, the service bins them, flushes the
//! last bin at the end of stream, passes the end of stream on and reports.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::sync::mpsc;
use std::time::{Duration, Instant};

use binner_service::BinnerServiceConfig;
use ipc_types::{AlignedBin, PoseEvent, RangeEvent, Stage, topics};
use runtime::Runtime;
use runtime::config::CommonConfig;

/// Generous: the machine may be busy building; a hang fails instead of blocking the suite.
const WATCHDOG: Duration = Duration::from_secs(120);

const STEPS: u64 = 20;
const STEP_NANOS: u64 = 100_000_000;

#[test]
fn events_are_binned_flushed_ended_and_reported() {
    let instance = format!("binner-test-{}", std::process::id());
    let report_path = std::env::temp_dir().join(format!("{instance}.json"));
    let config = BinnerServiceConfig {
        common: CommonConfig {
            instance: instance.clone(),
            wait_for_subscribers: 1,
            report: Some(report_path.clone()),
            ..CommonConfig::default()
        },
        origin_lat_lon_deg: Some([48.0, 11.0]),
        ..BinnerServiceConfig::default()
    };
    let rt = Runtime::new_named(&instance, "test", Stage::Denoiser).unwrap();
    let bins = rt.subscriber::<AlignedBin>(topics::BINS).unwrap();
    let mut ranges = rt.publisher::<RangeEvent>(topics::RANGES).unwrap();
    let mut poses = rt.publisher::<PoseEvent>(topics::POSES).unwrap();
    let (done_tx, done_rx) = mpsc::channel();
    let service_config = config.clone();
    std::thread::spawn(move || {
        let _ = done_tx.send(binner_service::run(&service_config).map_err(|e| formats::Chain(&e).to_string()));
    });
    let start = Instant::now();
    assert!(ranges.wait_for_subscribers(1, WATCHDOG) && poses.wait_for_subscribers(1, WATCHDOG));
    let mut got = Vec::new();
    for k in 0..STEPS {
        let t_nanos = 1_000_000_000 + k * STEP_NANOS;
        poses
            .send_with(|p| {
                p.t_nanos = t_nanos;
                (p.lat_deg, p.lon_deg, p.heading_rad) = (48.0, 11.0, 0.0);
            })
            .unwrap();
        for anchor_id in [7, 8] {
            ranges.send_with(|r| (r.t_nanos, r.anchor_id, r.range_m) = (t_nanos + 1, anchor_id, 4.0)).unwrap();
        }
        bins.drain(|b| got.push(*b));
    }
    // Late: its bin has gone out by the time it is merged in.
    ranges.send_with(|r| (r.t_nanos, r.anchor_id, r.range_m) = (1, 7, 4.0)).unwrap();
    ranges.send_end_of_stream(0).unwrap();
    poses.send_end_of_stream(0).unwrap();
    while !bins.ended() {
        assert!(start.elapsed() < WATCHDOG, "no end of stream after {} bins", got.len());
        bins.drain(|b| got.push(*b));
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(bins);
    let report = done_rx.recv_timeout(WATCHDOG).expect("the binner did not stop").unwrap();

    assert!(got.len() as u64 >= STEPS, "{} bins", got.len());
    assert!(got.windows(2).all(|w| w[1].index == w[0].index + 1), "dense indices");
    assert!(got.iter().filter(|b| b.has_pose == 1).all(|b| b.mask[..2] == [1, 1]), "both anchors in every bin");
    assert_eq!((report.service.as_str(), report.exit.as_str()), ("binner", "finished"));
    assert!(report.inputs.iter().all(|i| i.ended), "{:?}", report.inputs);
    assert_eq!(report.outputs[0].sent, got.len() as u64 + 1, "with the end of stream");
    assert_eq!(report.counters.get("bins_emitted"), Some(&(got.len() as u64)));
    assert_eq!(report.counters.get("poses_accepted"), Some(&STEPS));
    assert_eq!(report.counters.get("ranges_binned"), Some(&(2 * STEPS)));
    assert_eq!(report.counters.get("released_on_silence"), Some(&0));
    assert_eq!(report.rejected.get("late"), Some(&1));
    assert_eq!(report.rejected.get("held_at_exit"), Some(&0));
    assert_eq!(report.latency["bin_close_to_send"].count, got.len() as u64);
    assert_eq!(report.lost_or_discarded(), 0);
    let written: runtime::ServiceReport = serde_json::from_slice(&std::fs::read(&report_path).unwrap()).unwrap();
    assert_eq!(written, report);
    let _ = std::fs::remove_file(&report_path);
}

#[test]
fn the_config_reads_back_as_written_and_refuses_unknown_keys() {
    let config = BinnerServiceConfig {
        common: CommonConfig {
            instance: "i".into(),
            wait_for_subscribers: 2,
            report: Some("r.json".into()),
            ..CommonConfig::default()
        },
        origin_lat_lon_deg: Some([48.0, 11.0]),
        ..BinnerServiceConfig::default()
    };
    // As the launcher writes it: the common keys at the top, beside the binner's own.
    let text = toml::to_string_pretty(&config).unwrap();
    assert!(text.contains("instance = \"i\"") && text.contains("wait_for_subscribers = 2"), "{text}");
    assert_eq!(toml::from_str::<BinnerServiceConfig>(&text).unwrap(), config);
    assert_eq!(toml::from_str::<BinnerServiceConfig>("").unwrap(), BinnerServiceConfig::default());
    let err = toml::from_str::<BinnerServiceConfig>("bin_width = 0.1\n").unwrap_err().to_string();
    assert!(err.contains("unknown field `bin_width`"), "{err}");
}

#[test]
fn a_binner_whose_upstream_never_comes_ends_after_its_upstream_timeout() {
    let instance = format!("binner-orphan-{}", std::process::id());
    let config = BinnerServiceConfig {
        common: CommonConfig { instance, upstream_timeout_s: 0.5, ..CommonConfig::default() },
        ..BinnerServiceConfig::default()
    };
    let (done_tx, done_rx) = mpsc::channel();
    let start = Instant::now();
    std::thread::spawn(move || {
        let _ = done_tx.send(binner_service::run(&config).map_err(|e| formats::Chain(&e).to_string()));
    });
    let report = done_rx.recv_timeout(WATCHDOG).expect("the binner ended").unwrap();
    assert_eq!(report.exit, "upstream_gone");
    assert!(start.elapsed() >= Duration::from_millis(500), "{:?}", start.elapsed());
    // A timeout that is no duration is refused by name.
    let bad = BinnerServiceConfig {
        common: CommonConfig { instance: "x".into(), upstream_timeout_s: -1.0, ..CommonConfig::default() },
        ..BinnerServiceConfig::default()
    };
    let err = binner_service::run(&bad).err().map(|e| formats::Chain(&e).to_string()).unwrap_or_default();
    assert!(err.contains("upstream_timeout_s = -1"), "{err}");
}
