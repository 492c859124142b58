//! The LIAS-CUHKSZ planar dynamic recordings (github
//! `LIAS-CUHKSZ/Efficient-Pose-Estimation-via-UWB-measurements`, MIT licence;
//! `data/lias/README.md`).
//!
//! A trolley with three tags moves among eight anchors; a motion-capture
//! system gives the trolley's pose. Each run becomes three drives, one per
//! tag: the tag's place is written as the pose (lever arm 0), the anchors
//! are the surveyed cones.
//!
//! How the files are read, as the authors' MATLAB code reads them:
//! * **UWB** rows: a wall-clock time, then 24 ranges in the order a0-t0,
//!   a0-t1, a0-t2, a1-t0, ... (`Dynamic_alignment.mlx` reorders the same way).
//! * **Motion capture** rows (after a header line): time, the centroid's x y
//!   z, a quaternion stored **w, x, y, z** (`quat2angle(q, "ZYX")` in
//!   `Dynamic_outlier_rejection.mlx`). The body frame is upside down (roll
//!   180 degrees), so the tags are placed by the yaw of that decomposition
//!   alone, plus the authors' 7-degree rotation correction
//!   (`Dynamic_pose_estimation.mlx`: `degree = [7, 7, 7]`). Reading the
//!   quaternion with w last, or rotating the offsets by the full rotation,
//!   fits the ranges 2-3 times worse (residual MAD 0.14-0.26 m against
//!   0.06 m: `docs/real-data.md`).
//! * Both clocks are the same computer's; the pose is interpolated to each
//!   UWB row's time. Ranges outside the motion capture's span are left out.

use std::collections::BTreeMap;

use chrono::NaiveDateTime;
use formats::LocalFrame;
use formats::eventlog::Event;
use formats::survey::SurveyedCone;

use crate::{Drive, ImportError, sort_events};

/// The anchors in the motion-capture frame, metres (the dataset's README).
pub const ANCHORS_M: [[f64; 3]; 8] = [
    [-3.4203, 3.0053, 1.0442],
    [0.0016, 3.0110, 1.0446],
    [3.6056, 2.9795, 1.0463],
    [3.6011, -0.0008, 1.0422],
    [3.5674, -3.0087, 1.0443],
    [-0.0072, -2.9652, 1.0444],
    [-3.4673, -2.9587, 1.0445],
    [-3.4858, -0.0098, 1.0457],
];

/// The tags in the trolley's frame, metres (the dataset's README).
pub const TAGS_M: [[f64; 3]; 3] = [[-0.0689, -0.1423, 0.0011], [-0.0750, 0.1402, 0.0016], [0.2034, 0.1451, -0.0008]];

/// The authors' rotation correction of the motion capture's yaw, degrees.
pub const YAW_CORRECTION_DEG: f64 = 7.0;

/// Where the lab's frame is put on the globe (x east, y north): the
/// campus of CUHK-Shenzhen. Any origin gives the same ranges.
pub const ORIGIN_LAT_LON_DEG: (f64, f64) = (22.6913, 114.2096);

/// The anchor ids the drives use: anchor `i` of the dataset is radio `i`.
pub fn anchor_id(anchor: usize) -> u32 {
    anchor as u32
}

fn t_nanos(text: &str, file: &str, line: u64) -> Result<u64, ImportError> {
    let t = NaiveDateTime::parse_from_str(text.trim(), "%Y-%m-%d %H:%M:%S%.f").map_err(|e| ImportError::Row {
        file: file.to_string(),
        line,
        problem: format!("time `{text}` is not `YYYY-MM-DD H:MM:SS.sss`: {e}"),
    })?;
    let nanos = t.and_utc().timestamp_nanos_opt().and_then(|n| u64::try_from(n).ok());
    nanos.ok_or_else(|| ImportError::Row {
        file: file.to_string(),
        line,
        problem: format!("time `{text}` out of range"),
    })
}

fn number(text: &str, file: &str, line: u64, column: usize) -> Result<f64, ImportError> {
    text.trim().parse::<f64>().map_err(|_| ImportError::Row {
        file: file.to_string(),
        line,
        problem: format!("column {column}: `{text}` is not a number"),
    })
}

/// One motion-capture sample: time, centroid, yaw (radians, counter-clockwise from x).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Body {
    t_nanos: u64,
    centroid_m: [f64; 3],
    yaw_rad: f64,
}

/// The yaw of a `(w, x, y, z)` quaternion's Z-Y-X decomposition, radians.
pub fn zyx_yaw_rad(w: f64, x: f64, y: f64, z: f64) -> f64 {
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn read_mocap(text: &str, file: &str) -> Result<(Vec<Body>, u64), ImportError> {
    let mut reader = ::csv::ReaderBuilder::new().has_headers(true).flexible(true).from_reader(text.as_bytes());
    let mut out: Vec<Body> = Vec::new();
    let mut repeated = 0;
    for record in reader.records() {
        let record = record.map_err(|e| ImportError::File { file: file.to_string(), problem: e.to_string() })?;
        let line = record.position().map_or(0, ::csv::Position::line);
        if record.len() < 8 {
            return Err(ImportError::Row {
                file: file.to_string(),
                line,
                problem: format!("{} columns, expected 8 (time, x, y, z, qw, qx, qy, qz)", record.len()),
            });
        }
        let t = t_nanos(&record[0], file, line)?;
        let v: Vec<f64> = (1..8).map(|c| number(&record[c], file, line, c + 1)).collect::<Result<_, _>>()?;
        if out.last().is_some_and(|b| t <= b.t_nanos) {
            repeated += 1;
            continue;
        }
        out.push(Body { t_nanos: t, centroid_m: [v[0], v[1], v[2]], yaw_rad: zyx_yaw_rad(v[3], v[4], v[5], v[6]) });
    }
    if out.len() < 2 {
        return Err(ImportError::File { file: file.to_string(), problem: "fewer than two motion-capture rows".into() });
    }
    Ok((out, repeated))
}

/// The tag `tag`'s place (x, y in the lab frame) and the trolley's yaw at `t`.
fn tag_at(bodies: &[Body], tag: usize, t: u64) -> Option<([f64; 2], f64, f64)> {
    let i = bodies.partition_point(|b| b.t_nanos < t);
    if i == 0 || i == bodies.len() {
        return (i < bodies.len() && bodies[i].t_nanos == t).then(|| place(&bodies[i], tag));
    }
    let (a, b) = (&bodies[i - 1], &bodies[i]);
    let f = (t - a.t_nanos) as f64 / (b.t_nanos - a.t_nanos) as f64;
    let lerp = |p: f64, q: f64| p + f * (q - p);
    let yaw = a.yaw_rad + f * formats::frame::angle_diff_rad(a.yaw_rad, b.yaw_rad);
    let body = Body {
        t_nanos: t,
        centroid_m: [
            lerp(a.centroid_m[0], b.centroid_m[0]),
            lerp(a.centroid_m[1], b.centroid_m[1]),
            lerp(a.centroid_m[2], b.centroid_m[2]),
        ],
        yaw_rad: yaw,
    };
    Some(place(&body, tag))
}

/// Tag place, navigation heading (radians clockwise from north) and height.
fn place(b: &Body, tag: usize) -> ([f64; 2], f64, f64) {
    let yaw = b.yaw_rad + YAW_CORRECTION_DEG.to_radians();
    let (s, c) = yaw.sin_cos();
    let [ox, oy, oz] = TAGS_M[tag];
    let xy = [b.centroid_m[0] + c * ox - s * oy, b.centroid_m[1] + s * ox + c * oy];
    (xy, std::f64::consts::FRAC_PI_2 - yaw, b.centroid_m[2] + oz)
}

/// The three drives (one per tag) of one run, named `lias-{run}-tag{k}`.
pub fn import(
    run: &str,
    uwb_csv: &str,
    uwb_name: &str,
    mocap_csv: &str,
    mocap_name: &str,
) -> Result<Vec<Drive>, ImportError> {
    let (bodies, repeated) = read_mocap(mocap_csv, mocap_name)?;
    let frame = LocalFrame::new(ORIGIN_LAT_LON_DEG.0, ORIGIN_LAT_LON_DEG.1);
    let survey: Vec<SurveyedCone> = ANCHORS_M
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let [lat_deg, lon_deg] = frame.to_geodetic([a[0], a[1]]);
            SurveyedCone { anchor_id: anchor_id(i), lat_deg, lon_deg, height_m: a[2] }
        })
        .collect();
    let origin = Event::Origin { lat_deg: ORIGIN_LAT_LON_DEG.0, lon_deg: ORIGIN_LAT_LON_DEG.1 };
    let mut drives: Vec<Drive> = (0..TAGS_M.len())
        .map(|tag| Drive {
            name: format!("lias-{run}-tag{tag}"),
            events: vec![origin],
            survey: survey.clone(),
            tag_height_m: None,
            left_out: BTreeMap::from([("repeated_mocap_time", repeated)]),
        })
        .collect();
    let mut heights = vec![(0.0, 0u64); TAGS_M.len()];
    let mut reader = ::csv::ReaderBuilder::new().has_headers(false).from_reader(uwb_csv.as_bytes());
    for record in reader.records() {
        let record = record.map_err(|e| ImportError::File { file: uwb_name.to_string(), problem: e.to_string() })?;
        let line = record.position().map_or(0, ::csv::Position::line);
        if record.len() != 1 + ANCHORS_M.len() * TAGS_M.len() {
            return Err(ImportError::Row {
                file: uwb_name.to_string(),
                line,
                problem: format!("{} columns, expected 25 (time, then a0-t0, a0-t1, ..., a7-t2)", record.len()),
            });
        }
        let t = t_nanos(&record[0], uwb_name, line)?;
        for (tag, drive) in drives.iter_mut().enumerate() {
            let Some((xy, heading_rad, z)) = tag_at(&bodies, tag, t) else {
                *drive.left_out.entry("outside_truth").or_default() += ANCHORS_M.len() as u64;
                continue;
            };
            let [lat_deg, lon_deg] = frame.to_geodetic(xy);
            let heading_deg = heading_rad.to_degrees().rem_euclid(360.0);
            drive.events.push(Event::Pose { t_nanos: t, lat_deg, lon_deg, heading_deg, sigma_m: None });
            heights[tag].0 += z;
            heights[tag].1 += 1;
            for anchor in 0..ANCHORS_M.len() {
                let column = 1 + anchor * TAGS_M.len() + tag;
                let text = record[column].trim();
                if text.is_empty() || text.eq_ignore_ascii_case("nan") {
                    *drive.left_out.entry("missing_range").or_default() += 1;
                    continue;
                }
                let range_m = number(text, uwb_name, line, column + 1)?;
                drive.events.push(Event::Range {
                    t_nanos: t,
                    anchor_id: anchor_id(anchor),
                    range_m: range_m as f32,
                    labels: None,
                });
            }
        }
    }
    for (drive, (sum, n)) in drives.iter_mut().zip(heights) {
        if n == 0 {
            return Err(ImportError::File {
                file: uwb_name.to_string(),
                problem: format!("no UWB row falls inside the motion capture's span ({mocap_name})"),
            });
        }
        drive.tag_height_m = Some(sum / n as f64);
        sort_events(&mut drive.events);
    }
    Ok(drives)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MOCAP: &str = "time,x,y,z,rotation,,,\n\
        2022-08-15 9:42:22.968,0.2,1.9,0.96,0.0035,0.9998,0.0171,-0.0029\n\
        2022-08-15 9:42:22.968,0.2,1.9,0.96,0.0035,0.9998,0.0171,-0.0029\n\
        2022-08-15 9:42:23.968,1.2,1.9,0.96,0.0035,0.9998,0.0171,-0.0029\n";
    const UWB: &str = "2022-08-15 9:42:23.468,3.98,3.67,4.06,1.31,0.97,0.94,3.85,3.79,3.44,4.05,4.1,4.02,6.09,6.27,6.23,4.98,5.38,5.23,6.22,6.58,6.55,4.32,4.47,4.7\n\
        2022-08-15 9:42:24.468,3.98,3.67,4.06,1.31,0.97,0.94,3.85,3.79,3.44,4.05,4.1,4.02,6.09,6.27,6.23,4.98,5.38,5.23,6.22,6.58,6.55,4.32,4.47,\n";

    #[test]
    fn one_drive_per_tag_with_its_columns() {
        let drives = import("fast", UWB, "uwb.csv", MOCAP, "mocap.csv").expect("imports");
        assert_eq!(drives.len(), 3);
        let d = &drives[1];
        assert_eq!(d.name, "lias-fast-tag1");
        assert_eq!(d.left_out.get("repeated_mocap_time"), Some(&1));
        assert_eq!(d.left_out.get("outside_truth"), Some(&8), "the second row is after the motion capture");
        let ranges: Vec<(u32, f32)> = d
            .events
            .iter()
            .filter_map(|e| match *e {
                Event::Range { anchor_id, range_m, .. } => Some((anchor_id, range_m)),
                _ => None,
            })
            .collect();
        // Tag 1's columns: a0-t1, a1-t1, ...
        assert_eq!(ranges, vec![(0, 3.67), (1, 0.97), (2, 3.79), (3, 4.1), (4, 6.27), (5, 5.38), (6, 6.58), (7, 4.47)]);
        assert!((d.tag_height_m.expect("height") - (0.96 + 0.0016)).abs() < 1e-9);
        assert_eq!(d.survey.len(), 8);
        assert!(matches!(d.events[0], Event::Origin { .. }));
    }

    #[test]
    fn tags_sit_on_the_yaw_of_the_zyx_decomposition() {
        // w = 0, x = 1: roll 180 degrees, yaw 0; the 7-degree correction turns the offsets.
        let b = Body { t_nanos: 0, centroid_m: [1.0, 2.0, 0.9], yaw_rad: zyx_yaw_rad(0.0, 1.0, 0.0, 0.0) };
        let (xy, heading, _) = place(&b, 2);
        let r = YAW_CORRECTION_DEG.to_radians();
        let [ox, oy, _] = TAGS_M[2];
        assert!((xy[0] - (1.0 + r.cos() * ox - r.sin() * oy)).abs() < 1e-12);
        assert!((xy[1] - (2.0 + r.sin() * ox + r.cos() * oy)).abs() < 1e-12);
        assert!((heading - (std::f64::consts::FRAC_PI_2 - r)).abs() < 1e-12, "facing +x is a heading of 90 deg");
        // A pure yaw of 90 degrees about z.
        let h = std::f64::consts::FRAC_PI_4;
        assert!((zyx_yaw_rad(h.cos(), 0.0, 0.0, h.sin()) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn bad_rows_are_named() {
        let e = import("x", "2022-08-15 9:42:23.468,1,2\n", "u.csv", MOCAP, "m.csv").expect_err("short row");
        assert!(e.to_string().starts_with("u.csv:1:") && e.to_string().contains("25"), "{e}");
        let bad = UWB.replacen("3.98", "x3", 1);
        let e = import("x", &bad, "u.csv", MOCAP, "m.csv").expect_err("number");
        assert!(e.to_string().contains("u.csv:1") && e.to_string().contains("column 2"), "{e}");
        let e = import("x", UWB, "u.csv", "time\nyesterday,1,2,3,4,5,6,7\n", "m.csv").expect_err("time");
        assert!(e.to_string().contains("m.csv:2") && e.to_string().contains("yesterday"), "{e}");
    }
}
