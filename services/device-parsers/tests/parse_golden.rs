//! Golden-file tests of the device parsers: recorded-style device output under
//! `tests/golden/` (written by `tests/golden/make_samples.py`, independently of this crate)
//! is decoded exactly as the service decodes it, and the transcript of every reading and
//! every rejection is compared with its golden file, `<input>.snap` (insta).
//!
//! Each input is decoded in chunks of several sizes (1 byte, odd sizes, all at once); all must
//! give the same transcript, as a serial port may split the bytes anywhere.
//!
//! After a deliberate change of output, `cargo insta review` (or
//! `INSTA_UPDATE=always cargo test -p device-parsers --test parse_golden`) takes it; review the diff.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fmt::Write as _;
use std::fs;
use std::path::PathBuf;

use device_parsers::csv::parse_csv_line;
use device_parsers::lec::parse_lec_line;
use device_parsers::nmea::{Fix, Gga, Sentence, parse_sentence};
use device_parsers::nodeframe::{NodeFrame2, NodeFrameDecoder};
use device_parsers::{LineDecoder, Reading};

const CHUNK_SIZES: [usize; 5] = [1, 3, 7, 64, usize::MAX];

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests").join("golden")
}

fn read_input(name: &str) -> Vec<u8> {
    let path = golden_dir().join(name);
    fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Compares `actual` with its golden file, `tests/golden/<name>.snap`
/// (`cargo insta review`, or INSTA_UPDATE=always, takes an intended change).
fn check_golden(name: &str, actual: &str) {
    insta::with_settings!({ snapshot_path => golden_dir(), prepend_module_to_snapshot => false }, {
        insta::assert_snapshot!(name, actual);
    });
}

/// Feeds `bytes` to `decoder` in chunks of `chunk` bytes (`push`, then
/// `finish`) and numbers what `next` takes out after each: an item
/// described, or its error.
fn transcript<D>(
    bytes: &[u8],
    chunk: usize,
    mut decoder: D,
    push: impl Fn(&mut D, &[u8]),
    finish: impl Fn(&mut D),
    mut next: impl FnMut(&mut D) -> Option<String>,
) -> String {
    let mut out = String::new();
    let mut count = 0;
    let mut drain = |decoder: &mut D, out: &mut String| {
        while let Some(text) = next(decoder) {
            count += 1;
            writeln!(out, "#{count} {text}").unwrap();
        }
    };
    for piece in bytes.chunks(chunk.min(bytes.len()).max(1)) {
        push(&mut decoder, piece);
        drain(&mut decoder, &mut out);
    }
    finish(&mut decoder);
    drain(&mut decoder, &mut out);
    out
}

/// Decodes `bytes` as text lines in chunks of `chunk` bytes and describes each line with `describe`.
fn text_transcript(bytes: &[u8], chunk: usize, describe: &mut dyn FnMut(&str) -> String) -> String {
    transcript(bytes, chunk, LineDecoder::new(), LineDecoder::push, LineDecoder::finish, |decoder| {
        decoder.next_line().map(|item| match item {
            Ok(line) => describe(line),
            Err(error) => format!("err {error}"),
        })
    })
}

/// The transcript must not depend on how the bytes were chunked; returns it.
fn chunking_invariant(name: &str, mut transcript: impl FnMut(usize) -> String) -> String {
    let reference = transcript(usize::MAX);
    for chunk in CHUNK_SIZES {
        assert_eq!(transcript(chunk), reference, "{name}: chunks of {chunk} bytes give another transcript");
    }
    reference
}

fn readings_text(readings: &[Reading], hex: bool) -> String {
    let mut out = String::new();
    for r in readings {
        if hex {
            write!(out, " {:04X}={:?}", r.anchor_id, r.range_m).unwrap();
        } else {
            write!(out, " {}={:?}", r.anchor_id, r.range_m).unwrap();
        }
    }
    out
}

fn lec_transcript(name: &str) -> String {
    let bytes = read_input(name);
    chunking_invariant(name, |chunk| {
        let mut readings = Vec::new();
        text_transcript(&bytes, chunk, &mut |line| match parse_lec_line(line, &mut readings) {
            Ok(pos) => {
                let mut text = format!("ok{}", readings_text(&readings, true));
                if let Some(p) = pos {
                    write!(text, " | POS x={:?} y={:?} z={:?} qf={}", p.x_m, p.y_m, p.z_m, p.quality_pct).unwrap();
                }
                text
            }
            Err(error) => format!("err {error}"),
        })
    })
}

#[test]
fn dwm1001_lec() {
    let transcript = lec_transcript("dwm1001_lec.txt");
    check_golden("dwm1001_lec.txt", &transcript);
}

#[test]
fn dwm1001_lec_rejections() {
    let transcript = lec_transcript("dwm1001_lec_bad.txt");
    assert!(transcript.lines().all(|line| line.split(' ').nth(1) == Some("err")), "{transcript}");
    check_golden("dwm1001_lec_bad.txt", &transcript);
}

fn describe_fix(fix: &Fix) -> String {
    format!("{} t={:?} lat={:?} lon={:?}", fix.talker, fix.utc_time_of_day_secs, fix.lat_deg, fix.lon_deg)
}

fn describe_gga(g: &Gga) -> String {
    format!("{} quality={:?} sats={:?} hdop={:?}", describe_fix(&g.fix), g.quality, g.satellites_used, g.hdop)
}

fn describe_sentence(sentence: &Sentence) -> String {
    match sentence {
        Sentence::Gga(g) => format!("GGA {} alt_m={:?}", describe_gga(g), g.altitude_msl_m),
        Sentence::Gns(g) => format!("GNS {} age_s={:?}", describe_gga(g), g.correction_age_s),
        Sentence::Gll(fix) => format!("GLL {}", describe_fix(fix)),
        Sentence::Hdt(h) => format!("HDT {} heading={:?}", h.talker, h.heading_deg),
        Sentence::Ths(h) => format!("THS {} heading={:?} mode={:?}", h.talker, h.heading_deg, h.mode),
        Sentence::Vtg(v) => {
            format!("VTG {} course={:?} speed_kn={:?}", v.talker, v.course_over_ground_deg, v.speed_knots)
        }
        Sentence::Gst(g) => format!(
            "GST {} t={:?} lat_sigma_m={:?} lon_sigma_m={:?}",
            g.talker, g.utc_time_of_day_secs, g.lat_sigma_m, g.lon_sigma_m
        ),
        Sentence::Ignored(kind) => format!("ignored {kind}"),
        Sentence::Rmc(r) => format!(
            "RMC {} speed_kn={:?} course={:?} date={:?}",
            describe_fix(&r.fix),
            r.speed_knots,
            r.course_over_ground_deg,
            r.date
        ),
    }
}

#[test]
fn nmea() {
    let bytes = read_input("nmea.txt");
    let transcript = chunking_invariant("nmea.txt", |chunk| {
        text_transcript(&bytes, chunk, &mut |line| match parse_sentence(line) {
            Ok(sentence) => format!("ok {}", describe_sentence(&sentence)),
            Err(error) => format!("err {error}"),
        })
    });
    check_golden("nmea.txt", &transcript);
}

#[test]
fn ranges_csv() {
    let bytes = read_input("ranges.csv");
    let transcript = chunking_invariant("ranges.csv", |chunk| {
        text_transcript(&bytes, chunk, &mut |line| match parse_csv_line(line) {
            Ok(Some(reading)) => format!("ok{}", readings_text(&[reading], false)),
            Ok(None) => "skip".to_owned(),
            Err(error) => format!("err {error}"),
        })
    });
    check_golden("ranges.csv", &transcript);
}

/// Hex pairs separated by whitespace; `#` comments to the end of the line.
fn parse_hex(text: &str) -> Vec<u8> {
    text.lines()
        .flat_map(|line| line.split('#').next().unwrap_or_default().split_whitespace())
        .map(|pair| u8::from_str_radix(pair, 16).unwrap_or_else(|e| panic!("bad hex {pair:?}: {e}")))
        .collect()
}

fn describe_frame(frame: &NodeFrame2) -> String {
    let mut out = format!(
        "ok role={:?} id={} system_time_ms={} eop_3d_cm={:?} pos_3d_mm={:?} vel_3d_raw={:?} gyro={:?} acc={:?} \
         angle_3d_cdeg={:?} quaternion={:?} local_time_ms={} voltage_mv={}",
        frame.role,
        frame.id,
        frame.system_time_ms,
        frame.eop_3d_cm,
        frame.pos_3d_mm,
        frame.vel_3d_raw,
        frame.imu_gyro_3d,
        frame.imu_acc_3d,
        frame.angle_3d_cdeg,
        frame.quaternion,
        frame.local_time_ms,
        frame.voltage_mv
    );
    for node in &frame.nodes {
        write!(
            out,
            "\n    node role={:?} id={} distance_mm={} fp_rssi_dbm={:?} rx_rssi_dbm={:?} system_time_ms={}",
            node.role,
            node.id,
            node.distance_mm,
            node.fp_rssi_dbm(),
            node.rx_rssi_dbm(),
            node.system_time_ms
        )
        .unwrap();
    }
    let mut readings = Vec::new();
    frame.readings(&mut readings);
    write!(out, "\n    readings:{}", readings_text(&readings, false)).unwrap();
    out
}

#[test]
fn nodeframe2() {
    let bytes = parse_hex(&String::from_utf8(read_input("nodeframe2.hex")).unwrap());
    let transcript = chunking_invariant("nodeframe2.hex", |chunk| {
        transcript(&bytes, chunk, NodeFrameDecoder::new(), NodeFrameDecoder::push, NodeFrameDecoder::finish, |d| {
            d.next_frame().map(|item| match item {
                Ok(frame) => describe_frame(&frame),
                Err(error) => format!("err {error}"),
            })
        })
    });
    check_golden("nodeframe2.hex", &transcript);
}
