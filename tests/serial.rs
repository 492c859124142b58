//! Serial ingestion through real pseudo-terminals: device bytes (DWM1001
//! `lec` lines, NMEA GGA and HDT) written to the master side, the ingest
//! service reading the slave side as a serial port, its output read back
//! from iceoryx2 by this test.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::io::Write;
use std::time::{Duration, Instant};

use common::*;
use ipc_types::{PoseEvent, RangeEvent, Stage, topics};
use serialport::SerialPort;

fn nmea(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\r\n")
}

fn nmea_with_wrong_checksum(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b) ^ 0x5A;
    format!("${body}*{sum:02X}\r\n")
}

#[test]
fn device_bytes_on_a_pty_reach_the_pipeline_and_bad_input_is_counted() {
    let (mut uwb_master, uwb_slave) = serialport::TTYPort::pair().unwrap();
    let (mut gnss_master, gnss_slave) = serialport::TTYPort::pair().unwrap();
    let dir = out_dir("serial");
    let inst = instance("serial");
    let report = dir.join("ingest.json");
    let config = dir.join("ingest.toml");
    std::fs::write(
        &config,
        format!(
            "instance = \"{inst}\"\nreport = \"{}\"\n[wait_for]\nranges = 1\nposes = 1\n\
             [source]\nkind = \"serial\"\nuwb_format = \"lec\"\nidle_timeout_s = 1.5\n\
             [source.uwb]\npath = \"{}\"\n[source.nmea]\npath = \"{}\"\n",
            report.display(),
            uwb_slave.name().unwrap(),
            gnss_slave.name().unwrap()
        ),
    )
    .unwrap();

    let rt = runtime::Runtime::new_named(&inst, "serial-test", Stage::Binner).unwrap();
    let ranges = rt.subscriber::<RangeEvent>(topics::RANGES).unwrap();
    let poses = rt.subscriber::<PoseEvent>(topics::POSES).unwrap();
    let mut child = conemap().args(["service", "ingest", "--config"]).arg(&config).spawn().unwrap();
    // Let the service open both ports.
    std::thread::sleep(Duration::from_millis(1500));

    let lec_ok = "DIST,2,AN0,0C2A,1.00,2.00,0.00,5.23,AN1,1B57,3.00,4.00,0.00,7.50,POS,1.00,1.00,0.00,80\r\n";
    let lec_bad_count = "DIST,3,AN0,0C2A,1.00,2.00,0.00,5.23\r\n";
    let lec_nan = "DIST,1,AN0,22D1,1.00,2.00,0.00,nan\r\n";
    let lec_ok2 = "DIST,1,AN0,3E09,0.00,0.00,0.00,12.25\r\n";
    // Split mid-line, as a serial port delivers it.
    let all = format!("{lec_ok}{lec_bad_count}garbage without comma\r\n{lec_nan}{lec_ok2}");
    let (a, b) = all.as_bytes().split_at(37);
    uwb_master.write_all(a).unwrap();
    uwb_master.flush().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    uwb_master.write_all(b).unwrap();

    let hdt = nmea("GPHDT,87.5,T");
    let gga_body = "GPGGA,123519.00,4025.4220,N,08655.2720,W,4,12,0.9,180.0,M,-33.0,M,1.0,0000";
    let gga = nmea(gga_body);
    let gga_bad_sum = nmea_with_wrong_checksum(gga_body);
    let gsv = nmea("GPGSV,3,1,11,03,03,111,00");
    let gst = nmea("GPGST,123519.00,0.8,0.05,0.03,12.0,0.030,0.040,0.06");
    gnss_master.write_all(format!("{gga}{gsv}{hdt}{gst}{gga}{gga_bad_sum}").as_bytes()).unwrap();
    gnss_master.flush().unwrap();

    let mut got_ranges = Vec::new();
    let mut got_poses = Vec::new();
    let start = Instant::now();
    while !(ranges.ended() && poses.ended()) {
        assert!(start.elapsed() < Duration::from_secs(60), "watchdog: no end of stream from ingest");
        ranges.drain(|r| got_ranges.push(*r));
        poses.drain(|p| got_poses.push(*p));
        std::thread::sleep(Duration::from_millis(10));
    }
    // Leave the topics: the service lingers until its subscribers have read the end of stream.
    let (range_stats, pose_stats) = (ranges.stats(), poses.stats());
    drop(ranges);
    drop(poses);
    assert_eq!(range_stats.lost + pose_stats.lost, 0);
    let status = child.wait().unwrap();
    assert!(status.success(), "ingest exited with {status}");

    let ids: Vec<(u32, f32)> = got_ranges.iter().map(|r| (r.anchor_id, r.range_m)).collect();
    assert_eq!(ids, vec![(0x0C2A, 5.23), (0x1B57, 7.5), (0x3E09, 12.25)]);
    assert!(got_ranges.windows(2).all(|w| w[0].t_nanos <= w[1].t_nanos));
    // The first GGA has no heading yet (counted, not refused); the second carries HDT's (and GST's error);
    // the corrupted one is refused; the satellites in view are understood and not used.
    assert_eq!(got_poses.len(), 1, "{got_poses:?}");
    let p = got_poses[0];
    assert!((p.lat_deg - (40.0 + 25.422 / 60.0)).abs() < 1e-9, "{p:?}");
    assert!((p.lon_deg + (86.0 + 55.272 / 60.0)).abs() < 1e-9, "{p:?}");
    assert!((p.heading_rad - 87.5f64.to_radians()).abs() < 1e-9);
    // GST's latitude and longitude errors travel on the pose, as their root mean
    // square (to the event log's 0.1 mm).
    assert!((p.sigma_m - (0.0025f64 / 2.0).sqrt()).abs() < 1e-4, "{p:?}");

    let report = json(&report);
    let rejected = &report["rejected"];
    assert_eq!(rejected["bad_uwb_line"].as_u64(), Some(3), "{report}");
    assert_eq!(rejected["nmea_checksum"].as_u64(), Some(1), "{report}");
    assert_eq!(rejected.as_object().map(|r| r.values().filter(|n| n.as_u64() > Some(0)).count()), Some(2), "{report}");
    let ignored = &report["ignored"];
    assert_eq!(ignored["fix_before_heading"].as_u64(), Some(1), "{report}");
    assert_eq!(ignored["GSV"].as_u64(), Some(1), "{report}");
    drop(uwb_slave);
    drop(gnss_slave);
}
