//! The service end to end over iceoryx2: a test publishes a synthetic drive
//! on every topic of its own instance, the visualiser records it and stops at
//! the map's end of stream.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::sync::mpsc;
use std::time::Duration;

use common::{BINS, bin, denoised, events, map, rrd, scratch_dir, truths};
use ipc_types::Stage;
use ipc_types::topics::{BINS as BINS_TOPIC, DENOISED, MAP, POSES, RANGES, TRUTH};
use runtime::Runtime;
use visualiser::VisualiserConfig;

/// Generous: the machine may be busy building; a hang fails instead of blocking the suite.
const WATCHDOG: Duration = Duration::from_secs(120);

#[test]
fn the_service_records_every_topic_and_stops_when_the_map_ends() {
    let dir = scratch_dir("service");
    let config = VisualiserConfig {
        instance: format!("vis-test-{}", std::process::id()),
        out: Some(dir.join("live.rrd")),
        report: Some(dir.join("report.json")),
        ..VisualiserConfig::default()
    };
    let (done_tx, done_rx) = mpsc::channel();
    let service_config = config.clone();
    std::thread::spawn(move || {
        let _ = done_tx.send(visualiser::run(&service_config).map_err(|e| formats::Chain(&e).to_string()));
    });

    let rt = Runtime::new(&config.instance, Stage::Ingest).unwrap();
    let mut ranges = rt.publisher(RANGES).unwrap();
    let mut poses = rt.publisher(POSES).unwrap();
    let mut truth = rt.publisher(TRUTH).unwrap();
    let mut bins = rt.publisher(BINS_TOPIC).unwrap();
    let mut denoised_out = rt.publisher(DENOISED).unwrap();
    let mut maps = rt.publisher(MAP).unwrap();
    let wait = Duration::from_secs(60);
    assert!(ranges.wait_for_subscribers(1, wait) && poses.wait_for_subscribers(1, wait));
    assert!(truth.wait_for_subscribers(1, wait) && bins.wait_for_subscribers(1, wait));
    assert!(denoised_out.wait_for_subscribers(1, wait) && maps.wait_for_subscribers(1, wait));

    for t in truths() {
        truth.send(&t).unwrap();
    }
    for k in 0..BINS {
        let (pose, events) = events(k);
        poses.send(&pose).unwrap();
        for e in &events {
            ranges.send(e).unwrap();
        }
        bins.send(&bin(k)).unwrap();
        denoised_out.send(&denoised(k)).unwrap();
        maps.send(&map(k)).unwrap();
    }
    let end_nanos = (BINS + 1) * common::BIN_NANOS;
    ranges.send_end_of_stream(end_nanos).unwrap();
    poses.send_end_of_stream(end_nanos).unwrap();
    truth.send_end_of_stream(end_nanos).unwrap();
    bins.send_end_of_stream(end_nanos).unwrap();
    denoised_out.send_end_of_stream(end_nanos).unwrap();
    maps.send_end_of_stream(end_nanos).unwrap();

    let report = done_rx.recv_timeout(WATCHDOG).expect("the visualiser did not stop").unwrap();
    assert_eq!(report.exit, "finished");
    assert_eq!(report.lost_or_discarded(), 0);
    assert_eq!(report.inputs.len(), 6);
    assert!(report.inputs.iter().all(|i| i.ended), "{:?}", report.inputs);
    assert_eq!(report.counters.get("bins_logged"), Some(&BINS));
    assert_eq!(report.counters.get("maps_logged"), Some(&BINS));
    assert_eq!(report.counters.get("log_failures"), Some(&0));
    assert!(maps.wait_for_drain(Duration::from_secs(10)), "the visualiser still holds the map topic");

    let file = config.out.as_deref().unwrap();
    // The service writes no chunk manifest by default (flat memory): the file must load all the same.
    rrd(&["verify", "--check-footers", "false"], file);
    let printed = rrd(&["print", "-vv"], file);
    for entity in ["world/cones", "world/truth", "world/polygon", "ranges/denoised/101"] {
        assert!(printed.contains(entity), "`{entity}` is not in the recording");
    }
    let json = std::fs::read_to_string(config.report.as_deref().unwrap()).unwrap();
    assert!(json.contains("\"service\": \"visualiser\""), "{json}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_poll_interval_out_of_range_is_refused_with_its_key_named() {
    for poll_ms in [0, 251] {
        let config = VisualiserConfig {
            instance: format!("vis-poll-test-{}-{poll_ms}", std::process::id()),
            poll_ms,
            ..VisualiserConfig::default()
        };
        let e = formats::Chain(&visualiser::run(&config).unwrap_err()).to_string();
        assert!(e.contains("poll_ms") && e.contains(&poll_ms.to_string()), "{e}");
    }
}
