//! Events as the pipeline carries them, and the checks every source's
//! events pass before they are published.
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
    #[error("range {range_m} m from anchor {anchor_id} at t={t_nanos} ns is not a distance from 0 to {max_range_m} m")]
    BadRange {
        /// Time.
        t_nanos: u64,
        /// Anchor.
        anchor_id: u32,
        /// The value.
        range_m: f32,
        /// The gate's maximum.
        max_range_m: f32,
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
    /// A fix outside [-90, 90] x [-180, 180] degrees or with a non-finite heading.
    #[error("pose at t={t_nanos} ns has latitude {lat_deg}, longitude {lon_deg}, heading {heading_deg}")]
    BadPose {
        /// Time.
        t_nanos: u64,
        /// Latitude.
        lat_deg: f64,
        /// Longitude.
        lon_deg: f64,
        /// Heading.
        heading_deg: f64,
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

/// The longest range taken by default ([`crate::service::IngestConfig`]'s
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

/// One stream's clock: its newest event and a jump waiting for confirmation.
#[derive(Debug, Clone, Copy, Default)]
struct StreamClock {
    last_nanos: Option<u64>,
    /// The newest unconfirmed jumped stamp and how many in a row agreed.
    jump: Option<(u64, u32)>,
}

/// What a stream's clock makes of a stamp.
enum Order {
    Taken,
    Backwards(u64),
    Jump(u64),
}

impl StreamClock {
    /// Check `t` against this stream and the other stream's newest stamp.
    fn check(&mut self, t: u64, other_nanos: Option<u64>) -> Order {
        let Some(last) = self.last_nanos else {
            // The first event of a stream: it must not jump ahead of the other stream.
            if other_nanos.is_some_and(|o| t > o.saturating_add(MAX_TIME_JUMP_NANOS)) {
                return self.jumped(t, other_nanos.unwrap_or(0));
            }
            self.last_nanos = Some(t);
            return Order::Taken;
        };
        if t < last {
            return Order::Backwards(last);
        }
        let near = |clock: u64| t <= clock.saturating_add(MAX_TIME_JUMP_NANOS);
        if near(last) || other_nanos.is_some_and(near) {
            self.last_nanos = Some(t);
            self.jump = None;
            return Order::Taken;
        }
        self.jumped(t, last)
    }

    fn jumped(&mut self, t: u64, previous: u64) -> Order {
        let n = match self.jump {
            Some((p, n)) if t >= p && t - p <= MAX_TIME_JUMP_NANOS => n + 1,
            _ => 1,
        };
        if n >= JUMP_CONFIRMATIONS {
            self.last_nanos = Some(t);
            self.jump = None;
            Order::Taken
        } else {
            self.jump = Some((t, n));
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
}

impl Default for Gate {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_RANGE_M)
    }
}

impl Gate {
    /// A gate that takes ranges up to `max_range_m` (at most [`MAX_RANGE_M`]).
    pub fn new(max_range_m: f32) -> Self {
        Self {
            ranges: StreamClock::default(),
            poses: StreamClock::default(),
            max_range_m: max_range_m.min(MAX_RANGE_M),
        }
    }

    /// Pass `event` (the log's canonical form of it) or say why not.
    pub fn check(&mut self, event: Event) -> Result<Event, Refused> {
        let event = canonical(event);
        match event {
            Event::Range { t_nanos, anchor_id, range_m, .. } => {
                if !(range_m.is_finite() && (0.0..=self.max_range_m).contains(&range_m)) {
                    return Err(Refused::BadRange { t_nanos, anchor_id, range_m, max_range_m: self.max_range_m });
                }
                match self.ranges.check(t_nanos, self.poses.last_nanos) {
                    Order::Taken => {}
                    Order::Backwards(previous_nanos) => {
                        return Err(Refused::RangeBackwards { t_nanos, previous_nanos });
                    }
                    Order::Jump(previous_nanos) => return Err(Refused::RangeJump { t_nanos, previous_nanos }),
                }
            }
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg } => {
                if !(lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0 && heading_deg.is_finite()) {
                    return Err(Refused::BadPose { t_nanos, lat_deg, lon_deg, heading_deg });
                }
                match self.poses.check(t_nanos, self.ranges.last_nanos) {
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

    fn range(t_nanos: u64, range_m: f32) -> Event {
        Event::Range { t_nanos, anchor_id: 7, range_m, labels: None }
    }

    #[test]
    fn bad_values_and_backwards_time_are_refused() {
        let mut g = Gate::default();
        assert!(g.check(range(10, 3.0)).is_ok());
        assert_eq!(g.check(range(11, f32::NAN)).map_err(|e| e.reason()), Err("bad_range"));
        assert_eq!(g.check(range(11, -1.0)).map_err(|e| e.reason()), Err("bad_range"));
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
        let pose = |t_nanos, lat_deg| Event::Pose { t_nanos, lat_deg, lon_deg: 1.0, heading_deg: 0.0 };
        assert!(g.check(pose(5, 40.0)).is_ok());
        assert_eq!(g.check(pose(6, 91.0)).map_err(|e| e.reason()), Err("bad_pose"));
        assert_eq!(g.check(pose(4, 40.0)).map_err(|e| e.reason()), Err("pose_time_backwards"));
    }

    #[test]
    fn one_stamp_from_the_future_is_refused_and_the_stream_goes_on() {
        let mut g = Gate::default();
        let s = 1_000_000_000;
        let pose = |t_nanos| Event::Pose { t_nanos, lat_deg: 40.0, lon_deg: 1.0, heading_deg: 0.0 };
        assert!(g.check(pose(s)).is_ok() && g.check(range(s, 3.0)).is_ok());
        assert_eq!(g.check(range(1_000_000_000 * s, 3.0)).map_err(|e| e.reason()), Err("range_time_jump"));
        // The ranges after it are in order: the glitch did not move the clock.
        assert!(g.check(range(2 * s, 3.0)).is_ok());
        assert_eq!(g.check(pose(u64::MAX)).map_err(|e| e.reason()), Err("pose_time_jump"));
        assert!(g.check(pose(2 * s)).is_ok());
        // Ranges resuming after a 5-minute gap while the poses went on are in order.
        for k in 1..=30 {
            assert!(g.check(pose((2 + 10 * k) * s)).is_ok());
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
        assert!(g.check(Event::Pose { t_nanos: later + 30, lat_deg: 1.0, lon_deg: 1.0, heading_deg: 0.0 }).is_ok());
    }

    #[test]
    fn canonical_is_the_logged_precision() {
        let e = canonical(Event::Range { t_nanos: 1, anchor_id: 2, range_m: 3.123_456_7, labels: None });
        assert_eq!(e, Event::Range { t_nanos: 1, anchor_id: 2, range_m: 3.1235, labels: None });
        assert_eq!(canonical(e), e);
    }
}
