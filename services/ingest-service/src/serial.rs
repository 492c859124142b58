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
            spawn_reader(port.clone(), tx, rejected.clone(), last_byte.clone(), || Box::new(NmeaDecoder::default()));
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

    /// An RTK/INS unit's NMEA port.
    pub fn nmea() -> Self {
        Self { decoder: Box::new(NmeaDecoder::default()), rejected: Tally::default() }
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
/// at rest, keeps the last one).
#[derive(Default)]
struct NmeaDecoder {
    lines: LineDecoder,
    heading_deg: Option<f64>,
    /// An HDT has been seen: course over ground no longer sets the heading.
    true_heading: bool,
    /// Host time the heading was last set, ns.
    heading_t_nanos: u64,
}

/// How old (host time) the heading joined to a fix may be: an RTK/INS unit
/// sends HDT with every fix; one whose heading stopped a second ago while
/// its fixes go on would give every pose a stale heading, and the lever
/// arm would put the tag on the wrong side of the antenna.
pub const MAX_HEADING_AGE_NANOS: u64 = 1_000_000_000;

impl Decoder for NmeaDecoder {
    fn feed(&mut self, bytes: &[u8], t_nanos: u64, out: &mut Vec<Event>, tally: &Tally) {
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

    fn rmc(course: &str) -> String {
        sentence(&format!("GNRMC,120000.00,A,4807.038,N,01131.000,E,10.0,{course},230394,,,A"))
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
        let mut d = NmeaDecoder::default();
        let tally = Tally::default();
        let mut out = Vec::new();
        let gga = sentence("GNGGA,120000.00,4807.038,N,01131.000,E,4,12,0.8,500.0,M,46.9,M,,");
        d.feed(sentence("GNHDT,90.0,T").as_bytes(), 0, &mut out, &tally);
        d.feed(gga.as_bytes(), 500_000_000, &mut out, &tally);
        d.feed(gga.as_bytes(), 1_500_000_000, &mut out, &tally);
        assert_eq!(out.len(), 1, "the fix 1.5 s after the last heading is refused: {out:?}");
        assert_eq!(tally.lock().map(|t| t.get("stale_heading").copied()).ok().flatten(), Some(1));
        d.feed(sentence("GNHDT,91.0,T").as_bytes(), 1_600_000_000, &mut out, &tally);
        d.feed(gga.as_bytes(), 1_700_000_000, &mut out, &tally);
        assert_eq!(out.len(), 2, "a fresh heading takes fixes again");
    }

    #[test]
    fn an_rmc_only_receiver_s_heading_follows_its_course() {
        let mut d = NmeaDecoder::default();
        // A course at every fix, then one at rest (no course): the last is kept.
        let got = headings(&mut d, &[rmc("0.0"), rmc("90.0"), rmc("350.0"), rmc("")]);
        assert_eq!(got, [0.0, 90.0, 350.0, 350.0]);
    }

    #[test]
    fn a_true_heading_outranks_the_course_over_ground() {
        let mut d = NmeaDecoder::default();
        let got = headings(&mut d, &[rmc("10.0"), sentence("GNHDT,123.4,T"), rmc("200.0")]);
        assert_eq!(got, [10.0, 123.4], "after an HDT, RMC's course no longer sets the heading");
    }
}
