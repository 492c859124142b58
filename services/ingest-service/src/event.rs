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
    /// A range that is NaN, infinite or negative.
    #[error("range {range_m} m from anchor {anchor_id} at t={t_nanos} ns is not a finite non-negative distance")]
    BadRange {
        /// Time.
        t_nanos: u64,
        /// Anchor.
        anchor_id: u32,
        /// The value.
        range_m: f32,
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
            Refused::BadPose { .. } => "bad_pose",
        }
    }
}

/// Per-stream time order and value checks.
#[derive(Debug, Clone, Default)]
pub struct Gate {
    last_range_nanos: Option<u64>,
    last_pose_nanos: Option<u64>,
}

impl Gate {
    /// Pass `event` (the log's canonical form of it) or say why not.
    pub fn check(&mut self, event: Event) -> Result<Event, Refused> {
        let event = canonical(event);
        match event {
            Event::Range { t_nanos, anchor_id, range_m, .. } => {
                if !range_m.is_finite() || range_m < 0.0 {
                    return Err(Refused::BadRange { t_nanos, anchor_id, range_m });
                }
                if let Some(previous_nanos) = self.last_range_nanos.filter(|p| t_nanos < *p) {
                    return Err(Refused::RangeBackwards { t_nanos, previous_nanos });
                }
                self.last_range_nanos = Some(t_nanos);
            }
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg } => {
                if !(lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0 && heading_deg.is_finite()) {
                    return Err(Refused::BadPose { t_nanos, lat_deg, lon_deg, heading_deg });
                }
                if let Some(previous_nanos) = self.last_pose_nanos.filter(|p| t_nanos < *p) {
                    return Err(Refused::PoseBackwards { t_nanos, previous_nanos });
                }
                self.last_pose_nanos = Some(t_nanos);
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
        assert_eq!(g.check(range(9, 1.0)).map_err(|e| e.reason()), Err("range_time_backwards"));
        assert!(g.check(range(10, 1.0)).is_ok());
        let pose = |t_nanos, lat_deg| Event::Pose { t_nanos, lat_deg, lon_deg: 1.0, heading_deg: 0.0 };
        assert!(g.check(pose(5, 40.0)).is_ok());
        assert_eq!(g.check(pose(6, 91.0)).map_err(|e| e.reason()), Err("bad_pose"));
        assert_eq!(g.check(pose(4, 40.0)).map_err(|e| e.reason()), Err("pose_time_backwards"));
    }

    #[test]
    fn canonical_is_the_logged_precision() {
        let e = canonical(Event::Range { t_nanos: 1, anchor_id: 2, range_m: 3.123_456_7, labels: None });
        assert_eq!(e, Event::Range { t_nanos: 1, anchor_id: 2, range_m: 3.1235, labels: None });
        assert_eq!(canonical(e), e);
    }
}
