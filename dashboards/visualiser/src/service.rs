//! The visualiser service: every pipeline topic, drained into a
//! [`Recorder`] on a timer; it stops once the map topic has ended.
//!
//! It is the one consumer off the real-time path, so it does not wake on
//! each message: a wake-up per message would put it on a core at the very
//! moment a stage hands a bin on, and on two cores the next stage then waits
//! for it (the bin hop measured 44 us with it woken per message against 23 us
//! without it). Draining every `poll_ms` batches its work between bins; the
//! buffers (`ipc_types::topics`) hold over a quarter of a second of traffic
//! at 50x speed. It subscribes as an observer: a full buffer of its own
//! never makes a stage wait (a stalled visualiser once held the pipeline up
//! a second at a time); the samples it missed are counted on both ends and
//! named in the run's summary as not recorded.

use std::path::PathBuf;
use std::time::Duration;

use ipc_types::topics::{self, BINS, DENOISED, MAP, POSES, RANGES, TRUTH};
use ipc_types::{AlignedBin, AnchorTruth, DenoisedBin, MapState, PoseEvent, RangeEvent, Stage};
use runtime::rotate::Rotation;
use runtime::{Flow, InputPort, Metrics, Service, ServiceReport, Subscriber, Task, Wake};
use serde::{Deserialize, Serialize};

use crate::progress::{self, Progress, Tracker};
use crate::record::{RecordError, Recorder, RecorderCounters};

/// The visualiser's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisualiserConfig {
    /// Pipeline instance.
    pub instance: String,
    /// Write the recording to this `.rrd` file.
    pub out: Option<PathBuf>,
    /// Stream the recording to the viewer at this Rerun gRPC URL
    /// (`rerun+http://HOST:PORT/proxy`); with `out`, both.
    pub connect: Option<String>,
    /// Write the service report (JSON) here when stopping.
    pub report: Option<PathBuf>,
    /// Drain every topic this often (milliseconds, 1 to 250).
    pub poll_ms: u64,
    /// When the `.rrd` file rotates (`run.1.rrd`, ... beside it; each
    /// segment opens on its own, `rerun run.*.rrd run.rrd` shows them all)
    /// and how many closed segments are kept.
    pub rotation: Rotation,
    /// End once no topic has had a publisher for this many seconds; 0:
    /// wait for ever.
    pub upstream_timeout_s: f64,
    /// End each `.rrd` segment with Rerun's chunk manifest (faster random
    /// access in the viewer). Rerun builds it in memory from every chunk of
    /// the segment, so the visualiser's memory then grows with each segment
    /// (about 25 MiB over a 64 MiB one) and falls back at rotation; off,
    /// memory stays flat, and `rerun rrd optimize` adds the manifest to a
    /// finished file.
    pub rrd_footer: bool,
    /// Subscribe as a stage of the pipeline, not as an observer: every
    /// publisher waits for the recording as for its next stage, so nothing
    /// is discarded for it and the pipeline goes at the recording's pace.
    /// For a source that is not real time (a simulation or replay faster or
    /// slower than it was driven); in real time the recording must never
    /// hold the pipeline up, and is an observer (false, the default).
    pub lossless: bool,
    /// The antennas' heights the mapper solves with (the launcher copies
    /// `[mapper] heights`), for the residual series.
    pub heights: formats::survey::Heights,
}

impl Default for VisualiserConfig {
    fn default() -> Self {
        Self {
            instance: topics::default_instance(),
            out: None,
            connect: None,
            report: None,
            poll_ms: 50,
            rotation: Rotation::LARGE,
            upstream_timeout_s: runtime::DEFAULT_UPSTREAM_TIMEOUT.as_secs_f64(),
            rrd_footer: false,
            lossless: false,
            heights: formats::survey::Heights::default(),
        }
    }
}

/// Every topic's subscriber.
struct Inputs {
    ranges: Subscriber<RangeEvent>,
    poses: Subscriber<PoseEvent>,
    truth: Subscriber<AnchorTruth>,
    bins: Subscriber<AlignedBin>,
    denoised: Subscriber<DenoisedBin>,
    map: Subscriber<MapState>,
}

impl Inputs {
    /// Every topic, as an observer or (`lossless`) as a stage.
    fn subscribe(service: &Service, lossless: bool) -> Result<Self, runtime::RuntimeError> {
        fn port<T: ipc_types::Payload>(
            service: &Service,
            topic: ipc_types::topics::Topic,
            lossless: bool,
        ) -> Result<Subscriber<T>, runtime::RuntimeError> {
            if lossless { service.subscriber(topic) } else { service.observer(topic) }
        }
        Ok(Self {
            ranges: port(service, RANGES, lossless)?,
            poses: port(service, POSES, lossless)?,
            truth: port(service, TRUTH, lossless)?,
            bins: port(service, BINS, lossless)?,
            denoised: port(service, DENOISED, lossless)?,
            map: port(service, MAP, lossless)?,
        })
    }
}

impl runtime::Inputs for Inputs {
    /// Upstream first.
    fn ports(&self) -> Vec<&dyn InputPort> {
        vec![&self.ranges, &self.poses, &self.truth, &self.bins, &self.denoised, &self.map]
    }
}

/// Payloads that could not be logged: the first is logged at `warn`, the rest counted.
#[derive(Debug, Default)]
struct LogFailures {
    count: u64,
}

impl LogFailures {
    fn note(&mut self, result: Result<(), RecordError>) {
        let Err(error) = result else { return };
        self.count += 1;
        if self.count == 1 {
            tracing::warn!(%error, "a payload could not be logged (later failures are only counted)");
        } else {
            tracing::trace!(%error, "a payload could not be logged");
        }
    }
}

/// The visualiser's step: every topic drained into the recording.
struct VisualiserTask {
    /// Taken when the recording is closed.
    recorder: Option<Recorder>,
    poll: Duration,
    /// [`VisualiserConfig::lossless`].
    lossless: bool,
    failures: LogFailures,
    /// What the recording took in, once it is closed.
    logged: RecorderCounters,
    /// Why the recording could not be closed, if it could not: returned
    /// once the report is written.
    closed: Result<(), RecordError>,
    /// What was taken, against what a killed visualiser had flushed.
    tracker: Tracker,
    /// Where the progress goes (beside the `.rrd` file), and when it last did.
    progress: Option<(PathBuf, std::time::Instant)>,
}

/// How often the progress file is written (after a flush of the recording).
const PROGRESS_EVERY: Duration = Duration::from_secs(1);

/// How long a flush before a progress write may take (a slow viewer
/// among the sinks must not hold the drain up); one that takes longer
/// leaves the progress where it was, which only overstates a gap.
const PROGRESS_FLUSH_TIMEOUT: Duration = Duration::from_millis(200);

impl VisualiserTask {
    /// Flush the recording and write what it holds, at most every
    /// [`PROGRESS_EVERY`] unless `now`.
    fn write_progress(&mut self, now: bool) {
        let (Some((path, last)), Some(recorder)) = (self.progress.as_mut(), self.recorder.as_mut()) else { return };
        if !now && last.elapsed() < PROGRESS_EVERY {
            return;
        }
        *last = std::time::Instant::now();
        if recorder.flush(PROGRESS_FLUSH_TIMEOUT).is_err() {
            return;
        }
        if let Err(error) = self.tracker.progress().write(path) {
            tracing::debug!(%error, path = %path.display(), "the recording's progress could not be written");
        }
    }
}

impl Task for VisualiserTask {
    type Inputs = Inputs;
    type Outputs = ();
    type Error = VisualiserError;

    /// Observing, every `poll_ms` (a batch between the stages' hops);
    /// lossless, as soon as a sample arrives (the pipeline waits on it).
    fn wake(&self) -> Wake {
        if self.lossless { Wake::OnInput } else { Wake::Every(self.poll) }
    }

    /// Every topic into the recording, the map first: whatever upstream
    /// sent before the map's end of stream is then taken in the same pass.
    fn step(&mut self, inputs: &Inputs, _: &mut (), _: &mut Metrics) -> Result<Flow, VisualiserError> {
        let Some(recorder) = self.recorder.as_mut() else { return Ok(Flow::Stop) };
        let (failures, tracker) = (&mut self.failures, &mut self.tracker);
        let mut note = |topic: &'static str, h: &ipc_types::Header, logged: Result<(), RecordError>| {
            tracker.took(topic, h.seq, h.t_sensor_nanos);
            failures.note(logged);
        };
        inputs.map.drain(|m| note(MAP.name, &m.header, recorder.log_map(m)));
        inputs.denoised.drain(|d| note(DENOISED.name, &d.bin.header, recorder.log_denoised(d)));
        inputs.bins.drain(|b| note(BINS.name, &b.header, recorder.log_bin(b)));
        inputs.truth.drain(|t| note(TRUTH.name, &t.header, recorder.log_truth(t)));
        inputs.poses.drain(|p| note(POSES.name, &p.header, recorder.log_pose(p)));
        inputs.ranges.drain(|r| note(RANGES.name, &r.header, recorder.log_range(r)));
        failures.note(recorder.rotate_if_due().map(drop));
        self.write_progress(false);
        // Done at the map's end once every other topic has ended too, or lost
        // its publisher: an end of stream discarded for this observer while
        // it was stopped is sent again every 100 ms, and may come after the map's.
        let done = |ended: bool, has_publisher: bool| ended || !has_publisher;
        let rest = done(inputs.denoised.ended(), inputs.denoised.has_publisher())
            && done(inputs.bins.ended(), inputs.bins.has_publisher())
            && done(inputs.truth.ended(), inputs.truth.has_publisher())
            && done(inputs.poses.ended(), inputs.poses.has_publisher())
            && done(inputs.ranges.ended(), inputs.ranges.has_publisher());
        Ok(if inputs.map.ended() && rest { Flow::Stop } else { Flow::Continue })
    }

    fn finish(&mut self, metrics: &mut Metrics) -> Result<(), VisualiserError> {
        let Some(recorder) = self.recorder.take() else { return Ok(()) };
        self.logged = recorder.counters();
        self.closed = recorder.finish().map(drop);
        let progress = self.tracker.progress();
        if let (Ok(()), Some((path, _))) = (&self.closed, &self.progress)
            && let Err(error) = progress.write(path)
        {
            tracing::warn!(%error, path = %path.display(), "the recording's progress could not be written");
        }
        // What restarts left out of the recording, for the run's summary.
        metrics.set("restarted", u64::from(self.tracker.restarted()));
        metrics.set("restart_missed", progress.missed_total());
        for (topic, n) in &progress.missed {
            metrics.set(&format!("restart_missed_{}", topic.replace('/', "_")), *n);
        }
        if let Some((from, to)) = progress.gaps.last() {
            metrics.set("restart_gap_from_ms", from.map_or(0, |t| t / 1_000_000));
            metrics.set("restart_gap_to_ms", to / 1_000_000);
        }
        for (name, value) in self.logged.entries() {
            metrics.set(name, value);
        }
        metrics.set("log_failures", self.failures.count);
        metrics.set("flush_failed", u64::from(self.closed.is_err()));
        Ok(())
    }
}

/// What stops the visualiser.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VisualiserError {
    /// A setting is out of its range (named, with what it may be).
    #[error("{0}")]
    Setting(String),
    /// The recording of a restarted run could not be kept.
    #[error(transparent)]
    KeepRecording(#[from] KeepRecordingError),
    /// The recording could not be opened.
    #[error("opening the recording")]
    Open(#[source] RecordError),
    /// The recording could not be closed (flushed) whole.
    #[error("closing the recording")]
    Close(#[source] RecordError),
    /// The runtime failed (a topic, a node, the report).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
}

/// The recording of a run restarted could not be kept as a segment.
#[derive(Debug, thiserror::Error)]
#[error("keeping the recording {path} of a run restarted")]
pub struct KeepRecordingError {
    /// The recording.
    pub path: std::path::PathBuf,
    /// What the OS said.
    pub source: std::io::Error,
}

/// Make room for a new recording at `path`: one already there (this
/// run's, from before a restart: the launcher removes an earlier run's) is
/// closed as a segment (`STEM.1.rrd`), never overwritten.
pub fn close_earlier_recording(path: &std::path::Path, rotation: Rotation) -> Result<(), KeepRecordingError> {
    if std::fs::metadata(path).map(|m| m.len() == 0).unwrap_or(true) {
        return Ok(());
    }
    runtime::rotate::close_segment(path, rotation.keep)
        .map_err(|source| KeepRecordingError { path: path.to_owned(), source })?;
    tracing::warn!(kept = %runtime::rotate::segment_path(path, 1).display(), "a recording exists already (a restart): kept as a segment");
    Ok(())
}

/// Run the visualiser until the map topic ends or a signal arrives, then
/// close the recording and report (also to `config.report`, if set).
pub fn run(config: &VisualiserConfig) -> Result<ServiceReport, VisualiserError> {
    if !(1..=250).contains(&config.poll_ms) {
        return Err(VisualiserError::Setting(format!(
            "visualiser poll_ms = {}: must be 1 to 250 (the buffers hold a quarter of a second at the fastest feed)",
            config.poll_ms
        )));
    }
    // The sink first: a bad path or URL fails before anything waits for this subscriber.
    config.rotation.check().map_err(|e| VisualiserError::Setting(format!("visualiser rotation: {e}")))?;
    // A recording already there is this run's, from before a restart (the
    // launcher removes an earlier run's): what it holds, its progress says.
    let mut progress_file = None;
    let mut earlier = None;
    if let Some(out) = &config.out {
        let path = progress::path_for(out);
        let restarted = std::fs::metadata(out).is_ok_and(|m| m.len() > 0);
        if restarted {
            // None written yet (killed within its first second): everything before this one's first counts.
            earlier = Some(Progress::read(&path).unwrap_or_default());
        } else {
            let _ = std::fs::remove_file(&path);
        }
        close_earlier_recording(out, config.rotation)?;
        progress_file = Some((path, std::time::Instant::now()));
    }
    let mut recorder = Recorder::open(config.out.as_deref(), config.connect.as_deref(), config.rrd_footer)
        .map_err(VisualiserError::Open)?;
    recorder.set_rotation(config.rotation);
    recorder.set_flush_waits(config.lossless);
    config.heights.check().map_err(|e| VisualiserError::Setting(format!("[visualiser] {e}")))?;
    recorder.set_heights(config.heights.clone());
    if config.out.is_some() && !config.rrd_footer {
        tracing::info!(
            "recording without Rerun's chunk manifest, so that memory stays flat (rrd_footer = false); \
             `rerun rrd optimize` adds it to a finished file"
        );
    }
    // Not a stage: the stage only says which receive stamps our own copies get.
    let mut service = Service::new("visualiser", Stage::Mapper, &config.instance, config.report.as_deref())?;
    service.set_upstream_timeout(runtime::config::upstream_timeout(config.upstream_timeout_s)?);
    let inputs = Inputs::subscribe(&service, config.lossless)?;
    tracing::info!(
        instance = config.instance,
        lossless = config.lossless,
        out = ?config.out,
        connect = ?config.connect,
        "visualiser subscribed to every topic"
    );
    let mut task = VisualiserTask {
        recorder: Some(recorder),
        poll: Duration::from_millis(config.poll_ms),
        lossless: config.lossless,
        failures: LogFailures::default(),
        logged: RecorderCounters::default(),
        closed: Ok(()),
        tracker: Tracker::new(earlier),
        progress: progress_file,
    };
    let report = service.run(inputs, (), &mut task)?;
    tracing::info!(
        exit = report.exit,
        bins = task.logged.bins,
        maps = task.logged.maps,
        ranges = task.logged.ranges,
        log_failures = task.failures.count,
        lost = report.lost_or_discarded(),
        "visualiser stopped"
    );
    task.closed.map_err(VisualiserError::Close)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restart_keeps_what_was_recorded_as_a_segment() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-fresh-rrd-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        let run = dir.join("run.rrd");
        close_earlier_recording(&run, Rotation::LARGE)?;
        assert!(!run.exists(), "nothing there yet");
        std::fs::write(&run, b"first")?;
        close_earlier_recording(&run, Rotation::LARGE)?;
        std::fs::write(&run, b"second")?;
        close_earlier_recording(&run, Rotation::LARGE)?;
        assert_eq!(std::fs::read(dir.join("run.2.rrd"))?, b"first");
        assert_eq!(std::fs::read(dir.join("run.1.rrd"))?, b"second");
        assert!(!run.exists());
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
