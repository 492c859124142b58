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
//!
//! A cone the vehicle comes back to in the same run (the way back past a
//! zone) is solved by the mapper on everything it had of it: the earlier
//! pass's ranges, or the prior they were let go into, and the new ones. Its
//! estimate holds both passes, and rests on more observations than the
//! earlier pass closed with (a cone the mapper forgot and met again starts
//! from none). The fleet fuses passes as independent, so the report carries
//! what the later pass added to the estimate the earlier one closed with
//! ([`ConeReport::information_since`]), and the fleet's fused estimate is
//! the mapper's own instead of one that counts the first pass twice.

use std::collections::{BTreeSet, HashMap, VecDeque};

use crate::report::{ConeReport, PassReport};
use formats::LocalFrame;
use ipc_types::{ConeEstimate, MapState, cone_status};

/// Whether the mapper's estimate `now` of a cone builds on its estimate
/// `earlier` (of an earlier pass of this run): it rests on more
/// observations. The mapper keeps a cone's ranges, or the prior they were let
/// go into, for as long as it keeps the cone; one it forgot and met again
/// starts over from none.
fn builds_on(now: &ConeReport, earlier: &ConeReport) -> bool {
    now.observations > earlier.observations
}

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
    /// The heard cones as the mapper estimates them (what a later pass of
    /// this run builds on), by radio id.
    cumulative: Vec<(u32, ConeReport)>,
    /// Each cone as the mapper estimated it when the last closed pass of
    /// this run that heard it closed, by radio id.
    closed_before: HashMap<u32, ConeReport>,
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
    /// Cones of closed passes reported as what the pass added to an
    /// earlier pass's estimate.
    pub cones_less_earlier: u64,
    /// Of those, cones less certain than the earlier pass's estimate along
    /// some direction: the earlier pass's figure stands along it.
    pub cones_less_certain: u64,
    /// Cones building on an earlier pass that could not be taken off (a
    /// covariance that is none): reported whole, so that the fleet counts
    /// that pass twice for them.
    pub cones_counted_twice: u64,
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
            cumulative: Vec::new(),
            closed_before: HashMap::new(),
            heard_at_m: Vec::new(),
            start_unix_nanos: None,
            end_unix_nanos: 0,
            changed: false,
            bad_poses: 0,
            unusable_cones: 0,
            cones_less_earlier: 0,
            cones_less_certain: 0,
            cones_counted_twice: 0,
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
        self.cumulative.clear();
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
        let cumulative: Vec<(u32, ConeReport)> = heard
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
                    Some((c.anchor_id, cone))
                }
            })
            .take(crate::report::MAX_CONES_PER_REPORT)
            .collect();
        self.unusable_cones = unusable;
        let cones: Vec<ConeReport> = cumulative
            .iter()
            .map(|(id, cone)| self.since_earlier(*id, cone).map_or(*cone, |(added, _)| added))
            .collect();
        self.cumulative = cumulative;
        if cones != self.cones {
            self.cones = cones;
            self.changed = true;
        }
    }

    /// What the mapper's estimate `cone` of cone `id` adds to the estimate
    /// an earlier closed pass of this run reported, where it builds on that
    /// one ([`ConeReport::information_since`]); `None` to report it whole.
    fn since_earlier(&self, id: u32, cone: &ConeReport) -> Option<(ConeReport, bool)> {
        self.closed_before.get(&id).filter(|e| builds_on(cone, e)).and_then(|e| cone.information_since(e))
    }

    /// Count, for the pass closing, its cones that build on an earlier pass:
    /// taken off it or not; and keep its cones' estimates for the passes after.
    fn close(&mut self) {
        for (id, whole) in &self.cumulative {
            if !self.closed_before.get(id).is_some_and(|e| builds_on(whole, e)) {
                continue;
            }
            match self.since_earlier(*id, whole) {
                Some((_, less_certain)) => {
                    self.cones_less_earlier += 1;
                    self.cones_less_certain += u64::from(less_certain);
                }
                None => self.cones_counted_twice += 1,
            }
        }
        for (id, whole) in &self.cumulative {
            self.closed_before.insert(*id, *whole);
        }
    }

    /// The report of the pass as it stands.
    pub fn report(&mut self, pass: u64, closed: bool) -> PassReport {
        self.changed = false;
        if closed {
            self.close();
        }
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

    /// The estimate of two independent passes fused: `(x, [ee, en, nn])` of
    /// `(x1, C1)` and `(xa, Ca)` in information form.
    fn fused(x1: [f64; 2], c1: [f64; 3], xa: [f64; 2], ca: [f64; 3]) -> ([f64; 2], [f64; 3]) {
        let inv = |[ee, en, nn]: [f64; 3]| {
            let d = ee * nn - en * en;
            [nn / d, -en / d, ee / d]
        };
        let (l1, la) = (inv(c1), inv(ca));
        let l = [l1[0] + la[0], l1[1] + la[1], l1[2] + la[2]];
        let eta = |l: [f64; 3], x: [f64; 2]| [l[0] * x[0] + l[1] * x[1], l[1] * x[0] + l[2] * x[1]];
        let (e1, ea) = (eta(l1, x1), eta(la, xa));
        let c = inv(l);
        let e = [e1[0] + ea[0], e1[1] + ea[1]];
        ([c[0] * e[0] + c[1] * e[1], c[1] * e[0] + c[2] * e[1]], c)
    }

    #[test]
    fn a_cone_passed_again_reports_what_the_second_pass_added_and_the_fleet_fuses_the_mappers_estimate() {
        use crate::fusion::{FleetMap, FleetOptions};
        let frame = LocalFrame::new(48.0, 11.0);
        // The way out: the cone from its ranges alone. The way back: the
        // mapper solves the new ranges (their own estimate xa, Ca) with the
        // first pass's, and publishes the two together.
        let (x1, c1) = ([100.0, 5.0], [0.09, 0.02, 0.25]);
        let (xa, ca) = ([100.3, 4.8], [0.16, -0.03, 0.08]);
        let (x2, c2) = fused(x1, c1, xa, ca);
        let cone = |x: [f64; 2], c: [f64; 3], observations: u32| ConeEstimate {
            anchor_id: 7,
            status: cone_status::LOCALISED,
            observations,
            lat_lon_deg: frame.to_geodetic(x),
            covariance_m2: [c[0], c[1], c[1], c[2]],
            ..ConeEstimate::default()
        };
        let mut map = MapState { n_cones: 1, ..MapState::default() };
        let mut b = PassBuilder::new(shape());
        b.take_map(&map, 1);
        map.cones[0] = cone(x1, c1, 40);
        b.take_map(&map, 2);
        let out = b.report(0, true);
        b.start_next();
        map.cones[0] = cone(x2, c2, 90);
        b.take_map(&map, 3);
        let back = b.report(1, true);
        assert_eq!((b.cones_less_earlier, b.cones_less_certain, b.cones_counted_twice), (1, 0, 0));
        // The way back's report is the new ranges' own estimate.
        let added = back.cones[0];
        let at = LocalFrame::new(out.cones[0].lat_deg, out.cones[0].lon_deg);
        let [e, n] = at.to_local(added.lat_deg, added.lon_deg);
        let xa_local = at.to_local(frame.to_geodetic(xa)[0], frame.to_geodetic(xa)[1]);
        assert!((e - xa_local[0]).abs() < 1e-6 && (n - xa_local[1]).abs() < 1e-6, "{e} {n} against {xa_local:?}");
        for (got, want) in added.cov_m2.iter().zip(ca) {
            assert!((got - want).abs() < 1e-9, "{:?} against {ca:?}", added.cov_m2);
        }
        assert_eq!(added.observations, 50);
        // The fleet, fusing its passes as independent, has the mapper's estimate.
        let options = FleetOptions { floor_sd_m: 0.0, ..FleetOptions::default() };
        let fuse = |reports: &[&PassReport]| {
            let mut fleet = FleetMap::new(options);
            for r in reports {
                fleet.apply(r).unwrap_or_default();
            }
            fleet.cones()[0].cov_m2
        };
        let fleet = fuse(&[&out, &back]);
        for (got, want) in fleet.iter().zip(c2) {
            assert!((got - want).abs() < 1e-9, "fleet {fleet:?} against the mapper's {c2:?}");
        }
        // The estimate reported whole would count the way out twice: more certain than the mapper is.
        let mut whole = back.clone();
        whole.cones[0].cov_m2 = c2;
        whole.cones[0].lat_deg = frame.to_geodetic(x2)[0];
        whole.cones[0].lon_deg = frame.to_geodetic(x2)[1];
        let twice = fuse(&[&out, &whole]);
        assert!(twice[0] < 0.9 * c2[0] && twice[2] < 0.9 * c2[2], "{twice:?} against {c2:?}");
    }

    #[test]
    fn a_cone_that_does_not_build_on_the_earlier_pass_is_reported_whole_and_one_less_certain_adds_nothing() {
        let frame = LocalFrame::new(48.0, 11.0);
        let cone = |c: f64, observations: u32| ConeEstimate {
            anchor_id: 7,
            status: cone_status::LOCALISED,
            observations,
            lat_lon_deg: frame.to_geodetic([50.0, 3.0]),
            covariance_m2: [c, 0.0, 0.0, c],
            ..ConeEstimate::default()
        };
        let mut map = MapState { n_cones: 1, ..MapState::default() };
        let mut b = PassBuilder::new(shape());
        b.take_map(&map, 1);
        map.cones[0] = cone(0.04, 30);
        b.take_map(&map, 2);
        b.report(0, true);
        b.start_next();
        // Solved afresh from fewer observations (the mapper forgot it and met it again): whole.
        map.cones[0] = cone(0.03, 10);
        b.take_map(&map, 3);
        assert_eq!(b.report(1, true).cones[0].cov_m2, [0.03, 0.0, 0.03]);
        assert_eq!((b.cones_less_earlier, b.cones_less_certain, b.cones_counted_twice), (0, 0, 0));
        b.start_next();
        // Built on the last pass but less certain than it (its prior weakened):
        // nothing to add, so the report carries next to no information, at
        // the last pass's position.
        map.cones[0] = cone(0.05, 60);
        b.take_map(&map, 4);
        let r = b.report(2, true).cones[0];
        assert!(r.cov_m2[0] > 1e4 && r.cov_m2[2] > 1e4 && r.cov_m2[1].abs() < 1e-6 * r.cov_m2[0], "{:?}", r.cov_m2);
        let at = LocalFrame::new(48.0, 11.0).to_local(r.lat_deg, r.lon_deg);
        assert!((at[0] - 50.0).abs() < 1e-6 && (at[1] - 3.0).abs() < 1e-6, "{at:?}");
        assert_eq!((b.cones_less_earlier, b.cones_less_certain, b.cones_counted_twice), (1, 1, 0));
    }
}
