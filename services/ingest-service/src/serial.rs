//! Live devices: a UWB module and an RTK/INS unit on serial ports (real
//! ones or pseudo-terminals), each read by its own thread, parsed, stamped
//! with the host's clock on arrival and handed to the service in arrival
//! order. A port that fails is reported and reopened; malformed input is
//! counted and logged with its bytes, and the stream goes on.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use formats::eventlog::Event;
use serde::{Deserialize, Serialize};

use crate::parse::nodeframe::NodeFrameDecoder;
use crate::parse::{LineDecoder, Reading, csv, lec, nmea};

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

/// One serial port.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PortConfig {
    /// Device path (`/dev/ttyUSB0`, a pty's slave).
    pub path: PathBuf,
    /// Baud rate (ignored by pseudo-terminals).
    #[serde(default = "default_baud")]
    pub baud: u32,
}

fn default_baud() -> u32 {
    115_200
}

/// The live devices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialConfig {
    /// The UWB module.
    pub uwb: PortConfig,
    /// Its output format.
    pub uwb_format: UwbFormat,
    /// The RTK/INS unit's NMEA output (GGA or RMC position, HDT or RMC heading).
    pub nmea: Option<PortConfig>,
    /// End the stream after this many seconds without a byte on any port
    /// (a finished capture); default: run until a signal.
    #[serde(default)]
    pub idle_timeout_s: Option<f64>,
    /// Which GNSS fixes are taken.
    #[serde(default)]
    pub gnss: GnssGates,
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
    pub fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            !self.fix_qualities.is_empty(),
            "[ingest.source.gnss] fix_qualities is empty: no fix would be taken"
        );
        anyhow::ensure!(
            self.max_correction_age_s.is_finite() && self.max_correction_age_s > 0.0,
            "[ingest.source.gnss] max_correction_age_s = {}: give seconds above 0",
            self.max_correction_age_s
        );
        Ok(())
    }
}

type Tally = Arc<Mutex<BTreeMap<String, u64>>>;

/// Count one refusal for `reason`; whether to log it ([`runtime::worth_logging`]).
fn count(tally: &Tally, reason: &str) -> bool {
    let Ok(mut t) = tally.lock() else { return true };
    let n = t.entry(reason.to_string()).or_default();
    *n += 1;
    runtime::worth_logging(*n)
}

/// The running readers.
#[derive(Debug)]
pub struct SerialSource {
    events: Receiver<Event>,
    rejected: Tally,
    last_byte: Arc<Mutex<Instant>>,
    idle_timeout: Option<Duration>,
    finished: bool,
}

impl SerialSource {
    /// Start a reader thread per port. A port that cannot be opened yet is
    /// retried every second (a device plugged in later still joins).
    pub fn open(config: &SerialConfig) -> anyhow::Result<Self> {
        config.gnss.check()?;
        if let Some(s) = config.idle_timeout_s {
            anyhow::ensure!(
                s.is_finite() && (0.001..=86_400.0).contains(&s),
                "serial idle_timeout_s = {s} must be a number of seconds from 0.001 to 86400"
            );
        }
        let (tx, events) = sync_channel(4096);
        let rejected: Tally = Arc::default();
        let last_byte = Arc::new(Mutex::new(Instant::now()));
        let uwb_format = config.uwb_format;
        spawn_reader(config.uwb.clone(), tx.clone(), rejected.clone(), last_byte.clone(), move || {
            Box::new(UwbDecoder::new(uwb_format))
        });
        if let Some(port) = &config.nmea {
            let gates = config.gnss.clone();
            spawn_reader(port.clone(), tx, rejected.clone(), last_byte.clone(), move || {
                Box::new(NmeaDecoder::new(gates.clone()))
            });
        }
        Ok(Self {
            events,
            rejected,
            last_byte,
            idle_timeout: config.idle_timeout_s.map(Duration::from_secs_f64),
            finished: false,
        })
    }

    /// The next event, waiting at most `timeout`.
    pub fn next_timeout(&mut self, timeout: Duration) -> Option<Event> {
        match self.events.recv_timeout(timeout) {
            Ok(e) => Some(e),
            Err(RecvTimeoutError::Timeout) => {
                if let (Some(idle), Ok(last)) = (self.idle_timeout, self.last_byte.lock()) {
                    self.finished |= last.elapsed() > idle;
                }
                None
            }
            Err(RecvTimeoutError::Disconnected) => {
                self.finished = true;
                None
            }
        }
    }

    /// The stream has ended (idle timeout).
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// Input refused so far, by reason.
    pub fn rejected(&self) -> BTreeMap<String, u64> {
        self.rejected.lock().map(|t| t.clone()).unwrap_or_default()
    }
}

/// Bytes in, events out; problems counted and logged.
trait Decoder: Send {
    fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &Tally);
}

/// One port's decoding from bytes to events, exactly as its reader thread
/// runs it: for the fuzz targets (`fuzz/`) and tests that feed bytes
/// without a port.
pub struct PortDecoder {
    decoder: Box<dyn Decoder>,
    rejected: Tally,
}

impl std::fmt::Debug for PortDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PortDecoder").field("rejected", &self.rejected()).finish_non_exhaustive()
    }
}

impl PortDecoder {
    /// A UWB module's port sending `format`.
    pub fn uwb(format: UwbFormat) -> Self {
        Self { decoder: Box::new(UwbDecoder::new(format)), rejected: Tally::default() }
    }

    /// An RTK/INS unit's NMEA port, with the default gates.
    pub fn nmea() -> Self {
        Self { decoder: Box::new(NmeaDecoder::new(GnssGates::default())), rejected: Tally::default() }
    }

    /// Decode a chunk of bytes that arrived at host time `t_nanos`, appending
    /// the events it completes to `out`.
    pub fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>) {
        self.decoder.feed(bytes, t_nanos, out, &self.rejected);
    }

    /// Input refused so far, by reason.
    pub fn rejected(&self) -> BTreeMap<String, u64> {
        self.rejected.lock().map(|t| t.clone()).unwrap_or_default()
    }
}

fn spawn_reader(
    port: PortConfig,
    tx: SyncSender<Event>,
    tally: Tally,
    last_byte: Arc<Mutex<Instant>>,
    make: impl Fn() -> Box<dyn Decoder> + Send + 'static,
) {
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        let mut events = Vec::with_capacity(64);
        loop {
            let mut device = match serialport::new(port.path.to_string_lossy(), port.baud)
                .timeout(Duration::from_millis(100))
                .open()
            {
                Ok(d) => d,
                Err(e) => {
                    tracing::warn!(port = %port.path.display(), error = %e, "cannot open the port; retrying in 1 s");
                    count(&tally, "port_open_failed");
                    std::thread::sleep(Duration::from_secs(1));
                    continue;
                }
            };
            // Bytes the kernel held before the port was open are of unknown
            // age: stamped now they would be placed wrong. Only what arrives
            // from here on is read.
            if let Err(e) = device.clear(serialport::ClearBuffer::Input) {
                tracing::warn!(port = %port.path.display(), error = %e, "could not discard the bytes buffered before opening");
            }
            tracing::info!(port = %port.path.display(), "port open");
            let mut decoder = make();
            loop {
                match device.read(&mut buf) {
                    Ok(0) => {}
                    Ok(n) => {
                        if let Ok(mut t) = last_byte.lock() {
                            *t = Instant::now();
                        }
                        let t_nanos = runtime::clock::mono_nanos();
                        decoder.feed(&buf[..n], t_nanos, &mut events, &tally);
                        for e in events.drain(..) {
                            if tx.send(e).is_err() {
                                return;
                            }
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(e) => {
                        tracing::error!(port = %port.path.display(), error = %e, "port failed; reopening");
                        count(&tally, "port_failed");
                        std::thread::sleep(Duration::from_secs(1));
                        break;
                    }
                }
            }
        }
    });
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
    fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &Tally) {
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
                            if count(tally, "bad_uwb_frame") {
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
                            if count(tally, "bad_uwb_line") {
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
                            if count(tally, "bad_uwb_line") {
                                tracing::warn!(error = %e, "bad UWB line");
                            }
                        }
                    }
                }
            }
        }
    }
}

/// GGA/RMC positions joined with the latest HDT heading; until an HDT has
/// been seen, with the latest RMC course over ground (an RMC-only receiver's
/// heading follows the course as the vehicle turns; an RMC without a course,
/// at rest, keeps the last one). Fixes pass the [`GnssGates`] first, and
/// a fix whose UTC time is not after the last fix of its kind (a unit
/// repeating its last solution after it lost it) is refused as
/// `stale_fix`.
struct NmeaDecoder {
    lines: LineDecoder,
    gates: GnssGates,
    heading_deg: Option<f64>,
    /// An HDT has been seen: course over ground no longer sets the heading.
    true_heading: bool,
    /// Host time the heading was last set, ns.
    heading_t_nanos: u64,
    /// UTC time of day of the last GGA and the last RMC fix taken.
    last_fix_time_s: [Option<f64>; 2],
    /// The fixes of the chunk being decoded: where in `out`, their UTC time.
    batch: Vec<(usize, Option<f64>)>,
    /// Host time given to the last fix, ns.
    last_fix_t_nanos: Option<u64>,
}

/// The most a fix that came in a chunk with later ones is dated back.
const MAX_BACKDATE_NANOS: u64 = 2_000_000_000;

/// The UTC time of a fix sentence.
fn fix_time_s(sentence: &nmea::Sentence) -> Option<f64> {
    match sentence {
        nmea::Sentence::Gga(g) => g.utc_time_of_day_secs,
        nmea::Sentence::Rmc(r) => r.utc_time_of_day_secs,
        nmea::Sentence::Hdt(_) => None,
    }
}

/// Whether UTC time of day `now_s` is after `last_s`: later the same day,
/// or early next day after a late one (midnight passed).
fn after_in_day(now_s: f64, last_s: f64) -> bool {
    let d = now_s - last_s;
    !(-43_200.0..=0.0).contains(&d)
}

impl NmeaDecoder {
    fn new(gates: GnssGates) -> Self {
        Self {
            lines: LineDecoder::default(),
            gates,
            heading_deg: None,
            true_heading: false,
            heading_t_nanos: 0,
            last_fix_time_s: [None; 2],
            batch: Vec::new(),
            last_fix_t_nanos: None,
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

    /// The reason a fix is refused, if it is.
    fn refusal(&mut self, sentence: &nmea::Sentence) -> Option<&'static str> {
        let (kind, time) = match sentence {
            nmea::Sentence::Gga(gga) => {
                if !self.gates.fix_qualities.contains(&gga.quality) {
                    return Some("fix_quality");
                }
                if gga.correction_age_s.is_some_and(|a| a > self.gates.max_correction_age_s) {
                    return Some("stale_corrections");
                }
                (0, gga.utc_time_of_day_secs)
            }
            nmea::Sentence::Rmc(rmc) => (1, rmc.utc_time_of_day_secs),
            nmea::Sentence::Hdt(_) => return None,
        };
        if let (Some(now), Some(last)) = (time, self.last_fix_time_s[kind])
            && !after_in_day(now, last)
        {
            return Some("stale_fix");
        }
        if time.is_some() {
            self.last_fix_time_s[kind] = time;
        }
        None
    }
}

/// How old (host time) the heading joined to a fix may be: an RTK/INS unit
/// sends HDT with every fix; one whose heading stopped a second ago while
/// its fixes go on would give every pose a stale heading, and the lever
/// arm would put the tag on the wrong side of the antenna.
pub const MAX_HEADING_AGE_NANOS: u64 = 1_000_000_000;

impl Decoder for NmeaDecoder {
    fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &Tally) {
        self.decode(bytes, t_nanos, out, tally);
        self.date_batch(t_nanos, out);
    }
}

impl NmeaDecoder {
    fn decode(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &Tally) {
        self.lines.push(bytes);
        while let Some(line) = self.lines.next_line() {
            let sentence = match line
                .map_err(|e| e.to_string())
                .and_then(|l| nmea::parse_sentence(l).map_err(|e| e.to_string()))
            {
                Ok(s) => s,
                Err(e) => {
                    if count(tally, "bad_nmea_sentence") {
                        tracing::warn!(error = %e, "NMEA sentence refused");
                    }
                    continue;
                }
            };
            if let (nmea::Sentence::Hdt(_), Some(h)) = (&sentence, sentence.heading_deg()) {
                self.heading_deg = Some(h);
                self.heading_t_nanos = t_nanos;
                self.true_heading = true;
                continue;
            }
            if let (nmea::Sentence::Rmc(_), Some(course), false) =
                (&sentence, sentence.heading_deg(), self.true_heading)
            {
                self.heading_deg = Some(course);
                self.heading_t_nanos = t_nanos;
            }
            let Some((lat_deg, lon_deg)) = sentence.position_deg() else { continue };
            let Some(heading_deg) = self.heading_deg else {
                let _ = count(tally, "pose_without_heading");
                continue;
            };
            // An RMC-only receiver at rest keeps its last course: only a true heading ages.
            if self.true_heading && t_nanos.saturating_sub(self.heading_t_nanos) > MAX_HEADING_AGE_NANOS {
                if count(tally, "stale_heading") {
                    tracing::warn!(
                        age_ms = t_nanos.saturating_sub(self.heading_t_nanos) / 1_000_000,
                        "fix refused: its heading (HDT) is older than a second"
                    );
                }
                continue;
            }
            if let Some(reason) = self.refusal(&sentence) {
                if count(tally, reason) {
                    tracing::warn!(reason, "GNSS fix refused");
                }
                continue;
            }
            self.batch.push((out.len(), fix_time_s(&sentence)));
            out.push(Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg });
        }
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
        let tally = Tally::default();
        let mut out = Vec::new();
        for (k, l) in lines.iter().enumerate() {
            let t = k as u64 * 1_000_000_000;
            d.feed(sentence("GNHDT,90.0,T").as_bytes(), t, &mut out, &tally);
            d.feed(l.as_bytes(), t, &mut out, &tally);
        }
        let tally = tally.lock().map(|t| t.clone()).unwrap_or_default();
        (out.len(), tally)
    }

    fn headings(decoder: &mut NmeaDecoder, lines: &[String]) -> Vec<f64> {
        let tally = Tally::default();
        let mut out = Vec::new();
        for l in lines {
            decoder.feed(l.as_bytes(), 0, &mut out, &tally);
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
        let tally = Tally::default();
        let mut out = Vec::new();
        d.feed(sentence("GNHDT,90.0,T").as_bytes(), 0, &mut out, &tally);
        d.feed(gga("120000.50", 4, "").as_bytes(), 500_000_000, &mut out, &tally);
        d.feed(gga("120001.50", 4, "").as_bytes(), 1_500_000_000, &mut out, &tally);
        assert_eq!(out.len(), 1, "the fix 1.5 s after the last heading is refused: {out:?}");
        assert_eq!(tally.lock().map(|t| t.get("stale_heading").copied()).ok().flatten(), Some(1));
        d.feed(sentence("GNHDT,91.0,T").as_bytes(), 1_600_000_000, &mut out, &tally);
        d.feed(gga("120001.70", 4, "").as_bytes(), 1_700_000_000, &mut out, &tally);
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
    fn a_repeated_or_earlier_fix_is_refused_and_midnight_is_not() {
        let lines = [
            gga("120000.00", 4, ""),
            gga("120000.00", 4, ""),
            gga("115959.00", 4, ""),
            gga("120001.00", 4, ""),
            gga("235959.50", 4, ""),
            gga("000000.50", 4, ""),
        ];
        let (poses, tally) = decode(GnssGates::default(), &lines);
        assert_eq!((poses, tally.get("stale_fix").copied()), (4, Some(2)), "{tally:?}");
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
        let tally = Tally::default();
        let mut out = Vec::new();
        let fix = |t: &str| format!("{}{}", sentence("GNHDT,90.0,T"), gga(t, 4, ""));
        d.feed(fix("120000.00").as_bytes(), 10_000_000_000, &mut out, &tally);
        // Three fixes 0.1 s apart, read together half a second later.
        let chunk = [fix("120000.10"), fix("120000.20"), fix("120000.30")].concat();
        d.feed(chunk.as_bytes(), 10_500_000_000, &mut out, &tally);
        let times: Vec<u64> = out
            .iter()
            .filter_map(|e| match e {
                Event::Pose { t_nanos, .. } => Some(*t_nanos),
                _ => None,
            })
            .collect();
        assert_eq!(times, [10_000_000_000, 10_300_000_000, 10_400_000_000, 10_500_000_000]);
        // Dated back never to or before the fix before.
        d.feed([fix("120005.00"), fix("120005.10")].concat().as_bytes(), 10_500_000_100, &mut out, &tally);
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
