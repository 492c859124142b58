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
    /// Resident memory while running, `[seconds since set-up, KiB]` every
    /// [`RssSampler::EVERY`]: flat after warm-up, or it leaks.
    #[serde(default)]
    pub rss_samples_kib: Vec<[f64; 2]>,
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

/// Samples resident memory every [`Self::EVERY`] when ticked (from a
/// service's loop: one clock read per tick, a `/proc` read per sample).
#[derive(Debug, Clone)]
pub struct RssSampler {
    start: std::time::Instant,
    next_s: f64,
    start_kib: u64,
    samples: Vec<[f64; 2]>,
}

impl Default for RssSampler {
    fn default() -> Self {
        Self::start()
    }
}

impl RssSampler {
    /// Time between samples.
    pub const EVERY: std::time::Duration = std::time::Duration::from_secs(5);

    /// Start now: set-up is done, this is the baseline.
    pub fn start() -> Self {
        Self {
            start: std::time::Instant::now(),
            next_s: 0.0,
            start_kib: resident_kib(),
            samples: Vec::with_capacity(1024),
        }
    }

    /// Take a sample if one is due.
    pub fn tick(&mut self) {
        let t = self.start.elapsed().as_secs_f64();
        if t >= self.next_s {
            self.next_s = t + Self::EVERY.as_secs_f64();
            // Bounded: past the reserve, keep every other sample.
            if self.samples.len() == self.samples.capacity() {
                let kept: Vec<[f64; 2]> = self.samples.iter().step_by(2).copied().collect();
                self.samples.clear();
                self.samples.extend(kept);
            }
            self.samples.push([t, resident_kib() as f64]);
        }
    }

    /// The baseline, KiB.
    pub fn start_kib(&self) -> u64 {
        self.start_kib
    }

    /// The samples so far.
    pub fn samples(&self) -> Vec<[f64; 2]> {
        self.samples.clone()
    }
}

/// This process's resident memory, KiB (0 where `/proc` is unavailable).
pub fn resident_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status").map_or(0, |status| vm_rss_kib(&status))
}

/// The resident memory a `/proc/PID/status` text gives, KiB (0 without a `VmRSS` line).
pub fn vm_rss_kib(status: &str) -> u64 {
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resident_memory_is_read() {
        let kib = resident_kib();
        assert!(kib > 100, "{kib} KiB");
    }
}
