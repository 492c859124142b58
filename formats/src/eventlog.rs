//! The raw event log: a line-based text record of what the radios and the
//! RTK/INS unit said, in arrival order. The field simulator writes it, the
//! ingest service will record and replay it.
//!
//! ```text
//! # conemap-events v1
//! origin,<lat_deg>,<lon_deg>
//! anchor,<anchor_id>,<lat_deg>,<lon_deg>
//! pose,<t_nanos>,<lat_deg>,<lon_deg>,<heading_deg>[,<sigma_m>]
//! range,<t_nanos>,<anchor_id>,<range_m>[,<nlos>,<burst>]
//! ```
//!
//! * The first line is the format header; other lines starting with `#` and
//!   blank lines are ignored.
//! * A recording conemap makes has a second line, `# conemap-run {json}`
//!   ([`RunDescription`]): what made the run (source, lever arm, antenna
//!   heights, calibration, method and model), so that a replay of it can
//!   map as the run did.
//! * `origin` (optional) is the local planar frame's origin.
//! * `anchor` (optional, simulator only) is an anchor's true position.
//! * `pose` is a GNSS-antenna fix; the heading is degrees clockwise from north;
//!   `sigma_m` (optional) is the receiver's own 1-sigma error of the position
//!   per horizontal axis (from NMEA GST), metres.
//! * `range` is one two-way-ranging result; `nlos` and `burst` (0 or 1) are
//!   simulator truth labels and are absent in recordings of real devices.
//! * Times are nanoseconds on the sensor clock; ids are decimal u32.

use std::fmt;
use std::str::FromStr;

/// The header every log starts with.
pub const HEADER: &str = "# conemap-events v1";

/// What starts the line after [`HEADER`] in a recording: a [`RunDescription`] in JSON.
pub const RUN_PREFIX: &str = "# conemap-run ";

/// What made a recorded run: written after the header of every segment of
/// its `events.log`, read back by a replay of it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunDescription {
    /// Where the events came from, in words (`site layout 2000009 seed 1`,
    /// `serial /dev/ttyACM0 + /dev/ttyUSB0`, `replay of ...`).
    pub source: String,
    /// The tag's offset from the GNSS antenna.
    pub lever_arm: crate::frame::LeverArm,
    /// The tag's antenna height, metres.
    pub tag_height_m: f64,
    /// A cone's antenna height, unless `cone_heights_m` names its radio, metres.
    pub cone_height_m: f64,
    /// Antenna heights by radio id, metres.
    #[serde(default)]
    pub cone_heights_m: std::collections::BTreeMap<u32, f64>,
    /// The range calibration file applied, if any.
    pub calibration: Option<std::path::PathBuf>,
    /// The denoising method.
    pub method: String,
    /// The model directory, for a learned method.
    pub model: Option<std::path::PathBuf>,
}

impl RunDescription {
    /// The line that carries it (without a line ending).
    pub fn to_line(&self) -> String {
        // A struct of strings, numbers and maps with integer keys always serialises.
        format!("{RUN_PREFIX}{}", serde_json::to_string(self).unwrap_or_default())
    }

    /// The description at the head of the log file `path` (only its first
    /// two lines are read), if it has one.
    pub fn from_log(path: &std::path::Path) -> Result<Option<Self>, String> {
        use std::io::BufRead;
        let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
        let mut head = String::new();
        for line in std::io::BufReader::new(file).lines().take(2) {
            head.push_str(&line.map_err(|e| e.to_string())?);
            head.push('\n');
        }
        Self::from_text(&head)
    }

    /// The description in a log's text, if its header is followed by one.
    pub fn from_text(text: &str) -> Result<Option<Self>, String> {
        let mut lines = text.lines();
        if lines.next().map(str::trim) != Some(HEADER) {
            return Err(format!("the first line is not `{HEADER}`"));
        }
        match lines.next().and_then(|l| l.strip_prefix(RUN_PREFIX)) {
            None => Ok(None),
            Some(json) => serde_json::from_str(json).map(Some).map_err(|e| format!("line 2 ({RUN_PREFIX}...): {e}")),
        }
    }
}

/// One line of the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Local frame origin.
    Origin {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
    },
    /// True anchor position (simulator only).
    Anchor {
        /// Radio id.
        anchor_id: u32,
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
    },
    /// GNSS-antenna fix.
    Pose {
        /// Fix time.
        t_nanos: u64,
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
        /// Heading clockwise from north, degrees.
        heading_deg: f64,
        /// The fix's 1-sigma position error per horizontal axis, metres, where
        /// the receiver says it (NMEA GST): the root mean square of its
        /// latitude and longitude errors. Finite and positive.
        sigma_m: Option<f64>,
    },
    /// Ranging result.
    Range {
        /// Measurement time.
        t_nanos: u64,
        /// Radio id of the anchor.
        anchor_id: u32,
        /// Measured range, metres.
        range_m: f32,
        /// Simulator labels `(nlos, burst)`, if known.
        labels: Option<(bool, bool)>,
    },
}

impl Event {
    /// A true anchor's `(anchor_id, lat_deg, lon_deg)`; `None` for any other event.
    pub fn anchor(&self) -> Option<(u32, f64, f64)> {
        match *self {
            Event::Anchor { anchor_id, lat_deg, lon_deg } => Some((anchor_id, lat_deg, lon_deg)),
            _ => None,
        }
    }
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Fixed precision: 1e-9 deg is 0.1 mm; 0.1 mm of range; reproducible text.
        match *self {
            Event::Origin { lat_deg, lon_deg } => write!(f, "origin,{lat_deg:.9},{lon_deg:.9}"),
            Event::Anchor { anchor_id, lat_deg, lon_deg } => write!(f, "anchor,{anchor_id},{lat_deg:.9},{lon_deg:.9}"),
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m } => {
                write!(f, "pose,{t_nanos},{lat_deg:.9},{lon_deg:.9},{heading_deg:.4}")?;
                match sigma_m {
                    Some(s) => write!(f, ",{s:.4}"),
                    None => Ok(()),
                }
            }
            Event::Range { t_nanos, anchor_id, range_m, labels } => {
                write!(f, "range,{t_nanos},{anchor_id},{range_m:.4}")?;
                match labels {
                    Some((nlos, burst)) => write!(f, ",{},{}", u8::from(nlos), u8::from(burst)),
                    None => Ok(()),
                }
            }
        }
    }
}

/// A line that is not a valid event.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("event log line {line}: {problem}: `{text}`")]
pub struct ParseError {
    /// 1-based line number.
    pub line: usize,
    /// The line as read.
    pub text: String,
    /// What is wrong.
    pub problem: String,
}

fn field<T: FromStr>(parts: &[&str], i: usize, what: &str) -> Result<T, String> {
    let raw = parts.get(i).ok_or_else(|| format!("missing field {i} ({what})"))?;
    raw.trim().parse().map_err(|_| format!("field {i} ({what}) `{raw}` does not parse"))
}

fn finite(v: f64, what: &str) -> Result<f64, String> {
    if v.is_finite() { Ok(v) } else { Err(format!("{what} is not finite")) }
}

fn flag(parts: &[&str], i: usize, what: &str) -> Result<bool, String> {
    match parts.get(i).map(|s| s.trim()) {
        Some("0") => Ok(false),
        Some("1") => Ok(true),
        other => Err(format!("field {i} ({what}) must be 0 or 1, got {other:?}")),
    }
}

fn parse_fields(parts: &[&str]) -> Result<Event, String> {
    let arity =
        |n: usize| if parts.len() == n { Ok(()) } else { Err(format!("expected {n} fields, found {}", parts.len())) };
    match parts[0] {
        "origin" => {
            arity(3)?;
            Ok(Event::Origin {
                lat_deg: finite(field(parts, 1, "lat_deg")?, "lat")?,
                lon_deg: finite(field(parts, 2, "lon_deg")?, "lon")?,
            })
        }
        "anchor" => {
            arity(4)?;
            Ok(Event::Anchor {
                anchor_id: field(parts, 1, "anchor_id")?,
                lat_deg: finite(field(parts, 2, "lat_deg")?, "lat")?,
                lon_deg: finite(field(parts, 3, "lon_deg")?, "lon")?,
            })
        }
        "pose" => {
            if parts.len() != 5 && parts.len() != 6 {
                return Err(format!("expected 5 or 6 fields, found {}", parts.len()));
            }
            let sigma_m = match parts.len() {
                6 => match field::<f64>(parts, 5, "sigma_m")? {
                    s if s.is_finite() && s > 0.0 => Some(s),
                    _ => return Err("field 5 (sigma_m) must be a finite positive number of metres".to_string()),
                },
                _ => None,
            };
            Ok(Event::Pose {
                t_nanos: field(parts, 1, "t_nanos")?,
                lat_deg: finite(field(parts, 2, "lat_deg")?, "lat")?,
                lon_deg: finite(field(parts, 3, "lon_deg")?, "lon")?,
                heading_deg: finite(field(parts, 4, "heading_deg")?, "heading")?,
                sigma_m,
            })
        }
        "range" => {
            if parts.len() != 4 && parts.len() != 6 {
                return Err(format!("expected 4 or 6 fields, found {}", parts.len()));
            }
            let labels =
                if parts.len() == 6 { Some((flag(parts, 4, "nlos")?, flag(parts, 5, "burst")?)) } else { None };
            // NaN or negative ranges parse: refusing them is the binner's job, where they are counted.
            Ok(Event::Range {
                t_nanos: field(parts, 1, "t_nanos")?,
                anchor_id: field(parts, 2, "anchor_id")?,
                range_m: field(parts, 3, "range_m")?,
                labels,
            })
        }
        other => Err(format!("unknown record type `{other}`")),
    }
}

/// Parse one line; `Ok(None)` for comments and blank lines.
pub fn parse_line(line_no: usize, text: &str) -> Result<Option<Event>, ParseError> {
    let trimmed = text.trim();
    if trimmed.is_empty() || trimmed.starts_with('#') {
        return Ok(None);
    }
    let parts: Vec<&str> = trimmed.split(',').collect();
    parse_fields(&parts).map(Some).map_err(|problem| ParseError { line: line_no, text: text.to_string(), problem })
}

/// Write events as a complete log text.
pub fn to_text(events: &[Event]) -> String {
    let mut out = String::with_capacity(events.len() * 40 + HEADER.len() + 1);
    out.push_str(HEADER);
    out.push('\n');
    for e in events {
        out.push_str(&e.to_string());
        out.push('\n');
    }
    out
}

/// Parse a whole log: the header must be first; every other line must parse.
pub fn parse_text(text: &str) -> Result<Vec<Event>, ParseError> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, first)) if first.trim() == HEADER => {}
        Some((_, first)) => {
            return Err(ParseError {
                line: 1,
                text: first.to_string(),
                problem: format!("expected the header `{HEADER}`"),
            });
        }
        None => return Err(ParseError { line: 1, text: String::new(), problem: "empty log".into() }),
    }
    lines.filter_map(|(i, l)| parse_line(i + 1, l).transpose()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn lines_round_trip() {
        let events = vec![
            Event::Origin { lat_deg: 40.4237, lon_deg: -86.9212 },
            Event::Anchor { anchor_id: 3114, lat_deg: 40.42375, lon_deg: -86.92115 },
            Event::Pose {
                t_nanos: 50_000_000,
                lat_deg: 40.423_712_345,
                lon_deg: -86.921_187_654,
                heading_deg: 90.125,
                sigma_m: None,
            },
            Event::Pose { t_nanos: 60_000_000, lat_deg: 40.4, lon_deg: -86.9, heading_deg: 0.5, sigma_m: Some(0.0125) },
            Event::Range { t_nanos: 51_234_567, anchor_id: 3114, range_m: 12.3457, labels: Some((true, false)) },
            Event::Range { t_nanos: 52_000_000, anchor_id: 7, range_m: 0.5, labels: None },
        ];
        let text = to_text(&events);
        assert!(text.contains("range,51234567,3114,12.3457,1,0\n"), "{text}");
        assert!(text.contains("pose,60000000,40.400000000,-86.900000000,0.5000,0.0125\n"), "{text}");
        assert_eq!(parse_text(&text), Ok(events));
    }

    #[test]
    fn bad_lines_are_named() {
        let err = parse_text("# conemap-events v1\nrange,10,3,abc\n").expect_err("bad range");
        assert_eq!(err.line, 2);
        assert!(err.problem.contains("range_m") && err.to_string().contains("range,10,3,abc"), "{err}");
        assert!(parse_text("range,1,2,3\n").is_err(), "missing header");
        let err = parse_text("# conemap-events v1\n\n# note\nwarp,1\n").expect_err("unknown record");
        assert_eq!(err.line, 4);
        assert!(parse_line(1, "pose,1,NaN,0,0").is_err());
        for sigma in ["0", "-0.1", "NaN", "inf", "x"] {
            let err = parse_line(1, &format!("pose,1,40,1,0,{sigma}")).expect_err(sigma);
            assert!(err.problem.contains("sigma_m"), "{err}");
        }
        assert!(parse_line(1, "range,1,2,3.0,2,0").is_err(), "labels are 0 or 1");
    }

    proptest! {
        #[test]
        fn ranges_round_trip_at_log_precision(t in any::<u64>(), id in any::<u32>(), r in 0.0f32..200.0) {
            let e = Event::Range { t_nanos: t, anchor_id: id, range_m: r, labels: None };
            let Some(Event::Range { t_nanos, anchor_id, range_m, .. }) = parse_line(1, &e.to_string()).map_err(|e| TestCaseError::fail(e.to_string()))? else {
                return Err(TestCaseError::fail("not a range"));
            };
            prop_assert_eq!((t_nanos, anchor_id), (t, id));
            prop_assert!((range_m - r).abs() <= 5e-5 + r * 1e-6);
        }

        #[test]
        fn garbage_never_panics(line in "\\PC{0,60}") {
            let _ = parse_line(1, &line);
        }
    }
}
