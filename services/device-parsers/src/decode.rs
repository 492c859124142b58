//! A port's byte stream to events: the framing, parsing, gating and
//! counting that a reader thread of the ingest service runs on every chunk
//! it reads, with no port, thread or clock of its own (the chunk's host
//! time is given), so that the fuzz targets and tests feed it bytes alone.

use std::collections::BTreeMap;

use formats::eventlog::Event;
use serde::{Deserialize, Serialize};

use crate::nmea::{self, Framed, NmeaFramer};
use crate::nodeframe::NodeFrameDecoder;
use crate::{LineDecoder, Reading, csv, lec};

/// What a UWB module sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum UwbFormat {
    /// Qorvo/Decawave DWM1001 PANS shell `lec` lines.
    Lec,
    /// Nooploop LinkTrack NodeFrame2 binary frames.
    Nodeframe2,
    /// Plain `anchor_id,range_m` lines.
    Csv,
}

/// The plausibility gates on GNSS fixes, as a driver has them. Each
/// refusal is counted by its reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssGates {
    /// The GGA fix qualities taken (`fix_quality`); by default every fix
    /// but a position typed in by hand (`manual`) or made up by the unit
    /// (`simulation`).
    #[serde(default = "default_fix_qualities")]
    pub fix_qualities: Vec<nmea::FixQuality>,
    /// The oldest RTK corrections a GGA fix may have used, seconds
    /// (`stale_corrections`): past it an RTK solution drifts while it still
    /// says RTK. A fix without the field passes.
    #[serde(default = "default_max_correction_age_s")]
    pub max_correction_age_s: f64,
}

fn default_fix_qualities() -> Vec<nmea::FixQuality> {
    use nmea::FixQuality as Q;
    vec![Q::Gps, Q::Dgps, Q::Pps, Q::RtkFixed, Q::RtkFloat, Q::DeadReckoning]
}

fn default_max_correction_age_s() -> f64 {
    10.0
}

impl Default for GnssGates {
    fn default() -> Self {
        Self { fix_qualities: default_fix_qualities(), max_correction_age_s: default_max_correction_age_s() }
    }
}

impl GnssGates {
    /// A gate that cannot work, named.
    pub fn check(&self) -> Result<(), GatesError> {
        if self.fix_qualities.is_empty() {
            return Err(GatesError::NoFixQuality);
        }
        if !(self.max_correction_age_s.is_finite() && self.max_correction_age_s > 0.0) {
            return Err(GatesError::CorrectionAge(self.max_correction_age_s));
        }
        Ok(())
    }
}

/// [`GnssGates`] that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GatesError {
    /// No fix quality is taken.
    #[error("[ingest.source.gnss] fix_qualities is empty: no fix would be taken")]
    NoFixQuality,
    /// The correction age is not a time.
    #[error("[ingest.source.gnss] max_correction_age_s = {0}: give seconds above 0")]
    CorrectionAge(f64),
}

/// What a decoder counted of its input.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tally {
    /// Input refused (lost to the map), by reason.
    pub refused: BTreeMap<String, u64>,
    /// Input understood and not used, by kind (`GSV`, `GGA_no_fix`, ...).
    pub ignored: BTreeMap<String, u64>,
}

impl Tally {
    /// Count one refusal for `reason`; whether to log it ([`formats::worth_logging`]).
    pub fn refuse(&mut self, reason: &str) -> bool {
        formats::worth_logging(bump(&mut self.refused, reason))
    }

    /// Count one input ignored as `kind`; whether it is the first of its kind (to log).
    pub fn ignore(&mut self, kind: &str) -> bool {
        bump(&mut self.ignored, kind) == 1
    }
}

/// Add one to `map[key]` (the key allocated only the first time); the count.
fn bump(map: &mut BTreeMap<String, u64>, key: &str) -> u64 {
    let n = match map.get_mut(key) {
        Some(n) => n,
        None => map.entry(key.to_string()).or_default(),
    };
    *n += 1;
    *n
}

/// Bytes in, events out; problems counted in a [`Tally`] and logged.
pub trait Decoder: Send {
    /// Decode a chunk of bytes that arrived at host time `t_nanos`,
    /// appending the events it completes to `out`.
    fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &mut Tally);
}

/// The decoder of a UWB module's port sending `format`.
pub fn uwb_decoder(format: UwbFormat) -> Box<dyn Decoder> {
    Box::new(UwbDecoder::new(format))
}

/// The decoder of an RTK/INS unit's NMEA port, fixes taken by `gates`.
pub fn nmea_decoder(gates: GnssGates) -> Box<dyn Decoder> {
    Box::new(NmeaDecoder::new(gates))
}

/// One port's decoding from bytes to events, exactly as its reader thread
/// runs it: for the fuzz targets (`fuzz/`) and tests that feed bytes
/// without a port.
pub struct PortDecoder {
    decoder: Box<dyn Decoder>,
    tally: Tally,
}

impl std::fmt::Debug for PortDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PortDecoder").field("rejected", &self.rejected()).finish_non_exhaustive()
    }
}

impl PortDecoder {
    /// A UWB module's port sending `format`.
    pub fn uwb(format: UwbFormat) -> Self {
        Self { decoder: uwb_decoder(format), tally: Tally::default() }
    }

    /// An RTK/INS unit's NMEA port, with the default gates.
    pub fn nmea() -> Self {
        Self { decoder: nmea_decoder(GnssGates::default()), tally: Tally::default() }
    }

    /// Decode a chunk of bytes that arrived at host time `t_nanos`, appending
    /// the events it completes to `out`.
    pub fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>) {
        self.decoder.feed(bytes, t_nanos, out, &mut self.tally);
    }

    /// Input refused so far, by reason.
    pub fn rejected(&self) -> BTreeMap<String, u64> {
        self.tally.refused.clone()
    }

    /// Input understood and not used so far, by kind.
    pub fn ignored(&self) -> BTreeMap<String, u64> {
        self.tally.ignored.clone()
    }
}

enum Framer {
    Lines(LineDecoder),
    Frames(NodeFrameDecoder),
}

struct UwbDecoder {
    format: UwbFormat,
    framer: Framer,
    readings: Vec<Reading>,
}

impl UwbDecoder {
    fn new(format: UwbFormat) -> Self {
        let framer = match format {
            UwbFormat::Nodeframe2 => Framer::Frames(NodeFrameDecoder::new()),
            UwbFormat::Lec | UwbFormat::Csv => Framer::Lines(LineDecoder::new()),
        };
        Self { format, framer, readings: Vec::with_capacity(16) }
    }
}

fn push_readings(readings: &[Reading], t_nanos: u64, out: &mut Vec<Event>) {
    out.extend(readings.iter().map(|r| Event::Range {
        t_nanos,
        anchor_id: r.anchor_id,
        range_m: r.range_m,
        labels: None,
    }));
}

impl Decoder for UwbDecoder {
    fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &mut Tally) {
        match &mut self.framer {
            Framer::Frames(frames) => {
                frames.push(bytes);
                while let Some(frame) = frames.next_frame() {
                    match frame {
                        Ok(frame) => {
                            frame.readings(&mut self.readings);
                            push_readings(&self.readings, t_nanos, out);
                        }
                        Err(e) => {
                            if tally.refuse("bad_uwb_frame") {
                                tracing::warn!(error = %e, "bad NodeFrame2 bytes");
                            }
                        }
                    }
                }
            }
            Framer::Lines(lines) => {
                lines.push(bytes);
                while let Some(line) = lines.next_line() {
                    let line = match line {
                        Ok(l) => l,
                        Err(e) => {
                            if tally.refuse("bad_uwb_line") {
                                tracing::warn!(error = %e, "bad UWB line");
                            }
                            continue;
                        }
                    };
                    let parsed = match self.format {
                        UwbFormat::Lec => {
                            lec::parse_lec_line(line, &mut self.readings).map(|_| ()).map_err(|e| e.to_string())
                        }
                        _ => csv::parse_csv_line(line)
                            .map(|r| {
                                self.readings.clear();
                                self.readings.extend(r);
                            })
                            .map_err(|e| e.to_string()),
                    };
                    match parsed {
                        Ok(()) => push_readings(&self.readings, t_nanos, out),
                        Err(e) => {
                            if tally.refuse("bad_uwb_line") {
                                tracing::warn!(error = %e, "bad UWB line");
                            }
                        }
                    }
                }
            }
        }
    }
}

/// GGA, GNS, RMC and GLL positions joined with the latest true heading (HDT or
/// THS, from a dual-antenna unit or an INS: preferred whenever present);
/// until one has been seen, with the latest course over ground (RMC or
/// VTG) taken while moving (at rest a course is noise; the last one is
/// kept). One pose per fix epoch: a receiver sending GGA and RMC of the same
/// second gives one pose, the second fix counted as `fix_same_epoch`. Fixes
/// pass the [`GnssGates`] first, and a fix dated up to [`STALE_WINDOW_S`]
/// before the last of its type and talker is refused as `stale_fix`.
///
/// Counted apart from refusals (nothing lost): sentence types the pose does
/// not use, by type; the receiver's own "no fix" and "void"
/// (`GGA_no_fix`, `RMC_void`, ...); fixes before any heading
/// (`fix_before_heading`); VTG once a true heading is there (`VTG`).
struct NmeaDecoder {
    framer: NmeaFramer,
    gates: GnssGates,
    heading_deg: Option<f64>,
    /// A true heading has been seen: course over ground no longer sets the heading.
    true_heading: bool,
    /// Host time the heading was last set, ns.
    heading_t_nanos: u64,
    /// UTC time of day of the last fix seen, by sentence type and talker.
    last_fix_time_s: BTreeMap<(usize, Option<nmea::Talker>), f64>,
    /// UTC time of day of the last fix that made a pose, and its type and talker.
    last_pose: Option<(f64, (usize, Option<nmea::Talker>))>,
    /// The fixes of the chunk being decoded: where in `out`, their UTC time.
    batch: Vec<(usize, Option<f64>)>,
    /// Host time given to the last fix, ns.
    last_fix_t_nanos: Option<u64>,
    /// The newest GST error estimate: its UTC time, the host time it came,
    /// and its per-axis sigma, metres.
    gst: Option<(Option<f64>, u64, f64)>,
}

/// How far (UTC, or host time where a sentence has no UTC time) a GST error
/// estimate may be from a fix and still be carried on its pose: a receiver
/// sends its GST just before or after the fix of its epoch, and its error
/// changes slowly from one epoch to the next.
pub const MAX_GST_SPAN_S: f64 = 1.5;

/// The most a fix that came in a chunk with later ones is dated back.
const MAX_BACKDATE_NANOS: u64 = 2_000_000_000;

/// The slowest speed over ground, knots, at which a course sets the heading
/// (about 0.5 m/s: below it a receiver's course is noise). A course without
/// a speed is taken.
pub const MIN_COURSE_SPEED_KNOTS: f64 = 1.0;

/// What the gates and the epoch logic read of a position sentence.
#[derive(Debug, Clone, Copy)]
struct FixOf {
    /// Its type, as an index.
    kind: usize,
    /// UTC time of day, seconds.
    time: Option<f64>,
    /// Its quality, where the sentence says one.
    quality: Option<nmea::FixQuality>,
    /// The age of its differential corrections, seconds.
    age: Option<f64>,
}

fn fix_of(sentence: &nmea::Sentence) -> Option<FixOf> {
    let (kind, time, quality, age) = match sentence {
        nmea::Sentence::Gga(g) => (0, g.fix.utc_time_of_day_secs, Some(g.quality), g.correction_age_s),
        nmea::Sentence::Gns(g) => (1, g.fix.utc_time_of_day_secs, Some(g.quality), g.correction_age_s),
        nmea::Sentence::Rmc(r) => (2, r.fix.utc_time_of_day_secs, None, None),
        nmea::Sentence::Gll(fix) => (3, fix.utc_time_of_day_secs, None, None),
        _ => return None,
    };
    Some(FixOf { kind, time, quality, age })
}

/// How far UTC time of day `now_s` is at or before `last_s`, seconds
/// (`None`: after it, later the same day or early next day after a late
/// one, midnight passed).
fn back_s(now_s: f64, last_s: f64) -> Option<f64> {
    let d = last_s - now_s;
    (0.0..43_200.0).contains(&d).then_some(d)
}

/// How far back a fix may be dated from the last of its type and talker and
/// still be refused as `stale_fix` (an old solution sent again, out of
/// order); further back is a new session, taken. The fix that made the last
/// pose, sent again, is a repeat, counted as `fix_repeated`: nothing new,
/// nothing lost.
pub const STALE_WINDOW_S: f64 = 10.0;

/// What a fix that passed its gates makes.
enum Fate {
    /// A pose.
    Pose,
    /// Nothing: its epoch already has its pose.
    SameEpoch,
    /// Nothing: the same fix again.
    Repeated,
}

/// The sentence type of a refused sentence's text (`GGA` of `$GPGGA,...`).
fn type_of(line: &str) -> &str {
    line.get(3..6).filter(|t| t.bytes().all(|b| b.is_ascii_uppercase())).unwrap_or("NMEA")
}

impl NmeaDecoder {
    fn new(gates: GnssGates) -> Self {
        Self {
            framer: NmeaFramer::new(),
            gates,
            heading_deg: None,
            true_heading: false,
            heading_t_nanos: 0,
            last_fix_time_s: BTreeMap::new(),
            last_pose: None,
            batch: Vec::new(),
            last_fix_t_nanos: None,
            gst: None,
        }
    }

    /// Fixes that arrived in one chunk (a port read late, a USB adapter's
    /// latency timer) would all carry the chunk's host time: each but the
    /// last is dated back by its UTC time's distance from the last one's
    /// (at most [`MAX_BACKDATE_NANOS`], never to or before the fix before),
    /// so that the poses keep their spacing.
    fn date_batch(&mut self, t_nanos: u64, out: &mut [Event]) {
        let Some(&(_, Some(last_utc))) = self.batch.last() else {
            self.batch.clear();
            return;
        };
        let mut floor = self.last_fix_t_nanos;
        for &(at, utc) in &self.batch {
            let back = utc.map_or(0, |u| {
                let d = (last_utc - u).rem_euclid(86_400.0);
                ((d * 1e9).round() as u64).min(MAX_BACKDATE_NANOS)
            });
            let t =
                floor.map_or(t_nanos - back.min(t_nanos), |f| (t_nanos - back.min(t_nanos)).max(f + 1)).min(t_nanos);
            if let Some(Event::Pose { t_nanos: pose_t, .. }) = out.get_mut(at) {
                *pose_t = t;
            }
            floor = Some(t);
        }
        self.last_fix_t_nanos = floor;
        self.batch.clear();
    }

    /// A fix's fate by its gates and its time: `Err(refusal)`, or what to do with it.
    fn judge_fix(&mut self, sentence: &nmea::Sentence) -> Result<Fate, &'static str> {
        let Some(FixOf { kind, time, quality, age }) = fix_of(sentence) else { return Ok(Fate::SameEpoch) };
        if quality.is_some_and(|q| !self.gates.fix_qualities.contains(&q)) {
            return Err("fix_quality");
        }
        // Only an RTK solution drifts on old corrections while it still says RTK;
        // a code-differential one (SBAS, DGPS) degrades gently, and lives on ages of 10-60 s.
        let rtk = matches!(quality, Some(nmea::FixQuality::RtkFixed | nmea::FixQuality::RtkFloat));
        if rtk && age.is_some_and(|a| a > self.gates.max_correction_age_s) {
            return Err("stale_corrections");
        }
        let Some(now) = time else { return Ok(Fate::Pose) };
        let key = (kind, sentence.talker());
        if let Some(&last) = self.last_fix_time_s.get(&key) {
            match back_s(now, last) {
                Some(d) if d > 0.0 && d < STALE_WINDOW_S => return Err("stale_fix"),
                Some(d) if d >= STALE_WINDOW_S => {
                    // Far back: a new session (a receiver restarted, a capture resumed).
                    tracing::info!(now_s = now, last_s = last, "GNSS fix time went back: a new session");
                    self.last_fix_time_s.clear();
                    self.last_pose = None;
                }
                _ => {}
            }
        }
        self.last_fix_time_s.insert(key, now);
        match self.last_pose.and_then(|(last, by)| back_s(now, last).map(|d| (d, by))) {
            Some((d, by)) if d == 0.0 && by == key => Ok(Fate::Repeated),
            Some((d, _)) if d < STALE_WINDOW_S => Ok(Fate::SameEpoch),
            _ => Ok(Fate::Pose),
        }
    }

    fn sentence(&mut self, text: &str, t_nanos: u64, out: &mut Vec<Event>, tally: &mut Tally) {
        let sentence = match nmea::parse_sentence(text) {
            Ok(s) => s,
            Err(e) if e.kind.is_receiver_status() => {
                let kind = format!("{}_{}", type_of(&e.line), e.kind.reason());
                if tally.ignore(&kind) {
                    tracing::info!(%kind, sentence = %e.line, "the receiver reports no valid fix (counted, not refused)");
                }
                return;
            }
            Err(e) => {
                if tally.refuse(e.kind.reason()) {
                    tracing::warn!(reason = e.kind.reason(), error = %e, "NMEA sentence refused (logged: the first ten of a reason, then the 100th, 1000th, ...)");
                }
                return;
            }
        };
        match sentence {
            nmea::Sentence::Ignored(kind) => {
                let _ = tally.ignore(kind);
                return;
            }
            nmea::Sentence::Ths(ths)
                if matches!(ths.mode, nmea::HeadingMode::Manual | nmea::HeadingMode::Simulator) =>
            {
                if tally.refuse("heading_mode") {
                    tracing::warn!(sentence = text, "THS heading refused: typed in by hand or simulated");
                }
                return;
            }
            nmea::Sentence::Hdt(_) | nmea::Sentence::Ths(_) => {
                self.heading_deg = sentence.heading_deg();
                self.heading_t_nanos = t_nanos;
                self.true_heading = true;
                return;
            }
            nmea::Sentence::Vtg(_) if self.true_heading => {
                let _ = tally.ignore("VTG");
                return;
            }
            nmea::Sentence::Gst(gst) => {
                self.gst = Some((gst.utc_time_of_day_secs, t_nanos, gst.horizontal_sigma_m()));
                return;
            }
            _ => {}
        }
        let speed = match sentence {
            nmea::Sentence::Rmc(r) => r.speed_knots,
            nmea::Sentence::Vtg(v) => v.speed_knots,
            _ => None,
        };
        if let (Some(course), false) = (sentence.heading_deg(), self.true_heading)
            && speed.is_none_or(|v| v >= MIN_COURSE_SPEED_KNOTS)
        {
            self.heading_deg = Some(course);
            self.heading_t_nanos = t_nanos;
        }
        let Some((lat_deg, lon_deg)) = sentence.position_deg() else { return };
        match self.judge_fix(&sentence) {
            Err(reason) => {
                if tally.refuse(reason) {
                    tracing::warn!(reason, sentence = text, "GNSS fix refused");
                }
                return;
            }
            Ok(Fate::SameEpoch) => {
                let _ = tally.ignore("fix_same_epoch");
                return;
            }
            Ok(Fate::Repeated) => {
                let _ = tally.ignore("fix_repeated");
                return;
            }
            Ok(Fate::Pose) => {}
        }
        let Some(heading_deg) = self.heading_deg else {
            let _ = tally.ignore("fix_before_heading");
            return;
        };
        // A course is kept at rest: only a true heading ages.
        if self.true_heading && t_nanos.saturating_sub(self.heading_t_nanos) > MAX_HEADING_AGE_NANOS {
            if tally.refuse("stale_heading") {
                tracing::warn!(
                    age_ms = t_nanos.saturating_sub(self.heading_t_nanos) / 1_000_000,
                    sentence = text,
                    "fix refused: its true heading is older than a second"
                );
            }
            return;
        }
        let fix = fix_of(&sentence);
        if let Some(FixOf { kind, time: Some(t), .. }) = fix {
            self.last_pose = Some((t, (kind, sentence.talker())));
        }
        let fix_time = fix.and_then(|f| f.time);
        let sigma_m = self.gst.and_then(|(gst_time, gst_t_nanos, sigma)| {
            let span_s = match (fix_time, gst_time) {
                (Some(a), Some(b)) => {
                    let d = (a - b).rem_euclid(86_400.0);
                    d.min(86_400.0 - d)
                }
                _ => t_nanos.abs_diff(gst_t_nanos) as f64 / 1e9,
            };
            (span_s <= MAX_GST_SPAN_S).then_some(sigma)
        });
        self.batch.push((out.len(), fix_time));
        out.push(Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m });
    }
}

/// How old (host time) the true heading joined to a fix may be: an RTK/INS
/// unit sends HDT or THS with every fix; one whose heading stopped a second
/// ago while its fixes go on would give every pose a stale heading, and the
/// lever arm would put the tag on the wrong side of the antenna.
pub const MAX_HEADING_AGE_NANOS: u64 = 1_000_000_000;

impl Decoder for NmeaDecoder {
    fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &mut Tally) {
        let mut framer = std::mem::take(&mut self.framer);
        framer.push(bytes, |framed| match framed {
            Framed::Sentence(text) => self.sentence(text, t_nanos, out, tally),
            Framed::Junk(bytes) => {
                if tally.refuse("nmea_junk") {
                    tracing::warn!(%bytes, "bytes between NMEA sentences refused");
                }
            }
            Framed::Truncated(bytes) | Framed::TooLong(bytes) => {
                if tally.refuse("nmea_malformed") {
                    tracing::warn!(%bytes, "NMEA sentence cut off or too long, refused");
                }
            }
        });
        self.framer = framer;
        self.date_batch(t_nanos, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `body` as a sentence with its checksum.
    fn sentence(body: &str) -> String {
        let sum = body.bytes().fold(0u8, |a, b| a ^ b);
        format!("${body}*{sum:02X}\r\n")
    }

    /// An RMC fix `k` seconds after noon.
    fn rmc_at(k: u32, course: &str) -> String {
        sentence(&format!("GNRMC,1200{k:02}.00,A,4807.038,N,01131.000,E,10.0,{course},230394,,,A"))
    }

    /// A GGA fix at `time` (hhmmss.ss) with `quality` and corrections `age` seconds old.
    fn gga(time: &str, quality: u8, age: &str) -> String {
        sentence(&format!("GNGGA,{time},4807.038,N,01131.000,E,{quality},12,0.8,500.0,M,46.9,M,{age},0001"))
    }

    /// The poses and refusals of `lines`, each a second after the last (an HDT first).
    fn decode(gates: GnssGates, lines: &[String]) -> (usize, BTreeMap<String, u64>) {
        let mut d = NmeaDecoder::new(gates);
        let mut tally = Tally::default();
        let mut out = Vec::new();
        for (k, l) in lines.iter().enumerate() {
            let t = k as u64 * 1_000_000_000;
            d.feed(sentence("GNHDT,90.0,T").as_bytes(), t, &mut out, &mut tally);
            d.feed(l.as_bytes(), t, &mut out, &mut tally);
        }
        let tally = tally.refused.clone();
        (out.len(), tally)
    }

    fn headings(decoder: &mut NmeaDecoder, lines: &[String]) -> Vec<f64> {
        let mut tally = Tally::default();
        let mut out = Vec::new();
        for l in lines {
            decoder.feed(l.as_bytes(), 0, &mut out, &mut tally);
        }
        out.iter()
            .filter_map(|e| match e {
                Event::Pose { heading_deg, .. } => Some(*heading_deg),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_fix_whose_true_heading_stopped_a_second_ago_is_refused() {
        let mut d = NmeaDecoder::new(GnssGates::default());
        let mut tally = Tally::default();
        let mut out = Vec::new();
        d.feed(sentence("GNHDT,90.0,T").as_bytes(), 0, &mut out, &mut tally);
        d.feed(gga("120000.50", 4, "").as_bytes(), 500_000_000, &mut out, &mut tally);
        d.feed(gga("120001.50", 4, "").as_bytes(), 1_500_000_000, &mut out, &mut tally);
        assert_eq!(out.len(), 1, "the fix 1.5 s after the last heading is refused: {out:?}");
        assert_eq!(tally.refused.get("stale_heading").copied(), Some(1));
        d.feed(sentence("GNHDT,91.0,T").as_bytes(), 1_600_000_000, &mut out, &mut tally);
        d.feed(gga("120001.70", 4, "").as_bytes(), 1_700_000_000, &mut out, &mut tally);
        assert_eq!(out.len(), 2, "a fresh heading takes fixes again");
    }

    #[test]
    fn an_rmc_only_receiver_s_heading_follows_its_course() {
        let mut d = NmeaDecoder::new(GnssGates::default());
        // A course at every fix, then one at rest (no course): the last is kept.
        let got = headings(&mut d, &[rmc_at(0, "0.0"), rmc_at(1, "90.0"), rmc_at(2, "350.0"), rmc_at(3, "")]);
        assert_eq!(got, [0.0, 90.0, 350.0, 350.0]);
    }

    #[test]
    fn a_true_heading_outranks_the_course_over_ground() {
        let mut d = NmeaDecoder::new(GnssGates::default());
        let got = headings(&mut d, &[rmc_at(0, "10.0"), sentence("GNHDT,123.4,T"), rmc_at(1, "200.0")]);
        assert_eq!(got, [10.0, 123.4], "after an HDT, RMC's course no longer sets the heading");
    }

    #[test]
    fn fixes_of_a_quality_not_listed_are_refused() {
        let lines =
            [gga("120000.00", 4, "1.0"), gga("120001.00", 7, ""), gga("120002.00", 8, ""), gga("120003.00", 5, "")];
        let (poses, tally) = decode(GnssGates::default(), &lines);
        assert_eq!(
            (poses, tally.get("fix_quality").copied()),
            (2, Some(2)),
            "manual and simulation refused: {tally:?}"
        );
        let rtk_only = GnssGates { fix_qualities: vec![nmea::FixQuality::RtkFixed], ..GnssGates::default() };
        let (poses, tally) = decode(rtk_only, &lines);
        assert_eq!((poses, tally.get("fix_quality").copied()), (1, Some(3)), "{tally:?}");
    }

    #[test]
    fn a_fix_from_old_corrections_is_refused() {
        let lines = [gga("120000.00", 4, "2.0"), gga("120001.00", 5, "10.5"), gga("120002.00", 1, "")];
        let (poses, tally) = decode(GnssGates::default(), &lines);
        assert_eq!((poses, tally.get("stale_corrections").copied()), (2, Some(1)), "{tally:?}");
    }

    #[test]
    fn a_slightly_earlier_fix_is_refused_and_a_repeat_or_midnight_is_not() {
        let lines = [
            gga("120000.00", 4, ""),
            gga("120000.00", 4, ""),
            gga("115959.00", 4, ""),
            gga("120001.00", 4, ""),
            gga("235959.50", 4, ""),
            gga("000000.50", 4, ""),
        ];
        let (poses, tally) = decode(GnssGates::default(), &lines);
        assert_eq!((poses, tally.get("stale_fix").copied()), (4, Some(1)), "the repeat is not refused: {tally:?}");
        // A time an hour back is a new session (a receiver restarted): taken.
        let (poses, tally) = decode(GnssGates::default(), &[gga("120000.00", 4, ""), gga("110000.00", 4, "")]);
        assert_eq!((poses, tally.get("stale_fix")), (2, None));
    }

    /// What a decoder made of a stream: its poses (latitude, heading), refusals and what it ignored.
    type Decoded = (Vec<(f64, f64)>, BTreeMap<String, u64>, BTreeMap<String, u64>);

    /// The poses of `stream` fed in one go, and what was refused and ignored.
    fn run(stream: &str) -> Decoded {
        let mut d = NmeaDecoder::new(GnssGates::default());
        let mut tally = Tally::default();
        let mut out = Vec::new();
        for (k, line) in stream.lines().enumerate() {
            d.feed(format!("{line}\r\n").as_bytes(), k as u64 * 100_000_000, &mut out, &mut tally);
        }
        let poses = out
            .iter()
            .filter_map(|e| match e {
                Event::Pose { lat_deg, heading_deg, .. } => Some((*lat_deg, *heading_deg)),
                _ => None,
            })
            .collect();
        let t = tally.clone();
        (poses, t.refused, t.ignored)
    }

    /// The sigma each pose of `stream` carries.
    fn sigmas(stream: &str) -> Vec<Option<f64>> {
        let mut d = NmeaDecoder::new(GnssGates::default());
        let (mut tally, mut out) = (Tally::default(), Vec::new());
        for (k, line) in stream.lines().enumerate() {
            d.feed(format!("{line}\r\n").as_bytes(), k as u64 * 100_000_000, &mut out, &mut tally);
        }
        out.iter().filter_map(|e| if let Event::Pose { sigma_m, .. } = e { Some(*sigma_m) } else { None }).collect()
    }

    #[test]
    fn a_fix_carries_the_error_its_receiver_gives_in_gst() {
        let gst =
            |time: &str, lat: &str, lon: &str| sentence(&format!("GPGST,{time},1.2,0.05,0.03,10.0,{lat},{lon},0.1"));
        let stream = [
            sentence("GPHDT,90.0,T"),
            // Before its fix, in the same epoch: carried.
            gst("120000.00", "0.030", "0.040"),
            gga("120000.00", 4, ""),
            // A second later, the last one still stands in.
            gga("120001.00", 4, ""),
            // No error estimate for three seconds: none carried.
            gga("120004.00", 4, ""),
            // A receiver without a fix sends its GST empty: ignored, and the old one is not taken.
            gst("120005.00", "", ""),
            gga("120005.50", 4, ""),
        ]
        .concat();
        let got = sigmas(&stream);
        let rms = ((0.03f64 * 0.03 + 0.04 * 0.04) / 2.0).sqrt();
        assert_eq!(got, [Some(rms), Some(rms), None, None], "{got:?}");
        let (_, refused, ignored) = run(&stream);
        assert!(refused.is_empty(), "{refused:?}");
        assert_eq!(ignored.get("GST_void"), Some(&1), "{ignored:?}");
    }

    #[test]
    fn one_pose_per_epoch_and_what_is_not_used_is_ignored_not_refused() {
        let stream = [
            sentence("GPGGA,120000.00,,,,,0,00,99.9,,,,,,"),
            sentence("GPRMC,120000.00,V,,,,,,,230394,,,N"),
            sentence("GPGSV,3,1,11,03,03,111,00"),
            sentence("GPGSA,A,3,,,,,,,,,,,,,2.4,,"),
            sentence("GPGGA,120001.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
            rmc_at(1, "45.0"),
            sentence("GPTXT,01,01,02,ANTSTATUS=OK"),
            sentence("GPGGA,120002.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
            rmc_at(2, "46.0"),
        ]
        .concat();
        let (poses, refused, ignored) = run(&stream);
        // 12:00:01's GGA came before any heading; its RMC made the pose; 12:00:02's GGA
        // made its pose with 12:00:01's course and the RMC of the same second merged.
        assert_eq!(poses.iter().map(|p| p.1).collect::<Vec<_>>(), [45.0, 45.0], "{poses:?}");
        assert!(refused.is_empty(), "{refused:?}");
        let want: BTreeMap<String, u64> = [
            ("GGA_no_fix", 1),
            ("RMC_void", 1),
            ("GSV", 1),
            ("GSA", 1),
            ("TXT", 1),
            ("fix_before_heading", 1),
            ("fix_same_epoch", 1),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        assert_eq!(ignored, want);
    }

    #[test]
    fn a_gns_and_vtg_receiver_gives_poses_while_moving() {
        // ericsson-gru04's shape: GNS fixes, VTG courses (the first at rest: no course).
        let vtg = |course: &str, knots: &str| sentence(&format!("GPVTG,{course},T,,M,{knots},N,,K,A"));
        let gns = |t: &str| sentence(&format!("GNGNS,{t},4807.038,N,01131.000,E,AAN,10,0.9,545.4,46.9,,"));
        let stream = [
            vtg("10.0", "0.2"),
            gns("120000.00"),
            vtg("30.0", "12.0"),
            gns("120001.00"),
            vtg("31.0", "12.0"),
            gns("120002.00"),
        ]
        .concat();
        let (poses, refused, ignored) = run(&stream);
        assert_eq!(poses.iter().map(|p| p.1).collect::<Vec<_>>(), [30.0, 31.0], "the course at rest is not taken");
        assert!(refused.is_empty(), "{refused:?}");
        assert_eq!(ignored.get("fix_before_heading"), Some(&1));
    }

    #[test]
    fn an_ins_heading_is_preferred_over_the_course() {
        let stream = [
            rmc_at(0, "10.0"),
            sentence("INTHS,123.5,A"),
            rmc_at(1, "200.0"),
            sentence("GPVTG,201.0,T,,M,12.0,N,,K,A"),
            sentence("INTHS,124.0,E"),
            rmc_at(2, "202.0"),
            sentence("INTHS,125.0,V"),
            sentence("INTHS,126.0,S"),
        ]
        .concat();
        let (poses, refused, ignored) = run(&stream);
        assert_eq!(poses.iter().map(|p| p.1).collect::<Vec<_>>(), [10.0, 123.5, 124.0]);
        assert_eq!(ignored.get("VTG"), Some(&1), "VTG is not needed once a true heading is there");
        assert_eq!(ignored.get("THS_void"), Some(&1));
        assert_eq!(refused.get("heading_mode"), Some(&1), "a simulated heading is refused: {refused:?}");
    }

    #[test]
    fn refusals_are_counted_by_reason() {
        let good = gga("120000.00", 1, "");
        let stream = [
            good.replace('*', ",*"),
            good.replace("4807", "4808"),
            sentence("GPGGA,120000.00,4807.038,N"),
            sentence("ZZGGA,120000.00,4807.038,N"),
            "\u{1}\u{2}junk".to_string() + &sentence("GNHDT,90.0,T"),
        ]
        .concat();
        let (_, refused, _) = run(&stream);
        let want: BTreeMap<String, u64> =
            [("nmea_checksum", 2), ("nmea_malformed", 1), ("nmea_unsupported", 1), ("nmea_junk", 1)]
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect();
        assert_eq!(refused, want);
    }

    #[test]
    fn gates_that_take_nothing_are_refused_by_name() {
        let none = GnssGates { fix_qualities: vec![], ..GnssGates::default() };
        assert!(none.check().unwrap_err().to_string().contains("fix_qualities"));
        let age = GnssGates { max_correction_age_s: f64::NAN, ..GnssGates::default() };
        assert!(age.check().unwrap_err().to_string().contains("max_correction_age_s"));
    }

    #[test]
    fn fixes_read_in_one_chunk_keep_their_spacing() {
        let mut d = NmeaDecoder::new(GnssGates::default());
        let mut tally = Tally::default();
        let mut out = Vec::new();
        let fix = |t: &str| format!("{}{}", sentence("GNHDT,90.0,T"), gga(t, 4, ""));
        d.feed(fix("120000.00").as_bytes(), 10_000_000_000, &mut out, &mut tally);
        // Three fixes 0.1 s apart, read together half a second later.
        let chunk = [fix("120000.10"), fix("120000.20"), fix("120000.30")].concat();
        d.feed(chunk.as_bytes(), 10_500_000_000, &mut out, &mut tally);
        let times: Vec<u64> = out
            .iter()
            .filter_map(|e| match e {
                Event::Pose { t_nanos, .. } => Some(*t_nanos),
                _ => None,
            })
            .collect();
        assert_eq!(times, [10_000_000_000, 10_300_000_000, 10_400_000_000, 10_500_000_000]);
        // Dated back never to or before the fix before.
        d.feed([fix("120005.00"), fix("120005.10")].concat().as_bytes(), 10_500_000_100, &mut out, &mut tally);
        let last: Vec<u64> = out
            .iter()
            .rev()
            .take(2)
            .filter_map(|e| match e {
                Event::Pose { t_nanos, .. } => Some(*t_nanos),
                _ => None,
            })
            .collect();
        assert_eq!(last, [10_500_000_100, 10_500_000_001]);
    }
}
