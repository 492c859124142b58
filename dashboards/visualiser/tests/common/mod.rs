//! A synthetic drive past four cones, and the rerun CLI that checks recordings.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use formats::LocalFrame;
use ipc_types::{
    AlignedBin, AnchorTruth, ConeEstimate, DenoisedBin, FrameOrigin, Header, MapState, PoseEvent, RangeEvent,
    cone_status,
};

pub const ORIGIN: FrameOrigin = FrameOrigin { lat_deg: 40.4237, lon_deg: -86.9212 };
pub const ANCHORS: [u32; 4] = [101, 102, 103, 104];
pub const CONES_M: [[f64; 2]; 4] = [[5.0, 3.0], [15.0, 3.5], [25.0, 3.0], [15.0, 8.0]];
pub const BIN_NANOS: u64 = 100_000_000;
pub const BINS: u64 = 30;

/// The rerun CLI: `$CONEMAP_RERUN`, else the repository's `.venv/bin/rerun`.
pub fn rerun_cli() -> PathBuf {
    let path = match std::env::var_os("CONEMAP_RERUN") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/rerun"),
    };
    assert!(
        path.exists(),
        "the rerun CLI is not at {} : run scripts/setup.sh (it installs rerun-sdk 0.36.3 into .venv) \
         or point CONEMAP_RERUN at a rerun 0.36 binary",
        path.display()
    );
    path
}

/// Run `rerun rrd <args> <file>`; panics (with its output) unless it exits 0.
pub fn rrd(args: &[&str], file: &Path) -> String {
    let Output { status, stdout, stderr } = Command::new(rerun_cli())
        .arg("rrd")
        .args(args)
        .arg(file)
        .env("RERUN_ANALYTICS", "0")
        .output()
        .expect("running the rerun CLI");
    let text = format!("{}{}", String::from_utf8_lossy(&stdout), String::from_utf8_lossy(&stderr));
    assert!(status.success(), "rerun rrd {args:?} {} failed ({status}):\n{text}", file.display());
    text
}

/// A fresh scratch directory for one test.
pub fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("conemap-visualiser-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn header(seq: u64, t_sensor_nanos: u64) -> Header {
    Header { seq, t_sensor_nanos, ..Header::default() }
}

fn tag_at(k: u64) -> [f64; 2] {
    [k as f64, 0.5 * (k as f64 * 0.2).sin()]
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Truth of every cone, as the simulator sends it (lat/lon).
pub fn truths() -> Vec<AnchorTruth> {
    let frame = LocalFrame::new(ORIGIN.lat_deg, ORIGIN.lon_deg);
    ANCHORS
        .iter()
        .zip(CONES_M)
        .enumerate()
        .map(|(i, (&anchor_id, p))| {
            let [lat_deg, lon_deg] = frame.to_geodetic(p);
            AnchorTruth { header: header(i as u64, 0), anchor_id, lat_deg, lon_deg, ..AnchorTruth::default() }
        })
        .collect()
}

/// Each anchor is out of sight in one bin of five.
fn visible(anchor_id: u32, k: u64) -> bool {
    !(u64::from(anchor_id) + k).is_multiple_of(5)
}

/// Raw events of bin `k`: a pose and one range per visible anchor.
pub fn events(k: u64) -> (PoseEvent, Vec<RangeEvent>) {
    let frame = LocalFrame::new(ORIGIN.lat_deg, ORIGIN.lon_deg);
    let t = k * BIN_NANOS + BIN_NANOS / 2;
    let [lat_deg, lon_deg] = frame.to_geodetic(tag_at(k));
    let pose = PoseEvent { header: header(k, t), t_nanos: t, lat_deg, lon_deg, heading_rad: 1.5, sigma_m: 0.0 };
    let ranges = ANCHORS
        .iter()
        .zip(CONES_M)
        .filter(|(id, _)| visible(**id, k))
        .map(|(&anchor_id, p)| RangeEvent {
            header: header(k, t),
            t_nanos: t,
            anchor_id,
            range_m: distance(tag_at(k), p) as f32 + 0.05,
            ..RangeEvent::default()
        })
        .collect();
    (pose, ranges)
}

/// Bin `k`: the tag on its way east, anchor slot `i` masked out now and then.
pub fn bin(k: u64) -> AlignedBin {
    let mut bin = AlignedBin {
        header: header(k, (k + 1) * BIN_NANOS),
        index: k,
        origin: ORIGIN,
        tag_m: tag_at(k),
        heading_rad: 1.5,
        has_pose: 1,
        ..AlignedBin::default()
    };
    for (slot, (&id, p)) in ANCHORS.iter().zip(CONES_M).enumerate() {
        bin.owned[slot] = 1;
        bin.anchor_id[slot] = id;
        if visible(id, k) {
            bin.mask[slot] = 1;
            bin.range_m[slot] = distance(bin.tag_m, p) as f32 + 0.05;
        }
    }
    bin
}

pub fn denoised(k: u64) -> DenoisedBin {
    let bin = bin(k);
    let mut out = DenoisedBin { bin, ..DenoisedBin::default() };
    for slot in 0..ANCHORS.len() {
        if bin.mask[slot] == 1 {
            out.denoised_m[slot] = bin.range_m[slot] - 0.05;
        }
    }
    out
}

/// The map after bin `k`: cones localised one by one, a covariance that
/// shrinks and tilts, the polygon from the third cone on.
pub fn map(k: u64) -> MapState {
    let mut map = MapState {
        header: header(k, (k + 1) * BIN_NANOS),
        bin_index: k,
        origin: ORIGIN,
        n_cones: ANCHORS.len() as u32,
        n_in_slots: ANCHORS.len() as u32,
        ..MapState::default()
    };
    let localised = ((k / 5) as usize).min(ANCHORS.len());
    for (slot, (&anchor_id, p)) in ANCHORS.iter().zip(CONES_M).enumerate() {
        let var = 1.0 / (1.0 + k as f64);
        map.cones[slot] = ConeEstimate {
            anchor_id,
            status: if slot < localised { cone_status::LOCALISED } else { cone_status::PENDING },
            observations: k as u32,
            iterations: 3,
            position_m: [p[0] + 0.1, p[1] - 0.1],
            covariance_m2: [2.0 * var, 0.3 * var, 0.3 * var, var],
            ..ConeEstimate::default()
        };
    }
    // The convex hull of the localised cones, counter-clockwise.
    let hull = match localised {
        3 => vec![CONES_M[0], CONES_M[2], CONES_M[1]],
        4 => vec![CONES_M[0], CONES_M[2], CONES_M[3]],
        _ => vec![],
    };
    map.polygon_m[..hull.len()].copy_from_slice(&hull);
    map.n_polygon_vertices = hull.len() as u32;
    map
}

/// Bin `k` of the synthetic drive, everything in it, into `recorder`.
pub fn log_bin(recorder: &mut visualiser::Recorder, k: u64) {
    let (pose, ranges) = events(k);
    recorder.log_pose(&pose).unwrap();
    for range in &ranges {
        recorder.log_range(range).unwrap();
    }
    recorder.log_bin(&bin(k)).unwrap();
    // A model that says its own uncertainty: 5 cm.
    let mut d = denoised(k);
    d.has_variance = 1;
    d.log_variance.fill((0.05f32 * 0.05).ln());
    recorder.log_denoised(&d).unwrap();
    recorder.log_map(&map(k)).unwrap();
}

/// A recorder to `dir/run.rrd`, as the service records by default (no
/// chunk manifest) but rotating every 16 KiB, the truth logged: and the file.
pub fn rotating_recorder(dir: &Path) -> (visualiser::Recorder, PathBuf) {
    let file = dir.join("run.rrd");
    let mut recorder = visualiser::Recorder::open(Some(&file), None, false).unwrap();
    recorder.set_rotation(runtime::rotate::Rotation { segment_bytes: 16 << 10, keep: 50 });
    for truth in truths() {
        recorder.log_truth(&truth).unwrap();
    }
    (recorder, file)
}

/// The synthetic drive into `recorder`, flushed after every bin (the
/// file's size then shows what was logged) and rotated where due: the rotations.
pub fn drive_rotating(recorder: &mut visualiser::Recorder) -> u64 {
    let mut rotations = 0;
    for k in 0..BINS {
        log_bin(recorder, k);
        recorder.flush(std::time::Duration::from_secs(10)).unwrap();
        rotations += u64::from(recorder.rotate_if_due().unwrap());
    }
    rotations
}
