//! The fleet's map: every vehicle's passes associated cone by cone, fused
//! by their covariances, and kept current as cones are moved or taken away.
//!
//! * **Frame.** Positions are fused in one local east/north plane (the
//!   first report's first cone is its origin, kept for good); covariances
//!   come in each vehicle's local east/north axes, which are the same axes.
//! * **Association.** A cone whose radio reports an anchor id goes to the
//!   current track of that id. One without goes to the nearest current track
//!   without an id by Mahalanobis distance (the track's and the cone's
//!   covariances together), within [`FleetOptions::associate_gate`]; cones of
//!   one report are assigned greedily, nearest first, one per track. A cone
//!   that finds no track starts one.
//! * **Fusion.** Information form: a track holds the sum of its passes'
//!   inverse covariances and of their inverse-covariance-weighted
//!   positions. Each report's covariance first gets
//!   [`FleetOptions::floor_sd_m`] added to its diagonal: vehicles' RTK
//!   positions differ by centimetres, and a solve's covariance does not know
//!   its ranges' bias.
//! * **Open and closed passes.** A vehicle sends its pass's whole map again
//!   and again as it grows; each send replaces what that vehicle's open pass
//!   gave every track, so nothing is counted twice and the feed is current.
//!   When a pass closes its contribution becomes the track's for good.
//! * **Moved cones.** When a pass closes, a cone that lies beyond
//!   [`FleetOptions::move_gate`] (chi-square, 2 degrees of freedom) of its
//!   track's closed estimate is held as the track's *candidate*; a second
//!   closed pass that also disagrees with the track and agrees with the
//!   candidate moves the cone: the track is retired (`Moved`) and a new one
//!   starts from the two passes. A pass that agrees with the track clears
//!   the candidate.
//! * **Removed cones.** A closed pass whose path came within its range limit
//!   of a track and did not report it counts a miss; after
//!   [`FleetOptions::remove_after_passes`] misses in a row the track is
//!   retired (`Unseen`). A pass that reports it clears the misses. Retired
//!   tracks leave the map (the counters keep them), so that it stays the
//!   size of the zones it maps however long it runs.

use std::collections::BTreeMap;

use formats::frame::LocalFrame;
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::report::{ConeReport, PassReport, ReportError};

/// How the fleet associates, fuses and retires.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetOptions {
    /// Chi-square gate (2 dof) of nearest-neighbour association (13.8: p = 0.001).
    pub associate_gate: f64,
    /// Chi-square gate (2 dof) beyond which a closed pass disagrees with its track.
    pub move_gate: f64,
    /// Standard deviation added to every report's covariance, m.
    pub floor_sd_m: f64,
    /// Closed passes in range that miss a cone before it is removed.
    pub remove_after_passes: u32,
}

impl Default for FleetOptions {
    fn default() -> Self {
        Self { associate_gate: 13.82, move_gate: 13.82, floor_sd_m: 0.1, remove_after_passes: 3 }
    }
}

/// Information-form estimate of a position: `Lambda = sum Sigma^-1`, `eta = sum Sigma^-1 x`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Info {
    /// `[ee, en, nn]` of Lambda, 1/m^2.
    pub lambda: [f64; 3],
    /// eta, 1/m.
    pub eta: [f64; 2],
    /// Passes summed.
    pub passes: u32,
}

impl Info {
    fn of(position_m: Vector2<f64>, cov: Matrix2<f64>) -> Self {
        let l = cov.try_inverse().unwrap_or_else(Matrix2::zeros);
        let eta = l * position_m;
        Self { lambda: [l[(0, 0)], l[(0, 1)], l[(1, 1)]], eta: [eta[0], eta[1]], passes: 1 }
    }

    fn lambda(&self) -> Matrix2<f64> {
        let [ee, en, nn] = self.lambda;
        Matrix2::new(ee, en, en, nn)
    }

    fn add(&self, other: &Info) -> Info {
        Info {
            lambda: std::array::from_fn(|k| self.lambda[k] + other.lambda[k]),
            eta: [self.eta[0] + other.eta[0], self.eta[1] + other.eta[1]],
            passes: self.passes + other.passes,
        }
    }

    /// Mean and covariance, if anything was summed.
    pub fn estimate(&self) -> Option<(Vector2<f64>, Matrix2<f64>)> {
        if self.passes == 0 {
            return None;
        }
        let cov = self.lambda().try_inverse()?;
        Some((cov * Vector2::new(self.eta[0], self.eta[1]), cov))
    }
}

/// Path points a track keeps of the pass that drove nearest it.
pub const TRACK_PATH_POINTS: usize = 16;

/// A pass's path replaces a track's when it comes this much nearer the
/// cone, m: the lane beside it against the other (3.6 m), not two drives
/// down the same lane.
pub const NEARER_PATH_M: f64 = 1.0;

/// The points of `path` within `limit_m` of `at`, at most
/// [`TRACK_PATH_POINTS`] of them spread evenly, in the order driven.
fn path_by(path: &[[f64; 2]], at: [f64; 2], limit_m: f64) -> Vec<[f64; 2]> {
    let near: Vec<[f64; 2]> = path.iter().copied().filter(|p| (p[0] - at[0]).hypot(p[1] - at[1]) <= limit_m).collect();
    if near.len() <= TRACK_PATH_POINTS {
        return near;
    }
    let last = near.len() - 1;
    (0..TRACK_PATH_POINTS).map(|k| near[k * last / (TRACK_PATH_POINTS - 1)]).collect()
}

/// Why a track stopped being current.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Retired {
    /// Its cone was seen elsewhere by two closed passes in a row.
    Moved,
    /// Passes in range stopped seeing it.
    Unseen,
}

/// One cone as the fleet knows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Track {
    /// Fleet-wide id, never reused.
    pub id: u64,
    /// The anchor's radio id, where known.
    pub anchor_id: Option<u32>,
    /// What closed passes gave it.
    pub closed: Info,
    /// What each vehicle's open pass gives it now.
    pub open: BTreeMap<String, Info>,
    /// A position two passes must agree on before the cone is moved there.
    pub candidate: Option<Info>,
    /// Closed passes in range in a row that did not report it.
    pub misses: u32,
    /// When it was last reported, Unix nanoseconds.
    pub last_seen_unix_nanos: u64,
    /// Why it is no longer current, if it is not.
    pub retired: Option<Retired>,
    /// When it was first reported, Unix nanoseconds.
    pub first_seen_unix_nanos: u64,
    /// Where the pass that drove nearest it drove by it (the first of
    /// those within [`NEARER_PATH_M`] of each other): its path within the
    /// pass's range limit, local m, in the order driven, at most
    /// [`TRACK_PATH_POINTS`]. Its zone's direction of travel and what the
    /// zone does to the lanes are judged against it: the lane beside the
    /// cones, as the vehicle's mapper judges them, and the same whichever
    /// way a later pass drives by.
    pub path_m: Vec<[f64; 2]>,
    /// The vehicle and pass [`Self::path_m`] is of.
    pub path_of: Option<(String, u64)>,
}

impl Track {
    /// Its current estimate: closed and open passes together.
    pub fn estimate(&self) -> Option<(Vector2<f64>, Matrix2<f64>)> {
        self.open.values().fold(self.closed, |acc, i| acc.add(i)).estimate()
    }

    fn is_current(&self) -> bool {
        self.retired.is_none()
    }
}

/// What the fleet has counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct FleetCounters {
    /// Reports taken.
    pub reports: u64,
    /// Reports refused (bad content), by [`PassReport::check`].
    pub refused: u64,
    /// Reports of a pass already closed, or older than the vehicle's open one: ignored.
    pub stale: u64,
    /// Passes closed and fused.
    pub passes_closed: u64,
    /// Tracks started.
    pub tracks_started: u64,
    /// Cones moved.
    pub moved: u64,
    /// Cones removed after passes stopped seeing them.
    pub removed: u64,
}

/// The fleet's map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetMap {
    options: FleetOptions,
    /// `[lat, lon]` of the local frame's origin, set by the first report.
    origin: Option<[f64; 2]>,
    tracks: Vec<Track>,
    next_id: u64,
    /// Per vehicle: its open pass and the last pass it closed.
    vehicles: BTreeMap<String, VehicleState>,
    counters: FleetCounters,
    /// Bumped by every change of what the feed shows.
    version: u64,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub(crate) struct VehicleState {
    open: Option<u64>,
    last_closed: Option<u64>,
}

/// A current cone of the fleet's map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedCone {
    /// Fleet-wide track id.
    pub track_id: u64,
    /// The anchor's radio id, where known.
    pub anchor_id: Option<u32>,
    /// Local east/north, m.
    pub position_m: [f64; 2],
    /// WGS84 `[lat, lon]`, degrees.
    pub lat_lon_deg: [f64; 2],
    /// Covariance `[ee, en, nn]`, m^2.
    pub cov_m2: [f64; 3],
    /// Closed passes fused.
    pub passes: u32,
}

/// A cone without a radio id is published under its fleet track id with
/// this bit set, so that it cannot take a radio's id.
pub const TRACK_ID_BIT: u32 = 1 << 31;

impl FusedCone {
    /// The id the feeds publish it under: its radio's, else its track's
    /// with [`TRACK_ID_BIT`] set.
    pub fn feed_id(&self) -> u32 {
        self.anchor_id.unwrap_or(TRACK_ID_BIT | (self.track_id as u32 & !TRACK_ID_BIT))
    }
}

/// One work zone of the fleet's map: current cones less than
/// [`mapper::zones::ZONE_GAP_M`] apart, judged against the paths of the
/// passes that last reported them.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetZone {
    /// Its key, cones (by [`FusedCone::feed_id`], in the direction of
    /// travel), direction and vehicle impact.
    pub zone: mapper::zones::MappedZone,
    /// Its cones' track ids, in the same order.
    pub track_ids: Vec<u64>,
    /// The most closed passes any of its cones has fused.
    pub passes: u32,
    /// When a pass first reported one of its cones, Unix nanoseconds.
    pub first_seen_unix_nanos: u64,
    /// When a pass last reported one of its cones, Unix nanoseconds.
    pub last_seen_unix_nanos: u64,
    /// Where vehicles drove by it: each distinct pass path its cones keep
    /// ([`Track::path_m`]), local m, in the order driven.
    pub paths_m: Vec<Vec<[f64; 2]>>,
}

impl FleetMap {
    /// An empty map.
    pub fn new(options: FleetOptions) -> Self {
        Self {
            options,
            origin: None,
            tracks: Vec::new(),
            next_id: 1,
            vehicles: BTreeMap::new(),
            counters: FleetCounters::default(),
            version: 0,
        }
    }

    /// What was counted.
    pub fn counters(&self) -> FleetCounters {
        self.counters
    }

    /// Every current track (a retired one is dropped once counted).
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Changes with everything the feed shows.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The local frame, once a report set it.
    pub fn frame(&self) -> Option<LocalFrame> {
        self.origin.map(|[lat, lon]| LocalFrame::new(lat, lon))
    }

    /// The current cones, by track id.
    pub fn cones(&self) -> Vec<FusedCone> {
        let Some(frame) = self.frame() else { return Vec::new() };
        self.tracks
            .iter()
            .filter(|t| t.is_current())
            .filter_map(|t| {
                let (x, cov) = t.estimate()?;
                Some(FusedCone {
                    track_id: t.id,
                    anchor_id: t.anchor_id,
                    position_m: [x[0], x[1]],
                    lat_lon_deg: frame.to_geodetic([x[0], x[1]]),
                    cov_m2: [cov[(0, 0)], cov[(0, 1)], cov[(1, 1)]],
                    passes: t.closed.passes,
                })
            })
            .collect()
    }

    /// The work zones of the current cones ([`Self::cones`]), by key.
    pub fn zones(&self, cones: &[FusedCone]) -> Vec<FleetZone> {
        let by_id: BTreeMap<u64, &Track> = self.tracks.iter().map(|t| (t.id, t)).collect();
        let track = |id: u64| by_id.get(&id).copied();
        let zone_cones: Vec<mapper::zones::ZoneCone> = cones
            .iter()
            .map(|c| mapper::zones::ZoneCone {
                anchor_id: c.feed_id(),
                position_m: c.position_m,
                lat_lon_deg: c.lat_lon_deg,
                tags_m: track(c.track_id).map(|t| t.path_m.clone()).unwrap_or_default(),
            })
            .collect();
        let by_feed_id: BTreeMap<u32, &FusedCone> = cones.iter().map(|c| (c.feed_id(), c)).collect();
        mapper::zones::zones(&zone_cones)
            .into_iter()
            .map(|zone| {
                let members: Vec<&FusedCone> =
                    zone.anchor_ids.iter().filter_map(|id| by_feed_id.get(id).copied()).collect();
                let tracks: Vec<&Track> = members.iter().filter_map(|c| track(c.track_id)).collect();
                let mut passes_by: Vec<&(String, u64)> = Vec::new();
                let mut paths_m = Vec::new();
                for t in &tracks {
                    if let Some(of) = &t.path_of
                        && t.path_m.len() >= 2
                        && !passes_by.contains(&of)
                    {
                        passes_by.push(of);
                        paths_m.push(t.path_m.clone());
                    }
                }
                FleetZone {
                    paths_m,
                    track_ids: members.iter().map(|c| c.track_id).collect(),
                    passes: members.iter().map(|c| c.passes).max().unwrap_or(0),
                    first_seen_unix_nanos: tracks.iter().map(|t| t.first_seen_unix_nanos).min().unwrap_or(0),
                    last_seen_unix_nanos: tracks.iter().map(|t| t.last_seen_unix_nanos).max().unwrap_or(0),
                    zone,
                }
            })
            .collect()
    }

    /// Take one report. A refused report changes nothing and is counted.
    pub fn apply(&mut self, report: &PassReport) -> Result<(), ReportError> {
        if let Err(e) = report.check() {
            self.counters.refused += 1;
            return Err(e);
        }
        let state = self.vehicles.entry(report.vehicle.clone()).or_default();
        let stale = state.last_closed.is_some_and(|c| report.pass <= c) || state.open.is_some_and(|o| report.pass < o);
        if stale {
            self.counters.stale += 1;
            return Ok(());
        }
        self.counters.reports += 1;
        // A newer pass closes the open one as it last stood.
        if let Some(open) = state.open.filter(|&o| o < report.pass) {
            state.last_closed = Some(open);
            state.open = None;
            self.close_open(&report.vehicle, None);
        }
        let origin = *self.origin.get_or_insert_with(|| {
            report.cones.first().map_or(report.path.first().copied().unwrap_or([0.0, 0.0]), |c| [c.lat_deg, c.lon_deg])
        });
        let frame = LocalFrame::new(origin[0], origin[1]);
        let cones: Vec<(Vector2<f64>, Matrix2<f64>, &ConeReport)> =
            report.cones.iter().map(|c| (self.local(&frame, c), self.covariance(c), c)).collect();
        // Replace what this vehicle's open pass gave.
        for t in &mut self.tracks {
            t.open.remove(&report.vehicle);
        }
        let assigned = self.associate(&cones);
        let path: Vec<[f64; 2]> = report.path.iter().map(|p| frame.to_local(p[0], p[1])).collect();
        for ((x, cov, c), track) in cones.iter().zip(assigned) {
            let index = match track {
                Some(i) => i,
                None => self.start_track(c.anchor_id),
            };
            let t = &mut self.tracks[index];
            t.open.insert(report.vehicle.clone(), Info::of(*x, *cov));
            if t.first_seen_unix_nanos == 0 {
                t.first_seen_unix_nanos = report.end_unix_nanos.max(1);
            }
            t.last_seen_unix_nanos = t.last_seen_unix_nanos.max(report.end_unix_nanos);
            let same = t.path_of.as_ref().is_none_or(|(v, p)| *v == report.vehicle && *p == report.pass);
            let by = path_by(&path, [x[0], x[1]], report.range_limit_m);
            let nearer =
                distance_to_path_m([x[0], x[1]], &by) + NEARER_PATH_M < distance_to_path_m([x[0], x[1]], &t.path_m);
            if (same || nearer) && !by.is_empty() {
                t.path_m = by;
                t.path_of = Some((report.vehicle.clone(), report.pass));
            }
        }
        let state = self.vehicles.entry(report.vehicle.clone()).or_default();
        if report.closed {
            state.open = None;
            state.last_closed = Some(report.pass);
            self.close_open(&report.vehicle, Some((&path, report.range_limit_m)));
        } else {
            state.open = Some(report.pass);
        }
        // Retired tracks (counted) and tentative ones no open pass gives anything any more.
        self.tracks.retain(|t| t.retired.is_none() && (t.closed.passes > 0 || !t.open.is_empty()));
        self.version += 1;
        Ok(())
    }

    fn local(&self, frame: &LocalFrame, c: &ConeReport) -> Vector2<f64> {
        let [e, n] = frame.to_local(c.lat_deg, c.lon_deg);
        Vector2::new(e, n)
    }

    fn covariance(&self, c: &ConeReport) -> Matrix2<f64> {
        let [ee, en, nn] = c.cov_m2;
        let floor = self.options.floor_sd_m.powi(2);
        Matrix2::new(ee + floor, en, en, nn + floor)
    }

    /// Each cone's track index, or `None` for a new one.
    fn associate(&self, cones: &[(Vector2<f64>, Matrix2<f64>, &ConeReport)]) -> Vec<Option<usize>> {
        let mut out = vec![None; cones.len()];
        let mut taken = vec![false; self.tracks.len()];
        let mut pairs = Vec::new();
        for (k, (x, cov, c)) in cones.iter().enumerate() {
            match c.anchor_id {
                Some(id) => {
                    let found = self.tracks.iter().position(|t| t.is_current() && t.anchor_id == Some(id));
                    if let Some(i) = found {
                        out[k] = Some(i);
                        taken[i] = true;
                    }
                }
                None => {
                    for (i, t) in self.tracks.iter().enumerate() {
                        if !t.is_current() || t.anchor_id.is_some() {
                            continue;
                        }
                        if let Some(d2) = t.estimate().and_then(|(m, p)| mahalanobis2(x - m, cov + p))
                            && d2 <= self.options.associate_gate
                        {
                            pairs.push((d2, k, i));
                        }
                    }
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, k, i) in pairs {
            if out[k].is_none() && !taken[i] {
                out[k] = Some(i);
                taken[i] = true;
            }
        }
        out
    }

    fn start_track(&mut self, anchor_id: Option<u32>) -> usize {
        self.tracks.push(Track {
            id: self.next_id,
            anchor_id,
            closed: Info::default(),
            open: BTreeMap::new(),
            candidate: None,
            misses: 0,
            last_seen_unix_nanos: 0,
            retired: None,
            first_seen_unix_nanos: 0,
            path_m: Vec::new(),
            path_of: None,
        });
        self.next_id += 1;
        self.counters.tracks_started += 1;
        self.tracks.len() - 1
    }

    /// Make `vehicle`'s open contributions closed: move checks on each, and
    /// (with the pass's local path and range limit) misses for the tracks
    /// it should have seen.
    fn close_open(&mut self, vehicle: &str, seen_from: Option<(&[[f64; 2]], f64)>) {
        self.counters.passes_closed += 1;
        let options = self.options;
        let mut moved = Vec::new();
        for (index, t) in self.tracks.iter_mut().enumerate() {
            if !t.is_current() {
                continue;
            }
            match t.open.remove(vehicle) {
                Some(pass) => {
                    t.misses = 0;
                    let disagrees = t.closed.estimate().zip(pass.estimate()).is_some_and(|((m, p), (x, c))| {
                        mahalanobis2(x - m, p + c).is_some_and(|d2| d2 > options.move_gate)
                    });
                    if !disagrees {
                        t.closed = t.closed.add(&pass);
                        t.candidate = None;
                        continue;
                    }
                    let confirms =
                        t.candidate.and_then(|c| c.estimate()).zip(pass.estimate()).is_some_and(|((m, p), (x, c))| {
                            mahalanobis2(x - m, p + c).is_some_and(|d2| d2 <= options.move_gate)
                        });
                    match (confirms, t.candidate) {
                        (true, Some(candidate)) => moved.push((index, candidate.add(&pass))),
                        _ => t.candidate = Some(pass),
                    }
                }
                None => {
                    let in_range = seen_from.is_some_and(|(path, limit)| {
                        t.closed.estimate().is_some_and(|(m, _)| distance_to_path_m([m[0], m[1]], path) <= limit)
                    });
                    if in_range && t.closed.passes > 0 {
                        t.misses += 1;
                        if t.misses >= options.remove_after_passes {
                            t.retired = Some(Retired::Unseen);
                            self.counters.removed += 1;
                        }
                    }
                }
            }
        }
        for (index, info) in moved {
            let anchor_id = self.tracks[index].anchor_id;
            let last_seen = self.tracks[index].last_seen_unix_nanos;
            let path_m = std::mem::take(&mut self.tracks[index].path_m);
            let path_of = self.tracks[index].path_of.take();
            self.tracks[index].retired = Some(Retired::Moved);
            self.tracks[index].open.clear();
            self.counters.moved += 1;
            let new = self.start_track(anchor_id);
            let t = &mut self.tracks[new];
            t.closed = info;
            t.first_seen_unix_nanos = last_seen;
            t.last_seen_unix_nanos = last_seen;
            t.path_m = path_m;
            t.path_of = path_of;
        }
    }
}

/// The map as format version 1 of the store kept it: its tracks kept no
/// first sighting and no path. Read once, when a store of that version is
/// opened; a track's first sighting becomes its last, its path empty
/// until a pass reports it again.
pub(crate) mod v1 {
    use std::collections::BTreeMap;

    use serde::{Deserialize, Serialize};

    use super::{FleetCounters, FleetOptions, Info, Retired, VehicleState};

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    pub(crate) struct Track {
        id: u64,
        anchor_id: Option<u32>,
        closed: Info,
        open: BTreeMap<String, Info>,
        candidate: Option<Info>,
        misses: u32,
        last_seen_unix_nanos: u64,
        retired: Option<Retired>,
    }

    /// The map's fields in their order (postcard writes a struct as the
    /// tuple of its fields): options, origin, tracks, next id, vehicles,
    /// counters, version.
    pub(crate) type FleetMap =
        (FleetOptions, Option<[f64; 2]>, Vec<Track>, u64, BTreeMap<String, VehicleState>, FleetCounters, u64);

    /// The current map of a version-1 one.
    pub(crate) fn upgrade(
        (options, origin, tracks, next_id, vehicles, counters, version): FleetMap,
    ) -> super::FleetMap {
        let tracks = tracks
            .into_iter()
            .map(|t| super::Track {
                id: t.id,
                anchor_id: t.anchor_id,
                closed: t.closed,
                open: t.open,
                candidate: t.candidate,
                misses: t.misses,
                last_seen_unix_nanos: t.last_seen_unix_nanos,
                retired: t.retired,
                first_seen_unix_nanos: t.last_seen_unix_nanos,
                path_m: Vec::new(),
                path_of: None,
            })
            .collect();
        super::FleetMap { options, origin, tracks, next_id, vehicles, counters, version }
    }

    /// A version-1 copy of `m`, as an older conemap wrote it.
    #[cfg(test)]
    pub(crate) fn of(m: &super::FleetMap) -> FleetMap {
        let tracks = m
            .tracks
            .iter()
            .map(|t| Track {
                id: t.id,
                anchor_id: t.anchor_id,
                closed: t.closed,
                open: t.open.clone(),
                candidate: t.candidate,
                misses: t.misses,
                last_seen_unix_nanos: t.last_seen_unix_nanos,
                retired: t.retired,
            })
            .collect();
        (m.options, m.origin, tracks, m.next_id, m.vehicles.clone(), m.counters, m.version)
    }
}

/// `d^T S^-1 d`, if `S` is invertible.
fn mahalanobis2(d: Vector2<f64>, s: Matrix2<f64>) -> Option<f64> {
    s.try_inverse().map(|inv| (d.transpose() * inv * d)[(0, 0)])
}

/// Distance from `p` to the polyline `path` (to its point for one point; infinite for none), m.
pub fn distance_to_path_m(p: [f64; 2], path: &[[f64; 2]]) -> f64 {
    let point = |a: [f64; 2]| (p[0] - a[0]).hypot(p[1] - a[1]);
    match path {
        [] => f64::INFINITY,
        [a] => point(*a),
        _ => path
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let len2 = dx * dx + dy * dy;
                let t =
                    if len2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
                point([a[0] + t * dx, a[1] + t * dy])
            })
            .fold(f64::INFINITY, f64::min),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const ORIGIN: [f64; 2] = [40.0, -3.0];

    /// A pass by `vehicle` reporting `cones` (anchor id, local position),
    /// each with noise of `sd_m` and that covariance, driving along the
    /// east axis from -50 to 50 m.
    fn pass(vehicle: &str, n: u64, cones: &[(Option<u32>, [f64; 2])], sd_m: f64, rng: &mut ChaCha8Rng) -> PassReport {
        let frame = LocalFrame::new(ORIGIN[0], ORIGIN[1]);
        let noise = Normal::new(0.0, sd_m).unwrap();
        PassReport {
            vehicle: vehicle.into(),
            pass: n,
            closed: true,
            start_unix_nanos: n * 1_000,
            end_unix_nanos: n * 1_000 + 500,
            path: vec![frame.to_geodetic([-50.0, 0.0]), frame.to_geodetic([50.0, 0.0])],
            range_limit_m: 40.0,
            cones: cones
                .iter()
                .map(|(id, p)| {
                    let noisy = [p[0] + noise.sample(rng), p[1] + noise.sample(rng)];
                    ConeReport::at_local(&frame, *id, noisy, [sd_m * sd_m, 0.0, sd_m * sd_m], 40)
                })
                .collect(),
        }
    }

    fn options() -> FleetOptions {
        FleetOptions { floor_sd_m: 0.0, ..FleetOptions::default() }
    }

    fn error_m(map: &FleetMap, truth: [f64; 2], anchor: Option<u32>) -> f64 {
        let frame = LocalFrame::new(ORIGIN[0], ORIGIN[1]);
        map.cones()
            .iter()
            .filter(|c| anchor.is_none() || c.anchor_id == anchor)
            .map(|c| {
                let p = frame.to_local(c.lat_lon_deg[0], c.lat_lon_deg[1]);
                (p[0] - truth[0]).hypot(p[1] - truth[1])
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn passes_fuse_by_their_covariances_with_and_without_anchor_ids() {
        for id in [Some(5), None] {
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut map = FleetMap::new(options());
            let truth = [3.0, 8.0];
            for n in 0..50 {
                map.apply(&pass(&format!("v{}", n % 3), n, &[(id, truth)], 0.5, &mut rng)).unwrap();
            }
            let cones = map.cones();
            assert_eq!(cones.len(), 1, "{id:?}: one track, {cones:?}");
            assert_eq!(cones[0].passes, 50);
            // 50 passes of sd 0.5: the fused sd is 0.5 / sqrt(50) = 0.071 m.
            assert!((cones[0].cov_m2[0].sqrt() - 0.5 / 50f64.sqrt()).abs() < 1e-6, "{:?}", cones[0].cov_m2);
            assert!(error_m(&map, truth, id) < 0.25, "{id:?}: {}", error_m(&map, truth, id));
        }
    }

    #[test]
    fn a_moved_cone_moves_on_the_second_pass_that_sees_it_there_and_a_still_one_never() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut map = FleetMap::new(options());
        let (still, before, after) = ([-10.0, 6.0], [10.0, 6.0], [12.0, 6.0]);
        let mut n = 0;
        for _ in 0..10 {
            map.apply(&pass("a", n, &[(Some(1), still), (Some(2), before)], 0.1, &mut rng)).unwrap();
            n += 1;
        }
        map.apply(&pass("a", n, &[(Some(1), still), (Some(2), after)], 0.1, &mut rng)).unwrap();
        n += 1;
        assert!(error_m(&map, before, Some(2)) < 0.2, "one pass does not move it");
        map.apply(&pass("a", n, &[(Some(1), still), (Some(2), after)], 0.1, &mut rng)).unwrap();
        n += 1;
        assert!(error_m(&map, after, Some(2)) < 0.2, "two do: {}", error_m(&map, after, Some(2)));
        assert_eq!(map.counters().moved, 1);
        assert_eq!(map.tracks().len(), 2, "the retired track left the map");
        for _ in 0..100 {
            map.apply(&pass("a", n, &[(Some(1), still), (Some(2), after)], 0.1, &mut rng)).unwrap();
            n += 1;
        }
        assert_eq!(map.counters().moved, 1, "no still cone moved over 100 passes");
        assert_eq!(map.cones().len(), 2);
    }

    #[test]
    fn a_cone_passes_stop_seeing_is_removed_and_one_out_of_range_is_kept() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut map = FleetMap::new(options());
        let (near, far) = ([0.0, 5.0], [0.0, 30.0]);
        for n in 0..3 {
            map.apply(&pass("a", n, &[(Some(1), near), (Some(2), far)], 0.1, &mut rng)).unwrap();
        }
        // Later passes hear neither cone 2 (taken away) nor, from a shorter range, cone 3.
        for n in 3..5 {
            let mut r = pass("a", n, &[(Some(1), near)], 0.1, &mut rng);
            r.range_limit_m = 40.0;
            map.apply(&r).unwrap();
        }
        assert_eq!(map.cones().len(), 2, "two misses of three");
        let mut r = pass("a", 5, &[(Some(1), near)], 0.1, &mut rng);
        r.range_limit_m = 40.0;
        map.apply(&r).unwrap();
        assert_eq!(map.cones().len(), 1);
        assert_eq!(map.counters().removed, 1);
        // A cone beyond every pass's range limit is not missed.
        for n in 6..12 {
            let mut r = pass("a", n, &[(Some(1), near)], 0.1, &mut rng);
            r.range_limit_m = 10.0;
            if n == 6 {
                r.cones.push(pass("b", 0, &[(Some(9), [0.0, 25.0])], 0.1, &mut rng).cones[0]);
            }
            map.apply(&r).unwrap();
        }
        assert!(map.cones().iter().any(|c| c.anchor_id == Some(9)), "out of range: kept");
    }

    #[test]
    fn an_open_pass_counts_once_however_often_it_is_sent_and_stale_reports_are_counted() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut map = FleetMap::new(options());
        let mut r = pass("a", 0, &[(Some(1), [0.0, 5.0])], 0.3, &mut rng);
        r.closed = false;
        for _ in 0..5 {
            map.apply(&r).unwrap();
        }
        assert_eq!(map.tracks()[0].open.len(), 1);
        assert_eq!(map.cones()[0].passes, 0, "open: current in the feed, not closed");
        let sd = map.cones()[0].cov_m2[0].sqrt();
        assert!((sd - 0.3).abs() < 1e-9, "counted once: {sd}");
        // The next pass closes it as it last stood.
        map.apply(&pass("a", 1, &[(Some(1), [0.0, 5.0])], 0.3, &mut rng)).unwrap();
        assert_eq!(map.cones()[0].passes, 2);
        map.apply(&pass("a", 1, &[(Some(1), [0.0, 5.0])], 0.3, &mut rng)).unwrap();
        assert_eq!(map.counters().stale, 1);
        let mut bad = pass("a", 2, &[(Some(1), [0.0, 5.0])], 0.3, &mut rng);
        bad.cones[0].cov_m2[0] = -1.0;
        assert!(map.apply(&bad).is_err());
        assert_eq!(map.counters().refused, 1);
        assert_eq!(map.cones()[0].passes, 2, "a refused report changes nothing");
    }

    #[test]
    fn distance_to_a_path() {
        let path = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        assert_eq!(distance_to_path_m([5.0, 3.0], &path), 3.0);
        assert_eq!(distance_to_path_m([13.0, 5.0], &path), 3.0);
        assert_eq!(distance_to_path_m([-3.0, -4.0], &path), 5.0);
        assert_eq!(distance_to_path_m([1.0, 1.0], &[]), f64::INFINITY);
    }
}
