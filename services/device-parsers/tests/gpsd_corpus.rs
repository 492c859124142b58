//! Real receivers as gpsd's regression corpus records them: every NMEA
//! capture of `data/gpsd/` (an excerpt of github `ntpsec/gpsd`'s
//! `test/daemon/`, BSD-2-Clause, see its README) played through the NMEA
//! port's decoder exactly as the reader thread runs it, and set against
//! gpsd's own answers (`data/gpsd/answers.json`, from its `*.chk` files by
//! `data/gpsd/derive.py`).
//!
//! Must hold, per capture:
//! - no panic, no hang;
//! - of gpsd's fixes with a track while moving (the epochs a heading can
//!   come from), at least 95 % give a pose;
//! - of gpsd's fixes, at least 95 % are read as fixes (a pose, or a fix
//!   waiting for its first heading, or the second fix of an epoch);
//! - nothing a receiver normally sends is refused: refusals are corruption
//!   (checksum, malformed, junk between sentences) or the GNSS gates only.
//!
//! gpsd's fixes are counted where the capture holds an NMEA position
//! sentence of that time (fixed or not): a capture that mixes in a binary
//! protocol (UBX) has fixes gpsd read from that.
//!
//! `CONEMAP_GPSD_CORPUS=DIR` plays a whole corpus instead (`scripts/gpsd-corpus.sh`
//! fetches it and writes DIR/answers.json).

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use device_parsers::decode::PortDecoder;
use formats::eventlog::Event;
use serde::Deserialize;

#[derive(Debug, Deserialize)]
struct Answer {
    fixes: u64,
    fix_tod_ms: Vec<u64>,
    with_track: u64,
    moving_track_tod_ms: Vec<u64>,
}

/// What the decoder made of one capture.
#[derive(Debug, Default)]
struct Outcome {
    poses: usize,
    pose_tod_ms: BTreeSet<u64>,
    fix_tod_ms: BTreeSet<u64>,
    /// The times of every NMEA position sentence, fixed or not: gpsd's
    /// fixes at other times came from a binary protocol in the same capture.
    nmea_tod_ms: BTreeSet<u64>,
    refused: BTreeMap<String, u64>,
    ignored: BTreeMap<String, u64>,
}

/// The UTC time of day of the position sentence that ends `line`, ms.
fn utc_tod_ms(line: &[u8]) -> Option<u64> {
    let at = line.iter().rposition(|b| *b == b'$')?;
    let text = std::str::from_utf8(&line[at..]).ok()?;
    // GLL has its time after the position; GGA, GNS and RMC first.
    let field = if text.get(3..6) == Some("GLL") { 5 } else { 1 };
    let time = text.split(',').nth(field)?;
    let (hh, mm, ss) = (time.get(0..2)?, time.get(2..4)?, time.get(4..)?);
    let secs = hh.parse::<f64>().ok()? * 3600.0 + mm.parse::<f64>().ok()? * 60.0 + ss.parse::<f64>().ok()?;
    Some((secs * 1000.0).round() as u64)
}

fn fixes_counted(ignored: &BTreeMap<String, u64>) -> u64 {
    ["fix_before_heading", "fix_same_epoch"].iter().filter_map(|k| ignored.get(*k)).sum()
}

/// Feed a capture line by line (its `#` comment lines left out, as gpsd's
/// gpsfake does), 20 ms of host time apart.
fn play(bytes: &[u8]) -> Outcome {
    let mut decoder = PortDecoder::nmea();
    let mut out = Vec::new();
    let mut outcome = Outcome::default();
    let mut counted = 0;
    let debug = std::env::var_os("CONEMAP_GPSD_DEBUG").is_some();
    for (k, line) in bytes.split_inclusive(|b| *b == b'\n').filter(|l| !l.starts_with(b"#")).enumerate() {
        let poses_before = out.len();
        let refused_before = if debug { decoder.rejected() } else { BTreeMap::new() };
        decoder.feed(line, k as u64 * 20_000_000, &mut out);
        if debug && decoder.rejected() != refused_before {
            eprintln!("  refused {:?}: {}", decoder.rejected(), String::from_utf8_lossy(line).trim_end());
        }
        let now_counted = fixes_counted(&decoder.ignored());
        let posed = out.len() > poses_before;
        if line.windows(6).any(|w| w[0] == b'$' && [b"GGA", b"RMC", b"GNS", b"GLL"].contains(&&[w[3], w[4], w[5]]))
            && let Some(t) = utc_tod_ms(line)
        {
            outcome.nmea_tod_ms.insert(t);
        }
        if (posed || now_counted > counted)
            && let Some(t) = utc_tod_ms(line)
        {
            outcome.fix_tod_ms.insert(t);
            if posed {
                outcome.pose_tod_ms.insert(t);
            }
        }
        counted = now_counted;
    }
    outcome.poses = out.iter().filter(|e| matches!(e, Event::Pose { .. })).count();
    outcome.refused = decoder.rejected();
    outcome.ignored = decoder.ignored();
    outcome
}

/// The share of gpsd's times `theirs` that are among `ours`, counting only
/// times the capture has an NMEA position sentence for.
fn share(ours: &BTreeSet<u64>, theirs: &[u64], nmea: &BTreeSet<u64>) -> f64 {
    let theirs: Vec<&u64> = theirs.iter().filter(|t| nmea.contains(t)).collect();
    if theirs.is_empty() {
        return 1.0;
    }
    theirs.iter().filter(|t| ours.contains(t)).count() as f64 / theirs.len() as f64
}

/// Refusals a receiver's normal output never causes: corruption.
const CORRUPTION: [&str; 3] = ["nmea_checksum", "nmea_malformed", "nmea_junk"];

/// Refusals by the GNSS gates, the product's choice on a receiver's own
/// word (a simulated fix, an RTK fix on old corrections, a fix dated back):
/// allowed, and shown.
const GATES: [&str; 5] = ["fix_quality", "stale_corrections", "stale_fix", "stale_heading", "heading_mode"];

#[test]
fn every_nmea_capture_of_gpsd_s_corpus_gives_gpsd_s_fixes() {
    let given = std::env::var_os("CONEMAP_GPSD_CORPUS").map(PathBuf::from);
    let excerpt = given.is_none();
    let dir = given.unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/gpsd"));
    let answers_path = dir.join("answers.json");
    let answers: BTreeMap<String, Answer> = serde_json::from_str(
        &std::fs::read_to_string(&answers_path).unwrap_or_else(|e| panic!("{}: {e}", answers_path.display())),
    )
    .unwrap_or_else(|e| panic!("{}: {e}", answers_path.display()));
    assert!(!excerpt || answers.len() >= 30, "{} captures only", answers.len());
    let mut failures = Vec::new();
    eprintln!(
        "{:<32} {:>6} {:>6} {:>6} {:>6} {:>7} {:>7}  refused / ignored",
        "capture", "gpsd", "track", "moving", "poses", "fixes%", "moving%"
    );
    for (name, answer) in &answers {
        let path = dir.join(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let got = play(&bytes);
        let fixes = share(&got.fix_tod_ms, &answer.fix_tod_ms, &got.nmea_tod_ms);
        let moving = share(&got.pose_tod_ms, &answer.moving_track_tod_ms, &got.nmea_tod_ms);
        eprintln!(
            "{name:<32} {:>6} {:>6} {:>6} {:>6} {:>6.1}% {:>6.1}%  {:?} / {:?}",
            answer.fixes,
            answer.with_track,
            answer.moving_track_tod_ms.len(),
            got.poses,
            fixes * 100.0,
            moving * 100.0,
            got.refused,
            got.ignored
        );
        if moving < 0.95 {
            failures.push(format!("{name}: {:.1} % of gpsd's moving fixes with a track gave a pose", moving * 100.0));
        }
        if fixes < 0.95 {
            failures.push(format!("{name}: {:.1} % of gpsd's fixes read as fixes", fixes * 100.0));
        }
        if let Some(reason) =
            got.refused.keys().find(|r| !CORRUPTION.contains(&r.as_str()) && !GATES.contains(&r.as_str()))
        {
            failures.push(format!("{name}: refused as {reason}: {:?}", got.refused));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
