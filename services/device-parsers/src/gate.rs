//! The gate: the checks every source's events pass before the ingest
//! service publishes them (a range is a distance, a fix is on the globe,
//! neither stream runs backwards or jumps ahead unconfirmed), and the
//! canonical form events are published in.
//!
//! Every event goes through its line in the raw event log
//! ([`formats::eventlog`]) before it is published, recorded or not: what
//! the pipeline computes from is exactly what a recording holds, so
//! replaying a recording gives the same map, bit for bit.

use formats::eventlog::{self, Event};

/// Why an event was not published.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    /// A range that is NaN, infinite, negative or beyond the gate's maximum.
    #[error(
        "range {range_m} m from anchor {anchor_id} at t={t_nanos} ns is not a distance from {min_range_m} to {max_range_m} m"
    )]
    BadRange {
        /// Time.
        t_nanos: u64,
        /// Anchor.
        anchor_id: u32,
        /// The value.
        range_m: f32,
        /// The gate's maximum.
        max_range_m: f32,
        /// The gate's minimum.
        min_range_m: f32,
    },
    /// A range older than the previous range.
    #[error("range at t={t_nanos} ns is older than the previous one at t={previous_nanos} ns")]
    RangeBackwards {
        /// Time.
        t_nanos: u64,
        /// The previous range's time.
        previous_nanos: u64,
    },
    /// A fix older than the previous fix.
    #[error("pose at t={t_nanos} ns is older than the previous one at t={previous_nanos} ns")]
    PoseBackwards {
        /// Time.
        t_nanos: u64,
        /// The previous fix's time.
        previous_nanos: u64,
    },
    /// A range stamped far ahead of both streams' clocks, not (yet) confirmed by the ones after it.
    #[error(
        "range at t={t_nanos} ns is more than {MAX_TIME_JUMP_NANOS} ns ahead of the previous one at t={previous_nanos} ns and of the poses (taken once {JUMP_CONFIRMATIONS} ranges in a row agree)"
    )]
    RangeJump {
        /// Time.
        t_nanos: u64,
        /// The previous range's time.
        previous_nanos: u64,
    },
    /// A fix stamped far ahead of both streams' clocks, not (yet) confirmed.
    #[error(
        "pose at t={t_nanos} ns is more than {MAX_TIME_JUMP_NANOS} ns ahead of the previous one at t={previous_nanos} ns and of the ranges (taken once {JUMP_CONFIRMATIONS} poses in a row agree)"
    )]
    PoseJump {
        /// Time.
        t_nanos: u64,
        /// The previous fix's time.
        previous_nanos: u64,
    },
    /// A fix outside [-90, 90] x [-180, 180] degrees, with a non-finite
    /// heading, or with a position error that is not a finite positive length.
    #[error(
        "pose at t={t_nanos} ns has latitude {lat_deg}, longitude {lon_deg}, heading {heading_deg}, sigma {sigma_m:?} m"
    )]
    BadPose {
        /// Time.
        t_nanos: u64,
        /// Latitude.
        lat_deg: f64,
        /// Longitude.
        lon_deg: f64,
        /// Heading.
        heading_deg: f64,
        /// Position error.
        sigma_m: Option<f64>,
    },
}

impl Refused {
    /// The counter this refusal goes to.
    pub fn reason(&self) -> &'static str {
        match self {
            Refused::BadRange { .. } => "bad_range",
            Refused::RangeBackwards { .. } => "range_time_backwards",
            Refused::PoseBackwards { .. } => "pose_time_backwards",
            Refused::RangeJump { .. } => "range_time_jump",
            Refused::PoseJump { .. } => "pose_time_jump",
            Refused::BadPose { .. } => "bad_pose",
        }
    }
}

/// The longest range a configuration may allow, metres: beyond a
/// kilometre a value is a sentinel or a corrupt frame (the NodeFrame int24
/// maximum reads 8388.607 m), and one such range would drag its cone tens
/// of metres.
pub const MAX_RANGE_M: f32 = 1000.0;

/// The shortest range taken from a live device, metres: a tag and a cone's
/// radio, each in its housing, are never closer; a module that reports 0
/// (or 1e-45, or -0) has no range for that anchor, and the gate refuses it
/// (`bad_range`). A log or the simulator is taken as recorded (from 0 up):
/// a simulated tag may pass a cone's antenna closer than a real one.
pub const MIN_RANGE_M: f32 = 0.05;

/// The longest range taken by default (the ingest service's config's
/// `max_range_m`), metres: UWB modules range up to about 200 m line of
/// sight in the open; a longer value is a multipath artefact at best.
pub const DEFAULT_MAX_RANGE_M: f32 = 200.0;

/// How far one event may be stamped ahead of its own stream's previous
/// event and of the other stream's newest without confirmation: a minute.
/// Ranges that resume after a gap while the poses went on (or the other way
/// round) are within it; one stamp from the far future (a glitch, a corrupt
/// record) is not, and would otherwise move the stream's clock past every
/// later event and the binner's watermark with it.
pub const MAX_TIME_JUMP_NANOS: u64 = 60_000_000_000;

/// Events in a row, each beyond [`MAX_TIME_JUMP_NANOS`] of the clocks and
/// within it of the one before, that make a jump real (a device's clock
/// reset, a recording resumed): the last of them is taken, the others are
/// refused and counted.
pub const JUMP_CONFIRMATIONS: u32 = 3;

/// How much of the new clock a one-stream jump must span, while the other
/// stream says nothing at its old time, before it is taken: a burst of
/// future stamps within one bin is a glitch, whatever its length.
pub const JUMP_SPAN_NANOS: u64 = 1_000_000_000;

/// A jump waiting for confirmation.
#[derive(Debug, Clone, Copy)]
struct Pending {
    /// The first and the newest stamp of the run that agrees.
    first_nanos: u64,
    last_nanos: u64,
    /// Events in the run.
    n: u32,
    /// The other stream went on at the old time meanwhile: the run is an
    /// outlier burst, never a jump.
    contradicted: bool,
}

/// One stream's clock: its newest event and a jump waiting for confirmation.
/// A jump is judged against both clocks: it is taken at once when the other
/// stream jumped to the same time (a recording resumed), after
/// [`JUMP_CONFIRMATIONS`] events over [`JUMP_SPAN_NANOS`] when the other
/// stream is silent, and never while the other stream goes on at the old time.
#[derive(Debug, Clone, Copy, Default)]
struct StreamClock {
    last_nanos: Option<u64>,
    jump: Option<Pending>,
}

/// What a stream's clock makes of a stamp.
enum Order {
    Taken,
    Backwards(u64),
    Jump(u64),
}

impl StreamClock {
    /// Check `t` against this stream and the other stream's clock.
    fn check(&mut self, t: u64, other: &mut StreamClock) -> Order {
        let near = |clock: u64| t <= clock.saturating_add(MAX_TIME_JUMP_NANOS);
        let Some(last) = self.last_nanos else {
            // The first event of a stream: it must not jump ahead of the other stream.
            if let Some(o) = other.last_nanos.filter(|o| !near(*o)) {
                return self.jumped(t, o, other);
            }
            self.last_nanos = Some(t);
            other.contradict();
            return Order::Taken;
        };
        if t < last {
            return Order::Backwards(last);
        }
        if near(last) || other.last_nanos.is_some_and(near) {
            self.last_nanos = Some(t);
            self.jump = None;
            other.contradict();
            return Order::Taken;
        }
        self.jumped(t, last, other)
    }

    /// This stream went on at its time: a jump the other is waiting on is an outlier burst.
    fn contradict(&mut self) {
        if let Some(p) = &mut self.jump {
            p.contradicted = true;
        }
    }

    fn jumped(&mut self, t: u64, previous: u64, other: &mut StreamClock) -> Order {
        // Both streams jumped to the same time: the jump is real.
        if let Some(p) = other.jump
            && !p.contradicted
            && t.abs_diff(p.last_nanos) <= MAX_TIME_JUMP_NANOS
        {
            self.last_nanos = Some(t);
            self.jump = None;
            other.last_nanos = Some(p.last_nanos);
            other.jump = None;
            return Order::Taken;
        }
        let pending = match self.jump {
            Some(p) if t >= p.last_nanos && t - p.last_nanos <= MAX_TIME_JUMP_NANOS => {
                Pending { last_nanos: t, n: p.n + 1, ..p }
            }
            _ => Pending { first_nanos: t, last_nanos: t, n: 1, contradicted: false },
        };
        // With the other stream never heard there is nothing to judge against but the count.
        let spanned = other.last_nanos.is_none() || pending.last_nanos - pending.first_nanos >= JUMP_SPAN_NANOS;
        if pending.n >= JUMP_CONFIRMATIONS && spanned && !pending.contradicted {
            self.last_nanos = Some(t);
            self.jump = None;
            Order::Taken
        } else {
            self.jump = Some(pending);
            Order::Jump(previous)
        }
    }
}

/// Per-stream time order and value checks.
#[derive(Debug, Clone)]
pub struct Gate {
    ranges: StreamClock,
    poses: StreamClock,
    max_range_m: f32,
    min_range_m: f32,
}

impl Default for Gate {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_RANGE_M)
    }
}

impl Gate {
    /// A gate that takes ranges from 0 up to `max_range_m` (at most [`MAX_RANGE_M`]).
    pub fn new(max_range_m: f32) -> Self {
        Self {
            ranges: StreamClock::default(),
            poses: StreamClock::default(),
            max_range_m: max_range_m.min(MAX_RANGE_M),
            min_range_m: 0.0,
        }
    }

    /// The gate for a live device: ranges below [`MIN_RANGE_M`] are refused too.
    pub fn for_devices(max_range_m: f32) -> Self {
        Self { min_range_m: MIN_RANGE_M, ..Self::new(max_range_m) }
    }

    /// Pass `event` (the log's canonical form of it) or say why not.
    pub fn check(&mut self, event: Event) -> Result<Event, Refused> {
        let event = canonical(event);
        match event {
            Event::Range { t_nanos, anchor_id, range_m, .. } => {
                if !(range_m.is_finite() && (self.min_range_m..=self.max_range_m).contains(&range_m)) {
                    return Err(Refused::BadRange {
                        t_nanos,
                        anchor_id,
                        range_m,
                        max_range_m: self.max_range_m,
                        min_range_m: self.min_range_m,
                    });
                }
                match self.ranges.check(t_nanos, &mut self.poses) {
                    Order::Taken => {}
                    Order::Backwards(previous_nanos) => {
                        return Err(Refused::RangeBackwards { t_nanos, previous_nanos });
                    }
                    Order::Jump(previous_nanos) => return Err(Refused::RangeJump { t_nanos, previous_nanos }),
                }
            }
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m } => {
                if !(lat_deg.abs() <= 90.0
                    && lon_deg.abs() <= 180.0
                    && heading_deg.is_finite()
                    && sigma_m.is_none_or(|s| s.is_finite() && s > 0.0))
                {
                    return Err(Refused::BadPose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m });
                }
                match self.poses.check(t_nanos, &mut self.ranges) {
                    Order::Taken => {}
                    Order::Backwards(previous_nanos) => return Err(Refused::PoseBackwards { t_nanos, previous_nanos }),
                    Order::Jump(previous_nanos) => return Err(Refused::PoseJump { t_nanos, previous_nanos }),
                }
            }
            Event::Origin { .. } | Event::Anchor { .. } => {}
        }
        Ok(event)
    }
}

/// `event` as its log line reads back (the log's fixed precision).
pub fn canonical(event: Event) -> Event {
    match eventlog::parse_line(0, &event.to_string()) {
        Ok(Some(e)) => e,
        // Non-finite values print as `NaN`/`inf`, which the log refuses: keep the
        // event so the gate names the problem.
        _ => event,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fix at 40 N 1 E, heading north, at `t_nanos`.
    fn fix_at(t_nanos: u64) -> Event {
        Event::Pose { t_nanos, lat_deg: 40.0, lon_deg: 1.0, heading_deg: 0.0, sigma_m: None }
    }

    fn range(t_nanos: u64, range_m: f32) -> Event {
        Event::Range { t_nanos, anchor_id: 7, range_m, labels: None }
    }

    #[test]
    fn bad_values_and_backwards_time_are_refused() {
        let mut g = Gate::default();
        assert!(g.check(range(10, 3.0)).is_ok());
        assert_eq!(g.check(range(11, f32::NAN)).map_err(|e| e.reason()), Err("bad_range"));
        assert_eq!(g.check(range(11, -1.0)).map_err(|e| e.reason()), Err("bad_range"));
        assert!(g.check(range(10, 0.0)).is_ok(), "a log or the simulator: from 0");
        let mut live = Gate::for_devices(DEFAULT_MAX_RANGE_M);
        for (k, below_floor) in [0.0, -0.0, 1e-45, 0.0499].into_iter().enumerate() {
            let refused = live.check(range(20 + k as u64, below_floor)).map_err(|e| e.reason());
            assert_eq!(refused, Err("bad_range"), "{below_floor}");
        }
        assert!(live.check(range(30, 0.05)).is_ok());
        for absurd in [8388.607, 1e38, 3.4e38] {
            assert_eq!(g.check(range(11, absurd)).map_err(|e| e.reason()), Err("bad_range"), "{absurd}");
        }
        assert!(g.check(range(10, DEFAULT_MAX_RANGE_M)).is_ok());
        assert_eq!(g.check(range(10, DEFAULT_MAX_RANGE_M + 1.0)).map_err(|e| e.reason()), Err("bad_range"));
        // A configured maximum, capped at the absolute one.
        let mut far = Gate::new(500.0);
        assert!(far.check(range(10, 450.0)).is_ok());
        let mut capped = Gate::new(1e9);
        assert_eq!(capped.check(range(10, 1001.0)).map_err(|e| e.reason()), Err("bad_range"));
        assert_eq!(g.check(range(9, 1.0)).map_err(|e| e.reason()), Err("range_time_backwards"));
        assert!(g.check(range(10, 1.0)).is_ok());
        let pose = |t_nanos, lat_deg| Event::Pose { t_nanos, lat_deg, lon_deg: 1.0, heading_deg: 0.0, sigma_m: None };
        assert!(g.check(pose(5, 40.0)).is_ok());
        assert_eq!(g.check(pose(6, 91.0)).map_err(|e| e.reason()), Err("bad_pose"));
        assert_eq!(g.check(pose(4, 40.0)).map_err(|e| e.reason()), Err("pose_time_backwards"));
    }

    #[test]
    fn one_stamp_from_the_future_is_refused_and_the_stream_goes_on() {
        let mut g = Gate::default();
        let s = 1_000_000_000;
        assert!(g.check(fix_at(s)).is_ok() && g.check(range(s, 3.0)).is_ok());
        assert_eq!(g.check(range(1_000_000_000 * s, 3.0)).map_err(|e| e.reason()), Err("range_time_jump"));
        // The ranges after it are in order: the glitch did not move the clock.
        assert!(g.check(range(2 * s, 3.0)).is_ok());
        assert_eq!(g.check(fix_at(u64::MAX)).map_err(|e| e.reason()), Err("pose_time_jump"));
        assert!(g.check(fix_at(2 * s)).is_ok());
        // Ranges resuming after a 5-minute gap while the poses went on are in order.
        for k in 1..=30 {
            assert!(g.check(fix_at((2 + 10 * k) * s)).is_ok());
        }
        assert!(g.check(range(301 * s, 3.0)).is_ok());
    }

    #[test]
    fn a_real_jump_is_taken_once_the_events_after_it_agree() {
        let mut g = Gate::default();
        let s = 1_000_000_000;
        assert!(g.check(range(s, 3.0)).is_ok());
        // A recording resumed an hour later: the first events are refused, the third is taken.
        let later = 3600 * s;
        for k in 0..u64::from(JUMP_CONFIRMATIONS) - 1 {
            assert_eq!(g.check(range(later + k, 3.0)).map_err(|e| e.reason()), Err("range_time_jump"));
        }
        assert!(g.check(range(later + 10, 3.0)).is_ok());
        assert!(g.check(range(later + 20, 3.0)).is_ok());
        // Poses that jump to the same hour are near the ranges' clock: in order at once.
        assert!(
            g.check(Event::Pose { t_nanos: later + 30, lat_deg: 1.0, lon_deg: 1.0, heading_deg: 0.0, sigma_m: None })
                .is_ok()
        );
    }

    #[test]
    fn future_ranges_while_the_poses_go_on_are_outliers_not_a_jump() {
        // The audit's repro: three ranges in a row stamped far ahead, the poses on time.
        let mut g = Gate::default();
        let ms = 1_000_000;
        let mut refused = 0;
        for k in 0..200u64 {
            let t = 1000 * ms + k * 100 * ms;
            assert!(g.check(fix_at(t)).is_ok(), "poses stay continuous at {k}");
            for a in 0..8u64 {
                let future = (50..53).contains(&k) && a < 3;
                let stamp = if future { t + 3_600_000 * ms + a * ms } else { t + a * ms };
                match g.check(range(stamp, 3.0)) {
                    Ok(_) => assert!(!future, "a future range at {k} was taken"),
                    Err(e) => {
                        assert!(future, "range {k}/{a} refused: {}", e.reason());
                        assert_eq!(e.reason(), "range_time_jump");
                        refused += 1;
                    }
                }
            }
        }
        assert_eq!(refused, 9, "every future range dropped, nothing else");
        // A burst within one bin is an outlier even with no pose in between.
        let mut g = Gate::default();
        assert!(g.check(fix_at(1000 * ms)).is_ok() && g.check(range(1000 * ms, 3.0)).is_ok());
        for a in 0..5 {
            assert!(g.check(range(3_600_000 * ms + a, 3.0)).is_err());
        }
        assert!(g.check(range(1001 * ms, 3.0)).is_ok());
    }

    #[test]
    fn a_jump_of_both_streams_is_taken_at_once() {
        let mut g = Gate::default();
        let s = 1_000_000_000;
        assert!(g.check(fix_at(s)).is_ok() && g.check(range(s, 3.0)).is_ok());
        let later = 3600 * s;
        assert!(g.check(range(later, 3.0)).is_err(), "alone, a jump waits");
        assert!(g.check(fix_at(later + 1)).is_ok(), "the poses jumped too: both taken");
        assert!(g.check(range(later + 2, 3.0)).is_ok());
    }

    #[test]
    fn canonical_is_the_logged_precision() {
        let e = canonical(Event::Range { t_nanos: 1, anchor_id: 2, range_m: 3.123_456_7, labels: None });
        assert_eq!(e, Event::Range { t_nanos: 1, anchor_id: 2, range_m: 3.1235, labels: None });
        assert_eq!(canonical(e), e);
    }
}
