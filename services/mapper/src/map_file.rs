//! The final map file (`map.json`) and the timeline digest it carries.

use crate::map::{self, OnlineMap};
use ipc_types::{MapState, cone_status};
use serde::{Deserialize, Serialize};

/// One cone of the final map file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappedCone {
    /// Radio id.
    pub anchor_id: u32,
    /// `pending`, `localised`, `failed` or `side_unknown` (a fit held back:
    /// its mirror image across the tag path fits about as well).
    pub status: String,
    /// East/north metres in the map frame.
    pub position_m: [f64; 2],
    /// WGS84 degrees.
    pub lat_lon_deg: [f64; 2],
    /// Row-major 2x2, m^2.
    pub covariance_m2: [f64; 4],
    /// Observations the estimate rests on.
    pub observations: u32,
    /// How much worse the fit's mirror image across the tag path fits its
    /// ranges, in units of their noise ([`map::OnlineMap::mirror_tests`]):
    /// near 0, a single straight pass that cannot tell the two sides apart.
    /// `None` before a fit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror_delta_chi2: Option<f64>,
}

/// The final map file: what a replay must reproduce bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapFile {
    /// Bins mapped.
    pub bins: u64,
    /// Frame origin `[lat, lon]` degrees.
    pub origin_lat_lon_deg: [f64; 2],
    /// Every cone seen.
    pub cones: Vec<MappedCone>,
    /// Work-zone polygon, east/north metres.
    pub polygon_m: Vec<[f64; 2]>,
    /// Hash of every map state published, in order (stamps and sequence
    /// numbers left out): equal digests mean equal map timelines.
    pub timeline_digest: String,
    /// `best-fit` ranges: each cone's last choice between its raw and denoised fits.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fits: Vec<map::FitChoice>,
    /// The work zones of the published cones ([`crate::zones::zones`]).
    #[serde(default)]
    pub zones: Vec<crate::zones::MappedZone>,
}

fn status_name(s: u8) -> &'static str {
    match s {
        cone_status::LOCALISED => "localised",
        cone_status::FAILED => "failed",
        cone_status::SIDE_UNKNOWN => "side_unknown",
        _ => "pending",
    }
}

/// The timeline digest after a map whose state is `state` and whose
/// content digest is `content` ([`OnlineMap::content_digest`]), from the
/// digest before it: XXH3-64 of the digest before, the bin index, the
/// bin's sensor time and the content digest, each a little-endian u64.
pub fn chain_digest(before: u64, state: &MapState, content: u64) -> u64 {
    let mut b = [0u8; 32];
    for (k, v) in [before, state.bin_index, state.header.t_sensor_nanos, content].into_iter().enumerate() {
        b[8 * k..8 * k + 8].copy_from_slice(&v.to_le_bytes());
    }
    xxhash_rust::xxh3::xxh3_64(&b)
}

/// The final map file of `state`.
pub fn map_file(map: &OnlineMap, bins: u64, digest: u64) -> MapFile {
    let (state, mirror) = (map.state(), map.mirror_tests());
    MapFile {
        bins,
        origin_lat_lon_deg: [state.origin.lat_deg, state.origin.lon_deg],
        cones: state
            .cones()
            .iter()
            .map(|c| MappedCone {
                anchor_id: c.anchor_id,
                status: status_name(c.status).into(),
                position_m: c.position_m,
                lat_lon_deg: c.lat_lon_deg,
                covariance_m2: c.covariance_m2,
                observations: c.observations,
                mirror_delta_chi2: mirror.get(&c.anchor_id).copied(),
            })
            .collect(),
        polygon_m: state.polygon().to_vec(),
        timeline_digest: format!("{digest:016x}"),
        fits: map.fit_choices(),
        zones: crate::zones::zones(&map.zone_cones()),
    }
}
