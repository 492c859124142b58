//! The pass under way: the cones of the newest map that this pass heard,
//! and the tag's thinned path, as the report the fleet takes.
//!
//! A pass is one zone's: it ends when the vehicle leaves the zone, not
//! when the run does. The cones a pass *heard* are those whose estimate
//! changed while it was under way (the mapper updates a cone only when it
//! is ranged; a cone that gave its slot up keeps its estimate as it was).
//! The vehicle has left the zone once it is farther than
//! [`PassShape::zone_exit_m`] from every cone the pass heard that has a
//! position: the pass closes, and the next one starts there. Where the
//! vehicle is is read at the map's sensor time, not the newest pose's:
//! replayed fast, the poses run seconds of driving ahead of the map. Its path is
//! everything driven since the last pass closed, so that a zone taken away
//! whole (no cone heard) is still a place the next pass drove by, and the
//! fleet counts its cones missed.

use std::collections::{BTreeSet, HashMap, VecDeque};

use fleet::report::{ConeReport, PassReport};
use formats::LocalFrame;
use ipc_types::{ConeEstimate, MapState, cone_status};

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
    /// Farther than this from every cone it heard, the vehicle has left the
    /// pass's zone and the pass closes, m.
    pub zone_exit_m: f64,
}

/// Poses held until a map reaches their time, at most; past it the oldest
/// goes into the path at once (a map that stopped coming holds no pose up).
pub const MAX_PENDING_POSES: usize = 8192;

/// A pose not yet taken: sensor time, latitude, longitude, arrival (Unix ns).
type PendingPose = (u64, f64, f64, u64);

/// What the pass under way holds.
#[derive(Debug)]
pub struct PassBuilder {
    shape: PassShape,
    spacing_m: f64,
    /// Where positions are measured for the path's thinning (the first pose).
    frame: Option<LocalFrame>,
    path: Vec<[f64; 2]>,
    last_path_m: Option<[f64; 2]>,
    /// Poses later than the newest map, oldest first.
    pending: VecDeque<PendingPose>,
    /// The pose at the newest map's time, local m.
    here_m: Option<[f64; 2]>,
    cones: Vec<ConeReport>,
    /// Each cone's estimate in the last map taken, by radio id.
    last_estimates: HashMap<u32, ConeEstimate>,
    /// The map being taken, by radio id (kept to reuse its storage).
    estimates: HashMap<u32, ConeEstimate>,
    /// Whether a map was taken: the first one is what was there before, not what was heard.
    took_map: bool,
    /// Radio ids of the cones this pass heard.
    heard: BTreeSet<u32>,
    /// Where the cones this pass heard are (those with a fit), local m.
    heard_at_m: Vec<[f64; 2]>,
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
            pending: VecDeque::new(),
            here_m: None,
            cones: Vec::new(),
            last_estimates: HashMap::new(),
            estimates: HashMap::new(),
            took_map: false,
            heard: BTreeSet::new(),
            heard_at_m: Vec::new(),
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

    /// Whether the vehicle has left the zone of this pass: it heard a cone
    /// with a position, and the newest pose is farther than
    /// [`PassShape::zone_exit_m`] from every such cone.
    pub fn left_zone(&self) -> bool {
        let Some(here) = self.here_m else { return false };
        !self.heard_at_m.is_empty()
            && self.heard_at_m.iter().all(|p| (here[0] - p[0]).hypot(here[1] - p[1]) > self.shape.zone_exit_m)
    }

    /// Start the next pass where this one ended: no cones heard yet, the
    /// path from the newest pose on.
    pub fn start_next(&mut self) {
        self.spacing_m = self.shape.path_spacing_m;
        self.path.clear();
        self.last_path_m = None;
        self.cones.clear();
        self.heard.clear();
        self.heard_at_m.clear();
        self.start_unix_nanos = None;
        self.changed = false;
        if let (Some(frame), Some(here)) = (self.frame, self.here_m) {
            self.path.push(frame.to_geodetic(here));
            self.last_path_m = Some(here);
        }
    }

    fn stamp(&mut self, now_unix_nanos: u64) {
        self.start_unix_nanos.get_or_insert(now_unix_nanos);
        self.end_unix_nanos = self.end_unix_nanos.max(now_unix_nanos);
    }

    /// Take one antenna fix at sensor time `t_sensor_nanos`: it goes into
    /// the path once a map reaches its time ([`Self::take_map`]).
    pub fn take_pose(&mut self, lat_deg: f64, lon_deg: f64, t_sensor_nanos: u64, now_unix_nanos: u64) {
        if !(lat_deg.is_finite() && lon_deg.is_finite() && lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0) {
            self.bad_poses += 1;
            return;
        }
        self.pending.push_back((t_sensor_nanos, lat_deg, lon_deg, now_unix_nanos));
        while self.pending.len() > MAX_PENDING_POSES {
            if let Some(oldest) = self.pending.pop_front() {
                self.place(oldest);
            }
        }
    }

    /// Take every pose up to sensor time `t_sensor_nanos` into the path
    /// (`u64::MAX`: all of them, at the end of the drive).
    pub fn catch_up(&mut self, t_sensor_nanos: u64) {
        while let Some(&pose) = self.pending.front().filter(|p| p.0 <= t_sensor_nanos) {
            self.pending.pop_front();
            self.place(pose);
        }
    }

    /// The vehicle was here: the pose is the pass's newest, and a path point if far enough on.
    fn place(&mut self, (_, lat_deg, lon_deg, now_unix_nanos): PendingPose) {
        self.stamp(now_unix_nanos);
        let frame = *self.frame.get_or_insert_with(|| LocalFrame::new(lat_deg, lon_deg));
        let here = frame.to_local(lat_deg, lon_deg);
        self.here_m = Some(here);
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

    /// Take the mapper's newest map: the localised cones this pass heard
    /// replace the last map's.
    pub fn take_map(&mut self, map: &MapState, now_unix_nanos: u64) {
        self.catch_up(map.header.t_sensor_nanos);
        self.stamp(now_unix_nanos);
        self.estimates.clear();
        for c in map.cones() {
            if self.took_map && self.last_estimates.get(&c.anchor_id) != Some(c) {
                self.heard.insert(c.anchor_id);
            }
            self.estimates.insert(c.anchor_id, *c);
        }
        std::mem::swap(&mut self.last_estimates, &mut self.estimates);
        self.took_map = true;
        let heard: Vec<&ConeEstimate> = map.cones().iter().filter(|c| self.heard.contains(&c.anchor_id)).collect();
        if let Some(frame) = self.frame {
            self.heard_at_m = heard
                .iter()
                .filter(|c| c.status != cone_status::PENDING && c.lat_lon_deg.iter().all(|v| v.is_finite()))
                .map(|c| frame.to_local(c.lat_lon_deg[0], c.lat_lon_deg[1]))
                .collect();
        }
        let mut unusable = 0;
        let cones: Vec<ConeReport> = heard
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

    fn shape() -> PassShape {
        PassShape {
            vehicle: "van-1".into(),
            range_limit_m: 40.0,
            path_spacing_m: 5.0,
            max_path_points: 8,
            anchor_ids: true,
            zone_exit_m: 150.0,
        }
    }

    #[test]
    fn the_path_is_thinned_and_stays_within_its_cap() {
        let mut b = PassBuilder::new(shape());
        let frame = LocalFrame::new(48.0, 11.0);
        for i in 0..200 {
            let [lat, lon] = frame.to_geodetic([f64::from(i), 0.0]);
            b.take_pose(lat, lon, i as u64, 1_000 + i as u64);
        }
        b.take_pose(f64::NAN, 11.0, 300, 5_000);
        b.catch_up(u64::MAX);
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
        // The first map is what was there before; the next one heard them.
        b.take_map(&MapState::default(), 9);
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

    #[test]
    fn a_pass_is_one_zone_and_closes_once_the_vehicle_has_left_it() {
        // A road east past two zones 2 km apart, whose radios are heard
        // within 40 m (their estimates change), and a cone of an earlier
        // drive that stays in the map as it was (a retired cone).
        let frame = LocalFrame::new(48.0, 11.0);
        let zones: [(u32, f64); 7] =
            [(1, 500.0), (2, 510.0), (3, 520.0), (10, 2500.0), (11, 2515.0), (12, 2530.0), (20, 3200.0)];
        let mut map = MapState { n_cones: zones.len() as u32, ..MapState::default() };
        for (k, (id, x)) in zones.iter().enumerate() {
            map.cones[k] = ConeEstimate {
                anchor_id: *id,
                status: cone_status::LOCALISED,
                observations: 10,
                lat_lon_deg: frame.to_geodetic([*x, 5.0]),
                covariance_m2: [0.04, 0.0, 0.0, 0.04],
                ..ConeEstimate::default()
            };
        }
        let mut b = PassBuilder::new(PassShape { max_path_points: 2000, ..shape() });
        let mut closed: Vec<(PassReport, f64)> = Vec::new();
        // The poses run 30 steps (300 m) ahead of the maps, as in a fast replay.
        let pose = |b: &mut PassBuilder, step: u32| {
            let [lat, lon] = frame.to_geodetic([f64::from(step) * 10.0, 0.0]);
            b.take_pose(lat, lon, u64::from(step), u64::from(step));
        };
        (0..30).for_each(|step| pose(&mut b, step));
        for step in 0..=350_u32 {
            pose(&mut b, step + 30);
            let x = f64::from(step) * 10.0;
            for (k, (id, cx)) in zones.iter().enumerate() {
                if (cx - x).abs() < 40.0 && *id != 20 {
                    map.cones[k].observations += 1;
                }
            }
            map.header.t_sensor_nanos = u64::from(step);
            b.take_map(&map, u64::from(step));
            if b.left_zone() {
                closed.push((b.report(closed.len() as u64, true), x));
                b.start_next();
            }
        }
        let ids = |r: &PassReport| r.cones.iter().filter_map(|c| c.anchor_id).collect::<Vec<_>>();
        assert_eq!(closed.len(), 2, "one pass per zone");
        let [(first, first_left), (second, second_left)] = [&closed[0], &closed[1]];
        assert_eq!(ids(first), [1, 2, 3]);
        assert_eq!(ids(second), [10, 11, 12]);
        // Left once farther than 150 m from the zone's last cone.
        assert_eq!((*first_left, *second_left), (670.0, 2680.0));
        // The next pass drives on from where the last one left.
        let from = frame.to_local(second.path[0][0], second.path[0][1]);
        assert!((from[0] - 670.0).abs() < 1e-6 && from[1].abs() < 1e-6, "{from:?}");
        assert_eq!((second.start_unix_nanos, second.end_unix_nanos), (68, 268));
        // The rest of the drive heard nothing: the cone it went by unchanged is no cone of its pass.
        let rest = b.report(2, true);
        assert!(rest.cones.is_empty() && !b.left_zone() && !rest.path.is_empty(), "{rest:?}");
    }
}
