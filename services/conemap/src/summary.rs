//! The run's one-screen summary: cones found and their errors against the
//! truth (when the source knows it), polygon IoU, messages in, out and lost
//! per stage, latency, memory.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

use formats::LocalFrame;
use ingest_service::service::SourceConfig;
use mapper::ConvexPolygon;
use mapper::map_file::MapFile;
use runtime::{LatencySummary, ServiceReport};
use serde::{Deserialize, Serialize};

use crate::failure::Failure;
use crate::pipeline::PipelineConfig;
use crate::pipeline::{Files, ServiceName};
use crate::range_error::RangeError;

/// The exit code of a run that reached its end incomplete: something was
/// lost, refused or not recorded (`summary.json`'s `incomplete`).
pub const EXIT_INCOMPLETE: u8 = 3;

/// One cone of the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConeRow {
    /// Radio id.
    pub anchor_id: u32,
    /// Map status.
    pub status: String,
    /// Distance from the true position, metres (of a `side_unknown` cone:
    /// of the fit held back).
    pub error_m: Option<f64>,
    /// The map file's mirror test of the cone's fit (`side_unknown` below
    /// the mapper's `side_min_chi2`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror_delta_chi2: Option<f64>,
}

/// Map statuses a cone is published with (in the feeds and the polygon).
pub const PUBLISHED_STATUSES: [&str; 2] = ["localised", "failed"];

/// One service's traffic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRow {
    /// Service.
    pub service: String,
    /// How it ended.
    pub exit: String,
    /// Messages received.
    pub received: u64,
    /// Messages sent.
    pub sent: u64,
    /// Messages lost (sequence gaps) or discarded (back-pressure) or not sent.
    pub dropped: u64,
    /// Messages an observer (the visualiser) missed, its buffer full: never
    /// waited for and not lost to the map, but not in the recording.
    #[serde(default)]
    pub not_recorded: u64,
    /// Inputs refused (malformed, invalid), by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Inputs understood and not used, by kind (NMEA sentence types the pose
    /// does not need, a receiver's "no fix"): nothing lost.
    #[serde(default)]
    pub ignored: BTreeMap<String, u64>,
    /// Resident memory after set-up and at the end, KiB.
    pub rss_kib: [u64; 2],
    /// Resident memory halfway through the run (the sample nearest), KiB:
    /// growth from there to the end is what a leak would show.
    pub rss_half_kib: u64,
    /// The largest resident memory sampled in the drive's first hour and in
    /// its last, by sensor time, KiB (a drive of two hours or more only):
    /// equal, give or take, for a service whose memory is bounded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rss_first_last_hour_kib: Option<[u64; 2]>,
    /// The median (nearest rank) of the resident memory sampled in the
    /// drive's first hour and in its last, KiB: what the service holds
    /// through each hour, blind to one sample caught at a buffer's fullest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rss_median_first_last_hour_kib: Option<[u64; 2]>,
    /// [`Self::rss_first_last_hour_kib`] of the private anonymous memory
    /// alone (the heap and stacks; not the executable's pages or the shared
    /// memory of iceoryx2's pools, which are mapped once), KiB.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rss_anon_first_last_hour_kib: Option<[u64; 2]>,
    /// What the stage's anticipated wake-up did (`runtime::pace`): the
    /// windows it polled for its main input, those the sample came in, and
    /// the time polled. None where it was off (a run that is not real time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace: Option<runtime::PaceStats>,
}

/// How the run's ranges were calibrated: the file, and the anchors heard,
/// by how their ranges were corrected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRow {
    /// The calibration file applied (`None`: ranges as measured).
    pub file: Option<String>,
    /// Anchors corrected by a fit of their own.
    pub calibrated: u64,
    /// Anchors corrected by the file's prior.
    pub on_prior: u64,
    /// Anchors left as measured.
    pub uncalibrated: u64,
}

/// The summary of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Bins mapped.
    pub bins: u64,
    /// Cones in the map.
    pub cones: Vec<ConeRow>,
    /// Cones the source says exist (0 where it cannot know).
    pub true_cones: usize,
    /// IoU of the mapped and the true work-zone polygons; on a route of
    /// several zones, the median of [`Self::zone_polygon_iou`].
    pub polygon_iou: Option<f64>,
    /// On a route of several zones, each zone's IoU (by its key radio id):
    /// the hull of its mapped cones against the hull of their true places.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zone_polygon_iou: Vec<(u32, f64)>,
    /// The ranges the mapper was given against the slant reference at the
    /// configured heights (`--record-ranges`, where the source knows the cones).
    #[serde(default)]
    pub range_error: Option<RangeError>,
    /// The range calibration and the anchors it corrected (from ingest's report).
    #[serde(default)]
    pub calibration: Option<CalibrationRow>,
    /// Per service.
    pub stages: Vec<StageRow>,
    /// Latency spans, bin close to map published and per stage.
    pub latency: BTreeMap<String, LatencySummary>,
    /// Services whose report is missing.
    pub missing_reports: Vec<String>,
    /// Outputs a service failed to write (`service: counter = n`): the WZDx
    /// feed, the range record.
    #[serde(default)]
    pub write_failures: Vec<String>,
    /// Services the launcher restarted after they were killed.
    pub restarts: BTreeMap<String, u32>,
    /// The PM QoS CPU latency limit during the run: held, off, or why not held.
    #[serde(default)]
    pub cpu_latency_limit: String,
    /// `complete`, or `incomplete` when anything was lost, refused or not
    /// recorded ([`Self::incomplete`] says what, with counts).
    #[serde(default)]
    pub status: String,
    /// What the run lost, refused or did not record, per service, counted.
    #[serde(default)]
    pub incomplete: Vec<String>,
    /// What went wrong, by kind: a service that panicked, failed, was killed
    /// or did not stop, a report or output missing, the budget passed.
    #[serde(default)]
    pub failures: Vec<Failure>,
    /// How the recording took the topics: `lossless` (a stage the pipeline
    /// waited for: a source that is not real time), `observer` (real time:
    /// never waited for), or none (no visualiser).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<String>,
}

/// Service counters that say an output was not (fully) written.
const WRITE_FAILURES: [&str; 5] = [
    "wzdx_feed_writes_failed",
    "wzdx_feeds_invalid",
    "range_record_flush_failed",
    "journal_writes_failed",
    "record_writes_failed",
];

/// True anchors `(id, lat, lon)` the source knows.
fn truth(p: &PipelineConfig) -> crate::Result<Vec<(u32, f64, f64)>> {
    if let Some(cones) = crate::sources::truth(&p.ingest.source)? {
        return Ok(cones);
    }
    Ok(match &p.ingest.source {
        SourceConfig::Log { path } => anchors_in_log(path)?,
        // A simulated source was answered (or refused) above.
        SourceConfig::Serial(_) | SourceConfig::Sim { .. } | SourceConfig::Site { .. } | SourceConfig::Route { .. } => {
            Vec::new()
        }
    })
}

/// The true (or surveyed) anchors `(id, lat, lon)` in an event log's `anchor` records.
pub fn anchors_in_log(path: &Path) -> crate::Result<Vec<(u32, f64, f64)>> {
    let text = std::fs::read_to_string(path).map_err(formats::IoError::at("reading", path))?;
    Ok(text
        .lines()
        .filter(|l| l.starts_with("anchor,"))
        .filter_map(|l| formats::eventlog::parse_line(0, l).ok().flatten())
        .filter_map(|e| e.anchor())
        .collect())
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    std::fs::read(path).ok().and_then(|b| serde_json::from_slice(&b).ok())
}

/// A run's `summary.json` that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SummaryReadError {
    /// The file could not be read.
    #[error("reading {path}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is not a run summary of this version.
    #[error("{path} is not a run summary")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What was wrong.
        source: serde_json::Error,
    },
}

impl Summary {
    /// A run's `summary.json`, as a launcher of this version wrote it: what
    /// the lab's tools read of the runs they start.
    pub fn read(path: &Path) -> Result<Self, SummaryReadError> {
        let bytes = std::fs::read(path).map_err(|source| SummaryReadError::Io { path: path.to_owned(), source })?;
        serde_json::from_slice(&bytes).map_err(|source| SummaryReadError::Format { path: path.to_owned(), source })
    }

    /// Read what the services left in `files`.
    pub fn gather(
        files: &Files,
        p: &PipelineConfig,
        wall_s: f64,
        restarts: BTreeMap<String, u32>,
        cpu_latency_limit: String,
    ) -> crate::Result<Self> {
        let map: Option<MapFile> = read_json(&files.map());
        let truth = truth(p)?;
        let mut cones = Vec::new();
        let mut polygon_iou = None;
        let mut zone_polygon_iou = Vec::new();
        if let Some(map) = &map {
            let frame = LocalFrame::new(map.origin_lat_lon_deg[0], map.origin_lat_lon_deg[1]);
            let true_m: Vec<(u32, [f64; 2])> =
                truth.iter().map(|(id, lat, lon)| (*id, frame.to_local(*lat, *lon))).collect();
            for c in &map.cones {
                let error_m = true_m
                    .iter()
                    .find(|(id, _)| *id == c.anchor_id)
                    .filter(|_| c.status != "pending")
                    .map(|(_, t)| ((c.position_m[0] - t[0]).powi(2) + (c.position_m[1] - t[1]).powi(2)).sqrt());
                cones.push(ConeRow {
                    anchor_id: c.anchor_id,
                    status: c.status.clone(),
                    error_m,
                    mirror_delta_chi2: c.mirror_delta_chi2,
                });
            }
            if map.zones.len() > 1 {
                // A route: each zone's polygon against its own cones' true places.
                for zone in &map.zones {
                    let mapped: Vec<[f64; 2]> = map
                        .cones
                        .iter()
                        .filter(|c| zone.anchor_ids.contains(&c.anchor_id))
                        .map(|c| c.position_m)
                        .collect();
                    let true_of: Vec<[f64; 2]> =
                        true_m.iter().filter(|(id, _)| zone.anchor_ids.contains(id)).map(|(_, t)| *t).collect();
                    if let (Ok(m), Ok(t)) = (ConvexPolygon::hull(&mapped), ConvexPolygon::hull(&true_of)) {
                        zone_polygon_iou.push((zone.key_anchor_id, m.iou(&t)));
                    }
                }
                let mut ious: Vec<f64> = zone_polygon_iou.iter().map(|(_, iou)| *iou).collect();
                ious.sort_by(f64::total_cmp);
                polygon_iou = ious.get(ious.len() / 2).copied();
            } else {
                let points: Vec<[f64; 2]> = true_m.iter().map(|(_, t)| *t).collect();
                if let (Ok(mapped), Ok(truth)) = (ConvexPolygon::hull(&map.polygon_m), ConvexPolygon::hull(&points)) {
                    polygon_iou = Some(mapped.iou(&truth));
                }
            }
        }
        let mut stages = Vec::new();
        let mut incomplete = Vec::new();
        let mut missing_reports = Vec::new();
        let mut write_failures = Vec::new();
        let mut calibration = None;
        // What the publishers dropped for the observer, by their own count: an
        // observer that was stopped or killed cannot count what it never saw.
        let mut observer_discarded = 0u64;
        // What a restarted visualiser says its recording misses.
        let (mut visualiser_gap, mut visualiser_knows_gaps) = (None, false);
        for name in [
            ServiceName::Ingest,
            ServiceName::Binner,
            ServiceName::Denoiser,
            ServiceName::Mapper,
            ServiceName::Visualiser,
            ServiceName::FleetBridge,
        ] {
            let path = files.report(name);
            let Some(r) = read_json::<ServiceReport>(&path) else {
                if path.parent().is_some_and(|d| d.exists()) && files.config(name).exists() {
                    missing_reports.push(name.as_str().to_string());
                }
                continue;
            };
            if r.exit == "upstream_gone" {
                incomplete
                    .push(format!("{}: ended early, no publisher on its inputs for its upstream timeout", r.service));
            }
            if r.counters.get("live_restarts").is_some_and(|n| *n > 0) {
                incomplete.push(format!(
                    "{}: restarted on a live source; what the devices sent while it was down is lost ({} ms of sensor time between the last event recorded and the next read)",
                    r.service,
                    r.counters.get("live_gap_ms").copied().unwrap_or(0)
                ));
            }
            if name == ServiceName::Visualiser && r.counters.get("restart_missed").is_some_and(|n| *n > 0) {
                let count = |k: &str| r.counters.get(k).copied().unwrap_or(0);
                let by_topic: Vec<String> = r
                    .counters
                    .iter()
                    .filter_map(|(k, v)| k.strip_prefix("restart_missed_").map(|t| format!("{t}={v}")))
                    .collect();
                let s = |ms: u64| ms as f64 / 1000.0;
                visualiser_gap = Some(format!(
                    "visualiser: restarted after it was killed; {} messages published while it was down are not in the recording ({}), the last gap from sensor time {:.3} s to {:.3} s",
                    count("restart_missed"),
                    by_topic.join(" "),
                    s(count("restart_gap_from_ms")),
                    s(count("restart_gap_to_ms")),
                ));
            }
            if name == ServiceName::Visualiser && r.counters.contains_key("restarted") {
                visualiser_knows_gaps = true;
            }
            if name == ServiceName::Ingest {
                let count = |k: &str| r.counters.get(k).copied().unwrap_or(0);
                calibration = Some(CalibrationRow {
                    file: p.ingest.calibration.as_ref().map(|f| f.display().to_string()),
                    calibrated: count("anchors_calibrated"),
                    on_prior: count("anchors_on_prior"),
                    uncalibrated: count("anchors_uncalibrated"),
                });
            }
            let no_slot: Vec<String> = r
                .counters
                .iter()
                .filter_map(|(k, n)| k.strip_prefix("slots_full_anchor_").map(|id| format!("{id} ({n} ranges)")))
                .collect();
            if !no_slot.is_empty() {
                incomplete.push(format!("{}: no slot for anchors {}", r.service, no_slot.join(", ")));
            }
            for counter in WRITE_FAILURES {
                if let Some(n) = r.counters.get(counter).filter(|n| **n > 0) {
                    write_failures.push(format!("{}: {counter} = {n}", r.service));
                }
            }
            observer_discarded += r.outputs.iter().map(|o| o.observer_discarded).sum::<u64>();
            stages.push(StageRow {
                service: r.service,
                exit: r.exit,
                received: r.inputs.iter().map(|i| i.received).sum(),
                sent: r.outputs.iter().map(|o| o.sent).sum(),
                dropped: r.inputs.iter().filter(|i| !i.observer).map(|i| i.lost + i.receive_errors).sum::<u64>()
                    + r.outputs.iter().map(|o| o.discarded + o.send_errors).sum::<u64>()
                    + r.counters.get("bins_missing").copied().unwrap_or(0),
                not_recorded: r.inputs.iter().filter(|i| i.observer).map(|i| i.lost + i.receive_errors).sum(),
                rejected: r.rejected.into_iter().filter(|(_, n)| *n > 0).collect(),
                ignored: r.ignored.into_iter().filter(|(_, n)| *n > 0).collect(),
                rss_kib: [r.rss_start_kib, r.rss_end_kib],
                rss_half_kib: r.rss_samples.get(r.rss_samples.len() / 2).map_or(r.rss_start_kib, |s| s.kib),
                rss_first_last_hour_kib: runtime::rss_first_and_last_hour_kib(&r.rss_samples),
                rss_median_first_last_hour_kib: runtime::rss_median_first_and_last_hour_kib(&r.rss_samples),
                rss_anon_first_last_hour_kib: runtime::rss_anon_first_and_last_hour_kib(&r.rss_samples),
                pace: r.counters.get("pace_windows").map(|&windows| runtime::PaceStats {
                    windows,
                    caught: r.counters.get("pace_caught").copied().unwrap_or(0),
                    polled_nanos: r.counters.get("pace_polled_us").copied().unwrap_or(0) * 1_000,
                }),
            });
        }
        for st in &stages {
            if st.dropped > 0 {
                incomplete.push(format!("{}: {} messages lost", st.service, st.dropped));
            }
            let refused: u64 = st.rejected.values().sum();
            if refused > 0 {
                let reasons: Vec<String> = st.rejected.iter().map(|(k, v)| format!("{k}={v}")).collect();
                incomplete.push(format!("{}: {refused} inputs refused ({})", st.service, reasons.join(" ")));
            }
            if st.not_recorded > 0 {
                incomplete.push(format!("{}: {} messages not recorded", st.service, st.not_recorded));
            }
        }
        // A restarted visualiser that finished names its own gap, from what
        // its killed predecessor had flushed; one that did not, or says
        // nothing of it, cannot vouch for its recording.
        if let Some(n) = restarts.get(ServiceName::Visualiser.as_str()) {
            match visualiser_gap {
                Some(gap) => incomplete.push(gap),
                None if visualiser_knows_gaps => {}
                None => incomplete.push(format!(
                    "visualiser: restarted {n} time(s) after it was killed; what was published while it was down is not in the recording"
                )),
            }
        }
        let recorded_lost: u64 = stages.iter().map(|st| st.not_recorded).sum();
        if observer_discarded > recorded_lost {
            incomplete.push(format!(
                "visualiser: {observer_discarded} messages by the publishers' count (it counted {recorded_lost}) not recorded"
            ));
        }
        let status = if incomplete.is_empty() { "complete" } else { "incomplete" }.to_string();
        let recording = stages
            .iter()
            .any(|st| st.service == ServiceName::Visualiser.as_str())
            .then(|| if p.visualiser.lossless { "lossless" } else { "observer" }.to_string());
        let latency = read_json(&files.latency()).unwrap_or_default();
        let range_error = if files.ranges().is_file() && !truth.is_empty() {
            let records = mapper_service::range_log::read(&files.ranges())?;
            Some(RangeError::score(&records, &truth, &p.mapper.heights))
        } else {
            None
        };
        Ok(Self {
            wall_s,
            bins: map.as_ref().map_or(0, |m| m.bins),
            cones,
            true_cones: truth.len(),
            polygon_iou,
            zone_polygon_iou,
            range_error,
            calibration,
            stages,
            latency,
            missing_reports,
            write_failures,
            restarts,
            cpu_latency_limit,
            status,
            incomplete,
            failures: Vec::new(),
            recording,
        })
    }

    /// What failed in the run, if anything: a service without its report,
    /// an output not written. (What was lost, refused or not recorded makes
    /// it [`Self::incomplete`] instead.)
    pub fn problems(&self) -> Vec<Failure> {
        let mut out: Vec<Failure> =
            self.missing_reports.iter().map(|s| Failure::NoReport { service: s.clone() }).collect();
        out.extend(self.write_failures.iter().map(|f| Failure::OutputNotWritten { what: f.clone() }));
        out
    }

    /// Write as JSON.
    pub fn write(&self, path: &Path) -> crate::Result<()> {
        let bytes = serde_json::to_vec_pretty(self)
            .map_err(|source| crate::Error::Json { what: path.display().to_string(), source })?;
        Ok(std::fs::write(path, bytes).map_err(formats::IoError::at("writing", path))?)
    }

    /// The one-screen text.
    pub fn render(&self) -> String {
        let mut s = String::new();
        let found = self.cones.iter().filter(|c| PUBLISHED_STATUSES.contains(&c.status.as_str())).count();
        let held = self.cones.iter().filter(|c| c.status == "side_unknown").count();
        let _ = writeln!(s, "conemap run: {} bins in {:.1} s wall", self.bins, self.wall_s);
        let _ = writeln!(s, "cones localised: {found} of {} seen ({} true)", self.cones.len(), self.true_cones);
        if held > 0 {
            let _ = writeln!(
                s,
                "cones held back: {held} (side_unknown: the path has not told them from their mirror image across it; \
                 not in the feeds or the polygon)"
            );
        }
        for c in &self.cones {
            let err = c.error_m.map_or("-".to_string(), |e| format!("{e:.3} m"));
            let _ = writeln!(s, "  anchor {:>6}  {:<12}  error {err}", c.anchor_id, c.status);
        }
        for (service, n) in &self.restarts {
            let _ = writeln!(s, "{service} was killed and restarted {n} time(s)");
        }
        if let Some(iou) = self.polygon_iou {
            if self.zone_polygon_iou.is_empty() {
                let _ = writeln!(s, "polygon IoU vs truth: {iou:.3}");
            } else {
                let worst = self.zone_polygon_iou.iter().map(|(_, iou)| *iou).fold(f64::INFINITY, f64::min);
                let n = self.zone_polygon_iou.len();
                let _ =
                    writeln!(s, "polygon IoU vs truth, zone by zone: median {iou:.3}, worst {worst:.3} ({n} zones)");
            }
        }
        if let Some(e) = &self.range_error {
            let _ = writeln!(
                s,
                "ranges vs the slant reference: {} scored ({} not), MSE {:.4} m^2, MAE {:.4} m (raw: {:.4} m^2, {:.4} m)",
                e.ranges,
                e.unscored,
                e.mse_m2(),
                e.mae_m(),
                e.raw_mse_m2(),
                e.raw_mae_m()
            );
        }
        if let Some(c) = &self.calibration {
            let _ = writeln!(
                s,
                "range calibration: {}: {} anchors calibrated, {} on its prior, {} uncalibrated",
                c.file.as_deref().unwrap_or("none"),
                c.calibrated,
                c.on_prior,
                c.uncalibrated
            );
        }
        let _ = writeln!(
            s,
            "{:<11} {:>9} {:>9} {:>8}  {:>23}  rejected",
            "stage", "in", "out", "dropped", "RSS KiB start/half/end"
        );
        for st in &self.stages {
            let rejected: Vec<String> = st.rejected.iter().map(|(k, v)| format!("{k}={v}")).collect();
            let _ = writeln!(
                s,
                "{:<11} {:>9} {:>9} {:>8}  {:>7}/{:>7}/{:<7}  {}",
                st.service,
                st.received,
                st.sent,
                st.dropped,
                st.rss_kib[0],
                st.rss_half_kib,
                st.rss_kib[1],
                rejected.join(" ")
            );
        }
        for st in &self.stages {
            if let Some([first, last]) = st.rss_first_last_hour_kib {
                let growth = |first: u64, last: u64| 100.0 * (last as f64 / first.max(1) as f64 - 1.0);
                let median = st
                    .rss_median_first_last_hour_kib
                    .map_or(String::new(), |[f, l]| format!("; median {f} KiB and {l} KiB ({:+.1} %)", growth(f, l)));
                let anon = st.rss_anon_first_last_hour_kib.map_or(String::new(), |[f, l]| {
                    format!("; anonymous {f} KiB and {l} KiB ({:+.1} %)", growth(f, l))
                });
                let _ = writeln!(
                    s,
                    "{}: RSS peak {first} KiB in the drive's first hour, {last} KiB in its last ({:+.1} %){median}{anon}",
                    st.service,
                    growth(first, last)
                );
            }
        }
        for st in self.stages.iter().filter(|st| !st.ignored.is_empty()) {
            let ignored: Vec<String> = st.ignored.iter().map(|(k, v)| format!("{k}={v}")).collect();
            let _ = writeln!(s, "{}: understood and not used (not lost): {}", st.service, ignored.join(" "));
        }
        for st in self.stages.iter().filter(|st| st.not_recorded > 0) {
            let _ = writeln!(
                s,
                "{}: {} messages not recorded (it fell behind; the pipeline did not wait for it)",
                st.service, st.not_recorded
            );
        }
        match self.recording.as_deref() {
            Some("lossless") => {
                let _ = writeln!(s, "recording: lossless (not real time: the pipeline went at the recording's pace)");
            }
            Some(mode) => {
                let _ = writeln!(s, "recording: {mode} (real time: the recording never holds the pipeline up)");
            }
            None => {}
        }
        let _ = writeln!(s, "CPU latency limit: {}", self.cpu_latency_limit);
        if self.incomplete.is_empty() {
            let _ = writeln!(s, "status: complete (nothing lost, refused or left unrecorded)");
        } else {
            let _ = writeln!(s, "status: INCOMPLETE");
            for line in &self.incomplete {
                let _ = writeln!(s, "  {line}");
            }
        }
        for (name, l) in &self.latency {
            let _ = writeln!(
                s,
                "latency {name:<34} p50 {:>8.1} us  p99 {:>8.1} us  max {:>8.1} us  (n={})",
                l.p50_us, l.p99_us, l.max_us, l.count
            );
        }
        s
    }
}
