//! NMEA 0183 sentences for the vehicle pose: GGA (position fix), HDT (true heading) and RMC
//! (position and course over ground, the heading fallback).
//!
//! ```text
//! $<talker><type>,<field 1>,<field 2>,...*<hh>\r\n
//! $GNGGA,092751.000,5321.6802,N,00630.3371,W,4,12,0.7,58.2,M,55.0,M,1.0,0000*43
//! ```
//!
//! - `$`, then the address field: a two-letter talker (`GP` GPS, `GN` multi-GNSS, `GL`,
//!   `GA`, `GB`/`BD`, `GQ`, `GI`, `IN` integrated navigation, `HE` gyro, ... any two
//!   uppercase letters or digits are accepted) and the three-letter sentence type;
//! - comma-separated fields; `*hh`: the XOR of every byte between `$` and `*`, in hex.
//!   The checksum is required and checked before anything else.
//! - Latitude `ddmm.mmmm` and longitude `dddmm.mmmm` with `N`/`S`, `E`/`W` hemispheres are
//!   returned as signed decimal degrees (north and east positive).
//!
//! GGA: `time, lat, N/S, lon, E/W, quality, satellites, HDOP, altitude, M, geoid separation,
//! M, DGPS age, DGPS station`; quality 0 (no fix) is rejected. HDT: `heading, T`. RMC:
//! `time, status, lat, N/S, lon, E/W, speed (knots), course (deg true), date ddmmyy,
//! magnetic variation, E/W[, mode[, navigation status]]`; status `V` (void) and mode `N`
//! (not valid) are rejected. Field lists as in NMEA 0183 v2.3-v4.1 and the usual public
//! references (gpsd's `driver_nmea0183.c` notes, the `nmea` crate's docs, ESRI's NMEA notes).
//! Any other sentence is [`NmeaErrorKind::Unsupported`], so the caller can count and skip it.

use std::fmt;

use thiserror::Error;

use super::{Field, Location, fields, trim_line_ending};

/// A talker id: two ASCII uppercase letters or digits (`GP`, `GN`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Talker(pub [u8; 2]);

impl fmt::Display for Talker {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", char::from(self.0[0]), char::from(self.0[1]))
    }
}

/// GGA fix quality (field 6), without 0 (no fix), which is rejected.
/// Named in configs in snake case (`rtk_fixed`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FixQuality {
    /// 1: autonomous GNSS.
    Gps,
    /// 2: differential (SBAS, DGPS).
    Dgps,
    /// 3: PPS.
    Pps,
    /// 4: RTK with fixed integer ambiguities.
    RtkFixed,
    /// 5: RTK float.
    RtkFloat,
    /// 6: dead reckoning (estimated).
    DeadReckoning,
    /// 7: manual input.
    Manual,
    /// 8: simulation.
    Simulation,
}

/// A GGA fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gga {
    /// Who sent it.
    pub talker: Talker,
    /// UTC time of the fix, seconds since midnight (None if the field is empty).
    pub utc_time_of_day_secs: Option<f64>,
    /// Latitude, decimal degrees, north positive.
    pub lat_deg: f64,
    /// Longitude, decimal degrees, east positive.
    pub lon_deg: f64,
    /// Fix quality.
    pub quality: FixQuality,
    /// Satellites used.
    pub satellites_used: Option<u8>,
    /// Horizontal dilution of precision.
    pub hdop: Option<f32>,
    /// Antenna altitude above mean sea level, metres.
    pub altitude_msl_m: Option<f64>,
    /// Age of the differential (RTK) corrections the fix used, seconds
    /// (field 13; `None` when empty, as for a fix without corrections).
    pub correction_age_s: Option<f64>,
}

/// An HDT true heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hdt {
    /// Who sent it.
    pub talker: Talker,
    /// Heading, degrees clockwise from true north, in `[0, 360)`.
    pub heading_deg: f64,
}

/// A UTC date from RMC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NmeaDate {
    /// Four-digit year: two-digit years 80..=99 are 19xx, 00..=79 are 20xx (GPS began in 1980).
    pub year: u16,
    /// 1..=12.
    pub month: u8,
    /// 1..=31.
    pub day: u8,
}

/// An RMC fix with status `A` (valid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rmc {
    /// Who sent it.
    pub talker: Talker,
    /// UTC time of the fix, seconds since midnight.
    pub utc_time_of_day_secs: Option<f64>,
    /// Latitude, decimal degrees, north positive.
    pub lat_deg: f64,
    /// Longitude, decimal degrees, east positive.
    pub lon_deg: f64,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
    /// Course over ground, degrees true in `[0, 360)`; empty when the receiver has none (at rest).
    pub course_over_ground_deg: Option<f64>,
    /// UTC date.
    pub date: Option<NmeaDate>,
}

/// A parsed sentence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sentence {
    /// Position fix.
    Gga(Gga),
    /// True heading.
    Hdt(Hdt),
    /// Position, speed and course over ground.
    Rmc(Rmc),
}

impl Sentence {
    /// Latitude and longitude in decimal degrees, if the sentence has a position.
    pub fn position_deg(&self) -> Option<(f64, f64)> {
        match self {
            Self::Gga(gga) => Some((gga.lat_deg, gga.lon_deg)),
            Self::Rmc(rmc) => Some((rmc.lat_deg, rmc.lon_deg)),
            Self::Hdt(_) => None,
        }
    }

    /// Heading in degrees: HDT's true heading, else RMC's course over ground (the fallback).
    pub fn heading_deg(&self) -> Option<f64> {
        match self {
            Self::Hdt(hdt) => Some(hdt.heading_deg),
            Self::Rmc(rmc) => rmc.course_over_ground_deg,
            Self::Gga(_) => None,
        }
    }
}

/// A rejected sentence: what was wrong ([`NmeaErrorKind`]), where, and the line itself.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("NMEA sentence rejected: {kind} ({location}) in {line:?}")]
pub struct NmeaError {
    /// The offending line, without its line ending.
    pub line: String,
    /// Where in the line; field 0 is the address field (`GPGGA`).
    pub location: Location,
    /// What was wrong.
    pub kind: NmeaErrorKind,
}

/// What was wrong with a sentence.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum NmeaErrorKind {
    /// The line does not start with `$`.
    #[error("does not start with '$'")]
    MissingDollar,
    /// No `*hh` checksum.
    #[error("no '*' checksum")]
    MissingChecksum,
    /// What follows `*` is not exactly two hex digits.
    #[error("checksum {text:?} is not two hex digits")]
    BadChecksumField {
        /// What follows `*`.
        text: String,
    },
    /// The checksum does not match the sentence.
    #[error("checksum mismatch: stated {stated:02X}, computed {computed:02X}")]
    ChecksumMismatch {
        /// From `*hh`.
        stated: u8,
        /// XOR of the bytes between `$` and `*`.
        computed: u8,
    },
    /// The address field is not a talker and a sentence type (5 uppercase letters or digits).
    #[error("address field {text:?} is not a talker id and a sentence type")]
    BadAddress {
        /// The address field.
        text: String,
    },
    /// A well-formed sentence of a type this parser does not handle (GSV, VTG, proprietary `$P...`).
    #[error("unsupported sentence type {address:?}")]
    Unsupported {
        /// The address field.
        address: String,
    },
    /// The sentence ends before a required field.
    #[error("sentence ends where the {expected} was expected")]
    MissingField {
        /// The field's name.
        expected: &'static str,
    },
    /// A required field is empty.
    #[error("{what} is empty")]
    EmptyField {
        /// The field's name.
        what: &'static str,
    },
    /// A field that does not have its expected syntax.
    #[error("{what} {text:?} is malformed")]
    Malformed {
        /// The field's name.
        what: &'static str,
        /// The field.
        text: String,
    },
    /// A field whose value is out of its range (latitude above 90°, minutes >= 60, ...).
    #[error("{what} {text:?} is out of range")]
    OutOfRange {
        /// The field's name.
        what: &'static str,
        /// The field.
        text: String,
    },
    /// GGA with fix quality 0.
    #[error("GGA reports no fix (quality 0)")]
    NoFix,
    /// RMC with status `V` or mode `N`.
    #[error("RMC reports an invalid fix ({field_name} {text:?})")]
    InvalidFix {
        /// `status` or `mode`.
        field_name: &'static str,
        /// The field.
        text: String,
    },
}

type Failure = (Location, NmeaErrorKind);

/// Parses one sentence (a trailing `\r` / `\n` is ignored).
pub fn parse_sentence(line: &str) -> Result<Sentence, NmeaError> {
    let line = trim_line_ending(line);
    parse(line).map_err(|(location, kind)| NmeaError { line: line.to_owned(), location, kind })
}

fn parse(line: &str) -> Result<Sentence, Failure> {
    let at = |byte_offset| Location { byte_offset, field: None };
    let Some(body_and_checksum) = line.strip_prefix('$') else {
        return Err((at(0), NmeaErrorKind::MissingDollar));
    };
    let Some(star) = body_and_checksum.find('*') else {
        return Err((at(line.len()), NmeaErrorKind::MissingChecksum));
    };
    let body = &body_and_checksum[..star];
    let checksum_text = &body_and_checksum[star + 1..];
    let checksum_at = 1 + star + 1;
    let stated = parse_checksum(checksum_text)
        .ok_or_else(|| (at(checksum_at), NmeaErrorKind::BadChecksumField { text: checksum_text.to_owned() }))?;
    let computed = body.bytes().fold(0u8, |sum, b| sum ^ b);
    if stated != computed {
        return Err((at(checksum_at), NmeaErrorKind::ChecksumMismatch { stated, computed }));
    }

    // Offsets in `body` are one less than in `line` (the '$').
    let mut cursor = Cursor { fields: fields(body, ','), end: body.len() + 1, taken: 0 };
    let address = cursor.expect("address field")?;
    let bytes = address.text.as_bytes();
    let valid_address = bytes.len() == 5 && bytes.iter().all(|b| b.is_ascii_uppercase() || b.is_ascii_digit());
    if address.text.starts_with('P') && bytes.len() >= 4 {
        return Err((loc(&address), NmeaErrorKind::Unsupported { address: address.text.to_owned() }));
    }
    if !valid_address {
        return Err((loc(&address), NmeaErrorKind::BadAddress { text: address.text.to_owned() }));
    }
    let talker = Talker([bytes[0], bytes[1]]);
    match &address.text[2..] {
        "GGA" => parse_gga(talker, &mut cursor).map(Sentence::Gga),
        "HDT" => parse_hdt(talker, &mut cursor).map(Sentence::Hdt),
        "RMC" => parse_rmc(talker, &mut cursor).map(Sentence::Rmc),
        _ => Err((loc(&address), NmeaErrorKind::Unsupported { address: address.text.to_owned() })),
    }
}

/// Location of a field of the body in the whole line (one byte for the `$`).
fn loc(field: &Field<'_>) -> Location {
    Location { byte_offset: field.byte_offset + 1, field: Some(field.index) }
}

fn parse_checksum(text: &str) -> Option<u8> {
    let bytes = text.as_bytes();
    if bytes.len() != 2 || !bytes.iter().all(u8::is_ascii_hexdigit) {
        return None;
    }
    u8::from_str_radix(text, 16).ok()
}

struct Cursor<'a, I: Iterator<Item = Field<'a>>> {
    fields: I,
    /// Offset of the `*` in the line.
    end: usize,
    taken: usize,
}

impl<'a, I: Iterator<Item = Field<'a>>> Cursor<'a, I> {
    fn expect(&mut self, expected: &'static str) -> Result<Field<'a>, Failure> {
        match self.fields.next() {
            Some(field) => {
                self.taken += 1;
                Ok(field)
            }
            None => Err((
                Location { byte_offset: self.end, field: Some(self.taken) },
                NmeaErrorKind::MissingField { expected },
            )),
        }
    }

    /// A field that may be absent at the end of the sentence (older receivers omit trailing fields).
    fn optional(&mut self) -> Option<Field<'a>> {
        let field = self.fields.next()?;
        self.taken += 1;
        Some(field)
    }
}

fn parse_gga<'a>(talker: Talker, c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Gga, Failure> {
    let time = c.expect("UTC time")?;
    let lat = c.expect("latitude")?;
    let lat_hemisphere = c.expect("latitude hemisphere")?;
    let lon = c.expect("longitude")?;
    let lon_hemisphere = c.expect("longitude hemisphere")?;
    let quality_field = c.expect("fix quality")?;
    // The quality comes first: a no-fix GGA has empty position fields, and "no fix" is the news.
    let quality = match quality_field.text {
        "0" => return Err((loc(&quality_field), NmeaErrorKind::NoFix)),
        "1" => FixQuality::Gps,
        "2" => FixQuality::Dgps,
        "3" => FixQuality::Pps,
        "4" => FixQuality::RtkFixed,
        "5" => FixQuality::RtkFloat,
        "6" => FixQuality::DeadReckoning,
        "7" => FixQuality::Manual,
        "8" => FixQuality::Simulation,
        "" => return Err((loc(&quality_field), NmeaErrorKind::EmptyField { what: "fix quality" })),
        other => {
            let kind = if other.bytes().all(|b| b.is_ascii_digit()) {
                NmeaErrorKind::OutOfRange { what: "fix quality", text: other.to_owned() }
            } else {
                NmeaErrorKind::Malformed { what: "fix quality", text: other.to_owned() }
            };
            return Err((loc(&quality_field), kind));
        }
    };
    let utc_time_of_day_secs = parse_time(&time)?;
    let lat_deg = parse_angle(&lat, &lat_hemisphere, Axis::Latitude)?;
    let lon_deg = parse_angle(&lon, &lon_hemisphere, Axis::Longitude)?;
    let satellites_used = match c.optional() {
        Some(field) => parse_optional_int(&field, "satellites used")?,
        None => None,
    };
    let hdop = match c.optional() {
        Some(field) => parse_optional_number(&field, "HDOP", 0.0..=f64::MAX)?.map(|v| v as f32),
        None => None,
    };
    let altitude_msl_m = match c.optional() {
        Some(field) => parse_optional_number(&field, "altitude", f64::MIN..=f64::MAX)?,
        None => None,
    };
    if altitude_msl_m.is_some() {
        let unit = c.expect("altitude unit")?;
        if unit.text != "M" {
            return Err((loc(&unit), NmeaErrorKind::Malformed { what: "altitude unit", text: unit.text.to_owned() }));
        }
    } else {
        // Without an altitude its unit field, if any, is empty or `M`; not checked.
        let _ = c.optional();
    }
    // Geoid separation and its unit are not used; their syntax is not checked.
    let _ = (c.optional(), c.optional());
    let correction_age_s = match c.optional() {
        Some(field) => parse_optional_number(&field, "age of differential corrections", 0.0..=f64::MAX)?,
        None => None,
    };
    // The reference station's id is not used.
    Ok(Gga {
        talker,
        utc_time_of_day_secs,
        lat_deg,
        lon_deg,
        quality,
        satellites_used,
        hdop,
        altitude_msl_m,
        correction_age_s,
    })
}

fn parse_hdt<'a>(talker: Talker, c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Hdt, Failure> {
    let heading = c.expect("heading")?;
    let reference = c.expect("heading reference")?;
    if reference.text != "T" {
        return Err((
            loc(&reference),
            NmeaErrorKind::Malformed { what: "heading reference", text: reference.text.to_owned() },
        ));
    }
    let heading_deg = parse_optional_number(&heading, "heading", 0.0..=360.0)?
        .ok_or((loc(&heading), NmeaErrorKind::EmptyField { what: "heading" }))?;
    if let Some(extra) = c.optional() {
        return Err((
            loc(&extra),
            NmeaErrorKind::Malformed { what: "field after the heading", text: extra.text.to_owned() },
        ));
    }
    Ok(Hdt { talker, heading_deg: wrap_360(heading_deg) })
}

fn parse_rmc<'a>(talker: Talker, c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Rmc, Failure> {
    let time = c.expect("UTC time")?;
    let status = c.expect("status")?;
    match status.text {
        "A" => {}
        "V" => return Err((loc(&status), NmeaErrorKind::InvalidFix { field_name: "status", text: "V".to_owned() })),
        "" => return Err((loc(&status), NmeaErrorKind::EmptyField { what: "status" })),
        other => return Err((loc(&status), NmeaErrorKind::Malformed { what: "status", text: other.to_owned() })),
    }
    let lat = c.expect("latitude")?;
    let lat_hemisphere = c.expect("latitude hemisphere")?;
    let lon = c.expect("longitude")?;
    let lon_hemisphere = c.expect("longitude hemisphere")?;
    let speed = c.expect("speed over ground")?;
    let course = c.expect("course over ground")?;
    let date = c.expect("date")?;
    let utc_time_of_day_secs = parse_time(&time)?;
    let lat_deg = parse_angle(&lat, &lat_hemisphere, Axis::Latitude)?;
    let lon_deg = parse_angle(&lon, &lon_hemisphere, Axis::Longitude)?;
    let speed_knots = parse_optional_number(&speed, "speed over ground", 0.0..=f64::MAX)?;
    let course_over_ground_deg = parse_optional_number(&course, "course over ground", 0.0..=360.0)?.map(wrap_360);
    let date = parse_date(&date)?;
    // Magnetic variation and its direction, then the NMEA 2.3 mode indicator.
    let _variation = c.optional();
    let _variation_direction = c.optional();
    if let Some(mode) = c.optional() {
        match mode.text {
            "N" => return Err((loc(&mode), NmeaErrorKind::InvalidFix { field_name: "mode", text: "N".to_owned() })),
            "A" | "D" | "E" | "F" | "M" | "P" | "R" | "S" | "" => {}
            other => return Err((loc(&mode), NmeaErrorKind::Malformed { what: "mode", text: other.to_owned() })),
        }
    }
    Ok(Rmc { talker, utc_time_of_day_secs, lat_deg, lon_deg, speed_knots, course_over_ground_deg, date })
}

/// `360.0` is the same direction as `0.0`; one value for it keeps outputs comparable.
fn wrap_360(deg: f64) -> f64 {
    if deg >= 360.0 { deg - 360.0 } else { deg }
}

#[derive(Clone, Copy)]
enum Axis {
    Latitude,
    Longitude,
}

/// `ddmm.mmmm` / `dddmm.mmmm` plus hemisphere to signed decimal degrees.
fn parse_angle(value: &Field<'_>, hemisphere: &Field<'_>, axis: Axis) -> Result<f64, Failure> {
    let (what, hemisphere_what, limit_deg, positive, negative) = match axis {
        Axis::Latitude => ("latitude", "latitude hemisphere", 90.0, "N", "S"),
        Axis::Longitude => ("longitude", "longitude hemisphere", 180.0, "E", "W"),
    };
    let text = value.text;
    if text.is_empty() {
        return Err((loc(value), NmeaErrorKind::EmptyField { what }));
    }
    let malformed = || (loc(value), NmeaErrorKind::Malformed { what, text: text.to_owned() });
    let (int_part, frac_part) = text.split_once('.').unwrap_or((text, ""));
    let all_digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    // At least one degree digit and two minute digits; at most three degree digits.
    if !(3..=5).contains(&int_part.len()) || !all_digits(int_part) || !all_digits(frac_part) {
        return Err(malformed());
    }
    let (deg_text, min_int) = int_part.split_at(int_part.len() - 2);
    let degrees: f64 = deg_text.parse().map_err(|_| malformed())?;
    let minutes: f64 = text[deg_text.len()..].parse().map_err(|_| malformed())?;
    let out_of_range = || (loc(value), NmeaErrorKind::OutOfRange { what, text: text.to_owned() });
    if min_int >= "60" {
        return Err(out_of_range());
    }
    let magnitude = degrees + minutes / 60.0;
    if magnitude > limit_deg {
        return Err(out_of_range());
    }
    match hemisphere.text {
        h if h == positive => Ok(magnitude),
        h if h == negative => Ok(-magnitude),
        "" => Err((loc(hemisphere), NmeaErrorKind::EmptyField { what: hemisphere_what })),
        other => Err((loc(hemisphere), NmeaErrorKind::Malformed { what: hemisphere_what, text: other.to_owned() })),
    }
}

/// `hhmmss` or `hhmmss.sss` to seconds since midnight; empty gives `None`.
fn parse_time(field: &Field<'_>) -> Result<Option<f64>, Failure> {
    let text = field.text;
    if text.is_empty() {
        return Ok(None);
    }
    let malformed = || (loc(field), NmeaErrorKind::Malformed { what: "UTC time", text: text.to_owned() });
    let (int_part, frac_part) = text.split_once('.').unwrap_or((text, ""));
    if int_part.len() != 6
        || !int_part.bytes().all(|b| b.is_ascii_digit())
        || !frac_part.bytes().all(|b| b.is_ascii_digit())
    {
        return Err(malformed());
    }
    let two = |i: usize| int_part[i..i + 2].parse::<u32>().map_err(|_| malformed());
    let (hours, minutes) = (two(0)?, two(2)?);
    let seconds: f64 = text[4..].parse().map_err(|_| malformed())?;
    // 60 is allowed for a leap second.
    if hours > 23 || minutes > 59 || seconds >= 61.0 {
        return Err((loc(field), NmeaErrorKind::OutOfRange { what: "UTC time", text: text.to_owned() }));
    }
    Ok(Some(f64::from(hours * 3600 + minutes * 60) + seconds))
}

/// `ddmmyy`; empty gives `None`.
fn parse_date(field: &Field<'_>) -> Result<Option<NmeaDate>, Failure> {
    let text = field.text;
    if text.is_empty() {
        return Ok(None);
    }
    if text.len() != 6 || !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err((loc(field), NmeaErrorKind::Malformed { what: "date", text: text.to_owned() }));
    }
    let two = |i: usize| text[i..i + 2].parse::<u8>().unwrap_or_default();
    let (day, month, yy) = (two(0), two(2), two(4));
    if !(1..=31).contains(&day) || !(1..=12).contains(&month) {
        return Err((loc(field), NmeaErrorKind::OutOfRange { what: "date", text: text.to_owned() }));
    }
    let year = if yy >= 80 { 1900 } else { 2000 } + u16::from(yy);
    Ok(Some(NmeaDate { year, month, day }))
}

/// A decimal number (`-12.5`, `0.7`; no exponent, no `inf`/`nan`) within `range`; empty gives `None`.
fn parse_optional_number(
    field: &Field<'_>,
    what: &'static str,
    range: std::ops::RangeInclusive<f64>,
) -> Result<Option<f64>, Failure> {
    let text = field.text;
    if text.is_empty() {
        return Ok(None);
    }
    let digits = text.strip_prefix('-').unwrap_or(text);
    let (int_part, frac_part) = digits.split_once('.').unwrap_or((digits, ""));
    let all_digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    let has_digit = !int_part.is_empty() || !frac_part.is_empty();
    if !has_digit || !all_digits(int_part) || !all_digits(frac_part) {
        return Err((loc(field), NmeaErrorKind::Malformed { what, text: text.to_owned() }));
    }
    let value: f64 =
        text.parse().map_err(|_| (loc(field), NmeaErrorKind::Malformed { what, text: text.to_owned() }))?;
    if !value.is_finite() || !range.contains(&value) {
        return Err((loc(field), NmeaErrorKind::OutOfRange { what, text: text.to_owned() }));
    }
    Ok(Some(value))
}

fn parse_optional_int(field: &Field<'_>, what: &'static str) -> Result<Option<u8>, Failure> {
    let text = field.text;
    if text.is_empty() {
        return Ok(None);
    }
    if !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err((loc(field), NmeaErrorKind::Malformed { what, text: text.to_owned() }));
    }
    text.parse().map(Some).map_err(|_| (loc(field), NmeaErrorKind::OutOfRange { what, text: text.to_owned() }))
}

/// Appends `*hh` to a sentence body (`$...` without checksum); for tests and simulators.
pub fn with_checksum(sentence_without_checksum: &str) -> String {
    let body = sentence_without_checksum.strip_prefix('$').unwrap_or(sentence_without_checksum);
    let checksum = body.bytes().fold(0u8, |sum, b| sum ^ b);
    format!("${body}*{checksum:02X}")
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn kind(line: &str) -> NmeaErrorKind {
        parse_sentence(line).unwrap_err().kind
    }

    #[test]
    fn known_reference_checksums() {
        // The textbook GGA example (checksum 47), from the public NMEA references.
        assert_eq!(
            with_checksum("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
            "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"
        );
    }

    #[test]
    fn parses_gga() {
        let Sentence::Gga(gga) =
            parse_sentence("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n").unwrap()
        else {
            panic!()
        };
        assert_eq!(gga.talker, Talker(*b"GP"));
        assert_eq!(gga.utc_time_of_day_secs, Some(12.0 * 3600.0 + 35.0 * 60.0 + 19.0));
        assert_eq!(gga.lat_deg, 48.0 + 7.038 / 60.0);
        assert_eq!(gga.lon_deg, 11.0 + 31.0 / 60.0);
        assert_eq!(gga.quality, FixQuality::Gps);
        assert_eq!(gga.satellites_used, Some(8));
        assert_eq!(gga.hdop, Some(0.9));
        assert_eq!(gga.altitude_msl_m, Some(545.4));
    }

    #[test]
    fn south_and_west_are_negative_and_rtk_is_recognised() {
        let line = with_checksum("$GNGGA,092751.50,3351.3282,S,15112.4391,W,4,14,0.6,12.3,M,22.1,M,1.0,0001");
        let Sentence::Gga(gga) = parse_sentence(&line).unwrap() else { panic!() };
        assert_eq!(gga.lat_deg, -(33.0 + 51.3282 / 60.0));
        assert_eq!(gga.lon_deg, -(151.0 + 12.4391 / 60.0));
        assert_eq!(gga.quality, FixQuality::RtkFixed);
        assert_eq!(gga.utc_time_of_day_secs, Some(9.0 * 3600.0 + 27.0 * 60.0 + 51.5));
        assert_eq!(gga.correction_age_s, Some(1.0));
    }

    #[test]
    fn the_age_of_corrections_is_read_where_the_altitude_is_missing_too() {
        let line = with_checksum("$GNGGA,092751.50,3351.3282,S,15112.4391,W,5,14,0.6,,,,,12.5,0001");
        let Sentence::Gga(gga) = parse_sentence(&line).unwrap() else { panic!() };
        assert_eq!((gga.altitude_msl_m, gga.correction_age_s), (None, Some(12.5)));
        let bad = with_checksum("$GNGGA,092751.50,3351.3282,S,15112.4391,W,5,14,0.6,12.3,M,22.1,M,-1,0001");
        assert!(parse_sentence(&bad).is_err(), "a negative age is refused");
    }

    #[test]
    fn parses_hdt_and_rmc() {
        let hdt = parse_sentence(&with_checksum("$GNHDT,274.07,T")).unwrap();
        assert_eq!(hdt, Sentence::Hdt(Hdt { talker: Talker(*b"GN"), heading_deg: 274.07 }));
        assert_eq!(hdt.heading_deg(), Some(274.07));
        assert_eq!(parse_sentence(&with_checksum("$HEHDT,360.0,T")).unwrap().heading_deg(), Some(0.0));
        let rmc =
            parse_sentence(&with_checksum("$GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,191194,020.3,E")).unwrap();
        let Sentence::Rmc(r) = rmc else { panic!() };
        assert_eq!(r.lat_deg, 49.0 + 16.45 / 60.0);
        assert_eq!(r.lon_deg, -(123.0 + 11.12 / 60.0));
        assert_eq!(r.speed_knots, Some(0.5));
        assert_eq!(rmc.heading_deg(), Some(54.7));
        assert_eq!(r.date, Some(NmeaDate { year: 1994, month: 11, day: 19 }));
        let rmc =
            parse_sentence(&with_checksum("$GNRMC,001031.00,A,4404.13993,N,12118.86023,W,0.146,,100117,,,D")).unwrap();
        assert_eq!(rmc.heading_deg(), None, "empty course: no heading fallback");
    }

    #[test]
    fn checksum_errors() {
        let good = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47";
        let err = parse_sentence(&good.replace("*47", "*48")).unwrap_err();
        assert_eq!(err.kind, NmeaErrorKind::ChecksumMismatch { stated: 0x48, computed: 0x47 });
        assert_eq!(err.location, Location { byte_offset: good.len() - 2, field: None });
        assert_eq!(
            kind(&good.replace("4807", "4808")),
            NmeaErrorKind::ChecksumMismatch { stated: 0x47, computed: 0x48 }
        );
        assert_eq!(kind(&good.replace("*47", "")), NmeaErrorKind::MissingChecksum);
        assert_eq!(kind(&good.replace("*47", "*4")), NmeaErrorKind::BadChecksumField { text: "4".into() });
        assert_eq!(kind(&good.replace("*47", "*47 ")), NmeaErrorKind::BadChecksumField { text: "47 ".into() });
        assert_eq!(kind(&good.replace("*47", "*+7")), NmeaErrorKind::BadChecksumField { text: "+7".into() });
        assert_eq!(kind(&good[1..]), NmeaErrorKind::MissingDollar);
        assert!(parse_sentence(&good.replace("*47", "*47\r\n")).is_ok());
        assert_eq!(with_checksum("$GNHDT,1.0,T"), "$GNHDT,1.0,T*2A");
        assert!(parse_sentence("$GNHDT,1.0,T*2a").is_ok(), "lowercase hex is accepted");
    }

    #[test]
    fn rejections() {
        assert_eq!(kind(&with_checksum("$GPGGA,123519,,,,,0,00,99.9,,,,,,")), NmeaErrorKind::NoFix);
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,4807.038,N,01131.000,E,9,08")),
            NmeaErrorKind::OutOfRange { what: "fix quality", text: "9".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPRMC,225446,V,4916.45,N,12311.12,W,000.5,054.7,191194,020.3,E")),
            NmeaErrorKind::InvalidFix { field_name: "status", text: "V".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,191194,,,N")),
            NmeaErrorKind::InvalidFix { field_name: "mode", text: "N".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPGSV,3,1,11,03,03,111,00")),
            NmeaErrorKind::Unsupported { address: "GPGSV".into() }
        );
        assert_eq!(kind(&with_checksum("$PUBX,00,081350.00")), NmeaErrorKind::Unsupported { address: "PUBX".into() });
        assert_eq!(kind(&with_checksum("$GPgga,1")), NmeaErrorKind::BadAddress { text: "GPgga".into() });
        assert_eq!(kind(&with_checksum("$GP,1")), NmeaErrorKind::BadAddress { text: "GP".into() });
        let err = parse_sentence(&with_checksum("$GPGGA,123519,9107.038,N,01131.000,E,1")).unwrap_err();
        assert_eq!(err.kind, NmeaErrorKind::OutOfRange { what: "latitude", text: "9107.038".into() });
        assert_eq!(err.location, Location { byte_offset: 14, field: Some(2) });
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,4860.000,N,01131.000,E,1")),
            NmeaErrorKind::OutOfRange { what: "latitude", text: "4860.000".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,4807.038,X,01131.000,E,1")),
            NmeaErrorKind::Malformed { what: "latitude hemisphere", text: "X".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,48e7.038,N,01131.000,E,1")),
            NmeaErrorKind::Malformed { what: "latitude", text: "48e7.038".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,4807.038,N,18100.000,E,1")),
            NmeaErrorKind::OutOfRange { what: "longitude", text: "18100.000".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,,N,01131.000,E,1")),
            NmeaErrorKind::EmptyField { what: "latitude" }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,4807.038,N")),
            NmeaErrorKind::MissingField { expected: "longitude" }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,256000,4807.038,N,01131.000,E,1")),
            NmeaErrorKind::OutOfRange { what: "UTC time", text: "256000".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,4807.038,N,01131.000,E,1,08,nan")),
            NmeaErrorKind::Malformed { what: "HDOP", text: "nan".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,F")),
            NmeaErrorKind::Malformed { what: "altitude unit", text: "F".into() }
        );
        assert_eq!(kind(&with_checksum("$GNHDT,,T")), NmeaErrorKind::EmptyField { what: "heading" });
        assert_eq!(
            kind(&with_checksum("$GNHDT,361.0,T")),
            NmeaErrorKind::OutOfRange { what: "heading", text: "361.0".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GNHDT,-1.0,T")),
            NmeaErrorKind::OutOfRange { what: "heading", text: "-1.0".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GNHDT,inf,T")),
            NmeaErrorKind::Malformed { what: "heading", text: "inf".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GNHDT,90.0,M")),
            NmeaErrorKind::Malformed { what: "heading reference", text: "M".into() }
        );
        assert_eq!(
            kind(&with_checksum("$GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,321194")),
            NmeaErrorKind::OutOfRange { what: "date", text: "321194".into() }
        );
        let message = parse_sentence(&with_checksum("$GNHDT,-1.0,T")).unwrap_err().to_string();
        assert!(message.contains("heading \"-1.0\" is out of range (field 1 at byte 7)"), "{message}");
    }

    proptest! {
        #[test]
        fn never_panics_on_any_string(line in "\\PC{0,120}") {
            let _ = parse_sentence(&line);
        }

        #[test]
        fn never_panics_on_checksummed_sentence_like_strings(
            address in prop_oneof![Just("GPGGA"), Just("GNRMC"), Just("HEHDT"), Just("GPVTG"), Just("PUBX")],
            tokens in proptest::collection::vec(
                prop_oneof!["[0-9]{0,6}(\\.[0-9]{0,5})?", Just("N".to_owned()), Just("W".to_owned()),
                            Just("A".to_owned()), Just("T".to_owned()), Just("M".to_owned()), "\\PC{0,4}"],
                0..16,
            ),
        ) {
            let line = with_checksum(&format!("${address},{}", tokens.join(",")));
            if let Ok(sentence) = parse_sentence(&line) {
                if let Some((lat, lon)) = sentence.position_deg() {
                    prop_assert!(lat.abs() <= 90.0 && lon.abs() <= 180.0);
                }
                if let Some(heading) = sentence.heading_deg() {
                    prop_assert!((0.0..360.0).contains(&heading));
                }
            }
        }

        #[test]
        fn any_single_byte_change_is_caught(
            lat_min in 0u32..600_000, lon_min in 0u32..600_000, deg in 0u32..90, at in any::<prop::sample::Index>(),
            replacement in 0x20u8..0x7f,
        ) {
            let line = with_checksum(&format!(
                "$GNGGA,120000.00,{deg:02}{:02}.{:04},N,{:03}{:02}.{:04},E,4,12,0.7,58.2,M,55.0,M,,",
                lat_min / 10_000, lat_min % 10_000, deg + 90, lon_min / 10_000, lon_min % 10_000
            ));
            prop_assert!(parse_sentence(&line).is_ok(), "{}", line);
            let at = at.index(line.len());
            let mut bytes = line.clone().into_bytes();
            prop_assume!(bytes[at] != replacement);
            bytes[at] = replacement;
            let Ok(changed) = String::from_utf8(bytes) else { return Ok(()) };
            // A change to the body or the checksum digits must not go through, except one that
            // turns a lowercase-able hex digit into its other case.
            let same_checksum_other_case = at + 2 >= line.len()
                && changed[at..=at].eq_ignore_ascii_case(&line[at..=at]);
            prop_assert!(parse_sentence(&changed).is_err() || same_checksum_other_case, "{}", changed);
        }
    }
}
