//! The pass under way: the newest map's cones and the tag's thinned path,
//! as the report the fleet takes.

use fleet::report::{ConeReport, PassReport};
use formats::LocalFrame;
use ipc_types::{MapState, cone_status};

/// How a pass's report is drawn up.
#[derive(Debug, Clone, PartialEq)]
pub struct PassShape {
    /// The vehicle's id.
    pub vehicle: String,
    /// Beyond this distance from the path a cone is not expected to be heard, m.
    pub range_limit_m: f64,
    /// Path points at least this far apart, m.
    pub path_spacing_m: f64,
    /// The most path points a report carries; past it the spacing doubles.
    pub max_path_points: usize,
    /// Send each cone's anchor id (the radios report one); without it the
    /// fleet associates by position alone.
    pub anchor_ids: bool,
}

/// What the pass under way holds.
#[derive(Debug)]
pub struct PassBuilder {
    shape: PassShape,
    spacing_m: f64,
    /// Where positions are measured for the path's thinning (the first pose).
    frame: Option<LocalFrame>,
    path: Vec<[f64; 2]>,
    last_path_m: Option<[f64; 2]>,
    cones: Vec<ConeReport>,
    start_unix_nanos: Option<u64>,
    end_unix_nanos: u64,
    changed: bool,
    /// Poses that were not a WGS84 position.
    pub bad_poses: u64,
    /// Localised cones of the last map left out: not a position or a
    /// covariance the fleet can use.
    pub unusable_cones: u64,
}

impl PassBuilder {
    /// An empty pass.
    pub fn new(shape: PassShape) -> Self {
        Self {
            spacing_m: shape.path_spacing_m,
            shape,
            frame: None,
            path: Vec::new(),
            last_path_m: None,
            cones: Vec::new(),
            start_unix_nanos: None,
            end_unix_nanos: 0,
            changed: false,
            bad_poses: 0,
            unusable_cones: 0,
        }
    }

    /// Whether anything changed since the last [`Self::report`].
    pub fn changed(&self) -> bool {
        self.changed
    }

    /// Whether the pass has mapped any cone or driven anywhere.
    pub fn is_empty(&self) -> bool {
        self.cones.is_empty() && self.path.is_empty()
    }

    fn stamp(&mut self, now_unix_nanos: u64) {
        self.start_unix_nanos.get_or_insert(now_unix_nanos);
        self.end_unix_nanos = self.end_unix_nanos.max(now_unix_nanos);
    }

    /// Take one antenna fix into the path.
    pub fn take_pose(&mut self, lat_deg: f64, lon_deg: f64, now_unix_nanos: u64) {
        if !(lat_deg.is_finite() && lon_deg.is_finite() && lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0) {
            self.bad_poses += 1;
            return;
        }
        self.stamp(now_unix_nanos);
        let frame = *self.frame.get_or_insert_with(|| LocalFrame::new(lat_deg, lon_deg));
        let here = frame.to_local(lat_deg, lon_deg);
        let far_enough = self.last_path_m.is_none_or(|p| (here[0] - p[0]).hypot(here[1] - p[1]) >= self.spacing_m);
        if !far_enough {
            return;
        }
        self.path.push([lat_deg, lon_deg]);
        self.last_path_m = Some(here);
        self.changed = true;
        if self.path.len() > self.shape.max_path_points.max(2) {
            self.thin(frame);
        }
    }

    /// Double the spacing and keep the points it allows (the first always).
    fn thin(&mut self, frame: LocalFrame) {
        self.spacing_m *= 2.0;
        let mut kept: Vec<[f64; 2]> = Vec::with_capacity(self.path.len() / 2 + 1);
        let mut last: Option<[f64; 2]> = None;
        for p in &self.path {
            let here = frame.to_local(p[0], p[1]);
            if last.is_none_or(|l| (here[0] - l[0]).hypot(here[1] - l[1]) >= self.spacing_m) {
                kept.push(*p);
                last = Some(here);
            }
        }
        self.last_path_m = last;
        self.path = kept;
    }

    /// Take the mapper's newest map: its localised cones replace the last map's.
    pub fn take_map(&mut self, map: &MapState, now_unix_nanos: u64) {
        self.stamp(now_unix_nanos);
        let mut unusable = 0;
        let cones: Vec<ConeReport> = map
            .cones()
            .iter()
            .filter(|c| c.status == cone_status::LOCALISED)
            .filter_map(|c| {
                let [ee, en, ne, nn] = c.covariance_m2;
                let cone = ConeReport {
                    anchor_id: self.shape.anchor_ids.then_some(c.anchor_id),
                    lat_deg: c.lat_lon_deg[0],
                    lon_deg: c.lat_lon_deg[1],
                    cov_m2: [ee, 0.5 * (en + ne), nn],
                    observations: c.observations,
                };
                if cone.problem().is_some() {
                    unusable += 1;
                    None
                } else {
                    Some(cone)
                }
            })
            .take(fleet::report::MAX_CONES_PER_REPORT)
            .collect();
        self.unusable_cones = unusable;
        if cones != self.cones {
            self.cones = cones;
            self.changed = true;
        }
    }

    /// The report of the pass as it stands.
    pub fn report(&mut self, pass: u64, closed: bool) -> PassReport {
        self.changed = false;
        let start = self.start_unix_nanos.unwrap_or(self.end_unix_nanos);
        PassReport {
            vehicle: self.shape.vehicle.clone(),
            pass,
            closed,
            start_unix_nanos: start,
            end_unix_nanos: self.end_unix_nanos.max(start),
            path: self.path.clone(),
            range_limit_m: self.shape.range_limit_m,
            cones: self.cones.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::ConeEstimate;

    fn shape() -> PassShape {
        PassShape {
            vehicle: "van-1".into(),
            range_limit_m: 40.0,
            path_spacing_m: 5.0,
            max_path_points: 8,
            anchor_ids: true,
        }
    }

    #[test]
    fn the_path_is_thinned_and_stays_within_its_cap() {
        let mut b = PassBuilder::new(shape());
        let frame = LocalFrame::new(48.0, 11.0);
        for i in 0..200 {
            let [lat, lon] = frame.to_geodetic([f64::from(i), 0.0]);
            b.take_pose(lat, lon, 1_000 + i as u64);
        }
        b.take_pose(f64::NAN, 11.0, 5_000);
        let r = b.report(0, false);
        assert!(r.path.len() <= 8 && r.path.len() >= 4, "{} points", r.path.len());
        assert_eq!(r.path[0], frame.to_geodetic([0.0, 0.0]));
        assert_eq!(b.bad_poses, 1);
        assert_eq!((r.start_unix_nanos, r.end_unix_nanos), (1_000, 1_199));
        assert_eq!(r.check(), Ok(()));
    }

    #[test]
    fn only_localised_usable_cones_are_reported_and_a_change_is_noticed() {
        let mut b = PassBuilder::new(shape());
        let mut map = MapState { n_cones: 3, ..MapState::default() };
        let good = ConeEstimate {
            anchor_id: 4,
            status: cone_status::LOCALISED,
            observations: 50,
            lat_lon_deg: [48.0, 11.0],
            covariance_m2: [0.04, 0.01, 0.01, 0.09],
            ..ConeEstimate::default()
        };
        map.cones[0] = good;
        map.cones[1] = ConeEstimate { anchor_id: 5, status: cone_status::PENDING, ..good };
        map.cones[2] = ConeEstimate { anchor_id: 6, covariance_m2: [f64::NAN; 4], ..good };
        b.take_map(&map, 10);
        assert!(b.changed());
        let r = b.report(3, true);
        assert_eq!(r.cones.len(), 1);
        assert_eq!(r.cones[0].anchor_id, Some(4));
        assert_eq!(r.cones[0].cov_m2, [0.04, 0.01, 0.09]);
        assert_eq!(b.unusable_cones, 1);
        assert_eq!((r.pass, r.closed), (3, true));
        b.take_map(&map, 11);
        assert!(!b.changed(), "the same map again is no change");
    }
}
