//! Latency histograms: allocated once when a service starts, recorded
//! without allocation on the real-time path.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// A histogram of durations in nanoseconds, 1 ns to 60 s at 3 significant digits.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    histogram: Histogram<u64>,
    out_of_range: u64,
}

/// What a histogram says, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Durations recorded.
    pub count: u64,
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Largest.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
    /// Durations that were negative (clock misuse) or beyond 60 s, not recorded.
    pub out_of_range: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram.
    pub fn new() -> Self {
        // The bounds are constants that hdrhistogram accepts (low >= 1, high >= 2 low, sigfig <= 5).
        let mut histogram = match Histogram::new_with_bounds(1, 60_000_000_000, 3) {
            Ok(h) => h,
            Err(_) => Histogram::new(3).unwrap_or_else(|_| unreachable!("3 significant digits are valid")),
        };
        // Its counts (about 220 KiB) come zeroed from the OS and become
        // resident only where written. Written whole now, a duration of a
        // new magnitude later costs no page fault on the real-time path,
        // and the service's resident memory does not creep up hour by hour
        // as slower outliers come (the mapper's did, by about 0.5 MiB over
        // a four-hour route).
        histogram.reset();
        Self { histogram, out_of_range: 0 }
    }

    /// Empty again, in place (its counts stay resident).
    pub fn reset(&mut self) {
        self.histogram.reset();
        self.out_of_range = 0;
    }

    /// Record the time from `from_nanos` to `to_nanos` (both [`crate::clock::mono_nanos`]).
    /// Missing stamps (0) are skipped.
    pub fn record_span(&mut self, from_nanos: u64, to_nanos: u64) {
        if from_nanos == 0 || to_nanos == 0 {
            return;
        }
        match to_nanos.checked_sub(from_nanos) {
            Some(d) if self.histogram.record(d.max(1)).is_ok() => {}
            _ => self.out_of_range += 1,
        }
    }

    /// Percentiles in microseconds.
    pub fn summary(&self) -> LatencySummary {
        let us = |v: u64| v as f64 / 1000.0;
        LatencySummary {
            count: self.histogram.len(),
            p50_us: us(self.histogram.value_at_quantile(0.5)),
            p99_us: us(self.histogram.value_at_quantile(0.99)),
            max_us: us(self.histogram.max()),
            mean_us: self.histogram.mean() / 1000.0,
            out_of_range: self.out_of_range,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_spread() {
        let mut h = LatencyHistogram::new();
        for i in 1..=100u64 {
            h.record_span(1_000, 1_000 + i * 1_000);
        }
        h.record_span(0, 5); // missing stamp: skipped
        h.record_span(10, 5); // backwards: counted, not recorded
        let s = h.summary();
        assert_eq!(s.count, 100);
        assert!((s.p50_us - 50.0).abs() < 0.1, "{s:?}");
        assert!((s.p99_us - 99.0).abs() < 0.1, "{s:?}");
        assert!((s.max_us - 100.0).abs() < 0.1, "{s:?}");
        assert_eq!(s.out_of_range, 1);
    }
}
