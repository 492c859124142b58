//! The mapper stage: denoised bins in, the map out after every bin, its
//! journal and snapshot, and the pipeline's latency from the bins' stamps.

use std::path::Path;
use std::sync::Arc;

use ipc_types::{DenoisedBin, MapState, Stage, topics};
use mapper::map::OnlineMap;
use runtime::{Flow, Metrics, Publisher, ServiceReport, Subscriber, Task};
use serde::Serialize;

use crate::feeds::{FeedWriter, FeedsWritten};
use crate::{
    MapperServiceConfig, MapperServiceError, ZONES_EVERY_BINS, check_best_fit_margin, check_prior_trust_m,
    check_side_min_chi2, journal, range_log, snapshot,
};
use mapper::map_file::{chain_digest, map_file};

/// Latency spans measured from each bin's stamps, by name.
const SPANS: [&str; 6] = [
    "end_to_end_bin_close_to_map_sent",
    "binner_close_to_send",
    "ipc_hop_binner_to_denoiser",
    "denoiser_step",
    "ipc_hop_denoiser_to_mapper",
    "mapper_update",
];

/// Record the [`SPANS`] of `bin`, whose map went out at `map_sent_nanos`.
fn record_spans(metrics: &mut Metrics, bin: &DenoisedBin, map_sent_nanos: u64) {
    let h = &bin.bin.header;
    let b = h.stamp(Stage::Binner);
    let d = h.stamp(Stage::Denoiser);
    let m = h.stamp(Stage::Mapper);
    let pairs = [
        (b.received_mono_nanos, map_sent_nanos),
        (b.received_mono_nanos, b.sent_mono_nanos),
        (b.sent_mono_nanos, d.received_mono_nanos),
        (d.received_mono_nanos, d.sent_mono_nanos),
        (d.sent_mono_nanos, m.received_mono_nanos),
        (m.received_mono_nanos, map_sent_nanos),
    ];
    for (name, (from, to)) in SPANS.into_iter().zip(pairs) {
        metrics.histogram(name).record_span(from, to);
    }
}

/// The mapper's update time in the drive's first hour and in its latest,
/// by sensor time: a cost per bin that grows with hours driven shows as a
/// last hour slower than the first. Both as time taken (from the bin's
/// receipt to its map sent) and as the CPU time the mapper's thread ran for
/// it, the update's cost alone: on two cores shared by five stages at
/// `--speed 0`, the time taken is also the waits for a core, whose p99 moved
/// the hours' ratio from 0.74 to 1.75 over runs of one build.
#[derive(Debug, Default)]
struct DriveHours {
    /// Sensor time of the first bin, ns.
    start_nanos: Option<u64>,
    /// The hour (from the first bin) of the latest bin.
    hour: u64,
    taken: FirstAndLast,
    cpu: FirstAndLast,
}

/// One measure's histograms: the drive's first hour, and its latest.
#[derive(Debug, Default)]
struct FirstAndLast {
    first: runtime::LatencyHistogram,
    last: runtime::LatencyHistogram,
}

impl FirstAndLast {
    fn record(&mut self, first_hour: bool, from_nanos: u64, to_nanos: u64) {
        if first_hour {
            self.first.record_span(from_nanos, to_nanos);
        }
        self.last.record_span(from_nanos, to_nanos);
    }

    /// Into `metrics` as `NAME_first_hour` and `NAME_last_hour`.
    fn report(&self, metrics: &mut Metrics, name: &str) {
        *metrics.histogram(&format!("{name}_first_hour")) = self.first.clone();
        *metrics.histogram(&format!("{name}_last_hour")) = self.last.clone();
    }
}

impl DriveHours {
    const HOUR_NANOS: u64 = 3_600_000_000_000;

    /// Record an update from `from_nanos` to `to_nanos` of the bin closed
    /// at `t_sensor_nanos`, for which the thread ran `cpu` (from, to).
    fn record(&mut self, t_sensor_nanos: u64, from_nanos: u64, to_nanos: u64, cpu: (u64, u64)) {
        let start = *self.start_nanos.get_or_insert(t_sensor_nanos);
        let hour = t_sensor_nanos.saturating_sub(start) / Self::HOUR_NANOS;
        if hour > self.hour {
            // Once an hour, emptied in place: nothing allocated.
            self.hour = hour;
            self.taken.last.reset();
            self.cpu.last.reset();
        }
        self.taken.record(hour == 0, from_nanos, to_nanos);
        self.cpu.record(hour == 0, cpu.0, cpu.1);
    }

    /// Into `metrics` as `mapper_update_first_hour` and `mapper_update_last_hour`
    /// (and `mapper_update_cpu_...`), where the drive reached a second hour.
    fn report(&self, metrics: &mut Metrics) {
        if self.hour >= 1 {
            self.taken.report(metrics, "mapper_update");
            self.cpu.report(metrics, "mapper_update_cpu");
        }
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), MapperServiceError> {
    let bytes =
        serde_json::to_vec_pretty(value).map_err(|source| MapperServiceError::Encode { path: path.into(), source })?;
    Ok(std::fs::write(path, bytes).map_err(formats::IoError::at("writing", path))?)
}

/// The mapper's step: each bin into the online map, the map sent and offered to the feed writer.
struct MapperTask<'a> {
    config: &'a MapperServiceConfig,
    writer: Option<FeedWriter>,
    map: OnlineMap,
    /// The map's zones, made again every [`ZONES_EVERY_BINS`] bins.
    zones: Arc<Vec<mapper::zones::MappedZone>>,
    /// The map's [`OnlineMap::revision`] the zones were made from.
    zones_revision: u64,
    /// The update's time in the first and the latest hour of the drive.
    hours: DriveHours,
    /// The timeline digest so far ([`chain_digest`]).
    digest: u64,
    mapped: u64,
    /// Bin indices are dense: a jump means bins that never reached the
    /// mapper (an upstream stage died with them in its buffers).
    last_index: Option<u64>,
    bins_missing: u64,
    /// Of `bins_missing`: those sent before this mapper's first bin (a late join).
    bins_before_join: u64,
    /// Bins the binner skipped and said so ([`ipc_types::AlignedBin::skipped_before`]).
    bins_skipped: u64,
    /// The map's frame: that of the first bin with a pose.
    origin: Option<ipc_types::FrameOrigin>,
    /// Bins that came in another frame (a restarted binner takes its
    /// origin from the first fix it sees) and were re-expressed in the map's.
    bins_reframed: u64,
    ranges: Option<range_log::RangeLog>,
    journal: Option<journal::Journal>,
    /// The close of the last bin taken in (after a restart, the last the
    /// journal held): a bin handed over again up to it is already in the map.
    resumed_at_close: Option<u64>,
    /// Bins handed over again (a restart's history), already in the map.
    bins_resent: u64,
    /// What the journal held when this mapper started (`ended`: this mapper
    /// was started again after its input had ended).
    recovered: journal::Recovered,
    /// Bins the snapshot held when this mapper started.
    bins_from_snapshot: u64,
    /// Snapshots written, and those that could not be.
    snapshots_written: u64,
    snapshot_writes_failed: u64,
    /// After a snapshot that could not be written, the journal size at
    /// which the next is tried (not again at every bin).
    retry_compact_at: u64,
}

/// `bin` with its positions moved from its own frame into `map`'s (through
/// WGS84: both are local tangent frames).
fn reframe(bin: &DenoisedBin, map: ipc_types::FrameOrigin) -> DenoisedBin {
    let mut out = *bin;
    let from = formats::LocalFrame::new(bin.bin.origin.lat_deg, bin.bin.origin.lon_deg);
    let to = formats::LocalFrame::new(map.lat_deg, map.lon_deg);
    let moved = |p: [f64; 2]| {
        let [lat, lon] = from.to_geodetic(p);
        to.to_local(lat, lon)
    };
    out.bin.origin = map;
    if bin.bin.has_pose == 1 {
        out.bin.tag_m = moved(bin.bin.tag_m);
    }
    for s in 0..ipc_types::MAX_SLOTS {
        if bin.bin.mask[s] == 1 {
            out.bin.range_tag_m[s] = moved(bin.bin.range_tag_m[s]);
        }
    }
    out
}

impl MapperTask<'_> {
    /// `bin` into the map (gaps counted, moved into the map's frame,
    /// recorded, hashed): the bin as mapped, in the map's frame.
    fn take_in(&mut self, bin: &DenoisedBin) -> DenoisedBin {
        // The first bin this map takes in came after others: a mapper that
        // joined its input late (started after the denoiser had sent, with no
        // journal of what went before) never had them. The input's sequence
        // number counts the denoiser's bins from 0; bin indices, from the
        // sensor clock, do not.
        if self.last_index.is_none() && bin.bin.header.seq > 0 {
            let missing = bin.bin.header.seq;
            self.bins_missing += missing;
            self.bins_before_join = missing;
            tracing::error!(missing, "joined late: the denoiser had sent bins before this mapper took any");
        }
        // Bins the binner skipped (an empty run after a clock jump) are not missing.
        if let Some(last) = self.last_index.filter(|l| bin.bin.index > l + 1 + bin.bin.skipped_before) {
            let missing = bin.bin.index - last - 1 - bin.bin.skipped_before;
            self.bins_missing += missing;
            tracing::error!(first = last + 1, last = bin.bin.index - 1, missing, "bins never arrived");
        }
        self.last_index = Some(bin.bin.index);
        self.bins_skipped += bin.bin.skipped_before;
        let reframed;
        let bin = match self.origin {
            Some(map) if map != bin.bin.origin => {
                if self.bins_reframed == 0 {
                    tracing::warn!(?map, incoming = ?bin.bin.origin, "bins arrive in another frame (a restarted binner?): moved into the map's");
                }
                self.bins_reframed += 1;
                reframed = reframe(bin, map);
                &reframed
            }
            None if bin.bin.has_pose == 1 => {
                self.origin = Some(bin.bin.origin);
                bin
            }
            _ => bin,
        };
        let bin = *bin;
        if let Some(log) = &mut self.ranges {
            log.record(&bin);
        }
        self.map.update(&bin);
        self.digest = chain_digest(self.digest, self.map.state(), self.map.content_digest());
        self.mapped += 1;
        bin
    }

    fn map_bin(
        &mut self,
        bin: &DenoisedBin,
        out: &mut Publisher<MapState>,
        metrics: &mut Metrics,
    ) -> Result<(), MapperServiceError> {
        // Bins close in sensor-time order: one that closes no later than the
        // last taken in was taken in already (sent again from a history: a
        // restarted mapper's, a restarted binner's re-binning).
        if self.resumed_at_close.is_some_and(|close| bin.bin.header.t_sensor_nanos <= close) {
            self.bins_resent += 1;
            return Ok(());
        }
        self.resumed_at_close = Some(bin.bin.header.t_sensor_nanos);
        let cpu_from = runtime::clock::thread_cpu_nanos();
        if let Some(j) = &mut self.journal {
            j.append(&journal::RecordRef::Bin(bin));
        }
        let received = bin.bin.header.stamp(Stage::Mapper).received_mono_nanos;
        let bin = &self.take_in(bin);
        self.compact_if_due();
        let state = self.map.state();
        let mut header = bin.bin.header;
        header.stamp_mut(Stage::Mapper).received_mono_nanos = received;
        out.send_with(|p| {
            *p = *state;
            p.header.stamps = header.stamps;
        })?;
        let sent = runtime::clock::mono_nanos();
        let cpu_to = runtime::clock::thread_cpu_nanos();
        record_spans(metrics, bin, sent);
        self.hours.record(bin.bin.header.t_sensor_nanos, received, sent, (cpu_from, cpu_to));
        if let Some(w) = &self.writer {
            // Off the latency span: the zones are for the feeds, made once a second.
            // Only when the cones changed since: between zones, never.
            let revision = self.map.revision();
            if (self.mapped.is_multiple_of(ZONES_EVERY_BINS) || self.zones.is_empty())
                && revision != self.zones_revision
            {
                self.zones = Arc::new(mapper::zones::zones(&self.map.zone_cones()));
                self.zones_revision = revision;
            }
            w.offer(self.map.state(), &self.zones);
        }
        Ok(())
    }
}

impl MapperTask<'_> {
    /// What a restart would rebuild, saved.
    fn snapshot(&self) -> snapshot::TaskSnapshot {
        snapshot::TaskSnapshot {
            map: self.map.snapshot(),
            digest: self.digest,
            mapped: self.mapped,
            last_index: self.last_index,
            bins_missing: self.bins_missing,
            bins_before_join: self.bins_before_join,
            bins_skipped: self.bins_skipped,
            origin: self.origin,
            bins_reframed: self.bins_reframed,
            last_close: self.resumed_at_close.unwrap_or(0),
        }
    }

    /// Set to `saved` (an empty task, before anything is taken in).
    fn restore(&mut self, saved: &snapshot::TaskSnapshot, path: &Path) -> Result<(), MapperServiceError> {
        self.map.restore(&saved.map).map_err(|source| MapperServiceError::Restore { path: path.into(), source })?;
        self.digest = saved.digest;
        self.mapped = saved.mapped;
        self.last_index = saved.last_index;
        self.bins_missing = saved.bins_missing;
        self.bins_before_join = saved.bins_before_join;
        self.bins_skipped = saved.bins_skipped;
        self.origin = saved.origin;
        self.bins_reframed = saved.bins_reframed;
        self.resumed_at_close = Some(saved.last_close);
        self.bins_from_snapshot = saved.mapped;
        Ok(())
    }

    /// Past the journal's cap: save a snapshot, then empty the journal (kept
    /// whole where the snapshot cannot be written).
    fn compact_if_due(&mut self) {
        let limit = self.config.journal_compact_bytes;
        let Some(path) = self.config.journal.as_deref() else { return };
        let due = limit.max(self.retry_compact_at);
        if limit == 0 || self.ranges.is_some() || self.journal.as_ref().is_none_or(|j| j.bytes() < due) {
            return;
        }
        let result = snapshot::save(&snapshot::path_for(path), &self.snapshot()).and_then(|bytes| {
            self.journal
                .as_mut()
                .map_or(Ok(()), journal::Journal::clear)
                .map_err(formats::IoError::at("emptying the journal", path))?;
            Ok(bytes)
        });
        match result {
            Ok(bytes) => {
                self.snapshots_written += 1;
                self.retry_compact_at = 0;
                tracing::info!(bytes, bins = self.mapped, "mapper snapshot written, journal emptied");
            }
            Err(e) => {
                self.snapshot_writes_failed += 1;
                let bytes = self.journal.as_ref().map_or(0, journal::Journal::bytes);
                self.retry_compact_at = bytes + (limit / 8).max(1);
                if runtime::worth_logging(self.snapshot_writes_failed) {
                    tracing::error!(error = %formats::Chain(&e), "mapper snapshot not written: the journal grows on");
                }
            }
        }
    }
}

impl Task for MapperTask<'_> {
    type Inputs = Subscriber<DenoisedBin>;
    type Outputs = Publisher<MapState>;
    type Error = MapperServiceError;

    fn latency(&self) -> &'static [&'static str] {
        &SPANS
    }

    fn step(
        &mut self,
        bins: &Self::Inputs,
        out: &mut Self::Outputs,
        metrics: &mut Metrics,
    ) -> Result<Flow, MapperServiceError> {
        if self.recovered.ended {
            // Started again after the input had ended: the journal held it all.
            return Ok(Flow::Stop);
        }
        bins.try_drain(|bin| self.map_bin(bin, out, metrics))?;
        if bins.ended() {
            if let Some(j) = &mut self.journal {
                j.append(&journal::RecordRef::End);
            }
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }

    fn flush(&mut self, _: runtime::Exit, _: &mut Self::Outputs, _: &mut Metrics) -> Result<u64, MapperServiceError> {
        Ok(self.map.state().header.t_sensor_nanos)
    }

    fn finish(&mut self, metrics: &mut Metrics) -> Result<(), MapperServiceError> {
        self.hours.report(metrics);
        // The map, latency and counters are written even if the feed writer failed.
        let feeds = match self.writer.take() {
            Some(w) => {
                // The last feeds with the zones as the map ends.
                self.zones = Arc::new(mapper::zones::zones(&self.map.zone_cones()));
                w.offer(self.map.state(), &self.zones);
                w.finish()
            }
            None => Ok(FeedsWritten::default()),
        };
        if let Some(log) = self.ranges.take() {
            match log.finish() {
                Ok((written, lost)) => {
                    metrics.set("ranges_recorded", written);
                    if lost > 0 {
                        metrics.reject_n("range_record_lost", lost);
                    }
                }
                // The record is incomplete; the map is still written.
                Err(e) => {
                    tracing::error!(error = %formats::Chain(&e), "the range record is incomplete");
                    metrics.set("range_record_flush_failed", 1);
                }
            }
        }
        if let Some(path) = &self.config.map_out {
            write_json(path, &map_file(&self.map, self.mapped, self.digest))?;
        }
        // A mapper started again after the end measured nothing: the first one's latency stands.
        if let Some(path) = self.config.latency_out.as_ref().filter(|p| !(self.recovered.ended && p.exists())) {
            write_json(path, &metrics.latency())?;
        }
        let c = self.map.counters();
        metrics.reject_n("observation_refused", c.refused);
        if self.recovered.torn_bytes > 0 {
            metrics.reject_n("journal_torn_bytes", self.recovered.torn_bytes);
        }
        let mut counters = vec![
            ("bins_mapped", self.mapped),
            ("bins_missing", self.bins_missing),
            ("bins_before_join", self.bins_before_join),
            ("bins_skipped", self.bins_skipped),
            ("bins_reframed", self.bins_reframed),
            ("bins_resent", self.bins_resent),
            ("bins_recovered", self.recovered.bins + self.bins_from_snapshot),
            ("bins_from_snapshot", self.bins_from_snapshot),
            ("snapshots_written", self.snapshots_written),
            ("observations", c.observations),
            ("bins_without_pose", c.bins_without_pose),
            ("failed_updates", c.failed_updates),
            ("cones_retired", c.cones_retired),
            ("cones_resumed", c.cones_resumed),
            ("cones_forgotten", c.cones_forgotten),
            ("fits_let_go", c.fits_let_go),
            ("fits_kept_whole", c.fits_kept_whole),
            ("prior_reexpansions", c.prior_reexpansions),
        ];
        if self.snapshot_writes_failed > 0 {
            counters.push(("snapshot_writes_failed", self.snapshot_writes_failed));
        }
        if let Some(j) = &self.journal {
            counters.push(("journal_writes_failed", j.failed));
        }
        if self.config.ranges.best_fit() {
            counters.extend([("raw_fits_chosen", c.raw_fits_chosen), ("denoised_fits_chosen", c.denoised_fits_chosen)]);
        }
        for (name, value) in counters {
            metrics.set(name, value);
        }
        let feeds = feeds?;
        for (name, value) in [
            ("wzdx_feeds_written", feeds.written),
            ("wzdx_feed_writes_failed", feeds.failed),
            ("wzdx_feeds_validated", feeds.validated),
            ("wzdx_feeds_invalid", feeds.invalid),
        ] {
            metrics.set(name, value);
        }
        Ok(())
    }
}

/// Run the mapper service until its input ends or a signal arrives.
pub fn run(config: &MapperServiceConfig) -> Result<ServiceReport, MapperServiceError> {
    config.heights.check().map_err(MapperServiceError::Heights)?;
    check_best_fit_margin(config.best_fit_margin)?;
    check_side_min_chi2(config.side_min_chi2)?;
    check_prior_trust_m(config.prior_trust_m)?;
    let service = config.common.service(Stage::Mapper)?;
    // With a journal, the input's history too: bins sent while this mapper
    // was down (killed, then started again) are handed over.
    let bins = if config.journal.is_some() {
        service.subscriber_with_history(topics::DENOISED)?
    } else {
        service.subscriber(topics::DENOISED)?
    };
    let mut task = MapperTask {
        config,
        writer: config.wzdx.clone().map(|p| FeedWriter::start(p, config.feed.clone(), config.validate_feeds)),
        map: OnlineMap::with_ranges(config.solver, config.heights.clone(), config.ranges, config.best_fit_margin)
            .with_side_gate(config.side_min_chi2)
            .with_prior_trust(config.prior_trust_m),
        zones: Arc::new(Vec::new()),
        zones_revision: u64::MAX,
        hours: DriveHours::default(),
        digest: 0,
        mapped: 0,
        last_index: None,
        bins_missing: 0,
        bins_before_join: 0,
        bins_skipped: 0,
        origin: None,
        bins_reframed: 0,
        ranges: config.ranges_out.as_deref().map(range_log::RangeLog::create).transpose()?,
        journal: None,
        resumed_at_close: None,
        bins_resent: 0,
        recovered: journal::Recovered::default(),
        bins_from_snapshot: 0,
        snapshots_written: 0,
        snapshot_writes_failed: 0,
        retry_compact_at: 0,
    };
    if let Some(path) = &config.journal {
        let snapshot_path = snapshot::path_for(path);
        let saved = snapshot::load(&snapshot_path)?;
        if let Some(saved) = &saved {
            task.restore(saved, &snapshot_path)?;
        }
        let mut last_close = task.resumed_at_close;
        let in_snapshot = task.resumed_at_close;
        let (journal, recovered) = journal::Journal::open(path, |bin| {
            // Held by the snapshot already (a kill between its write and the journal's emptying).
            if in_snapshot.is_some_and(|c| bin.bin.header.t_sensor_nanos <= c) {
                return;
            }
            last_close = Some(bin.bin.header.t_sensor_nanos);
            task.take_in(bin);
        })?;
        if recovered.bins > 0 || recovered.ended || saved.is_some() {
            tracing::warn!(
                from_snapshot = task.bins_from_snapshot,
                bins = recovered.bins,
                ended = recovered.ended,
                torn_bytes = recovered.torn_bytes,
                "started again: the map rebuilt from the journal"
            );
        }
        task.journal = Some(journal);
        task.resumed_at_close = last_close;
        task.recovered = recovered;
    }
    // Started again after the end, nobody is left to wait for.
    let wait = if task.recovered.ended { 0 } else { config.common.wait_for_subscribers };
    let mut out = service.publisher(topics::MAP, wait)?;
    if (task.recovered.bins > 0 || task.bins_from_snapshot > 0) && !task.recovered.ended {
        // The rebuilt map goes out at once (and to the feed).
        let state = *task.map.state();
        out.send(&state)?;
        if let Some(w) = &task.writer {
            task.zones = Arc::new(mapper::zones::zones(&task.map.zone_cones()));
            w.offer(&state, &task.zones);
        }
    }
    service.run(bins, out, &mut task)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bin_in_another_frame_is_moved_into_the_map_s() {
        let map = ipc_types::FrameOrigin { lat_deg: 48.0, lon_deg: 11.0 };
        let frame = formats::LocalFrame::new(map.lat_deg, map.lon_deg);
        // The restarted binner's origin: 35 m east and 10 m north of the map's.
        let [lat, lon] = frame.to_geodetic([35.0, 10.0]);
        let mut bin = DenoisedBin::default();
        bin.bin.origin = ipc_types::FrameOrigin { lat_deg: lat, lon_deg: lon };
        bin.bin.has_pose = 1;
        bin.bin.tag_m = [1.0, 2.0];
        bin.bin.mask[3] = 1;
        bin.bin.range_tag_m[3] = [0.5, 2.0];
        let moved = reframe(&bin, map);
        assert_eq!(moved.bin.origin, map);
        let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-4;
        assert!(near(moved.bin.tag_m, [36.0, 12.0]), "{:?}", moved.bin.tag_m);
        assert!(near(moved.bin.range_tag_m[3], [35.5, 12.0]), "{:?}", moved.bin.range_tag_m[3]);
        assert_eq!(moved.bin.range_tag_m[0], [0.0, 0.0], "masked slots are left alone");
    }
}
