//! The online map: every cone's weighted Gauss-Newton estimate, updated as
//! denoised bins arrive, and the convex-hull work zone. Pure: no IPC.

use formats::LocalFrame;
use ipc_types::{ConeEstimate, DenoisedBin, FrameOrigin, MAX_POLYGON_VERTICES, MapState, N_MAX_ANCHORS, cone_status};
use mapper::{AnchorOutcome, ConvexPolygon, OnlineAnchor, RangeObservation, SolverOptions};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Observations one cone's estimate rests on at most: the newest ones (at
/// 0.1 s bins, five minutes within range). Older ones are let go in one
/// block when twice as many have gathered, so memory stays flat however
/// long the drive, and nothing is allocated per bin.
pub const WINDOW: usize = 3000;

#[derive(Debug)]
struct Cone {
    anchor_id: Option<u32>,
    solver: OnlineAnchor,
    estimate: ConeEstimate,
}

/// Counters of the online map.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MapCounters {
    /// Observations taken.
    pub observations: u64,
    /// Observations refused by the solver (non-finite values).
    pub refused: u64,
    /// Bins without a pose (their ranges cannot be placed).
    pub bins_without_pose: u64,
    /// Solves that failed (ill-conditioned) after a first fix.
    pub failed_updates: u64,
}

/// Antenna heights above the ground, metres: the tag's (on the vehicle)
/// and every cone's (a default, and per radio id where they differ). The
/// mapper solves each cone's planar position from the 3D slant range over
/// their difference. With the tag and the cones at one height the model is
/// the paper's planar one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Heights {
    /// The UWB tag's antenna.
    pub tag_m: f64,
    /// A cone's antenna, unless `cones_m` names its radio id.
    pub cone_m: f64,
    /// Per radio id (a TOML table with string keys: `"17" = 0.4`).
    pub cones_m: BTreeMap<u32, f64>,
}

impl Default for Heights {
    fn default() -> Self {
        Self { tag_m: DEFAULT_ANTENNA_HEIGHT_M, cone_m: DEFAULT_ANTENNA_HEIGHT_M, cones_m: BTreeMap::new() }
    }
}

/// The default height of both antennas, metres: equal heights, so that an
/// unconfigured pipeline solves the planar model.
pub const DEFAULT_ANTENNA_HEIGHT_M: f64 = 1.0;

impl Heights {
    /// The tag's height above the cone `anchor_id`'s antenna.
    pub fn difference_m(&self, anchor_id: u32) -> f64 {
        self.tag_m - self.cones_m.get(&anchor_id).copied().unwrap_or(self.cone_m)
    }

    /// Every height finite and between -10 and 100 m, or the first that is not.
    pub fn check(&self) -> Result<(), String> {
        let named = [("tag_m".to_string(), self.tag_m), ("cone_m".to_string(), self.cone_m)]
            .into_iter()
            .chain(self.cones_m.iter().map(|(id, v)| (format!("cones_m.{id}"), *v)));
        for (key, v) in named {
            if !(v.is_finite() && (-10.0..=100.0).contains(&v)) {
                return Err(format!("heights.{key} = {v} must be a height in metres within -10..=100"));
            }
        }
        Ok(())
    }
}

/// The live map.
#[derive(Debug)]
pub struct OnlineMap {
    heights: Heights,
    cones: Vec<Cone>,
    scratch: Vec<RangeObservation>,
    state: MapState,
    counters: MapCounters,
}

impl Default for OnlineMap {
    fn default() -> Self {
        Self::new(SolverOptions::default(), Heights::default())
    }
}

impl OnlineMap {
    /// An empty map with storage for every slot reserved, solving with
    /// `options` over the antenna `heights`.
    pub fn new(options: SolverOptions, heights: Heights) -> Self {
        let cones = (0..N_MAX_ANCHORS)
            .map(|_| Cone {
                anchor_id: None,
                solver: OnlineAnchor::with_capacity(2 * WINDOW, options),
                estimate: ConeEstimate::default(),
            })
            .collect();
        Self {
            heights,
            cones,
            scratch: Vec::with_capacity(WINDOW),
            state: MapState::default(),
            counters: MapCounters::default(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> MapCounters {
        self.counters
    }

    /// The map after the last bin.
    pub fn state(&self) -> &MapState {
        &self.state
    }

    /// Take one denoised bin (weights `w = m`: no labels on real data).
    pub fn update(&mut self, bin: &DenoisedBin) -> &MapState {
        let b = &bin.bin;
        if b.has_pose == 0 {
            self.counters.bins_without_pose += 1;
        }
        let frame = LocalFrame::new(b.origin.lat_deg, b.origin.lon_deg);
        for s in 0..N_MAX_ANCHORS {
            let owner = (b.owned[s] == 1).then_some(b.anchor_id[s]);
            let cone = &mut self.cones[s];
            if owner != cone.anchor_id {
                cone.solver.reset();
                cone.anchor_id = owner;
                cone.estimate = ConeEstimate { anchor_id: owner.unwrap_or(0), ..ConeEstimate::default() };
            }
            if owner.is_none() || b.mask[s] == 0 || b.has_pose == 0 {
                continue;
            }
            if cone.solver.observations().len() >= 2 * WINDOW {
                self.scratch.clear();
                self.scratch.extend_from_slice(&cone.solver.observations()[WINDOW..]);
                cone.solver.reset();
                // Same capacity, valid observations: cannot fail.
                let _ = cone.solver.extend(&self.scratch);
            }
            let observation = RangeObservation {
                tag_m: b.tag_m,
                range_m: f64::from(bin.denoised_m[s]),
                height_m: self.heights.difference_m(b.anchor_id[s]),
                weight: 1.0,
            };
            if cone.solver.push(observation).is_err() {
                self.counters.refused += 1;
                continue;
            }
            self.counters.observations += 1;
            let outcome = cone.solver.update();
            let e = &mut cone.estimate;
            e.observations = cone.solver.observations().len() as u32;
            match outcome {
                AnchorOutcome::Converged(fit) | AnchorOutcome::MaxIterations(fit) => {
                    e.status = cone_status::LOCALISED;
                    e.iterations = fit.iterations;
                    e.position_m = fit.position_m;
                    e.lat_lon_deg = frame.to_geodetic(fit.position_m);
                    let c = fit.covariance_m2;
                    e.covariance_m2 = [c[0][0], c[0][1], c[1][0], c[1][1]];
                }
                AnchorOutcome::TooFewObservations { .. } => e.status = cone_status::PENDING,
                AnchorOutcome::IllConditioned { .. } => {
                    if e.status == cone_status::LOCALISED || e.status == cone_status::FAILED {
                        e.status = cone_status::FAILED;
                        self.counters.failed_updates += 1;
                    }
                }
            }
        }
        self.rebuild(b.index, b.header.t_sensor_nanos, b.origin);
        &self.state
    }

    fn rebuild(&mut self, bin_index: u64, t_sensor_nanos: u64, origin: FrameOrigin) {
        let st = &mut self.state;
        st.bin_index = bin_index;
        st.header.t_sensor_nanos = t_sensor_nanos;
        st.origin = origin;
        st.n_cones = 0;
        let mut points = [[0.0f64; 2]; N_MAX_ANCHORS];
        let mut n_points = 0;
        for cone in self.cones.iter().filter(|c| c.anchor_id.is_some()) {
            st.cones[st.n_cones as usize] = cone.estimate;
            st.n_cones += 1;
            // A failed update keeps its last fix.
            if cone.estimate.status != cone_status::PENDING {
                points[n_points] = cone.estimate.position_m;
                n_points += 1;
            }
        }
        st.n_polygon_vertices = 0;
        if n_points >= 3
            && let Ok(hull) = ConvexPolygon::hull(&points[..n_points])
        {
            for (i, v) in hull.vertices_m().into_iter().take(MAX_POLYGON_VERTICES).enumerate() {
                st.polygon_m[i] = v;
                st.n_polygon_vertices = i as u32 + 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tag driving a straight line past four cones, with exact ranges.
    fn drive(map: &mut OnlineMap, cones: &[(u32, [f64; 2])], bins: u64) {
        drive_slant(map, cones, bins, &Heights::default());
    }

    /// [`drive`] with the slant ranges of antennas at `heights`.
    fn drive_slant(map: &mut OnlineMap, cones: &[(u32, [f64; 2])], bins: u64, heights: &Heights) {
        for k in 0..bins {
            let tag = [-30.0 + 0.6 * (k % 100) as f64, 2.0 * (k as f64 * 0.05).sin()];
            let mut bin = DenoisedBin::default();
            bin.bin.index = k;
            bin.bin.has_pose = 1;
            bin.bin.tag_m = tag;
            for (s, (id, p)) in cones.iter().enumerate() {
                bin.bin.owned[s] = 1;
                bin.bin.anchor_id[s] = *id;
                bin.bin.mask[s] = 1;
                let dz = heights.difference_m(*id);
                bin.denoised_m[s] = ((tag[0] - p[0]).powi(2) + (tag[1] - p[1]).powi(2) + dz * dz).sqrt() as f32;
            }
            map.update(&bin);
        }
    }

    #[test]
    fn slant_ranges_over_configured_heights_place_the_cones() {
        let cones = [(11, [0.0, 6.0]), (12, [8.0, 6.0]), (13, [6.0, 11.0])];
        let heights = Heights { tag_m: 2.0, cone_m: 0.5, cones_m: BTreeMap::from([(13, 1.2)]) };
        assert_eq!(heights.difference_m(13), 0.8);
        let error = |map_heights: Heights| {
            let mut map = OnlineMap::new(SolverOptions::default(), map_heights);
            drive_slant(&mut map, &cones, 100, &heights);
            let st = map.state();
            st.cones()
                .iter()
                .zip(&cones)
                .map(|(c, (_, p))| (c.position_m[0] - p[0]).hypot(c.position_m[1] - p[1]))
                .fold(0.0, f64::max)
        };
        assert!(error(heights.clone()) < 1e-3, "{}", error(heights.clone()));
        assert!(error(Heights::default()) > 0.05, "planar model on slant ranges");
        let parsed: Heights = toml::from_str("tag_m = 2.0\ncone_m = 0.5\n[cones_m]\n13 = 1.2\n").unwrap();
        assert_eq!(parsed, heights);
        assert!(Heights { tag_m: f64::NAN, ..Heights::default() }.check().unwrap_err().contains("tag_m"));
        let bad = Heights { cones_m: BTreeMap::from([(7, 500.0)]), ..Heights::default() };
        assert!(bad.check().unwrap_err().contains("cones_m.7"));
    }

    #[test]
    fn exact_ranges_place_every_cone_and_the_polygon() {
        let cones = [(11, [0.0, 6.0]), (12, [8.0, 6.0]), (13, [6.0, 11.0]), (14, [2.0, 11.0])];
        let mut map = OnlineMap::default();
        drive(&mut map, &cones, 100);
        let st = map.state();
        assert_eq!(st.n_cones, 4);
        for (c, (id, p)) in st.cones().iter().zip(&cones) {
            assert_eq!(c.anchor_id, *id);
            assert_eq!(c.status, cone_status::LOCALISED);
            let err = ((c.position_m[0] - p[0]).powi(2) + (c.position_m[1] - p[1]).powi(2)).sqrt();
            assert!(err < 1e-3, "cone {id}: error {err} m");
        }
        assert_eq!(st.n_polygon_vertices, 4);
    }

    #[test]
    fn the_window_bounds_storage_and_keeps_the_fix() {
        let cones = [(1, [0.0, 6.0]), (2, [8.0, 6.0]), (3, [6.0, 11.0])];
        let mut map = OnlineMap::default();
        drive(&mut map, &cones, (2 * WINDOW + 10) as u64);
        for cone in &map.cones[..3] {
            assert!(cone.solver.observations().len() <= 2 * WINDOW);
            assert_eq!(cone.solver.capacity(), 2 * WINDOW, "storage never grew");
        }
        assert!(map.state().cones().iter().all(|c| c.status == cone_status::LOCALISED));
    }
}
