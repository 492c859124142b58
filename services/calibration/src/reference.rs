//! Each range of a recorded drive beside its slant reference: the 3D
//! distance from the tag, where it was when the range was measured, to the
//! surveyed cone.
//!
//! The tag's place is the GNSS antenna's fix interpolated to the range's
//! time (position linearly in the local frame, heading along the shorter
//! arc), moved by the lever arm, at the tag's antenna height.

use std::collections::BTreeMap;
use std::path::Path;

use formats::eventlog::Event;
use formats::frame::angle_diff_rad;
use formats::survey::SurveyedCone;
use formats::{LeverArm, LocalFrame};

/// Longest gap between two fixes a range may fall in, ns: further from a
/// fix, an interpolated tag place is a guess.
pub const MAX_POSE_GAP_NANOS: u64 = 1_000_000_000;

/// Where the tag sits on the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagGeometry {
    /// GNSS antenna to tag.
    pub lever_arm: LeverArm,
    /// Tag antenna height above the ground, metres.
    pub tag_height_m: f64,
}

/// One range and its reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    /// Measurement time, ns.
    pub t_nanos: u64,
    /// Radio id.
    pub anchor_id: u32,
    /// The range as measured, metres.
    pub measured_m: f64,
    /// The slant reference, metres.
    pub reference_m: f64,
}

/// Ranges that got no reference, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unreferenced {
    /// Outside the fixes' span, or in a gap of more than [`MAX_POSE_GAP_NANOS`].
    pub no_pose: u64,
    /// Of an anchor the survey does not hold.
    pub not_surveyed: u64,
    /// Not finite, or negative.
    pub bad_range: u64,
}

/// The fixes of a drive in its local frame, in time order.
struct Track {
    t_nanos: Vec<u64>,
    east_north_m: Vec<[f64; 2]>,
    heading_rad: Vec<f64>,
}

impl Track {
    fn new(events: &[Event], frame: &LocalFrame) -> Self {
        let mut track = Track { t_nanos: Vec::new(), east_north_m: Vec::new(), heading_rad: Vec::new() };
        for e in events {
            if let Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, .. } = *e {
                // A fix not after the last is not a new one (the ingest gate refuses it too).
                if track.t_nanos.last().is_some_and(|&last| t_nanos <= last) {
                    continue;
                }
                track.t_nanos.push(t_nanos);
                track.east_north_m.push(frame.to_local(lat_deg, lon_deg));
                track.heading_rad.push(heading_deg.to_radians());
            }
        }
        track
    }

    /// Antenna place and heading at `t`, if two fixes close enough bracket it.
    fn at(&self, t: u64) -> Option<([f64; 2], f64)> {
        let i = self.t_nanos.partition_point(|&x| x < t);
        if i < self.t_nanos.len() && self.t_nanos[i] == t {
            return Some((self.east_north_m[i], self.heading_rad[i]));
        }
        if i == 0 || i == self.t_nanos.len() {
            return None;
        }
        let (t0, t1) = (self.t_nanos[i - 1], self.t_nanos[i]);
        if t1 - t0 > MAX_POSE_GAP_NANOS {
            return None;
        }
        let f = (t - t0) as f64 / (t1 - t0) as f64;
        let (p0, p1) = (self.east_north_m[i - 1], self.east_north_m[i]);
        let h0 = self.heading_rad[i - 1];
        let heading = h0 + f * angle_diff_rad(h0, self.heading_rad[i]);
        Some(([p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1])], heading))
    }
}

/// Every range of `events` with its slant reference to the cones of `survey`.
pub fn pairs(events: &[Event], survey: &[SurveyedCone], geometry: TagGeometry) -> (Vec<Pair>, Unreferenced) {
    let mut skipped = Unreferenced::default();
    let origin = events.iter().find_map(|e| match *e {
        Event::Origin { lat_deg, lon_deg } | Event::Pose { lat_deg, lon_deg, .. } => Some((lat_deg, lon_deg)),
        _ => None,
    });
    let Some((lat0, lon0)) = origin else {
        skipped.no_pose = events.iter().filter(|e| matches!(e, Event::Range { .. })).count() as u64;
        return (Vec::new(), skipped);
    };
    let frame = LocalFrame::new(lat0, lon0);
    let track = Track::new(events, &frame);
    let cones: BTreeMap<u32, ([f64; 2], f64)> =
        survey.iter().map(|c| (c.anchor_id, (frame.to_local(c.lat_deg, c.lon_deg), c.height_m))).collect();
    let mut out = Vec::new();
    for e in events {
        let Event::Range { t_nanos, anchor_id, range_m, .. } = *e else { continue };
        let measured_m = f64::from(range_m);
        if !(measured_m.is_finite() && measured_m >= 0.0) {
            skipped.bad_range += 1;
            continue;
        }
        let Some(&(cone, cone_height_m)) = cones.get(&anchor_id) else {
            skipped.not_surveyed += 1;
            continue;
        };
        let Some((antenna, heading)) = track.at(t_nanos) else {
            skipped.no_pose += 1;
            continue;
        };
        let tag = geometry.lever_arm.tag_from_antenna(antenna, heading);
        let dz = cone_height_m - geometry.tag_height_m;
        let reference_m = ((tag[0] - cone[0]).powi(2) + (tag[1] - cone[1]).powi(2) + dz * dz).sqrt();
        out.push(Pair { t_nanos, anchor_id, measured_m, reference_m });
    }
    (out, skipped)
}

/// A recorded drive that gives no references, and why.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// The log could not be read.
    #[error("reading {path}: {source}")]
    Read {
        /// The log.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The log does not parse.
    #[error("event log {path}: {source}")]
    Log {
        /// The log.
        path: String,
        /// The line and what is wrong with it.
        #[source]
        source: formats::eventlog::ParseError,
    },
    /// The survey cannot be used.
    #[error(transparent)]
    Survey(#[from] formats::survey::SurveyError),
    /// Not one range of the log has a reference.
    #[error(
        "{log}: no range has a reference ({} outside the fixes, {} of anchors {survey} does not hold, {} bad)",
        .skipped.no_pose, .skipped.not_surveyed, .skipped.bad_range
    )]
    NoReference {
        /// The log.
        log: String,
        /// The survey.
        survey: String,
        /// Why each range had none.
        skipped: Unreferenced,
    },
}

/// Every range of the recorded drive `log` beside its slant reference to
/// the cones of the survey file `survey`.
pub fn load(log: &Path, survey: &Path, geometry: TagGeometry) -> Result<Vec<Pair>, LoadError> {
    let path = log.display().to_string();
    let text = std::fs::read_to_string(log).map_err(|source| LoadError::Read { path: path.clone(), source })?;
    let events =
        formats::eventlog::parse_text(&text).map_err(|source| LoadError::Log { path: path.clone(), source })?;
    let cones = formats::survey::load(survey)?;
    let (found, skipped) = pairs(&events, &cones, geometry);
    if found.is_empty() {
        return Err(LoadError::NoReference { log: path, survey: survey.display().to_string(), skipped });
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tag_between_fixes_with_lever_arm_and_heights() {
        let frame = LocalFrame::new(22.6, 114.2);
        let geo = |p: [f64; 2]| frame.to_geodetic(p);
        let [lat0, lon0] = geo([0.0, 0.0]);
        let [lat1, lon1] = geo([10.0, 0.0]);
        let [clat, clon] = geo([5.0, 4.0]);
        let events = vec![
            Event::Origin { lat_deg: 22.6, lon_deg: 114.2 },
            // Heading east (90 deg), from x = 0 to x = 10 in 1 s.
            Event::Pose { t_nanos: 1_000_000_000, lat_deg: lat0, lon_deg: lon0, heading_deg: 90.0, sigma_m: None },
            Event::Range { t_nanos: 1_500_000_000, anchor_id: 7, range_m: 4.2, labels: None },
            Event::Range { t_nanos: 1_500_000_000, anchor_id: 8, range_m: 4.2, labels: None },
            Event::Range { t_nanos: 9_000_000_000, anchor_id: 7, range_m: 4.2, labels: None },
            Event::Pose { t_nanos: 2_000_000_000, lat_deg: lat1, lon_deg: lon1, heading_deg: 90.0, sigma_m: None },
        ];
        let survey = [SurveyedCone { anchor_id: 7, lat_deg: clat, lon_deg: clon, height_m: 2.0 }];
        // The tag 1 m left of the antenna: heading east, left is north.
        let geometry = TagGeometry { lever_arm: LeverArm { forward_m: 0.0, right_m: -1.0 }, tag_height_m: 0.0 };
        let (pairs, skipped) = pairs(&events, &survey, geometry);
        assert_eq!(skipped, Unreferenced { no_pose: 1, not_surveyed: 1, bad_range: 0 });
        assert_eq!(pairs.len(), 1);
        // Tag at (5, 1), cone at (5, 4), 2 m up: sqrt(9 + 4).
        assert!((pairs[0].reference_m - 13f64.sqrt()).abs() < 1e-6, "{:?}", pairs[0]);
    }
}
