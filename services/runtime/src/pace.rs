//! Anticipated wake-up: a stage whose main input arrives at a steady rate
//! (the denoiser's bins, the mapper's denoised bins: 10 Hz) is awake and
//! polling when the next sample is due, instead of asleep in its WaitSet.
//!
//! Why: on this class of machine (a KVM guest, 2 vCPUs) a wake-up through
//! the kernel after 100 ms of sleep costs 35 to 60 us p50, the sender's
//! notify and the receiver's return from `epoll_wait` on cold caches; a
//! receiver already polling sees the sample 4 to 5 us after it is sent
//! (`conemap-lab hop`, reports/latency.md). Polling all the time would burn a
//! core per stage; polling only around the predicted arrival costs a
//! bounded share of one.
//!
//! The rule ([`Pacer`], pure and tested here):
//! - it keeps the detection times of the last [`HISTORY`] arrivals;
//! - the period is the median of their intervals; the jitter is the
//!   third largest distance of an interval from the period (one late
//!   arrival, which makes one long interval and one short, is forgiven);
//! - the next arrival is due one period after the last; the poll window
//!   spans it by the jitter plus [`MARGIN_NANOS`] either side;
//! - no window while there are fewer than [`MIN_INTERVALS`] intervals, the
//!   period is outside [`MIN_PERIOD_NANOS`]..[`MAX_PERIOD_NANOS`] (a fast
//!   replay's backlog, a trickle), or the window would take more than the
//!   CPU share it is given of each period (an input too irregular to
//!   predict: it is left to the WaitSet).
//!
//! A share of 0 turns it off. The launcher turns it off for runs that are
//! not real time ([`SPIN_SHARE_ENV`]), where nothing is late and the CPU
//! is better spent on the backlog.

use std::collections::VecDeque;

/// Arrivals kept for the estimate.
pub const HISTORY: usize = 17;

/// Intervals needed before any window is opened.
pub const MIN_INTERVALS: usize = 8;

/// Shortest period anticipated: faster inputs are a backlog, not a rate.
pub const MIN_PERIOD_NANOS: u64 = 5_000_000;

/// Longest period anticipated.
pub const MAX_PERIOD_NANOS: u64 = 2_000_000_000;

/// Slack each side of the predicted arrival beyond the measured jitter.
pub const MARGIN_NANOS: u64 = 250_000;

/// The share of each period a stage may poll by default (2 %: 2 ms at 10 Hz).
pub const DEFAULT_SPIN_SHARE: f64 = 0.02;

/// The environment variable that sets the share (0 turns anticipation off).
pub const SPIN_SHARE_ENV: &str = "CONEMAP_SPIN_SHARE";

/// [`DEFAULT_SPIN_SHARE`], or what [`SPIN_SHARE_ENV`] says (a value that is
/// no share from 0 to 0.5 is warned about and the default holds).
pub fn spin_share_from_env() -> f64 {
    let Ok(value) = std::env::var(SPIN_SHARE_ENV) else {
        return DEFAULT_SPIN_SHARE;
    };
    match value.trim().parse::<f64>() {
        Ok(share) if (0.0..=0.5).contains(&share) => share,
        _ => {
            tracing::warn!(%value, "{SPIN_SHARE_ENV} is no share from 0 to 0.5: the default {DEFAULT_SPIN_SHARE} holds");
            DEFAULT_SPIN_SHARE
        }
    }
}

/// When to poll for the next arrival, monotonic nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Start polling here.
    pub from_nanos: u64,
    /// Give up here (the WaitSet takes over).
    pub until_nanos: u64,
}

/// What anticipation did over a run (the service report's counters).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PaceStats {
    /// Windows polled.
    pub windows: u64,
    /// Windows in which the sample arrived while polling.
    pub caught: u64,
    /// Time spent polling, ns.
    pub polled_nanos: u64,
}

/// Predicts the next arrival of a steady input (see the module docs).
#[derive(Debug, Clone)]
pub struct Pacer {
    share: f64,
    arrivals: VecDeque<u64>,
    /// The window for the next arrival, set at each arrival.
    next: Option<Window>,
    stats: PaceStats,
}

impl Pacer {
    /// A pacer that may poll `share` of each period (0: never).
    pub fn new(share: f64) -> Self {
        Self {
            share: share.clamp(0.0, 0.5),
            arrivals: VecDeque::with_capacity(HISTORY),
            next: None,
            stats: PaceStats::default(),
        }
    }

    /// Whether it can ever open a window.
    pub fn enabled(&self) -> bool {
        self.share > 0.0
    }

    /// A sample was seen at `t_nanos` (monotonic).
    pub fn arrived(&mut self, t_nanos: u64) {
        if self.arrivals.back().is_some_and(|&last| t_nanos < last) {
            return;
        }
        if self.arrivals.len() == HISTORY {
            self.arrivals.pop_front();
        }
        self.arrivals.push_back(t_nanos);
        self.next = self.predict();
    }

    /// The window for the next arrival, if it is predictable within the share.
    pub fn window(&self) -> Option<Window> {
        self.next
    }

    /// [`Self::window`] from the arrivals kept (on the stack: it runs once per sample).
    fn predict(&self) -> Option<Window> {
        if !self.enabled() || self.arrivals.len() < MIN_INTERVALS + 1 {
            return None;
        }
        let mut intervals = [0u64; HISTORY - 1];
        let n = self.arrivals.len() - 1;
        for (slot, (a, b)) in intervals.iter_mut().zip(self.arrivals.iter().zip(self.arrivals.iter().skip(1))) {
            *slot = b - a;
        }
        let intervals = &mut intervals[..n];
        intervals.sort_unstable();
        let period = intervals[n / 2];
        if !(MIN_PERIOD_NANOS..=MAX_PERIOD_NANOS).contains(&period) {
            return None;
        }
        let mut deviations = [0u64; HISTORY - 1];
        for (d, &i) in deviations.iter_mut().zip(intervals.iter()) {
            *d = i.abs_diff(period);
        }
        let deviations = &mut deviations[..n];
        deviations.sort_unstable();
        let jitter = deviations[n - 3];
        let half = jitter + MARGIN_NANOS;
        if (2 * half) as f64 > self.share * period as f64 {
            return None;
        }
        let due = *self.arrivals.back()? + period;
        Some(Window { from_nanos: due.saturating_sub(half), until_nanos: due + half })
    }

    /// Count one window polled for `polled_nanos`, `caught` if the sample came in it.
    pub fn polled(&mut self, caught: bool, polled_nanos: u64) {
        self.stats.windows += 1;
        self.stats.caught += u64::from(caught);
        self.stats.polled_nanos += polled_nanos;
    }

    /// What it did so far.
    pub fn stats(&self) -> PaceStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn fed(share: f64, times: impl IntoIterator<Item = u64>) -> Pacer {
        let mut p = Pacer::new(share);
        for t in times {
            p.arrived(t);
        }
        p
    }

    #[test]
    fn a_steady_input_gets_a_window_around_its_next_arrival() {
        // 10 Hz with +-0.1 ms of jitter.
        let times = (0..20u64).map(|k| 1_000 * MS + 100 * MS * k + if k % 2 == 0 { 0 } else { MS / 10 });
        let p = fed(0.02, times);
        let w = p.window().unwrap();
        let last = 1_000 * MS + 100 * MS * 19 + MS / 10;
        // The median interval is 100 ms +- 0.1 ms; the window holds it and is inside the share.
        assert!(w.from_nanos < last + 100 * MS && w.until_nanos > last + 100 * MS - MS / 10, "{w:?}");
        assert!(w.until_nanos - w.from_nanos <= 2 * MS, "{w:?}");
        assert!(w.until_nanos - w.from_nanos >= 2 * MARGIN_NANOS);
    }

    #[test]
    fn no_window_before_enough_arrivals_or_when_off() {
        let steady = |n: u64| (0..n).map(|k| 100 * MS * k);
        assert_eq!(fed(0.02, steady(MIN_INTERVALS as u64)).window(), None);
        assert!(fed(0.02, steady(MIN_INTERVALS as u64 + 1)).window().is_some());
        assert_eq!(fed(0.0, steady(20)).window(), None);
    }

    #[test]
    fn a_backlog_or_an_irregular_input_is_left_to_the_waitset() {
        // A fast replay: samples 50 us apart.
        assert_eq!(fed(0.02, (0..20).map(|k| 50_000 * k)).window(), None);
        // 10 Hz, but arrivals wander by +-5 ms: the window would cost 10 % of each period.
        let wandering = (0..20u64).map(|k| 100 * MS * k + [0, 5 * MS, 2 * MS, 4 * MS][k as usize % 4]);
        assert_eq!(fed(0.02, wandering.clone()).window(), None);
        // Given a share that covers it, it polls.
        assert!(fed(0.25, wandering).window().is_some());
    }

    #[test]
    fn one_stall_is_forgiven_and_old_history_is_forgotten() {
        let mut times: Vec<u64> = (0..18u64).map(|k| 100 * MS * k).collect();
        // One arrival 30 ms late (a stall upstream), then on the grid again.
        times[10] += 30 * MS;
        assert!(fed(0.02, times.clone()).window().is_some());
        // Two stalls in the history: too irregular.
        times[14] += 30 * MS;
        assert_eq!(fed(0.02, times.clone()).window(), None);
        // HISTORY steady arrivals later, the stalls have left the estimate.
        let last = *times.last().unwrap();
        let mut p = fed(0.02, times);
        for k in 1..=HISTORY as u64 {
            p.arrived(last + 100 * MS * k);
        }
        assert!(p.window().is_some());
        // A time that goes backwards is not an arrival.
        let before = p.window();
        p.arrived(5);
        assert_eq!(p.window(), before);
    }

    #[test]
    fn polling_is_counted() {
        let mut p = Pacer::new(0.02);
        p.polled(true, 300_000);
        p.polled(false, 1_000_000);
        assert_eq!(p.stats(), PaceStats { windows: 2, caught: 1, polled_nanos: 1_300_000 });
    }
}
