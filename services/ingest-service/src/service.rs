//! The ingest service: events from the configured source, checked,
//! recorded and published on the raw topics.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use formats::eventlog::{self, Event};
use ipc_types::{AnchorTruth, PoseEvent, RangeEvent, Stage, labels, topics};
use runtime::rotate::RotatingFile;
use runtime::{Exit, Flow, Metrics, OutputPort, Publisher, Service, ServiceReport, Task, Wake};
use serde::{Deserialize, Serialize};

use crate::IngestError;
use crate::serial::{SerialConfig, SerialSource};
use crate::source::{Replay, event_time};
use device_parsers::gate::{self, Gate, JUMP_CONFIRMATIONS, MAX_TIME_JUMP_NANOS};

/// Where the events come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "kind")]
pub enum SourceConfig {
    /// The built-in field drive.
    Sim {
        /// Simulator seed.
        seed: u64,
        /// Seconds of driving.
        duration_s: f64,
    },
    /// The whole drive past a randomised site of the simulator (one layout id,
    /// its own cones, vehicle, radios and noise).
    Site {
        /// Layout id (held-out test layouts from 1000000).
        layout: u64,
        /// Simulator seed (noise and radio timing).
        seed: u64,
        /// Cones a crew moved before this drive: `[radio id, east m, north m]`
        /// shifts in the drive's frame (`conemap-lab fleet-sim` moves them).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        moved: Vec<(u32, [f64; 2])>,
        /// Every pass driven at this speed, m/s, instead of its drawn one
        /// (`sim_feeder::sites::draw_at_speed`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pass_speed_mps: Option<f64>,
    },
    /// One drive of hours down a road past many randomised held-out sites,
    /// out and back (`sim_feeder::route`): work zones kilometres apart.
    Route {
        /// The first zone's layout id (zone k is layout `first_layout + k`).
        first_layout: u64,
        /// Work zones along the road.
        zones: usize,
        /// Simulator seed (noise and radio timing).
        seed: u64,
        /// Seconds of driving, out and back.
        duration_s: f64,
        /// Share of the zones where the crew moves a cone while the vehicle turns.
        moved_share: f64,
        /// The radios of this layout's zone only: the zone alone, passed as
        /// the route passes it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        alone: Option<u64>,
    },
    /// A recorded raw event log.
    Log {
        /// The log file.
        path: PathBuf,
    },
    /// Live devices on serial ports (or pseudo-terminals).
    Serial(SerialConfig),
}

impl SourceConfig {
    /// The route a [`SourceConfig::Route`] drives, and its seed.
    pub fn route_spec(&self) -> Option<(crate::source::RouteSpec, u64)> {
        match *self {
            Self::Route { first_layout, zones, seed, duration_s, moved_share, alone } => {
                Some((crate::source::RouteSpec { first_layout, zones, duration_s, moved_share, alone }, seed))
            }
            _ => None,
        }
    }
}

impl Default for SourceConfig {
    fn default() -> Self {
        SourceConfig::Sim { seed: 7, duration_s: 60.0 }
    }
}

/// Subscribers to wait for, per topic, before the first event goes out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WaitFor {
    /// On the range topic.
    pub ranges: usize,
    /// On the pose topic.
    pub poses: usize,
    /// On the truth topic.
    pub truth: usize,
}

/// The ingest service's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IngestConfig {
    /// Pipeline instance.
    pub instance: String,
    /// Event source.
    pub source: SourceConfig,
    /// Replay speed against sensor time (1: real time; 0: as fast as the
    /// pipeline takes it). Live serial sources run at their own pace.
    pub speed: f64,
    /// Record every event read to this raw event log.
    pub record: Option<PathBuf>,
    /// The longest range taken, metres (default 200, at most 1000); a
    /// longer one is refused and counted (`bad_range`).
    pub max_range_m: f32,
    /// When the record rotates (`events.1.log`, ... beside it) and how many
    /// closed segments it keeps; a replay of the record reads them all.
    pub record_rotation: runtime::rotate::Rotation,
    /// Subscribers to wait for before publishing.
    pub wait_for: WaitFor,
    /// A range calibration (`conemap calibrate`'s TOML) applied to every
    /// range after it is recorded and checked, before it is published: the
    /// record keeps what the radios said, every stage after ingest sees
    /// calibrated ranges.
    pub calibration: Option<PathBuf>,
    /// What made the run, written after the record's header
    /// ([`formats::eventlog::RunDescription`]).
    pub describe: Option<formats::eventlog::RunDescription>,
    /// Write the service report (JSON) here when stopping.
    pub report: Option<PathBuf>,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self {
            instance: topics::default_instance(),
            source: SourceConfig::default(),
            speed: 1.0,
            record: None,
            record_rotation: runtime::rotate::Rotation::default(),
            max_range_m: gate::DEFAULT_MAX_RANGE_M,
            wait_for: WaitFor::default(),
            calibration: None,
            describe: None,
            report: None,
        }
    }
}

/// The raw topics.
struct Outputs {
    ranges: Publisher<RangeEvent>,
    poses: Publisher<PoseEvent>,
    truth: Publisher<AnchorTruth>,
    last_t_nanos: u64,
}

impl runtime::Outputs for Outputs {
    fn ports(&mut self) -> Vec<&mut dyn OutputPort> {
        vec![&mut self.ranges, &mut self.poses, &mut self.truth]
    }
}

impl Outputs {
    fn publish(&mut self, event: &Event) -> Result<(), runtime::RuntimeError> {
        let received = runtime::clock::mono_nanos();
        if let Some(t_nanos) = event_time(event) {
            self.last_t_nanos = t_nanos;
        }
        let sensed = |header: &mut ipc_types::Header, t_nanos| {
            header.t_sensor_nanos = t_nanos;
            header.stamp_mut(Stage::Ingest).received_mono_nanos = received;
        };
        match *event {
            Event::Range { t_nanos, anchor_id, range_m, labels: l } => self.ranges.send_with(|p| {
                sensed(&mut p.header, t_nanos);
                p.t_nanos = t_nanos;
                p.anchor_id = anchor_id;
                p.range_m = range_m;
                p.labels = match l {
                    None => 0,
                    Some((nlos, burst)) => {
                        labels::KNOWN | if nlos { labels::NLOS } else { 0 } | if burst { labels::BURST } else { 0 }
                    }
                };
            }),
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m } => self.poses.send_with(|p| {
                sensed(&mut p.header, t_nanos);
                p.t_nanos = t_nanos;
                p.lat_deg = lat_deg;
                p.lon_deg = lon_deg;
                p.heading_rad = heading_deg.to_radians();
                p.sigma_m = sigma_m.unwrap_or(0.0);
            }),
            Event::Anchor { anchor_id, lat_deg, lon_deg } => self.truth.send_with(|p| {
                p.header.stamp_mut(Stage::Ingest).received_mono_nanos = received;
                p.anchor_id = anchor_id;
                p.lat_deg = lat_deg;
                p.lon_deg = lon_deg;
            }),
            // The binner takes its frame from its config or the first fix.
            Event::Origin { .. } => Ok(()),
        }
    }
}

/// Where this run's events come from.
enum Feed {
    /// Read ahead, paced in sensor time from the first step.
    Replay { events: Replay, pacer: Pacer },
    /// Live devices, at their own pace.
    Serial(SerialSource),
}

/// A replay's clock: each event due `speed` times faster than its stamp
/// says, from the first. A stamp more than [`MAX_TIME_JUMP_NANOS`] ahead of
/// the newest is not waited for (the gate refuses it: one glitch must not
/// stall the replay for years); [`JUMP_CONFIRMATIONS`] of them in a row are
/// a real gap in the recording, which is cut out of the pacing.
#[derive(Debug)]
struct Pacer {
    speed: f64,
    start: Instant,
    t0_nanos: Option<u64>,
    newest_nanos: u64,
    /// Sensor time cut out of the pacing (confirmed gaps).
    cut_nanos: u64,
    jumped: u32,
}

impl Pacer {
    fn new(speed: f64) -> Self {
        Self { speed, start: Instant::now(), t0_nanos: None, newest_nanos: 0, cut_nanos: 0, jumped: 0 }
    }

    /// How long to wait before the event stamped `t` is due (`None`: now).
    fn wait(&mut self, t: u64) -> Option<Duration> {
        if self.speed <= 0.0 {
            return None;
        }
        let t0 = *self.t0_nanos.get_or_insert(t);
        self.newest_nanos = self.newest_nanos.max(t0);
        if t > self.newest_nanos.saturating_add(MAX_TIME_JUMP_NANOS) {
            self.jumped += 1;
            if self.jumped < JUMP_CONFIRMATIONS {
                return None;
            }
            self.cut_nanos += t - self.newest_nanos;
        }
        self.jumped = 0;
        self.newest_nanos = self.newest_nanos.max(t);
        let sensor_s = t.saturating_sub(t0).saturating_sub(self.cut_nanos) as f64 / 1e9;
        Duration::try_from_secs_f64(sensor_s / self.speed).ok()?.checked_sub(self.start.elapsed())
    }
}

/// What a feed has next.
enum Next {
    /// An event, due now.
    Event(Event),
    /// Nothing yet (a device is quiet).
    Idle,
    /// The source has ended, or a signal cut the wait for the next event short.
    End,
}

impl Feed {
    /// A replay at `speed`.
    fn replay(events: Replay, speed: f64) -> Self {
        Feed::Replay { events, pacer: Pacer::new(speed) }
    }

    /// The next event, once it is due.
    fn next(&mut self) -> Next {
        match self {
            Feed::Replay { events, pacer } => {
                let Some(event) = events.next() else { return Next::End };
                if let Some(ahead) = event_time(&event).and_then(|t| pacer.wait(t))
                    && runtime::sleep_unless_signalled(ahead) == Flow::Stop
                {
                    return Next::End;
                }
                Next::Event(event)
            }
            Feed::Serial(source) => match source.next_timeout(Duration::from_millis(100)) {
                Some(event) => Next::Event(event),
                None if source.finished() => Next::End,
                None => Next::Idle,
            },
        }
    }
}

/// The ingest service's step: the next event read, recorded, checked and published.
struct IngestTask {
    feed: Feed,
    record: Option<RotatingFile>,
    /// The line being recorded (reused).
    line: String,
    gate: Gate,
    malformed_lines: u64,
    read: u64,
    published: u64,
    /// Events of a replayed source skipped at a restart (recorded before it).
    resumed: u64,
    /// What the gate refused among them, by reason.
    resume_refused: std::collections::BTreeMap<&'static str, u64>,
    /// Live sources: a restart, and the sensor time of the last event the
    /// record held then (what the devices sent while it was down is lost).
    live_restart: Option<Option<u64>>,
    /// Sensor time the live stream was not read at a restart, ns.
    live_gap_nanos: Option<u64>,
    /// Events that could not be written to the record (a full disk): the
    /// stream goes on without them in the record, counted.
    record_writes_failed: u64,
    /// The range calibration (none: every range as measured, counted).
    corrector: calibration::Corrector,
}

impl IngestTask {
    /// A restarted ingest whose record already holds `recorded` events of
    /// a replayed source (a log, the simulator: the same events again) goes
    /// on after them: they are read again through the gate, so its state
    /// and its refusals are as before the restart, but neither recorded nor
    /// published again.
    fn resume_after(&mut self, recorded: u64) {
        let Feed::Replay { events, .. } = &mut self.feed else { return };
        let mut skipped = 0;
        while skipped < recorded {
            let Some(event) = events.next() else { break };
            skipped += 1;
            if let Err(refused) = self.gate.check(gate::canonical(event)) {
                *self.resume_refused.entry(refused.reason()).or_default() += 1;
            }
        }
        self.read += skipped;
        self.resumed = skipped;
        tracing::warn!(skipped, "a restart: going on after the events the record holds");
    }

    fn handle(&mut self, event: Event, out: &mut Outputs, metrics: &mut Metrics) -> Result<(), IngestError> {
        self.read += 1;
        let event = gate::canonical(event);
        if let (Some(last), None, Some(t)) = (self.live_restart, self.live_gap_nanos, event_time(&event)) {
            self.live_gap_nanos = Some(last.map_or(0, |last| t.saturating_sub(last)));
        }
        if let Some(w) = self.record.as_mut() {
            // One write per event: a kill leaves every event read before it in the record.
            self.line.clear();
            // Formatting into a String cannot fail.
            let _ = writeln!(self.line, "{event}");
            if let Err(e) = w.write_record(self.line.as_bytes()) {
                self.record_writes_failed += 1;
                if runtime::worth_logging(self.record_writes_failed) {
                    tracing::error!(error = %e, failed = self.record_writes_failed, "event not recorded; the stream goes on");
                }
            }
        }
        match self.gate.check(event) {
            Ok(mut event) => {
                if let Event::Range { anchor_id, range_m, .. } = &mut event {
                    *range_m = self.corrector.correct(*anchor_id, *range_m).0;
                }
                out.publish(&event)?;
                self.published += 1;
            }
            Err(refused) => {
                if runtime::worth_logging(metrics.reject(refused.reason())) {
                    tracing::warn!(%refused, "event refused (logged: the first ten of a reason, then the 100th, 1000th, ...)");
                }
            }
        }
        Ok(())
    }
}

impl Task for IngestTask {
    type Inputs = ();
    type Outputs = Outputs;
    type Error = IngestError;

    fn wake(&self) -> Wake {
        Wake::Continuously
    }

    fn start(&mut self) {
        if let Feed::Replay { pacer, .. } = &mut self.feed {
            pacer.start = Instant::now();
        }
    }

    fn step(&mut self, _: &(), out: &mut Outputs, metrics: &mut Metrics) -> Result<Flow, IngestError> {
        let next = self.feed.next();
        if let Feed::Replay { events, .. } = &mut self.feed {
            for bad in events.take_malformed() {
                self.malformed_lines += 1;
                if runtime::worth_logging(self.malformed_lines) {
                    tracing::warn!(%bad, malformed = self.malformed_lines, "malformed log line");
                }
            }
        }
        match next {
            Next::Event(event) => self.handle(event, out, metrics)?,
            Next::Idle => {}
            Next::End => return Ok(Flow::Stop),
        }
        Ok(Flow::Continue)
    }

    fn flush(&mut self, _: Exit, out: &mut Outputs, _: &mut Metrics) -> Result<u64, IngestError> {
        Ok(out.last_t_nanos)
    }

    fn finish(&mut self, metrics: &mut Metrics) -> Result<(), IngestError> {
        if self.malformed_lines > 0 {
            metrics.reject_n("malformed_log_line", self.malformed_lines);
        }
        if let Feed::Serial(source) = &self.feed {
            let counts = source.counts();
            for (reason, n) in counts.refused {
                metrics.reject_n(&reason, n);
            }
            for (kind, n) in counts.ignored {
                metrics.ignore_n(&kind, n);
            }
            for (name, n) in counts.counters {
                metrics.set(&name, n);
            }
        }
        if let Some(record) = &self.record {
            let counts = record.counts();
            metrics.set("record_rotations", counts.rotations);
            metrics.set("record_segments_deleted", counts.segments_deleted);
            metrics.set("record_bytes_deleted", counts.bytes_deleted);
            metrics.set("record_writes_failed", self.record_writes_failed);
        }
        for (reason, n) in &self.resume_refused {
            metrics.reject_n(reason, *n);
        }
        metrics.set("events_read", self.read);
        metrics.set("events_resumed_after", self.resumed);
        if self.live_restart.is_some() {
            // Counted as lost: the run cannot say what it missed, only that it did.
            metrics.set("live_restarts", 1);
            metrics.set("live_gap_ms", self.live_gap_nanos.unwrap_or(0) / 1_000_000);
        }
        metrics.set("events_published", self.published);
        let anchors = self.corrector.counts();
        metrics.set("anchors_calibrated", anchors.calibrated);
        metrics.set("anchors_on_prior", anchors.on_prior);
        metrics.set("anchors_uncalibrated", anchors.uncalibrated);
        Ok(())
    }
}

/// How many events a record holds, across its segments, and the sensor
/// time of its last timed one.
fn recorded_events(path: &std::path::Path) -> Result<(u64, Option<u64>), IngestError> {
    use std::io::BufRead;
    let mut count = 0;
    let mut last_t = None;
    for segment in runtime::rotate::segments_oldest_first(path) {
        let file = std::fs::File::open(&segment).map_err(formats::IoError::at("reading the record", &segment))?;
        for line in std::io::BufReader::new(file).split(b'\n') {
            let line = line.map_err(formats::IoError::at("reading the record", &segment))?;
            let text = String::from_utf8_lossy(&line);
            if let Ok(Some(event)) = eventlog::parse_line(0, &text) {
                count += 1;
                last_t = event_time(&event).or(last_t);
            }
        }
    }
    Ok((count, last_t))
}

impl IngestConfig {
    /// Whether events arrive in real time: from live devices, or fed at
    /// speed 1 against their sensor time.
    pub fn real_time(&self) -> bool {
        matches!(self.source, SourceConfig::Serial(_)) || self.speed == 1.0
    }
}

/// What is wrong with `config`'s own values, named (before anything opens).
pub fn check(config: &IngestConfig) -> Result<(), IngestError> {
    if let SourceConfig::Sim { duration_s, .. } = config.source
        && !(duration_s.is_finite() && (0.1..=MAX_SIM_DURATION_S).contains(&duration_s))
    {
        return Err(IngestError::Setting(format!(
            "--duration-s {duration_s}: give seconds of driving from 0.1 to {MAX_SIM_DURATION_S} (a week)"
        )));
    }
    if let SourceConfig::Serial(serial) = &config.source {
        serial.gnss.check()?;
    }
    if !(config.max_range_m.is_finite() && (1.0..=gate::MAX_RANGE_M).contains(&config.max_range_m)) {
        return Err(IngestError::Setting(format!(
            "[ingest] max_range_m = {}: give metres from 1 to {}",
            config.max_range_m,
            gate::MAX_RANGE_M
        )));
    }
    config.record_rotation.check().map_err(|e| IngestError::Setting(format!("[ingest] record_rotation: {e}")))?;
    if let Some(path) = &config.calibration {
        calibration::Calibration::load(path)?;
    }
    Ok(())
}

/// The longest simulated drive, seconds: a week. The drive is made as it
/// plays, so its length costs no memory; the bound keeps times far inside
/// the clock's range.
pub const MAX_SIM_DURATION_S: f64 = 7.0 * 86_400.0;

/// Run the ingest service until its source ends or a signal arrives.
pub fn run(config: &IngestConfig) -> Result<ServiceReport, IngestError> {
    let service = Service::new(Stage::Ingest.name(), Stage::Ingest, &config.instance, config.report.as_deref())?;
    let w = config.wait_for;
    let out = Outputs {
        ranges: service.publisher(topics::RANGES, w.ranges)?,
        poses: service.publisher(topics::POSES, w.poses)?,
        truth: service.publisher(topics::TRUTH, w.truth)?,
        last_t_nanos: 0,
    };
    check(config)?;
    let record = match &config.record {
        Some(path) => {
            // A record that already holds events is this run's, from before
            // a restart (the launcher removes an earlier run's): appended to,
            // never truncated.
            let mut header = format!("{}\n", eventlog::HEADER);
            if let Some(d) = &config.describe {
                header.push_str(&d.to_line());
                header.push('\n');
            }
            let w = RotatingFile::open(path, config.record_rotation, header.as_bytes())
                .map_err(formats::IoError::at("opening the record", path))?;
            if w.held_records() {
                tracing::warn!(path = %path.display(), "the record holds events already (a restart): appending");
            }
            Some(w)
        }
        None => None,
    };
    // A simulated drive is made ahead (set-up, not growth); a log is read as it plays.
    let feed = match &config.source {
        SourceConfig::Sim { seed, duration_s } => Feed::replay(Replay::simulated(*seed, *duration_s)?, config.speed),
        SourceConfig::Site { layout, seed, moved, pass_speed_mps } => {
            Feed::replay(Replay::site(*layout, *seed, moved, *pass_speed_mps)?, config.speed)
        }
        SourceConfig::Route { first_layout, zones, seed, duration_s, moved_share, alone } => {
            let route = crate::source::RouteSpec {
                first_layout: *first_layout,
                zones: *zones,
                duration_s: *duration_s,
                moved_share: *moved_share,
                alone: *alone,
            };
            Feed::replay(Replay::route(route, *seed)?, config.speed)
        }
        SourceConfig::Log { path } => Feed::replay(Replay::log(path)?, config.speed),
        SourceConfig::Serial(serial) => Feed::Serial(SerialSource::open(serial)?),
    };
    let restarted = record.as_ref().is_some_and(RotatingFile::held_records);
    let recorded = match (&config.record, restarted) {
        (Some(path), true) => Some(recorded_events(path)?),
        _ => None,
    };
    let mut task = IngestTask {
        feed,
        record,
        line: String::new(),
        gate: if matches!(config.source, SourceConfig::Serial(_)) {
            Gate::for_devices(config.max_range_m)
        } else {
            Gate::new(config.max_range_m)
        },
        malformed_lines: 0,
        read: 0,
        published: 0,
        resumed: 0,
        resume_refused: Default::default(),
        live_restart: None,
        live_gap_nanos: None,
        record_writes_failed: 0,
        corrector: calibration::Corrector::new(
            config.calibration.as_deref().map(calibration::Calibration::load).transpose()?.as_ref(),
        ),
    };
    if let Some((count, last_t)) = recorded {
        match &task.feed {
            Feed::Replay { .. } => task.resume_after(count),
            Feed::Serial(_) => task.live_restart = Some(last_t),
        }
    }
    service.run((), out, &mut task)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use std::sync::mpsc;

    use runtime::Runtime;

    use super::*;

    /// Generous: the machine may be busy building; a hang fails instead of blocking the suite.
    const WATCHDOG: Duration = Duration::from_secs(120);

    #[test]
    fn a_log_is_published_recorded_ended_and_reported() {
        let instance = format!("ingest-test-{}", std::process::id());
        let dir = std::env::temp_dir().join(&instance);
        std::fs::create_dir_all(&dir).unwrap();
        let mut events = vec![Event::Anchor { anchor_id: 7, lat_deg: 48.0, lon_deg: 11.0 }];
        for k in 0..20u64 {
            let t_nanos = 1_000_000_000 + k * 100_000_000;
            events.push(Event::Pose { t_nanos, lat_deg: 48.0, lon_deg: 11.0, heading_deg: 90.0, sigma_m: None });
            events.push(Event::Range { t_nanos, anchor_id: 7, range_m: 5.0, labels: None });
        }
        // Refused by the gate: a range that goes back in time.
        events.push(Event::Range { t_nanos: 5, anchor_id: 7, range_m: 5.0, labels: None });
        let log = dir.join("events.log");
        std::fs::write(&log, format!("{}not,a,line\n", eventlog::to_text(&events))).unwrap();
        let config = IngestConfig {
            instance: instance.clone(),
            source: SourceConfig::Log { path: log },
            speed: 0.0,
            record: Some(dir.join("record.log")),
            wait_for: WaitFor { ranges: 1, poses: 1, truth: 1 },
            report: Some(dir.join("ingest.json")),
            ..IngestConfig::default()
        };

        let rt = Runtime::new_named(&instance, "test", Stage::Binner).unwrap();
        let ranges = rt.subscriber::<RangeEvent>(topics::RANGES).unwrap();
        let poses = rt.subscriber::<PoseEvent>(topics::POSES).unwrap();
        let truth = rt.subscriber::<AnchorTruth>(topics::TRUTH).unwrap();
        let (done_tx, done_rx) = mpsc::channel();
        let service_config = config.clone();
        std::thread::spawn(move || {
            let _ = done_tx.send(run(&service_config).map_err(|e| formats::Chain(&e).to_string()));
        });
        let mut got = [0usize; 3];
        let start = Instant::now();
        while !(ranges.ended() && poses.ended() && truth.ended()) {
            assert!(start.elapsed() < WATCHDOG, "no end of stream: {got:?}");
            got[0] += ranges.drain(|_| {});
            got[1] += poses.drain(|_| {});
            got[2] += truth.drain(|_| {});
            std::thread::sleep(Duration::from_millis(2));
        }
        drop((ranges, poses, truth));
        let report = done_rx.recv_timeout(WATCHDOG).expect("ingest did not stop").unwrap();

        assert_eq!(got, [20, 20, 1]);
        assert_eq!((report.service.as_str(), report.exit.as_str()), ("ingest", "finished"));
        let sent: Vec<(&str, u64)> = report.outputs.iter().map(|o| (o.topic.as_str(), o.sent)).collect();
        let names = [topics::RANGES.name, topics::POSES.name, topics::TRUTH.name];
        assert_eq!(sent, [(names[0], 21), (names[1], 21), (names[2], 2)], "each with its end of stream");
        assert_eq!(report.counters.get("events_read"), Some(&42));
        assert_eq!(report.counters.get("events_published"), Some(&41));
        assert_eq!(report.rejected.get("malformed_log_line"), Some(&1));
        assert_eq!(report.rejected.values().sum::<u64>(), 2, "{:?}", report.rejected);
        assert!(report.inputs.is_empty() && report.latency.is_empty());
        let written = std::fs::read_to_string(dir.join("ingest.json")).unwrap();
        assert!(written.contains("\"events_published\": 41"), "{written}");
        let recorded = std::fs::read_to_string(dir.join("record.log")).unwrap();
        assert_eq!(recorded, eventlog::to_text(&events), "every event read, in order");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_replay_does_not_wait_for_a_stamp_from_the_far_future() {
        let s = 1_000_000_000;
        let mut p = Pacer::new(1.0);
        assert_eq!(p.wait(s), None, "the first event is due at once");
        let near = |d: Option<Duration>, secs: f64| d.is_some_and(|d| (d.as_secs_f64() - secs).abs() < 1.0);
        assert!(near(p.wait(11 * s), 10.0));
        assert_eq!(p.wait(u64::MAX), None, "a glitch is not waited for");
        assert!(near(p.wait(12 * s), 11.0), "nor does it move the clock");
        // A gap of an hour in the recording, confirmed by the events after it, is cut out.
        let later = 3600 * s;
        for k in 0..u64::from(JUMP_CONFIRMATIONS) - 1 {
            assert_eq!(p.wait(later + k), None);
        }
        assert!(near(p.wait(later + 2), 11.0), "paced as if the gap were not there");
        assert!(near(p.wait(later + 5 * s), 16.0));
    }
}
