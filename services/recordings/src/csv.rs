//! A user's own recording as two CSV files with a header row each (columns
//! in any order, other columns ignored):
//!
//! * ranges: `t_s,anchor_id,range_m`;
//! * poses: `t_s,lat_deg,lon_deg,heading_deg` (WGS84), or
//!   `t_s,x_m,y_m,heading_deg` in a local frame (x east, y north, metres)
//!   placed at an origin the caller gives.
//!
//! `t_s` is seconds on one clock for both files (any epoch, not negative);
//! the heading is the navigation heading, degrees clockwise from north.

use formats::LocalFrame;
use formats::eventlog::Event;

use crate::{ImportError, sort_events};

/// How the pose file gives positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Positions {
    /// `lat_deg`, `lon_deg` columns.
    Geodetic,
    /// `x_m`, `y_m` columns in a frame at this `(lat, lon)` origin.
    Local {
        /// Latitude of the frame's origin, degrees.
        origin_lat_deg: f64,
        /// Longitude of the frame's origin, degrees.
        origin_lon_deg: f64,
    },
}

struct Table<'a> {
    file: &'a str,
    headers: ::csv::StringRecord,
    reader: ::csv::Reader<&'a [u8]>,
}

impl<'a> Table<'a> {
    fn new(text: &'a str, file: &'a str) -> Result<Self, ImportError> {
        let mut reader = ::csv::ReaderBuilder::new().trim(::csv::Trim::All).from_reader(text.as_bytes());
        let headers =
            reader.headers().map_err(|e| ImportError::File { file: file.to_string(), problem: e.to_string() })?.clone();
        Ok(Self { file, headers, reader })
    }

    fn column(&self, name: &str) -> Result<usize, ImportError> {
        self.headers.iter().position(|h| h == name).ok_or_else(|| ImportError::File {
            file: self.file.to_string(),
            problem: format!(
                "no `{name}` column (the header is `{}`)",
                self.headers.iter().collect::<Vec<_>>().join(",")
            ),
        })
    }

    fn has(&self, name: &str) -> bool {
        self.headers.iter().any(|h| h == name)
    }

    /// Every row's values at `columns`, parsed, with its line.
    fn rows<T: std::str::FromStr>(&mut self, columns: &[usize]) -> Result<Vec<(u64, Vec<T>)>, ImportError> {
        let mut out = Vec::new();
        for record in self.reader.records() {
            let record =
                record.map_err(|e| ImportError::File { file: self.file.to_string(), problem: e.to_string() })?;
            let line = record.position().map_or(0, ::csv::Position::line);
            let mut values = Vec::with_capacity(columns.len());
            for &c in columns {
                let text = record.get(c).unwrap_or("");
                let v = text.parse::<T>().map_err(|_| ImportError::Row {
                    file: self.file.to_string(),
                    line,
                    problem: format!("`{}` = `{text}` does not parse", &self.headers[c]),
                })?;
                values.push(v);
            }
            out.push((line, values));
        }
        Ok(out)
    }
}

fn nanos(t_s: f64, file: &str, line: u64) -> Result<u64, ImportError> {
    if t_s.is_finite() && (0.0..1.8e10).contains(&t_s) {
        Ok((t_s * 1e9).round() as u64)
    } else {
        Err(ImportError::Row { file: file.to_string(), line, problem: format!("t_s = {t_s}: give seconds from 0") })
    }
}

/// The events of a ranges file and a poses file, merged in time order.
pub fn import(
    ranges_csv: &str,
    ranges_name: &str,
    poses_csv: &str,
    poses_name: &str,
    positions: Positions,
) -> Result<Vec<Event>, ImportError> {
    let mut events = Vec::new();
    let mut ranges = Table::new(ranges_csv, ranges_name)?;
    let columns = [ranges.column("t_s")?, ranges.column("range_m")?];
    let id_column = ranges.column("anchor_id")?;
    let values: Vec<(u64, Vec<f64>)> = ranges.rows(&[columns[0], columns[1], id_column])?;
    for (line, v) in values {
        let id = v[2];
        if !(id.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&id)) {
            return Err(ImportError::Row {
                file: ranges_name.to_string(),
                line,
                problem: format!("`anchor_id` = {id}: give a whole number from 0 to {}", u32::MAX),
            });
        }
        // The range's own value is checked where it is used: the ingest gate counts bad ones.
        events.push(Event::Range {
            t_nanos: nanos(v[0], ranges_name, line)?,
            anchor_id: id as u32,
            range_m: v[1] as f32,
            labels: None,
        });
    }
    let mut poses = Table::new(poses_csv, poses_name)?;
    let (a, b, frame) = match positions {
        Positions::Geodetic => (poses.column("lat_deg")?, poses.column("lon_deg")?, None),
        Positions::Local { origin_lat_deg, origin_lon_deg } => {
            if poses.has("lat_deg") && !poses.has("x_m") {
                return Err(ImportError::File {
                    file: poses_name.to_string(),
                    problem: "it gives lat_deg/lon_deg: leave the origin out for geodetic positions".into(),
                });
            }
            events.insert(0, Event::Origin { lat_deg: origin_lat_deg, lon_deg: origin_lon_deg });
            (poses.column("x_m")?, poses.column("y_m")?, Some(LocalFrame::new(origin_lat_deg, origin_lon_deg)))
        }
    };
    let columns = [poses.column("t_s")?, a, b, poses.column("heading_deg")?];
    for (line, v) in poses.rows::<f64>(&columns)? {
        let [lat_deg, lon_deg] = match &frame {
            Some(frame) => frame.to_geodetic([v[1], v[2]]),
            None => [v[1], v[2]],
        };
        if !(lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0 && v[3].is_finite()) {
            return Err(ImportError::Row {
                file: poses_name.to_string(),
                line,
                problem: format!("position ({}, {}) or heading {} is not a place on the globe", v[1], v[2], v[3]),
            });
        }
        events.push(Event::Pose {
            t_nanos: nanos(v[0], poses_name, line)?,
            lat_deg,
            lon_deg,
            heading_deg: v[3],
            sigma_m: None,
        });
    }
    sort_events(&mut events);
    Ok(events)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merges_in_time_order() {
        let ranges = "t_s,anchor_id,range_m,rssi\n1.25,17,4.5,-80\n1.0,3,2.25,-81\n";
        let poses = "heading_deg,t_s,x_m,y_m\n90,1.0,0,0\n90,1.5,1,0\n";
        let events =
            import(ranges, "r.csv", poses, "p.csv", Positions::Local { origin_lat_deg: 40.0, origin_lon_deg: -86.0 })
                .expect("imports");
        assert!(matches!(events[0], Event::Origin { .. }));
        assert!(matches!(events[1], Event::Pose { t_nanos: 1_000_000_000, .. }), "{:?}", events[1]);
        assert!(matches!(events[2], Event::Range { t_nanos: 1_000_000_000, anchor_id: 3, .. }));
        assert!(matches!(events[3], Event::Range { t_nanos: 1_250_000_000, anchor_id: 17, .. }));
        let Event::Pose { lat_deg, lon_deg, .. } = events[4] else { panic!("{:?}", events[4]) };
        let back = LocalFrame::new(40.0, -86.0).to_local(lat_deg, lon_deg);
        assert!((back[0] - 1.0).abs() < 1e-6 && back[1].abs() < 1e-6, "{back:?}");
    }

    #[test]
    fn bad_files_are_named() {
        let poses = "t_s,lat_deg,lon_deg,heading_deg\n1,40,-86,0\n";
        let e = import("t_s,id,range_m\n", "r.csv", poses, "p.csv", Positions::Geodetic).expect_err("no anchor_id");
        assert!(e.to_string().contains("r.csv") && e.to_string().contains("anchor_id"), "{e}");
        let e = import("t_s,anchor_id,range_m\n1,2,abc\n", "r.csv", poses, "p.csv", Positions::Geodetic)
            .expect_err("range");
        assert!(e.to_string().contains("r.csv:2") && e.to_string().contains("range_m"), "{e}");
        let e =
            import("t_s,anchor_id,range_m\n1,2.5,3\n", "r.csv", poses, "p.csv", Positions::Geodetic).expect_err("id");
        assert!(e.to_string().contains("anchor_id"), "{e}");
        let e =
            import("t_s,anchor_id,range_m\n-1,2,3\n", "r.csv", poses, "p.csv", Positions::Geodetic).expect_err("time");
        assert!(e.to_string().contains("t_s"), "{e}");
        let bad_pose = "t_s,lat_deg,lon_deg,heading_deg\n1,95,-86,0\n";
        let e = import("t_s,anchor_id,range_m\n", "r.csv", bad_pose, "p.csv", Positions::Geodetic).expect_err("lat");
        assert!(e.to_string().contains("p.csv:2"), "{e}");
        let local = Positions::Local { origin_lat_deg: 1.0, origin_lon_deg: 2.0 };
        let e = import("t_s,anchor_id,range_m\n", "r.csv", poses, "p.csv", local).expect_err("geodetic with origin");
        assert!(e.to_string().contains("origin"), "{e}");
    }
}
