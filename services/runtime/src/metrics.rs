//! What a service counts while it runs, held by the service skeleton and
//! put into its [`crate::ServiceReport`]: named counters, inputs refused by
//! reason, latency histograms by name.

use std::collections::BTreeMap;

use crate::latency::{LatencyHistogram, LatencySummary};

/// A service's counters, refusals and latency histograms.
#[derive(Debug, Clone, Default)]
pub struct Metrics {
    counters: BTreeMap<String, u64>,
    rejected: BTreeMap<String, u64>,
    ignored: BTreeMap<String, u64>,
    latency: Vec<(String, LatencyHistogram)>,
}

/// What [`Metrics`] hands to the report.
pub(crate) struct Counted {
    pub(crate) counters: BTreeMap<String, u64>,
    pub(crate) rejected: BTreeMap<String, u64>,
    pub(crate) ignored: BTreeMap<String, u64>,
    pub(crate) latency: BTreeMap<String, LatencySummary>,
}

pub use formats::worth_logging;

impl Metrics {
    /// Empty counters, and a histogram for each of `latency` (allocated
    /// now, so that recording into them later allocates nothing).
    pub fn new(latency: &[&str]) -> Self {
        Self {
            latency: latency.iter().map(|name| (name.to_string(), LatencyHistogram::new())).collect(),
            ..Self::default()
        }
    }

    /// Set counter `name` (reported even when 0).
    pub fn set(&mut self, name: &str, value: u64) {
        *Self::entry(&mut self.counters, name) = value;
    }

    /// Count one input refused for `reason`; the count so far.
    pub fn reject(&mut self, reason: &str) -> u64 {
        self.reject_n(reason, 1)
    }

    /// Count `n` inputs refused for `reason` (reported even when 0); the count so far.
    pub fn reject_n(&mut self, reason: &str, n: u64) -> u64 {
        let count = Self::entry(&mut self.rejected, reason);
        *count += n;
        *count
    }

    /// Count `n` inputs understood and deliberately not used, by `kind` (an
    /// NMEA sentence type the pose does not need, a receiver's "no fix"):
    /// nothing was lost, so they never make a run incomplete.
    pub fn ignore_n(&mut self, kind: &str, n: u64) -> u64 {
        let count = Self::entry(&mut self.ignored, kind);
        *count += n;
        *count
    }

    /// The histogram `name`: one of those made by [`Self::new`] (found
    /// without allocating), else a new one.
    pub fn histogram(&mut self, name: &str) -> &mut LatencyHistogram {
        let at = match self.latency.iter().position(|(n, _)| n == name) {
            Some(at) => at,
            None => {
                self.latency.push((name.to_string(), LatencyHistogram::new()));
                self.latency.len() - 1
            }
        };
        &mut self.latency[at].1
    }

    /// Every histogram's summary, by name.
    pub fn latency(&self) -> BTreeMap<String, LatencySummary> {
        self.latency.iter().map(|(name, h)| (name.clone(), h.summary())).collect()
    }

    /// The counters, the refusals, what was ignored and the latency summaries, for the report.
    pub(crate) fn into_report(self) -> Counted {
        let latency = self.latency();
        Counted { counters: self.counters, rejected: self.rejected, ignored: self.ignored, latency }
    }

    /// `map[key]`, allocating the key only the first time it is seen.
    fn entry<'a>(map: &'a mut BTreeMap<String, u64>, key: &str) -> &'a mut u64 {
        if !map.contains_key(key) {
            map.insert(key.to_string(), 0);
        }
        map.get_mut(key).unwrap_or_else(|| unreachable!("inserted above"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_refusals_and_histograms_are_kept_by_name() {
        let mut m = Metrics::new(&["step"]);
        m.set("bins", 3);
        m.set("missing", 0);
        assert_eq!(m.reject("late"), 1);
        assert_eq!(m.reject("late"), 2, "the count so far");
        m.reject_n("held_at_exit", 0);
        m.histogram("step").record_span(1_000, 3_000);
        m.histogram("undeclared").record_span(1_000, 2_000);
        assert_eq!(m.ignore_n("GSV", 2), 2);
        let Counted { counters, rejected, ignored, latency } = m.into_report();
        assert_eq!(ignored, BTreeMap::from([("GSV".into(), 2)]), "ignored is kept apart from refused");
        assert_eq!(counters, BTreeMap::from([("bins".into(), 3), ("missing".into(), 0)]));
        assert_eq!(rejected, BTreeMap::from([("held_at_exit".into(), 0), ("late".into(), 2)]));
        assert_eq!(latency.keys().collect::<Vec<_>>(), ["step", "undeclared"]);
        assert_eq!(latency["step"].count, 1);
    }

    #[test]
    fn a_declared_histogram_is_reported_when_empty() {
        let latency = Metrics::new(&["a", "b"]).latency();
        assert_eq!(latency.len(), 2);
        assert_eq!(latency["b"].count, 0);
    }
}
