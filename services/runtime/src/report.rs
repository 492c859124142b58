//! What a service writes when it stops: its counters, its latency and its
//! memory, as JSON for the launcher's summary.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::latency::LatencySummary;

/// One subscription's counters.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicInStats {
    /// Topic.
    pub topic: String,
    /// Samples received (end-of-stream markers included).
    pub received: u64,
    /// Samples that never arrived (sequence gaps).
    pub lost: u64,
    /// Gaps.
    pub gaps: u64,
    /// Publisher restarts seen.
    pub publisher_restarts: u64,
    /// Duplicate or reordered sequence numbers.
    pub stale: u64,
    /// Failed receives.
    pub receive_errors: u64,
    /// Whether the end of stream arrived.
    pub ended: bool,
    /// An observer's subscriber (the visualiser): what it lost was never
    /// waited for, and is not lost to the pipeline.
    #[serde(default)]
    pub observer: bool,
}

/// One publisher's counters.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicOutStats {
    /// Topic.
    pub topic: String,
    /// Samples sent (end-of-stream markers included).
    pub sent: u64,
    /// Failed loans or sends.
    pub send_errors: u64,
    /// Deliveries discarded after the back-pressure limit.
    pub discarded: u64,
    /// Deliveries to observers discarded at once, their buffer full (the
    /// observer counts them as lost).
    #[serde(default)]
    pub observer_discarded: u64,
    /// Sends that had to wait for a full subscriber buffer.
    pub backpressure_waits: u64,
}

/// Everything one service reports when it stops: written by the service
/// skeleton ([`crate::Service`]), read back by the launcher's summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ServiceReport {
    /// The service (`ingest`, `binner`, ...).
    pub service: String,
    /// How it ended (`finished`, `signal`).
    pub exit: String,
    /// Topics read.
    pub inputs: Vec<TopicInStats>,
    /// Topics written.
    pub outputs: Vec<TopicOutStats>,
    /// Inputs refused, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Inputs understood and not used, by kind: not lost, never a reason
    /// for an incomplete run.
    #[serde(default)]
    pub ignored: BTreeMap<String, u64>,
    /// Other counters of the service.
    pub counters: BTreeMap<String, u64>,
    /// Latency spans measured by this service, by name.
    pub latency: BTreeMap<String, LatencySummary>,
    /// Resident memory after set-up, KiB.
    pub rss_start_kib: u64,
    /// Resident memory at the end, KiB.
    pub rss_end_kib: u64,
    /// Resident memory while running, every [`RssSampler::EVERY`]: flat
    /// after warm-up, or it leaks.
    #[serde(default)]
    pub rss_samples: Vec<RssSample>,
}

impl ServiceReport {
    /// Every message that went missing between this service and its peers.
    pub fn lost_or_discarded(&self) -> u64 {
        self.inputs.iter().map(|i| i.lost).sum::<u64>()
            + self.outputs.iter().map(|o| o.discarded + o.send_errors).sum::<u64>()
    }

    /// Write as pretty JSON to `path`, all-or-nothing
    /// ([`formats::staged::write_atomically`]), so a reader never sees half of it.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let json = serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?;
        formats::staged::write_atomically(path, &json).map_err(std::io::Error::other)
    }
}

/// Samples resident memory every [`Self::EVERY`] of wall time or
/// [`Self::EVERY_SENSOR_NANOS`] of the drive's sensor time, whichever comes
/// first, when asked (from a service's loop: one clock read per step, a
/// `/proc` read per sample), each with the sensor time the service had
/// reached: memory over the drive, not only over the wall clock (a drive
/// replayed at 700x covers an hour in 5 s, which the wall clock alone
/// sampled 20 times).
#[derive(Debug, Clone)]
pub struct RssSampler {
    start: std::time::Instant,
    next_s: f64,
    next_t_sensor_nanos: u64,
    start_kib: u64,
    samples: Vec<RssSample>,
}

/// One sample of resident memory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RssSample {
    /// Seconds since set-up.
    pub wall_s: f64,
    /// Sensor time the service had reached, ns (0: no data yet).
    pub t_sensor_nanos: u64,
    /// Resident memory, KiB.
    pub kib: u64,
    /// Of it, private anonymous memory (`RssAnon`: the heap, stacks), KiB;
    /// the rest is the executable's pages and shared memory (iceoryx2's
    /// pools), which a service maps once.
    #[serde(default)]
    pub anon_kib: u64,
}

impl Default for RssSampler {
    fn default() -> Self {
        Self::start()
    }
}

impl RssSampler {
    /// Wall time between samples at most.
    pub const EVERY: std::time::Duration = std::time::Duration::from_millis(250);

    /// Sensor time between samples at most: 720 an hour of drive however
    /// fast it is replayed.
    pub const EVERY_SENSOR_NANOS: u64 = 5_000_000_000;

    /// Samples kept: past them, every other one goes.
    const KEPT: usize = 4096;

    /// Start now: set-up is done, this is the baseline.
    pub fn start() -> Self {
        Self {
            start: std::time::Instant::now(),
            next_s: 0.0,
            next_t_sensor_nanos: 0,
            start_kib: resident_kib(),
            samples: resident_vec(Self::KEPT),
        }
    }

    /// Whether a sample is due, the service's data having reached `t_sensor_nanos`.
    pub fn due(&self, t_sensor_nanos: u64) -> bool {
        t_sensor_nanos >= self.next_t_sensor_nanos || self.start.elapsed().as_secs_f64() >= self.next_s
    }

    /// Take a sample now, the service's data having reached `t_sensor_nanos`.
    pub fn sample(&mut self, t_sensor_nanos: u64) {
        let wall_s = self.start.elapsed().as_secs_f64();
        self.next_s = wall_s + Self::EVERY.as_secs_f64();
        self.next_t_sensor_nanos = t_sensor_nanos.saturating_add(Self::EVERY_SENSOR_NANOS);
        // Bounded: past the reserve, keep every other sample.
        if self.samples.len() == Self::KEPT {
            let mut kept = 0;
            for i in (0..Self::KEPT).step_by(2) {
                self.samples[kept] = self.samples[i];
                kept += 1;
            }
            self.samples.truncate(kept);
        }
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        self.samples.push(RssSample {
            wall_s,
            t_sensor_nanos,
            kib: status_kib(&status, "VmRSS"),
            anon_kib: status_kib(&status, "RssAnon"),
        });
    }

    /// The baseline, KiB.
    pub fn start_kib(&self) -> u64 {
        self.start_kib
    }

    /// The samples so far.
    pub fn samples(&self) -> Vec<RssSample> {
        self.samples.clone()
    }
}

/// An empty vector with room for `capacity` samples, its storage written
/// once so that it is resident from the start: filling it later does not
/// show as the service's memory growing.
fn resident_vec(capacity: usize) -> Vec<RssSample> {
    let mut samples = vec![RssSample { wall_s: 0.0, t_sensor_nanos: 0, kib: 0, anon_kib: 0 }; capacity];
    std::hint::black_box(&mut samples);
    samples.clear();
    samples
}

/// The largest resident memory sampled in the first and in the last hour
/// of sensor time that `samples` span (from the first sample with data),
/// KiB: `None` unless they span at least two hours.
pub fn rss_first_and_last_hour_kib(samples: &[RssSample]) -> Option<[u64; 2]> {
    first_and_last_hour(samples, |s| s.kib, |kib| kib.iter().copied().max())
}

/// [`rss_first_and_last_hour_kib`] of the private anonymous memory alone
/// ([`RssSample::anon_kib`]): what the service allocated, without the pages
/// of the executable and of shared memory it maps.
pub fn rss_anon_first_and_last_hour_kib(samples: &[RssSample]) -> Option<[u64; 2]> {
    first_and_last_hour(samples, |s| s.anon_kib, |kib| kib.iter().copied().max())
}

/// [`rss_first_and_last_hour_kib`] with the median (nearest rank) of each
/// hour's samples instead of its peak: what the service holds through the
/// hour, blind to one sample caught at a buffer's fullest.
pub fn rss_median_first_and_last_hour_kib(samples: &[RssSample]) -> Option<[u64; 2]> {
    first_and_last_hour(
        samples,
        |s| s.kib,
        |kib| {
            let mut sorted = kib.to_vec();
            sorted.sort_unstable();
            formats::stats::percentile_sorted(&sorted, 0.5)
        },
    )
}

/// `of` the first and the last hour's samples (KiB), by sensor time from
/// the first sample with data; `None` unless they span two hours.
fn first_and_last_hour(
    samples: &[RssSample],
    value: impl Fn(&RssSample) -> u64,
    of: impl Fn(&[u64]) -> Option<u64>,
) -> Option<[u64; 2]> {
    const HOUR_NANOS: u64 = 3_600_000_000_000;
    let with_data: Vec<&RssSample> = samples.iter().filter(|s| s.t_sensor_nanos > 0).collect();
    let (first, last) = (with_data.first()?.t_sensor_nanos, with_data.last()?.t_sensor_nanos);
    if last < first + 2 * HOUR_NANOS {
        return None;
    }
    let hour = |keep: &dyn Fn(u64) -> bool| {
        of(&with_data.iter().filter(|s| keep(s.t_sensor_nanos)).map(|s| value(s)).collect::<Vec<_>>())
    };
    Some([hour(&|t| t < first + HOUR_NANOS)?, hour(&|t| t + HOUR_NANOS > last)?])
}

/// This process's resident memory, KiB (0 where `/proc` is unavailable).
pub fn resident_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status").map_or(0, |status| vm_rss_kib(&status))
}

/// The `key:` line of a `/proc/PID/status` text, KiB (0 without one).
fn status_kib(status: &str, key: &str) -> u64 {
    status
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

/// The resident memory a `/proc/PID/status` text gives, KiB (0 without a `VmRSS` line).
pub fn vm_rss_kib(status: &str) -> u64 {
    status_kib(status, "VmRSS")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_by_hour_of_the_drive_is_the_peak_of_its_first_and_last_hours() {
        let hour = 3_600_000_000_000u64;
        let at = |t_sensor_nanos: u64, kib: u64| RssSample { wall_s: 0.0, t_sensor_nanos, kib, anon_kib: kib / 2 };
        // Before any data (0), and set-up's peak, are not the drive's.
        let mut samples = vec![at(0, 90_000), at(hour / 2, 100), at(hour / 2 + 1, 120), at(hour + hour / 2 + 1, 500)];
        assert_eq!(rss_first_and_last_hour_kib(&samples), None, "under two hours of drive");
        samples.extend([at(2 * hour, 130), at(3 * hour, 140), at(3 * hour + hour / 2, 125)]);
        assert_eq!(rss_first_and_last_hour_kib(&samples), Some([120, 140]));
        // The median of each hour: one sample at a buffer's fullest does not move it.
        assert_eq!(rss_median_first_and_last_hour_kib(&samples), Some([100, 125]));
        samples.push(at(3 * hour + hour / 2 + 1, 900));
        assert_eq!(rss_first_and_last_hour_kib(&samples), Some([120, 900]));
        assert_eq!(rss_median_first_and_last_hour_kib(&samples), Some([100, 140]));
        assert_eq!(rss_anon_first_and_last_hour_kib(&samples), Some([60, 450]), "the anonymous share alone");
    }

    #[test]
    fn a_status_text_gives_its_resident_and_anonymous_memory() {
        let status = "Name:\tconemap\nVmRSS:\t   52400 kB\nRssAnon:\t   12416 kB\nRssFile:\t   14668 kB\nRssShmem:\t   15348 kB\n";
        assert_eq!((status_kib(status, "VmRSS"), status_kib(status, "RssAnon")), (52400, 12416));
        assert_eq!(status_kib(status, "Rss"), 0, "a key is matched whole");
        assert_eq!(status_kib("VmPeak: 1 kB\n", "VmRSS"), 0);
    }

    #[test]
    fn the_sampler_is_due_at_once_then_every_period_and_keeps_a_bounded_record() {
        let mut rss = RssSampler::start();
        assert!(rss.due(0));
        rss.sample(7);
        assert!(!rss.due(7), "the next one is a period away");
        assert!(!rss.due(7 + RssSampler::EVERY_SENSOR_NANOS - 1));
        assert!(rss.due(7 + RssSampler::EVERY_SENSOR_NANOS), "or that much further into the drive");
        let s = rss.samples();
        assert_eq!((s.len(), s[0].t_sensor_nanos), (1, 7));
        assert!(s[0].kib > 100);
        for t in 0..2 * RssSampler::KEPT as u64 {
            rss.sample(t);
        }
        assert!(rss.samples().len() <= RssSampler::KEPT);
        let times: Vec<u64> = rss.samples().iter().map(|s| s.t_sensor_nanos).collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]), "in order");
    }

    #[test]
    fn resident_memory_is_read() {
        let kib = resident_kib();
        assert!(kib > 100, "{kib} KiB");
    }
}
