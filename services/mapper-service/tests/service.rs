//! The mapper service over iceoryx2: a test publishes denoised bins of a
//! drive past one cone on its own instance (one bin left out), the service
//! maps them, passes the end of stream on, writes its files and reports.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::sync::mpsc;
use std::time::{Duration, Instant};

use ipc_types::{DenoisedBin, FrameOrigin, MapState, Stage, topics};
use mapper::map_file::MapFile;
use mapper_service::MapperServiceConfig;
use runtime::config::CommonConfig;
use runtime::{LatencySummary, Runtime, ServiceReport};

/// Generous: the machine may be busy building; a hang fails instead of blocking the suite.
const WATCHDOG: Duration = Duration::from_secs(120);

const BINS: u64 = 40;
const SKIPPED: u64 = 17;

/// Bin `k` of a weaving drive east past a cone at (20, 8).
fn bin(k: u64) -> DenoisedBin {
    let mut d = DenoisedBin::default();
    let tag_m = [k as f64, 3.0 * (0.3 * k as f64).sin()];
    let range_m = ((20.0 - tag_m[0]).powi(2) + (8.0 - tag_m[1]).powi(2)).sqrt() as f32;
    d.bin.header.t_sensor_nanos = (k + 1) * 100_000_000;
    d.bin.index = k;
    d.bin.origin = FrameOrigin { lat_deg: 48.0, lon_deg: 11.0 };
    (d.bin.has_pose, d.bin.tag_m, d.bin.heading_rad) = (1, tag_m, std::f64::consts::FRAC_PI_2);
    (d.bin.owned[0], d.bin.anchor_id[0], d.bin.mask[0], d.bin.range_m[0]) = (1, 7, 1, range_m);
    d.denoised_m[0] = range_m;
    d
}

/// A fresh instance `prefix-<pid>`, its scratch folder, and a mapper
/// config of that instance that waits for one subscriber and reports there.
fn scratch(prefix: &str) -> (String, std::path::PathBuf, MapperServiceConfig) {
    let instance = format!("{prefix}-{}", std::process::id());
    let dir = std::env::temp_dir().join(&instance);
    std::fs::create_dir_all(&dir).unwrap();
    let common = CommonConfig {
        instance: instance.clone(),
        wait_for_subscribers: 1,
        report: Some(dir.join("r.json")),
        ..CommonConfig::default()
    };
    (instance, dir, MapperServiceConfig { common, ..MapperServiceConfig::default() })
}

/// The mapper service run on a thread of its own: its result, when it ends.
fn start_mapper(config: MapperServiceConfig) -> mpsc::Receiver<Result<ServiceReport, String>> {
    let (done_tx, done_rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = done_tx.send(mapper_service::run(&config).map_err(|e| formats::Chain(&e).to_string()));
    });
    done_rx
}

#[test]
fn bins_are_mapped_ended_written_and_reported() {
    let (instance, dir, config) = scratch("mapper-test");
    let config = MapperServiceConfig {
        wzdx: Some(dir.join("wzdx.geojson")),
        map_out: Some(dir.join("map.json")),
        latency_out: Some(dir.join("latency.json")),
        ..config
    };
    let rt = Runtime::new_named(&instance, "test", Stage::Denoiser).unwrap();
    let maps = rt.subscriber::<MapState>(topics::MAP).unwrap();
    let mut bins = rt.publisher::<DenoisedBin>(topics::DENOISED).unwrap();
    let done_rx = start_mapper(config);
    let start = Instant::now();
    assert!(bins.wait_for_subscribers(1, WATCHDOG), "the mapper did not subscribe");
    let mut got = 0;
    for k in (0..BINS).filter(|k| *k != SKIPPED) {
        bins.send(&bin(k)).unwrap();
        got += maps.drain(|_| {});
    }
    bins.send_end_of_stream(BINS * 100_000_000).unwrap();
    while !maps.ended() {
        assert!(start.elapsed() < WATCHDOG, "no end of stream after {got} maps");
        got += maps.drain(|_| {});
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(maps);
    let report = done_rx.recv_timeout(WATCHDOG).expect("the mapper did not stop").unwrap();

    assert_eq!(got as u64, BINS - 1, "a map after every bin");
    assert_eq!((report.service.as_str(), report.exit.as_str()), ("mapper", "finished"));
    assert_eq!(report.counters.get("bins_mapped"), Some(&(BINS - 1)));
    assert_eq!(report.counters.get("bins_missing"), Some(&1));
    assert!(report.counters.get("wzdx_feeds_written").is_some_and(|n| *n >= 1), "{:?}", report.counters);
    assert_eq!(report.rejected.get("observation_refused"), Some(&0));
    assert_eq!(report.outputs[0].sent, BINS, "the maps and the end of stream");
    let map: MapFile = serde_json::from_slice(&std::fs::read(dir.join("map.json")).unwrap()).unwrap();
    assert_eq!(map.bins, BINS - 1);
    assert_eq!(map.cones.len(), 1);
    let cone = &map.cones[0];
    assert_eq!((cone.anchor_id, cone.status.as_str()), (7, "localised"));
    assert!((cone.position_m[0] - 20.0).abs() < 0.5 && (cone.position_m[1] - 8.0).abs() < 0.5, "{cone:?}");
    let latency: std::collections::BTreeMap<String, LatencySummary> =
        serde_json::from_slice(&std::fs::read(dir.join("latency.json")).unwrap()).unwrap();
    assert_eq!(latency, report.latency);
    assert_eq!(latency.len(), 6);
    assert_eq!(latency["ipc_hop_denoiser_to_mapper"].count, BINS - 1);
    let written: ServiceReport = serde_json::from_slice(&std::fs::read(dir.join("r.json")).unwrap()).unwrap();
    assert_eq!(written, report);
    assert!(dir.join("wzdx.geojson").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mapper_that_joins_late_counts_the_bins_it_never_had() {
    const BEFORE: u64 = 12;
    let (instance, dir, config) = scratch("mapper-late");
    let rt = Runtime::new_named(&instance, "test", Stage::Denoiser).unwrap();
    let maps = rt.subscriber::<MapState>(topics::MAP).unwrap();
    let mut bins = rt.publisher::<DenoisedBin>(topics::DENOISED).unwrap();
    // Sent before any mapper subscribed: no mapper ever has them.
    for k in 0..BEFORE {
        bins.send(&bin(k)).unwrap();
    }
    let done_rx = start_mapper(config);
    let start = Instant::now();
    assert!(bins.wait_for_subscribers(1, WATCHDOG), "the mapper did not subscribe");
    for k in BEFORE..BINS {
        bins.send(&bin(k)).unwrap();
        maps.drain(|_| {});
    }
    bins.send_end_of_stream(BINS * 100_000_000).unwrap();
    while !maps.ended() {
        assert!(start.elapsed() < WATCHDOG, "no end of stream");
        maps.drain(|_| {});
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(maps);
    let report = done_rx.recv_timeout(WATCHDOG).expect("the mapper did not stop").unwrap();
    assert_eq!(report.counters.get("bins_mapped"), Some(&(BINS - BEFORE)));
    assert_eq!(report.counters.get("bins_missing"), Some(&BEFORE), "{:?}", report.counters);
    assert_eq!(report.counters.get("bins_before_join"), Some(&BEFORE));
    let _ = std::fs::remove_dir_all(&dir);
}
