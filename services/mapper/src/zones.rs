//! Work zones from mapped cones: which cones are one zone, its direction
//! of travel and what it does to the lanes. Pure: no IPC. The vehicle's
//! mapper makes its zones with it, and the fleet its fused ones.
//!
//! Published cones less than [`ZONE_GAP_M`] apart (through each other) are
//! one zone. Its road direction is the principal axis of the tag positions
//! that ranged its cones (the vehicle's path by the zone), pointed the way
//! of the lane beside the cones: where the tag went both ways (out on one
//! lane, back on the other), the way whose positions lie nearer the cones;
//! where it went one way only, that way. Its cones are ordered along it.
//! Its vehicle impact is judged from the cones against that lane: a line of
//! cones whose distance from the path changes by [`TAPER_M`] or more from
//! its first third to its last is a taper, closing a lane (merge away from
//! the cones' side); a line at a steady distance leaves every lane open.
//! Fewer than three cones say nothing: `unknown`.

use serde::{Deserialize, Serialize};

/// Cones closer than this (to some cone of the zone) are one zone, metres:
/// wider than any gap within a zone (tapers space cones up to 20 m, work
/// areas spread tens of metres), far below the kilometres between zones.
pub const ZONE_GAP_M: f64 = 60.0;

/// A change this large in the cones' distance from the path along the zone
/// makes it a taper, metres (half a lane).
pub const TAPER_M: f64 = 1.5;

/// What a zone does to the lanes of its road in its direction, in the
/// vocabulary of WZDx `VehicleImpact` (its values, as the feeds write them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleImpact {
    AllLanesOpen,
    SomeLanesClosed,
    SomeLanesClosedMergeLeft,
    SomeLanesClosedMergeRight,
    AllLanesOpenShiftLeft,
    AllLanesOpenShiftRight,
    Unknown,
}

/// One published cone, with where the tag was when it was ranged.
#[derive(Debug, Clone, PartialEq)]
pub struct ZoneCone {
    /// Radio id.
    pub anchor_id: u32,
    /// East/north metres in the map's frame.
    pub position_m: [f64; 2],
    /// WGS84 degrees.
    pub lat_lon_deg: [f64; 2],
    /// Tag positions it was ranged from, in the order they came (a sample).
    pub tags_m: Vec<[f64; 2]>,
}

/// One work zone of the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappedZone {
    /// Its lowest radio id: names the zone (and its road event).
    pub key_anchor_id: u32,
    /// Its cones' radio ids in the direction of travel.
    pub anchor_ids: Vec<u32>,
    /// The direction of travel, degrees clockwise from north (`None`: no path).
    pub heading_deg: Option<f64>,
    /// What its cones do to the lanes.
    pub impact: VehicleImpact,
}

/// The zones of `cones`, by their lowest radio id.
pub fn zones(cones: &[ZoneCone]) -> Vec<MappedZone> {
    let points: Vec<[f64; 2]> = cones.iter().map(|c| c.position_m).collect();
    let (mut order, mut roots) = (Vec::new(), Vec::new());
    link_roots(&points, &mut order, &mut roots);
    let mut groups: std::collections::BTreeMap<usize, Vec<&ZoneCone>> = std::collections::BTreeMap::new();
    for (cone, r) in cones.iter().zip(&roots) {
        groups.entry(*r).or_default().push(cone);
    }
    let mut out: Vec<MappedZone> = groups.into_values().map(|members| zone(&members)).collect();
    out.sort_by_key(|z| z.key_anchor_id);
    out
}

/// Single linkage of `points` under [`ZONE_GAP_M`]: `roots[i]` is the
/// least index of the points a chain of [`linked`] gaps joins to
/// `points[i]` (one zone's). The points are swept in `order`, sorted along
/// the axis they spread most on, so that each is compared only with those
/// within the gap along it. `order` and `roots` are the caller's storage:
/// within their capacity nothing is allocated.
pub fn link_roots(points: &[[f64; 2]], order: &mut Vec<usize>, roots: &mut Vec<usize>) {
    let spread = |axis: usize| {
        let values = points.iter().map(|p| p[axis]);
        values.clone().fold(f64::NEG_INFINITY, f64::max) - values.fold(f64::INFINITY, f64::min)
    };
    let axis = usize::from(spread(1) > spread(0));
    order.clear();
    order.extend(0..points.len());
    order.sort_unstable_by(|&a, &b| {
        let (a, b) = (points[a], points[b]);
        a[axis].total_cmp(&b[axis]).then(a[1 - axis].total_cmp(&b[1 - axis]))
    });
    roots.clear();
    roots.extend(0..points.len());
    fn root(roots: &mut [usize], mut i: usize) -> usize {
        while roots[i] != i {
            roots[i] = roots[roots[i]];
            i = roots[i];
        }
        i
    }
    for (k, &i) in order.iter().enumerate() {
        for &j in &order[k + 1..] {
            if points[j][axis] - points[i][axis] >= ZONE_GAP_M {
                break;
            }
            if linked(points[i], points[j]) {
                let (a, b) = (root(roots, i), root(roots, j));
                roots[a.max(b)] = a.min(b);
            }
        }
    }
    for i in 0..points.len() {
        roots[i] = root(roots, i);
    }
}

/// Whether cones at `a` and `b` are one zone's: closer than [`ZONE_GAP_M`].
pub fn linked(a: [f64; 2], b: [f64; 2]) -> bool {
    distance(a, b) < ZONE_GAP_M
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// One zone from its cones.
fn zone(members: &[&ZoneCone]) -> MappedZone {
    let key_anchor_id = members.iter().map(|c| c.anchor_id).min().unwrap_or(0);
    let tags: Vec<[f64; 2]> = members.iter().flat_map(|c| c.tags_m.iter().copied()).collect();
    let Some((centre, along)) = path_axis(&tags, members) else {
        let mut anchor_ids: Vec<u32> = members.iter().map(|c| c.anchor_id).collect();
        anchor_ids.sort_unstable();
        return MappedZone { key_anchor_id, anchor_ids, heading_deg: None, impact: VehicleImpact::Unknown };
    };
    let left = [-along[1], along[0]];
    let project = |p: [f64; 2], axis: [f64; 2]| (p[0] - centre[0]) * axis[0] + (p[1] - centre[1]) * axis[1];
    let mut placed: Vec<(f64, f64, u32)> =
        members.iter().map(|c| (project(c.position_m, along), project(c.position_m, left), c.anchor_id)).collect();
    placed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
    let impact = if placed.len() < 3 {
        VehicleImpact::Unknown
    } else {
        let third = placed.len().div_ceil(3);
        let median = |v: &[(f64, f64, u32)]| {
            let d: Vec<f64> = v.iter().map(|p| p.1.abs()).collect();
            formats::stats::median(&d)
        };
        let change = median(&placed[placed.len() - third..]) - median(&placed[..third]);
        let sides: Vec<f64> = placed.iter().map(|p| p.1).collect();
        let right = formats::stats::median(&sides) < 0.0;
        match (change.abs() >= TAPER_M, right) {
            (false, _) => VehicleImpact::AllLanesOpen,
            (true, true) => VehicleImpact::SomeLanesClosedMergeLeft,
            (true, false) => VehicleImpact::SomeLanesClosedMergeRight,
        }
    };
    MappedZone {
        key_anchor_id,
        anchor_ids: placed.iter().map(|p| p.2).collect(),
        heading_deg: Some(along[0].atan2(along[1]).to_degrees().rem_euclid(360.0)),
        impact,
    }
}

/// Tag positions a way must hold to be a lane of its own.
const MIN_WAY_TAGS: usize = 3;

/// A point on the lane beside the cones and the unit axis along it, pointed
/// the way that lane is driven; `None` for fewer than two distinct positions.
fn path_axis(tags: &[[f64; 2]], members: &[&ZoneCone]) -> Option<([f64; 2], [f64; 2])> {
    let (centre, along) = formats::stats::principal_axis(tags)?;
    let left = [-along[1], along[0]];
    let lateral = |p: [f64; 2]| (p[0] - centre[0]) * left[0] + (p[1] - centre[1]) * left[1];
    // Each cone's tags in the order ranged: which way the tag was going at each.
    let mut ways: [Vec<[f64; 2]>; 2] = [Vec::new(), Vec::new()];
    for c in members {
        for w in c.tags_m.windows(2) {
            let step = (w[1][0] - w[0][0]) * along[0] + (w[1][1] - w[0][1]) * along[1];
            if step != 0.0 {
                ways[usize::from(step < 0.0)].push(w[1]);
            }
        }
    }
    let cones = members.iter().map(|c| lateral(c.position_m)).sum::<f64>() / members.len() as f64;
    let nearest = ways
        .iter()
        .enumerate()
        .filter(|(_, w)| w.len() >= MIN_WAY_TAGS)
        .map(|(k, w)| {
            let n = w.len() as f64;
            let mean = [w.iter().map(|p| p[0]).sum::<f64>() / n, w.iter().map(|p| p[1]).sum::<f64>() / n];
            (k, (lateral(mean) - cones).abs(), mean)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1));
    match nearest {
        Some((0, _, lane)) => Some((lane, along)),
        Some((_, _, lane)) => Some((lane, [-along[0], -along[1]])),
        None => first_way(centre, along, members),
    }
}

/// `centre` and `along` pointed the way the vehicle first drove (the cone
/// ranged longest: its first quarter of ranges), for tags too few to tell
/// their ways apart.
fn first_way(centre: [f64; 2], mut along: [f64; 2], members: &[&ZoneCone]) -> Option<([f64; 2], [f64; 2])> {
    let longest = members.iter().max_by_key(|c| c.tags_m.len())?;
    let first = longest.tags_m.first()?;
    let later = longest.tags_m.get(longest.tags_m.len() / 4)?;
    if (later[0] - first[0]) * along[0] + (later[1] - first[1]) * along[1] < 0.0 {
        along = [-along[0], -along[1]];
    }
    Some((centre, along))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cones at `(along, left)` of a road heading east past the origin, driven eastward.
    fn site(first_id: u32, at: [f64; 2], cones: &[[f64; 2]]) -> Vec<ZoneCone> {
        let tags: Vec<[f64; 2]> = (0..200).map(|k| [at[0] - 100.0 + k as f64, at[1]]).collect();
        cones
            .iter()
            .enumerate()
            .map(|(i, c)| ZoneCone {
                anchor_id: first_id + i as u32,
                position_m: [at[0] + c[0], at[1] + c[1]],
                lat_lon_deg: [0.0, 0.0],
                tags_m: tags.clone(),
            })
            .collect()
    }

    #[test]
    fn cones_kilometres_apart_are_zones_of_their_own_each_judged_by_its_shape() {
        // A taper on the right closing in (merge left), a steady line on the left, a lone cone.
        let taper = site(30, [0.0, 0.0], &[[0.0, -5.0], [10.0, -4.0], [20.0, -3.0], [30.0, -2.0], [40.0, -2.0]]);
        let shoulder = site(10, [2000.0, 0.0], &[[0.0, 4.0], [15.0, 4.2], [30.0, 3.9], [45.0, 4.1]]);
        let lone = site(5, [5000.0, 0.0], &[[0.0, 3.0]]);
        let mut all: Vec<ZoneCone> = [taper, shoulder, lone].concat();
        all.reverse();
        let zones = zones(&all);
        assert_eq!(zones.iter().map(|z| z.key_anchor_id).collect::<Vec<_>>(), [5, 10, 30]);
        let [lone, shoulder, taper] = [&zones[0], &zones[1], &zones[2]];
        assert_eq!(taper.anchor_ids, [30, 31, 32, 33, 34], "in the direction of travel");
        assert_eq!(taper.impact, VehicleImpact::SomeLanesClosedMergeLeft);
        assert_eq!(shoulder.impact, VehicleImpact::AllLanesOpen);
        assert_eq!(lone.impact, VehicleImpact::Unknown);
        let heading = taper.heading_deg.unwrap();
        assert!((heading - 90.0).abs() < 1e-6, "eastward: {heading}");
    }

    #[test]
    fn the_direction_is_the_way_the_vehicle_first_drove() {
        let mut westward = site(1, [0.0, 0.0], &[[0.0, 3.0], [10.0, 4.0], [20.0, 5.0]]);
        for c in &mut westward {
            c.tags_m.reverse();
        }
        let z = &zones(&westward)[0];
        assert!((z.heading_deg.unwrap() - 270.0).abs() < 1e-6, "{z:?}");
        assert_eq!(z.anchor_ids, [3, 2, 1]);
        // Driving west, the cones are on the right, closing in on the path: merge left.
        assert_eq!(z.impact, VehicleImpact::SomeLanesClosedMergeLeft);
        // No path: no direction, no judgement.
        let mut blind = site(1, [0.0, 0.0], &[[0.0, 3.0], [10.0, 4.0], [20.0, 5.0]]);
        blind.iter_mut().for_each(|c| c.tags_m.clear());
        let z = &zones(&blind)[0];
        assert_eq!((z.heading_deg, z.impact), (None, VehicleImpact::Unknown));
    }

    #[test]
    fn a_zone_passed_both_ways_is_the_way_of_the_lane_beside_it() {
        // Out east on the lane at north 0, back west on the lane at north 3.6.
        let both_ways: Vec<[f64; 2]> =
            (0..100).map(|k| [k as f64 - 50.0, 0.0]).chain((0..100).map(|k| [50.0 - k as f64, 3.6])).collect();
        let zone_at = |north: [f64; 3]| -> Vec<ZoneCone> {
            north
                .iter()
                .enumerate()
                .map(|(i, n)| ZoneCone {
                    anchor_id: 1 + i as u32,
                    position_m: [-20.0 + 20.0 * i as f64, *n],
                    lat_lon_deg: [0.0, 0.0],
                    tags_m: both_ways.clone(),
                })
                .collect()
        };
        // North of the westbound lane, closing in on it: the westbound lanes' zone, a taper on their right.
        let north = &zones(&zone_at([5.0, 6.5, 7.6]))[0];
        assert!((north.heading_deg.unwrap() - 270.0).abs() < 0.5, "{north:?}");
        assert_eq!(north.anchor_ids, [3, 2, 1], "westward: {north:?}");
        assert_eq!(north.impact, VehicleImpact::SomeLanesClosedMergeLeft);
        // South of the eastbound lane, a steady line: the eastbound lanes', all open.
        let south = &zones(&zone_at([-3.0, -3.1, -2.9]))[0];
        assert!((south.heading_deg.unwrap() - 90.0).abs() < 0.5, "{south:?}");
        assert_eq!(south.impact, VehicleImpact::AllLanesOpen);
    }
}
