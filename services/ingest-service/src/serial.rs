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

pub use device_parsers::decode::{
    Decoder, GatesError, GnssGates, MAX_GST_SPAN_S, MAX_HEADING_AGE_NANOS, MIN_COURSE_SPEED_KNOTS, PortDecoder,
    STALE_WINDOW_S, Tally, UwbFormat,
};
use device_parsers::decode::{nmea_decoder, uwb_decoder};

use crate::IngestError;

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

/// What the readers counted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PortCounts {
    /// Input refused (lost to the map), by reason.
    pub refused: BTreeMap<String, u64>,
    /// Input understood and not used, by kind (`GSV`, `GGA_no_fix`, ...).
    pub ignored: BTreeMap<String, u64>,
    /// The ports' own counters: `port_wait_ms` (a device not there yet at
    /// start, waited for), `port_outage_ms` (a port that failed mid-run, until it
    /// came back or the others stopped).
    pub counters: BTreeMap<String, u64>,
}

#[derive(Debug, Default)]
struct Shared {
    /// What the decoders counted of the bytes.
    decoded: Tally,
    /// What the ports themselves lost (`port_outage`): refusals, and their counters.
    ports: PortCounts,
    /// Ports down since a failure, by path: an outage still open.
    down_since: BTreeMap<PathBuf, Instant>,
    /// Ports never opened yet.
    never_opened: BTreeMap<PathBuf, Instant>,
}

type Shares = Arc<Mutex<Shared>>;

/// How long another port must have gone on after one failed for the failure
/// to be an outage rather than the end of the capture (every port stops together).
const OUTAGE_MIN: Duration = Duration::from_secs(1);

fn millis(d: Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}

/// The running readers.
#[derive(Debug)]
pub struct SerialSource {
    events: Receiver<Event>,
    rejected: Shares,
    last_byte: Arc<Mutex<Instant>>,
    idle_timeout: Option<Duration>,
    finished: bool,
}

impl SerialSource {
    /// Start a reader thread per port. A port that cannot be opened yet is
    /// retried every second (a device plugged in later still joins).
    pub fn open(config: &SerialConfig) -> Result<Self, IngestError> {
        config.gnss.check()?;
        if let Some(s) = config.idle_timeout_s
            && !(s.is_finite() && (0.001..=86_400.0).contains(&s))
        {
            return Err(IngestError::Setting(format!(
                "serial idle_timeout_s = {s} must be a number of seconds from 0.001 to 86400"
            )));
        }
        let (tx, events) = sync_channel(4096);
        let rejected: Shares = Arc::default();
        let last_byte = Arc::new(Mutex::new(Instant::now()));
        let uwb_format = config.uwb_format;
        spawn_reader(config.uwb.clone(), tx.clone(), rejected.clone(), last_byte.clone(), move || {
            uwb_decoder(uwb_format)
        });
        if let Some(port) = &config.nmea {
            let gates = config.gnss.clone();
            spawn_reader(port.clone(), tx, rejected.clone(), last_byte.clone(), move || nmea_decoder(gates.clone()));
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

    /// Everything counted so far. An outage still open counts up to the
    /// last byte any port gave, if that came [`OUTAGE_MIN`] after it began;
    /// a port never opened is refused as `port_never_opened`.
    pub fn counts(&self) -> PortCounts {
        let Ok(t) = self.rejected.lock() else { return PortCounts::default() };
        let mut counts = t.ports.clone();
        counts.ignored = t.decoded.ignored.clone();
        for (reason, n) in &t.decoded.refused {
            *counts.refused.entry(reason.clone()).or_default() += n;
        }
        let last = self.last_byte.lock().map(|l| *l).ok();
        for since in t.down_since.values() {
            if let Some(gone_on) = last.and_then(|l| l.checked_duration_since(*since)).filter(|d| *d >= OUTAGE_MIN) {
                *counts.refused.entry("port_outage".into()).or_default() += 1;
                *counts.counters.entry("port_outage_ms".into()).or_default() += millis(gone_on);
            }
        }
        for since in t.never_opened.values() {
            *counts.refused.entry("port_never_opened".into()).or_default() += 1;
            *counts.counters.entry("port_wait_ms".into()).or_default() += millis(since.elapsed());
        }
        counts
    }
}

fn spawn_reader(
    port: PortConfig,
    tx: SyncSender<Event>,
    tally: Shares,
    last_byte: Arc<Mutex<Instant>>,
    make: impl Fn() -> Box<dyn Decoder> + Send + 'static,
) {
    let started = Instant::now();
    if let Ok(mut t) = tally.lock() {
        t.never_opened.insert(port.path.clone(), started);
    }
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        let mut events = Vec::with_capacity(64);
        let mut ever_open = false;
        let mut waits = 0u64;
        loop {
            let mut device = match serialport::new(port.path.to_string_lossy(), port.baud)
                .timeout(Duration::from_millis(100))
                .open()
            {
                Ok(d) => d,
                Err(e) => {
                    // Not there yet (plugged in later, a pty made after the start), or
                    // gone after a failure: waited for, and counted as time, not as input.
                    waits += 1;
                    if runtime::worth_logging(waits) {
                        tracing::warn!(port = %port.path.display(), error = %e, tries = waits, "cannot open the port; retrying every second");
                    }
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
            if let Ok(mut t) = tally.lock() {
                if !ever_open {
                    t.never_opened.remove(&port.path);
                    let waited = millis(started.elapsed());
                    *t.ports.counters.entry("port_wait_ms".into()).or_default() += waited;
                } else if let Some(since) = t.down_since.remove(&port.path) {
                    *t.ports.refused.entry("port_outage".into()).or_default() += 1;
                    *t.ports.counters.entry("port_outage_ms".into()).or_default() += millis(since.elapsed());
                }
            }
            ever_open = true;
            waits = 0;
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
                        if let Ok(mut t) = tally.lock() {
                            decoder.feed(&buf[..n], t_nanos, &mut events, &mut t.decoded);
                        }
                        for e in events.drain(..) {
                            if tx.send(e).is_err() {
                                return;
                            }
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(e) => {
                        tracing::error!(port = %port.path.display(), error = %e, "port failed; reopening");
                        if let Ok(mut t) = tally.lock() {
                            t.down_since.insert(port.path.clone(), Instant::now());
                        }
                        std::thread::sleep(Duration::from_secs(1));
                        break;
                    }
                }
            }
        }
    });
}
