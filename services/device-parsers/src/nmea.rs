//! NMEA 0183 sentences for the vehicle pose, as receivers really send them:
//! GGA and GNS (position fix), RMC (position and course over ground), VTG
//! (course over ground), HDT and THS (true heading, from a dual-antenna unit
//! or an INS), GST (the fix's error estimate). Every other well-formed
//! sentence of a known talker (GSV, GSA, TXT, ZDA, ..., and proprietary
//! `$P...` ones) is [`Sentence::Ignored`] by type: understood, not used,
//! never a refusal.
//!
//! ```text
//! $<talker><type>,<field 1>,<field 2>,...*<hh>\r\n
//! $GNGGA,092751.000,5321.6802,N,00630.3371,W,4,12,0.7,58.2,M,55.0,M,1.0,0000*43
//! ```
//!
//! - `$`, then the address field: a two-letter talker ([`TALKERS`]: `GP` GPS, `GN`
//!   multi-GNSS, `GL`, `GA`, `GB`/`BD`, `GQ`, `GI`, `IN` integrated navigation, `HE`
//!   gyro, ...) and the three-letter sentence type;
//! - comma-separated fields; `*hh`: the XOR of every byte between `$` and `*`, in hex.
//!   The checksum is required and checked before anything else.
//! - Latitude `ddmm.mmmm` and longitude `dddmm.mmmm` with `N`/`S`, `E`/`W` hemispheres are
//!   returned as signed decimal degrees (north and east positive).
//!
//! GGA: `time, lat, N/S, lon, E/W, quality, satellites, HDOP, altitude, M, geoid separation,
//! M, DGPS age, DGPS station`; quality 0 (or empty) is [`NmeaErrorKind::NoFix`]. GLL: `lat,
//! N/S, lon, E/W, time, status[, mode]`. GNS: `time, lat, N/S,
//! lon, E/W, mode (one letter per constellation), satellites, HDOP, altitude, geoid
//! separation, DGPS age, DGPS station[, navigation status]`; every mode `N` is no fix. HDT:
//! `heading, T`. THS: `heading, mode` (`A` autonomous, `E` estimated, `M` manual, `S`
//! simulator; `V` not valid). RMC: `time, status, lat, N/S, lon, E/W, speed (knots), course
//! (deg true), date ddmmyy, magnetic variation, E/W[, mode[, navigation status]]`; status `V`
//! and mode `N` are [`NmeaErrorKind::InvalidFix`]. VTG: `course true, T, course magnetic, M,
//! speed knots, N, speed km/h, K[, mode]`, or the pre-2.3 form without the unit letters.
//! GST: `time, RMS of the ranges, error ellipse semi-major, semi-minor (m), its orientation
//! (deg), latitude error, longitude error, altitude error (1-sigma, m)`; empty latitude
//! and longitude errors (a receiver without a fix) are [`NmeaErrorKind::InvalidFix`].
//! Field lists as in NMEA 0183 v2.3-v4.1 and the usual public references (gpsd's
//! `driver_nmea0183.c` notes, the `nmea` crate's docs, ESRI's NMEA notes).
//!
//! [`NmeaFramer`] cuts sentences out of a byte stream as gpsd does: a sentence starts at
//! any `$` (or `!`), binary bytes or a doubled `$` before it included, and ends at the line
//! ending; what lies between sentences is junk, handed back with its bytes.

use std::fmt;

use thiserror::Error;

use super::{ByteExcerpt, Field, Location, fields, trim_line_ending};

/// A talker id: two ASCII uppercase letters or digits (`GP`, `GN`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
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

/// Where and when a fix was: the fields GGA, GNS, GLL and RMC share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Who sent it.
    pub talker: Talker,
    /// UTC time of the fix, seconds since midnight (None if the field is empty).
    pub utc_time_of_day_secs: Option<f64>,
    /// Latitude, decimal degrees, north positive.
    pub lat_deg: f64,
    /// Longitude, decimal degrees, east positive.
    pub lon_deg: f64,
}

/// A GGA fix, or a GNS one (the multi-constellation GGA, whose best
/// per-constellation mode is its quality and whose altitude is not read).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gga {
    /// Who, when and where.
    pub fix: Fix,
    /// Fix quality.
    pub quality: FixQuality,
    /// Satellites used.
    pub satellites_used: Option<u8>,
    /// Horizontal dilution of precision.
    pub hdop: Option<f32>,
    /// Antenna altitude above mean sea level, metres (GGA only).
    pub altitude_msl_m: Option<f64>,
    /// Age of the differential (RTK) corrections the fix used, seconds
    /// (GGA's field 13, GNS's 11; `None` when empty, as for a fix without
    /// corrections).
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
    /// Who, when and where.
    pub fix: Fix,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
    /// Course over ground, degrees true in `[0, 360)`; empty when the receiver has none (at rest).
    pub course_over_ground_deg: Option<f64>,
    /// UTC date.
    pub date: Option<NmeaDate>,
}

/// A VTG course and speed over ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vtg {
    /// Who sent it.
    pub talker: Talker,
    /// Course over ground, degrees true in `[0, 360)`; empty at rest.
    pub course_over_ground_deg: Option<f64>,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
}

/// How a THS heading was found (its mode field; `V`, not valid, is refused).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HeadingMode {
    /// `A`: measured.
    Autonomous,
    /// `E`: estimated (dead reckoning through an outage).
    Estimated,
    /// `M`: typed in by hand.
    Manual,
    /// `S`: a simulator's.
    Simulator,
}

/// A THS true heading with its mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ths {
    /// Who sent it.
    pub talker: Talker,
    /// Heading, degrees clockwise from true north, in `[0, 360)`.
    pub heading_deg: f64,
    /// How it was found.
    pub mode: HeadingMode,
}

/// A GST error estimate of the fix at its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gst {
    /// Who sent it.
    pub talker: Talker,
    /// UTC time of the fix it describes, seconds since midnight.
    pub utc_time_of_day_secs: Option<f64>,
    /// 1-sigma latitude error, metres.
    pub lat_sigma_m: f64,
    /// 1-sigma longitude error, metres.
    pub lon_sigma_m: f64,
}

impl Gst {
    /// The 1-sigma position error per horizontal axis, metres: the root
    /// mean square of the latitude and longitude errors (the error an
    /// average line of sight sees), at least 0.1 mm (the event log's
    /// precision, so that a recorded sigma is never 0).
    pub fn horizontal_sigma_m(&self) -> f64 {
        ((self.lat_sigma_m * self.lat_sigma_m + self.lon_sigma_m * self.lon_sigma_m) / 2.0).sqrt().max(1e-4)
    }
}

/// A parsed sentence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sentence {
    /// Position fix.
    Gga(Gga),
    /// Position fix, multi-constellation.
    Gns(Gga),
    /// Position and time (a GLL with status `A`).
    Gll(Fix),
    /// True heading.
    Hdt(Hdt),
    /// True heading with its mode.
    Ths(Ths),
    /// Position, speed and course over ground.
    Rmc(Rmc),
    /// Course and speed over ground.
    Vtg(Vtg),
    /// The fix's error estimate.
    Gst(Gst),
    /// A well-formed, checksummed sentence of a known talker that the pose
    /// does not use: its type (`GSV`, `GST`, ...; `proprietary` for `$P...`,
    /// `encapsulated` for `!...`).
    Ignored(&'static str),
}

impl Sentence {
    /// Latitude and longitude in decimal degrees, if the sentence has a position.
    pub fn position_deg(&self) -> Option<(f64, f64)> {
        self.fix().map(|f| (f.lat_deg, f.lon_deg))
    }

    /// Who, when and where, if the sentence is a position fix.
    pub fn fix(&self) -> Option<&Fix> {
        match self {
            Self::Gga(g) | Self::Gns(g) => Some(&g.fix),
            Self::Gll(fix) => Some(fix),
            Self::Rmc(r) => Some(&r.fix),
            Self::Hdt(_) | Self::Ths(_) | Self::Vtg(_) | Self::Gst(_) | Self::Ignored(_) => None,
        }
    }

    /// Heading in degrees: HDT's or THS's true heading, else RMC's or VTG's
    /// course over ground (the fallback).
    pub fn heading_deg(&self) -> Option<f64> {
        match self {
            Self::Hdt(hdt) => Some(hdt.heading_deg),
            Self::Ths(ths) => Some(ths.heading_deg),
            Self::Rmc(rmc) => rmc.course_over_ground_deg,
            Self::Vtg(vtg) => vtg.course_over_ground_deg,
            Self::Gga(_) | Self::Gns(_) | Self::Gll(_) | Self::Gst(_) | Self::Ignored(_) => None,
        }
    }

    /// Who sent it (`None` for an ignored sentence, which is not read further).
    pub fn talker(&self) -> Option<Talker> {
        match self {
            Self::Gga(_) | Self::Gns(_) | Self::Gll(_) | Self::Rmc(_) => self.fix().map(|f| f.talker),
            Self::Hdt(h) => Some(h.talker),
            Self::Ths(h) => Some(h.talker),
            Self::Vtg(v) => Some(v.talker),
            Self::Gst(g) => Some(g.talker),
            Self::Ignored(_) => None,
        }
    }
}

/// The talker ids accepted (NMEA 0183 v4.11's list and the GNSS ones
/// receivers use: `QZ` and `IM` for QZSS and NavIC on Quectel units); any
/// other is [`NmeaErrorKind::UnsupportedTalker`].
pub const TALKERS: [&str; 51] = [
    "AB", "AD", "AG", "AI", "AN", "AP", "AR", "AS", "AT", "AU", "AX", "BD", "BI", "BN", "CA", "CD", "CR", "CS", "CT",
    "CV", "CX", "DE", "DF", "DU", "EC", "EI", "EP", "ER", "GA", "GB", "GI", "GL", "GN", "GP", "GQ", "HC", "HE", "HN",
    "II", "IM", "IN", "LC", "QZ", "RA", "SD", "SN", "SS", "TI", "VD", "WI", "YX",
];

/// The sentence types parsed for the pose.
pub const PARSED_TYPES: [&str; 8] = ["GGA", "GNS", "GLL", "HDT", "THS", "RMC", "VTG", "GST"];

/// Standard sentence types a receiver sends that the pose does not use:
/// [`Sentence::Ignored`]. A type in neither this list nor the parsed ones is
/// [`NmeaErrorKind::Unsupported`].
pub const IGNORED_TYPES: [&str; 54] = [
    "AAM", "ALM", "APA", "APB", "BOD", "BWC", "BWR", "BWW", "DBK", "DBS", "DBT", "DPT", "DTM", "FSI", "GBQ", "GBS",
    "GLC", "GLQ", "GNQ", "GPQ", "GRS", "GSA", "GSV", "HDG", "HDM", "MSK", "MSS", "MTW", "MWD", "MWV", "OSD", "RMA",
    "RMB", "RMM", "ROT", "RPM", "RSA", "RSD", "RTE", "STN", "TTM", "TXT", "VBW", "VHW", "VLW", "VPW", "WCV", "WPL",
    "XDR", "XTE", "ZDA", "ZDL", "ZFO", "ZTG",
];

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
    /// A sentence type that is neither parsed nor a known one to ignore.
    #[error("unsupported sentence type {address:?}")]
    Unsupported {
        /// The address field.
        address: String,
    },
    /// A talker id not in [`TALKERS`].
    #[error("unsupported talker {talker:?} in {address:?}")]
    UnsupportedTalker {
        /// The talker id.
        talker: String,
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
    /// GGA with fix quality 0, GNS with every mode `N`.
    #[error("the receiver reports no fix")]
    NoFix,
    /// RMC with status `V` or mode `N`, VTG with mode `N`, THS with mode `V`.
    #[error("the receiver reports an invalid fix ({field_name} {text:?})")]
    InvalidFix {
        /// `status` or `mode`.
        field_name: &'static str,
        /// The field.
        text: String,
    },
}

impl NmeaErrorKind {
    /// The counter this kind is counted under: `nmea_checksum`,
    /// `nmea_malformed`, `nmea_unsupported`, or the receiver's own word that
    /// it has nothing (`no_fix`, `void`), which is not a refusal: nothing
    /// was lost.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::MissingChecksum | Self::BadChecksumField { .. } | Self::ChecksumMismatch { .. } => "nmea_checksum",
            Self::Unsupported { .. } | Self::UnsupportedTalker { .. } => "nmea_unsupported",
            Self::NoFix => "no_fix",
            Self::InvalidFix { .. } => "void",
            Self::MissingDollar
            | Self::BadAddress { .. }
            | Self::MissingField { .. }
            | Self::EmptyField { .. }
            | Self::Malformed { .. }
            | Self::OutOfRange { .. } => "nmea_malformed",
        }
    }

    /// The receiver said it has no fix or an invalid one: nothing was lost.
    pub fn is_receiver_status(&self) -> bool {
        matches!(self, Self::NoFix | Self::InvalidFix { .. })
    }
}

type Failure = (Location, NmeaErrorKind);

/// Parses one sentence (a trailing `\r` / `\n` is ignored).
pub fn parse_sentence(line: &str) -> Result<Sentence, NmeaError> {
    let line = trim_line_ending(line);
    parse(line).map_err(|(location, kind)| NmeaError { line: line.to_owned(), location, kind })
}

fn parse(line: &str) -> Result<Sentence, Failure> {
    let at = |byte_offset| Location { byte_offset, field: None };
    let encapsulated = line.starts_with('!');
    let Some(body_and_checksum) = line.strip_prefix('$').or_else(|| line.strip_prefix('!')) else {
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
    // `!` starts an encapsulated sentence (AIS `!AIVDM`), never a type parsed
    // here: a `!GNGGA` is a `$GNGGA` whose first byte was hit, and its checksum
    // (which leaves the start out) cannot tell.
    if encapsulated {
        return match address.text.get(2..) {
            Some(t) if PARSED_TYPES.contains(&t) => {
                Err((loc(&address), NmeaErrorKind::BadAddress { text: format!("!{}", address.text) }))
            }
            _ => Ok(Sentence::Ignored("encapsulated")),
        };
    }
    let upper = |b: &u8| b.is_ascii_uppercase() || b.is_ascii_digit();
    // `$P` and a maker's code (SiRF's `$PSRFTXT` runs its text into the address),
    // or a maker's own address of another length (Unicore's `$SNRSTAT`): a
    // checksummed sentence of the receiver's own, understood as that.
    if (bytes.first() == Some(&b'P') && bytes.len() >= 4 && bytes[..4].iter().all(upper))
        || (bytes.len() != 5 && (3..=10).contains(&bytes.len()) && bytes.iter().all(upper))
    {
        return Ok(Sentence::Ignored("proprietary"));
    }
    let valid_address = bytes.len() == 5 && bytes.iter().all(upper);
    if !valid_address {
        return Err((loc(&address), NmeaErrorKind::BadAddress { text: address.text.to_owned() }));
    }
    let (talker_text, kind) = address.text.split_at(2);
    if !TALKERS.contains(&talker_text) {
        return Err((
            loc(&address),
            NmeaErrorKind::UnsupportedTalker { talker: talker_text.to_owned(), address: address.text.to_owned() },
        ));
    }
    let talker = Talker([bytes[0], bytes[1]]);
    match kind {
        "GGA" => parse_gga_or_gns(talker, &mut cursor, false).map(Sentence::Gga),
        "GNS" => parse_gga_or_gns(talker, &mut cursor, true).map(Sentence::Gns),
        "GLL" => parse_gll(talker, &mut cursor).map(Sentence::Gll),
        "HDT" => parse_hdt(talker, &mut cursor).map(Sentence::Hdt),
        "THS" => parse_ths(talker, &mut cursor).map(Sentence::Ths),
        "RMC" => parse_rmc(talker, &mut cursor).map(Sentence::Rmc),
        "VTG" => parse_vtg(talker, &mut cursor).map(Sentence::Vtg),
        "GST" => parse_gst(talker, &mut cursor).map(Sentence::Gst),
        other => match IGNORED_TYPES.iter().find(|t| **t == other) {
            Some(t) => Ok(Sentence::Ignored(t)),
            None => Err((loc(&address), NmeaErrorKind::Unsupported { address: address.text.to_owned() })),
        },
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

    /// [`parse_optional_number`] of a field that may be absent.
    fn optional_number(
        &mut self,
        what: &'static str,
        range: std::ops::RangeInclusive<f64>,
    ) -> Result<Option<f64>, Failure> {
        self.optional().map_or(Ok(None), |field| parse_optional_number(&field, what, range))
    }

    /// [`parse_optional_int`] of a field that may be absent.
    fn optional_int(&mut self, what: &'static str) -> Result<Option<u8>, Failure> {
        self.optional().map_or(Ok(None), |field| parse_optional_int(&field, what))
    }

    /// Latitude and longitude, each with its hemisphere: the four fields,
    /// taken now and parsed by [`Position::fix`] (after the fields that
    /// say whether there is a fix at all).
    fn position(&mut self) -> Result<Position<'a>, Failure> {
        Ok(Position {
            lat: self.expect("latitude")?,
            lat_hemisphere: self.expect("latitude hemisphere")?,
            lon: self.expect("longitude")?,
            lon_hemisphere: self.expect("longitude hemisphere")?,
        })
    }
}

/// The four position fields of a fix, not yet parsed.
struct Position<'a> {
    lat: Field<'a>,
    lat_hemisphere: Field<'a>,
    lon: Field<'a>,
    lon_hemisphere: Field<'a>,
}

impl Position<'_> {
    /// The fix at UTC time `time`.
    fn fix(&self, talker: Talker, time: &Field<'_>) -> Result<Fix, Failure> {
        Ok(Fix {
            talker,
            utc_time_of_day_secs: parse_time(time)?,
            lat_deg: parse_angle(&self.lat, &self.lat_hemisphere, Axis::Latitude)?,
            lon_deg: parse_angle(&self.lon, &self.lon_hemisphere, Axis::Longitude)?,
        })
    }
}

/// GGA's fix quality; "0", or empty as some receivers leave it while they
/// have no fix (a MyGuide 3100), is [`NmeaErrorKind::NoFix`].
fn gga_quality(field: &Field<'_>) -> Result<FixQuality, Failure> {
    Ok(match field.text {
        "1" => FixQuality::Gps,
        "2" => FixQuality::Dgps,
        "3" => FixQuality::Pps,
        "4" => FixQuality::RtkFixed,
        "5" => FixQuality::RtkFloat,
        "6" => FixQuality::DeadReckoning,
        "7" => FixQuality::Manual,
        "8" => FixQuality::Simulation,
        "0" | "" => return Err((loc(field), NmeaErrorKind::NoFix)),
        other => {
            let kind = if other.bytes().all(|b| b.is_ascii_digit()) {
                NmeaErrorKind::OutOfRange { what: "fix quality", text: other.to_owned() }
            } else {
                NmeaErrorKind::Malformed { what: "fix quality", text: other.to_owned() }
            };
            return Err((loc(field), kind));
        }
    })
}

/// GGA and GNS, which differ in their quality field and in GGA's altitude
/// (read with its unit) where GNS's is skipped.
fn parse_gga_or_gns<'a>(
    talker: Talker,
    c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>,
    gns: bool,
) -> Result<Gga, Failure> {
    let time = c.expect("UTC time")?;
    let position = c.position()?;
    // The quality comes first: a no-fix sentence has empty position fields, and "no fix" is the news.
    let quality = if gns { gns_quality(&c.expect("mode")?)? } else { gga_quality(&c.expect("fix quality")?)? };
    let fix = position.fix(talker, &time)?;
    let satellites_used = c.optional_int("satellites used")?;
    let hdop = c.optional_number("HDOP", 0.0..=f64::MAX)?.map(|v| v as f32);
    let altitude_msl_m = if gns { None } else { gga_altitude(c)? };
    // GGA's geoid separation and its unit, GNS's altitude and geoid
    // separation: not used, their syntax not checked.
    let _ = (c.optional(), c.optional());
    let correction_age_s = c.optional_number("age of differential corrections", 0.0..=f64::MAX)?;
    // The reference station's id (and GNS's navigational status) are not used.
    Ok(Gga { fix, quality, satellites_used, hdop, altitude_msl_m, correction_age_s })
}

/// GGA's altitude and its unit, which must be `M` after an altitude
/// (without one the unit field, if any, is empty or `M`; not checked).
fn gga_altitude<'a>(c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Option<f64>, Failure> {
    let altitude_msl_m = c.optional_number("altitude", f64::MIN..=f64::MAX)?;
    if altitude_msl_m.is_none() {
        let _ = c.optional();
        return Ok(None);
    }
    let unit = c.expect("altitude unit")?;
    if unit.text != "M" {
        return Err((loc(&unit), NmeaErrorKind::Malformed { what: "altitude unit", text: unit.text.to_owned() }));
    }
    Ok(altitude_msl_m)
}

/// GNS's mode letters, one per constellation, to the best of them as a GGA quality.
fn gns_quality(field: &Field<'_>) -> Result<FixQuality, Failure> {
    let text = field.text;
    if text.is_empty() {
        return Err((loc(field), NmeaErrorKind::EmptyField { what: "mode" }));
    }
    // Best first: a fix is as good as its best constellation's.
    const RANK: [(u8, FixQuality); 8] = [
        (b'R', FixQuality::RtkFixed),
        (b'F', FixQuality::RtkFloat),
        (b'D', FixQuality::Dgps),
        (b'P', FixQuality::Pps),
        (b'A', FixQuality::Gps),
        (b'E', FixQuality::DeadReckoning),
        (b'M', FixQuality::Manual),
        (b'S', FixQuality::Simulation),
    ];
    if text.bytes().any(|b| b != b'N' && !RANK.iter().any(|(c, _)| *c == b)) {
        return Err((loc(field), NmeaErrorKind::Malformed { what: "mode", text: text.to_owned() }));
    }
    RANK.iter().find(|(c, _)| text.as_bytes().contains(c)).map(|(_, q)| *q).ok_or((loc(field), NmeaErrorKind::NoFix))
}

fn parse_gll<'a>(talker: Talker, c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Fix, Failure> {
    let position = c.position()?;
    let time = c.expect("UTC time")?;
    // SiRF units write `N` for not valid here.
    check_status(&c.expect("status")?, &["V", "N"])?;
    if let Some(mode) = c.optional() {
        check_mode(&mode)?;
    }
    position.fix(talker, &time)
}

fn parse_ths<'a>(talker: Talker, c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Ths, Failure> {
    let heading = c.expect("heading")?;
    let mode_field = c.expect("heading mode")?;
    let mode = match mode_field.text {
        "A" => HeadingMode::Autonomous,
        "E" => HeadingMode::Estimated,
        "M" => HeadingMode::Manual,
        "S" => HeadingMode::Simulator,
        "V" => {
            return Err((loc(&mode_field), NmeaErrorKind::InvalidFix { field_name: "mode", text: "V".to_owned() }));
        }
        "" => return Err((loc(&mode_field), NmeaErrorKind::EmptyField { what: "heading mode" })),
        other => {
            return Err((loc(&mode_field), NmeaErrorKind::Malformed { what: "heading mode", text: other.to_owned() }));
        }
    };
    let heading_deg = parse_optional_number(&heading, "heading", 0.0..=360.0)?
        .ok_or((loc(&heading), NmeaErrorKind::EmptyField { what: "heading" }))?;
    Ok(Ths { talker, heading_deg: wrap_360(heading_deg), mode })
}

fn parse_vtg<'a>(talker: Talker, c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Vtg, Failure> {
    let course = c.expect("course over ground")?;
    let second = c.expect("course reference")?;
    // NMEA 2.3 and later: `course, T, course magnetic, M, knots, N, km/h, K[, mode]`;
    // before: `course, course magnetic, knots, km/h`.
    let speed = if second.text == "T" {
        let _magnetic = c.expect("magnetic course")?;
        let _m = c.expect("magnetic course reference")?;
        let knots = c.expect("speed over ground")?;
        let _n = c.expect("speed unit")?;
        let _kmh = c.optional();
        let _k = c.optional();
        if let Some(mode) = c.optional() {
            check_mode(&mode)?;
        }
        knots
    } else {
        c.expect("speed over ground")?
    };
    let course_over_ground_deg = parse_optional_number(&course, "course over ground", 0.0..=360.0)?.map(wrap_360);
    let speed_knots = parse_optional_number(&speed, "speed over ground", 0.0..=f64::MAX)?;
    Ok(Vtg { talker, course_over_ground_deg, speed_knots })
}

fn parse_gst<'a>(talker: Talker, c: &mut Cursor<'a, impl Iterator<Item = Field<'a>>>) -> Result<Gst, Failure> {
    let time = c.expect("UTC time")?;
    // The range RMS and the error ellipse are not used; their syntax is not checked.
    for what in ["range RMS", "semi-major error", "semi-minor error", "error orientation"] {
        let _ = c.expect(what)?;
    }
    let lat = c.expect("latitude error")?;
    let lon = c.expect("longitude error")?;
    let utc_time_of_day_secs = parse_time(&time)?;
    let sigma = |field: &Field<'a>, what: &'static str| -> Result<f64, Failure> {
        match parse_optional_number(field, what, 0.0..=f64::MAX)? {
            Some(v) if v > 0.0 => Ok(v),
            // No estimate (or none that is a length): the receiver has no fix to describe.
            _ => Err((loc(field), NmeaErrorKind::InvalidFix { field_name: what, text: field.text.to_owned() })),
        }
    };
    let (lat_sigma_m, lon_sigma_m) = (sigma(&lat, "latitude error")?, sigma(&lon, "longitude error")?);
    // The altitude error is not used.
    Ok(Gst { talker, utc_time_of_day_secs, lat_sigma_m, lon_sigma_m })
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
    // An empty heading is the unit's word that it has none (a dual-antenna
    // receiver before its baseline is solved).
    let heading_deg = parse_optional_number(&heading, "heading", 0.0..=360.0)?
        .ok_or((loc(&heading), NmeaErrorKind::InvalidFix { field_name: "heading", text: String::new() }))?;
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
    check_status(&c.expect("status")?, &["V"])?;
    let position = c.position()?;
    let speed = c.expect("speed over ground")?;
    let course = c.expect("course over ground")?;
    let date = c.expect("date")?;
    let fix = position.fix(talker, &time)?;
    let speed_knots = parse_optional_number(&speed, "speed over ground", 0.0..=f64::MAX)?;
    let course_over_ground_deg = parse_optional_number(&course, "course over ground", 0.0..=360.0)?.map(wrap_360);
    let date = parse_date(&date)?;
    // Magnetic variation and its direction, then the NMEA 2.3 mode indicator.
    let _variation = c.optional();
    let _variation_direction = c.optional();
    if let Some(mode) = c.optional() {
        check_mode(&mode)?;
    }
    Ok(Rmc { fix, speed_knots, course_over_ground_deg, date })
}

/// RMC's and GLL's status: `A` passes, one of `invalid` is
/// [`NmeaErrorKind::InvalidFix`].
fn check_status(status: &Field<'_>, invalid: &[&str]) -> Result<(), Failure> {
    match status.text {
        "A" => Ok(()),
        "" => Err((loc(status), NmeaErrorKind::EmptyField { what: "status" })),
        text if invalid.contains(&text) => {
            Err((loc(status), NmeaErrorKind::InvalidFix { field_name: "status", text: text.to_owned() }))
        }
        other => Err((loc(status), NmeaErrorKind::Malformed { what: "status", text: other.to_owned() })),
    }
}

/// The NMEA 2.3 mode indicator of RMC, GLL and VTG: `N` (not valid) is
/// [`NmeaErrorKind::InvalidFix`], the other letters (or none) pass.
fn check_mode(mode: &Field<'_>) -> Result<(), Failure> {
    match mode.text {
        "N" => Err((loc(mode), NmeaErrorKind::InvalidFix { field_name: "mode", text: "N".to_owned() })),
        "A" | "D" | "E" | "F" | "M" | "P" | "R" | "S" | "" => Ok(()),
        other => Err((loc(mode), NmeaErrorKind::Malformed { what: "mode", text: other.to_owned() })),
    }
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

/// The longest sentence [`NmeaFramer`] takes, in bytes from `$` to the
/// checksum: NMEA 0183 allows 82 with the line ending; receivers' high-precision
/// and proprietary sentences run longer.
pub const MAX_SENTENCE_BYTES: usize = 160;

/// What [`NmeaFramer`] cuts out of the stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Framed<'a> {
    /// A sentence from its `$` (or `!`) to its line ending, without it.
    Sentence(&'a str),
    /// Bytes between sentences that are not a line ending or blank: binary
    /// output of another protocol, noise, or a sentence cut off by a byte
    /// that no sentence holds.
    Junk(ByteExcerpt),
    /// A sentence cut off by the next `$` before its line ending.
    Truncated(ByteExcerpt),
    /// A sentence longer than [`MAX_SENTENCE_BYTES`]; the rest of its line is dropped.
    TooLong(ByteExcerpt),
}

/// Cuts NMEA sentences out of a byte stream pushed in chunks of any size.
/// A sentence starts at any `$` or `!` (what came before it on the line is
/// junk, except a doubled `$`, which is not counted), holds printable ASCII
/// only, and ends at `\r` or `\n`.
#[derive(Debug, Clone, Default)]
pub struct NmeaFramer {
    sentence: Vec<u8>,
    in_sentence: bool,
    /// Dropping the rest of an over-long sentence's line.
    skipping: bool,
    junk: ByteExcerpt,
}

impl NmeaFramer {
    /// A framer at the start of a stream.
    pub fn new() -> Self {
        Self { sentence: Vec::with_capacity(MAX_SENTENCE_BYTES), ..Self::default() }
    }

    /// Cut what `bytes` completes, handing each piece to `emit` in stream order.
    pub fn push(&mut self, bytes: &[u8], mut emit: impl FnMut(Framed<'_>)) {
        for &b in bytes {
            self.byte(b, &mut emit);
        }
    }

    /// The end of the stream: junk and a sentence without its line ending are handed out.
    pub fn finish(&mut self, mut emit: impl FnMut(Framed<'_>)) {
        if self.in_sentence && self.sentence.len() > 1 {
            emit(Framed::Truncated(ByteExcerpt::new(&self.sentence)));
        }
        self.in_sentence = false;
        self.skipping = false;
        self.sentence.clear();
        self.flush_junk(&mut emit);
    }

    fn flush_junk(&mut self, emit: &mut impl FnMut(Framed<'_>)) {
        if !self.junk.is_empty() {
            emit(Framed::Junk(std::mem::take(&mut self.junk)));
        }
    }

    fn byte(&mut self, b: u8, emit: &mut impl FnMut(Framed<'_>)) {
        let line_end = b == b'\r' || b == b'\n';
        if self.skipping {
            self.skipping = !line_end;
            return;
        }
        if b == b'$' || b == b'!' {
            if self.in_sentence && self.sentence.len() > 1 {
                emit(Framed::Truncated(ByteExcerpt::new(&self.sentence)));
            }
            self.flush_junk(emit);
            self.sentence.clear();
            self.sentence.push(b);
            self.in_sentence = true;
            return;
        }
        if !self.in_sentence {
            if !(line_end || b == b' ' || b == b'\t') {
                self.junk.extend(&[b]);
            }
            return;
        }
        if line_end {
            self.in_sentence = false;
            if self.sentence.len() > 1 {
                // Printable ASCII only was taken: always UTF-8.
                if let Ok(text) = std::str::from_utf8(&self.sentence) {
                    emit(Framed::Sentence(text));
                }
            }
            self.sentence.clear();
        } else if (0x20..=0x7e).contains(&b) {
            self.sentence.push(b);
            if self.sentence.len() > MAX_SENTENCE_BYTES {
                emit(Framed::TooLong(ByteExcerpt::new(&self.sentence)));
                self.sentence.clear();
                self.in_sentence = false;
                self.skipping = true;
            }
        } else {
            // A byte no sentence holds: what was taken is junk with it.
            self.junk.extend(&self.sentence);
            self.junk.extend(&[b]);
            self.sentence.clear();
            self.in_sentence = false;
        }
    }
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
        assert_eq!(gga.fix.talker, Talker(*b"GP"));
        assert_eq!(gga.fix.utc_time_of_day_secs, Some(12.0 * 3600.0 + 35.0 * 60.0 + 19.0));
        assert_eq!(gga.fix.lat_deg, 48.0 + 7.038 / 60.0);
        assert_eq!(gga.fix.lon_deg, 11.0 + 31.0 / 60.0);
        assert_eq!(gga.quality, FixQuality::Gps);
        assert_eq!(gga.satellites_used, Some(8));
        assert_eq!(gga.hdop, Some(0.9));
        assert_eq!(gga.altitude_msl_m, Some(545.4));
    }

    #[test]
    fn south_and_west_are_negative_and_rtk_is_recognised() {
        let line = with_checksum("$GNGGA,092751.50,3351.3282,S,15112.4391,W,4,14,0.6,12.3,M,22.1,M,1.0,0001");
        let Sentence::Gga(gga) = parse_sentence(&line).unwrap() else { panic!() };
        assert_eq!(gga.fix.lat_deg, -(33.0 + 51.3282 / 60.0));
        assert_eq!(gga.fix.lon_deg, -(151.0 + 12.4391 / 60.0));
        assert_eq!(gga.quality, FixQuality::RtkFixed);
        assert_eq!(gga.fix.utc_time_of_day_secs, Some(9.0 * 3600.0 + 27.0 * 60.0 + 51.5));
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
        assert_eq!(r.fix.lat_deg, 49.0 + 16.45 / 60.0);
        assert_eq!(r.fix.lon_deg, -(123.0 + 11.12 / 60.0));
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
            kind(&with_checksum("$GPXYZ,3,1,11,03,03,111,00")),
            NmeaErrorKind::Unsupported { address: "GPXYZ".into() }
        );
        assert_eq!(
            kind(&with_checksum("$ZZGGA,123519,4807.038,N,01131.000,E,1")),
            NmeaErrorKind::UnsupportedTalker { talker: "ZZ".into(), address: "ZZGGA".into() }
        );
        assert_eq!(kind(&with_checksum("$GPgga,1")), NmeaErrorKind::BadAddress { text: "GPgga".into() });
        assert_eq!(kind(&with_checksum("$GP,1")), NmeaErrorKind::BadAddress { text: "GP".into() });
        assert_eq!(kind(&with_checksum("$GP GGA,1")), NmeaErrorKind::BadAddress { text: "GP GGA".into() });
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
        assert_eq!(
            kind(&with_checksum("$GNHDT,,T")),
            NmeaErrorKind::InvalidFix { field_name: "heading", text: String::new() }
        );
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

    #[test]
    fn gst_gives_the_fix_s_error() {
        let line = with_checksum("$GPGST,172814.0,0.006,0.023,0.020,273.6,0.030,0.040,0.031");
        let Ok(Sentence::Gst(gst)) = parse_sentence(&line) else { panic!("{line}") };
        assert_eq!(gst.utc_time_of_day_secs, Some(62_894.0));
        assert_eq!((gst.lat_sigma_m, gst.lon_sigma_m), (0.030, 0.040));
        assert!((gst.horizontal_sigma_m() - 0.0353553).abs() < 1e-6);
        // No estimate: the receiver's own "no fix", not a refusal.
        for void in ["$GPGST,172814.0,,,,,,,", "$GPGST,172814.0,0.006,0.023,0.020,273.6,0.0,0.0,0.031"] {
            let k = kind(&with_checksum(void));
            assert!(k.is_receiver_status() && k.reason() == "void", "{void}: {k:?}");
        }
        assert_eq!(
            kind(&with_checksum("$GPGST,172814.0,0.006,0.023,0.020,273.6,x,0.040,0.031")).reason(),
            "nmea_malformed"
        );
        assert_eq!(kind(&with_checksum("$GPGST,172814.0,0.006")).reason(), "nmea_malformed");
    }

    #[test]
    fn sentences_a_receiver_sends_but_the_pose_does_not_use_are_ignored_by_type() {
        for (line, ignored) in [
            ("$GPGSV,3,1,11,03,03,111,00", "GSV"),
            ("$GNGSA,A,3,80,71,73,79,69,,,,,,,,1.83,1.09,1.47", "GSA"),
            ("$GPTXT,01,01,02,ANTSTATUS=OK", "TXT"),
            ("$GPZDA,143444.28,09,06,2005,00,00", "ZDA"),
            ("$GPGBS,172814.0,0.023,0.020,0.031,,,,", "GBS"),
            ("$PUBX,00,081350.00", "proprietary"),
            ("$PGRME,15.0,M,45.0,M,25.0,M", "proprietary"),
            ("$PSRFTXTVersion GSW3.2.2_3.1.00.12-SDK003P1.01a ", "proprietary"),
            ("$SNRSTAT,1,1,0,0", "proprietary"),
        ] {
            assert_eq!(parse_sentence(&with_checksum(line)), Ok(Sentence::Ignored(ignored)), "{line}");
        }
        let ais = with_checksum("$AIVDM,1,1,,A,13u?etPv2;0n:dDPwUM1U1Cb069D,0").replacen('$', "!", 1);
        assert_eq!(parse_sentence(&ais), Ok(Sentence::Ignored("encapsulated")));
        // A fix whose `$` was hit is not taken for an encapsulated sentence.
        let hit =
            with_checksum("$GNGGA,120000.00,0000.0000,N,09000.0000,E,4,12,0.7,58.2,M,55.0,M,,").replacen('$', "!", 1);
        assert_eq!(kind(&hit).reason(), "nmea_malformed");
        // Ignored only when well-formed: a bad checksum is still refused.
        assert_eq!(kind("$GPGSV,3,1,11*00").reason(), "nmea_checksum");
    }

    #[test]
    fn refusals_are_named_by_reason() {
        assert_eq!(kind(&with_checksum("$GPGGA,123519,,,,,0,00,99.9,,,,,,")).reason(), "no_fix");
        assert_eq!(kind(&with_checksum("$GPRMC,225446,V,,,,,,,191194,,")).reason(), "void");
        assert_eq!(kind("$GPGGA,123519*00").reason(), "nmea_checksum");
        assert_eq!(kind("$GPGGA,123519").reason(), "nmea_checksum");
        assert_eq!(kind(&with_checksum("$GPGGA,123519,4807.038,N")).reason(), "nmea_malformed");
        assert_eq!(kind(&with_checksum("$GPXYZ,1")).reason(), "nmea_unsupported");
        assert_eq!(kind(&with_checksum("$QQGGA,1")).reason(), "nmea_unsupported");
        assert!(NmeaErrorKind::NoFix.is_receiver_status());
    }

    #[test]
    fn parses_gns_vtg_and_ths() {
        let line = with_checksum("$GNGNS,014035.00,4332.69262,S,17235.48549,E,RR,13,0.9,25.63,11.24,,");
        let Sentence::Gns(g) = parse_sentence(&line).unwrap() else { panic!() };
        assert_eq!((g.fix.lat_deg, g.fix.lon_deg), (-(43.0 + 32.69262 / 60.0), 172.0 + 35.48549 / 60.0));
        assert_eq!(
            (g.quality, g.satellites_used, g.fix.utc_time_of_day_secs),
            (FixQuality::RtkFixed, Some(13), Some(6035.0))
        );
        let line =
            with_checksum("$GPGNS,224749.00,3333.4268304,N,11153.3538273,W,DN,19,0.6,406.110,-26.294,6.0,0138,S");
        let Sentence::Gns(g) = parse_sentence(&line).unwrap() else { panic!() };
        assert_eq!((g.quality, g.correction_age_s), (FixQuality::Dgps, Some(6.0)));
        assert_eq!(kind(&with_checksum("$GNGNS,014035.00,,,,,NNN,00,,,,,")), NmeaErrorKind::NoFix);
        assert_eq!(kind(&with_checksum("$GNGNS,014035.00,,,,,XN,00,,,,,")).reason(), "nmea_malformed");

        let vtg = parse_sentence(&with_checksum("$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,A")).unwrap();
        assert_eq!(vtg.heading_deg(), Some(54.7));
        let Sentence::Vtg(v) = vtg else { panic!() };
        assert_eq!(v.speed_knots, Some(5.5));
        let old = parse_sentence(&with_checksum("$GPVTG,054.7,034.4,005.5,010.2")).unwrap();
        assert_eq!(
            old,
            Sentence::Vtg(Vtg { talker: Talker(*b"GP"), course_over_ground_deg: Some(54.7), speed_knots: Some(5.5) })
        );
        let at_rest = parse_sentence(&with_checksum("$GNVTG,,T,,M,0.012,N,0.022,K,A")).unwrap();
        assert_eq!(at_rest.heading_deg(), None);
        assert_eq!(kind(&with_checksum("$GPVTG,,T,,M,,N,,K,N")).reason(), "void");

        let ths = parse_sentence(&with_checksum("$GPTHS,77.52,E")).unwrap();
        assert_eq!(
            ths,
            Sentence::Ths(Ths { talker: Talker(*b"GP"), heading_deg: 77.52, mode: HeadingMode::Estimated })
        );
        assert_eq!(kind(&with_checksum("$INTHS,77.52,V")).reason(), "void");
        assert_eq!(kind(&with_checksum("$INTHS,77.52,Q")).reason(), "nmea_malformed");
    }

    /// Everything a framer cuts from `chunks`, as text.
    fn framed(chunks: &[&[u8]]) -> Vec<String> {
        let mut framer = NmeaFramer::new();
        let mut out = Vec::new();
        let mut take = |f: Framed<'_>| {
            out.push(match f {
                Framed::Sentence(s) => s.to_owned(),
                Framed::Junk(e) => format!("junk {e}"),
                Framed::Truncated(e) => format!("truncated {e}"),
                Framed::TooLong(e) => format!("too long ({} bytes)", e.total_len()),
            })
        };
        for chunk in chunks {
            framer.push(chunk, &mut take);
        }
        framer.finish(&mut take);
        out
    }

    #[test]
    fn the_framer_resyncs_on_dollar_as_gpsd_does() {
        // A doubled `$` (st-teseo-liv4f), binary bytes before `$` (quectel-l76k-dual), a
        // sentence split across reads, and a sentence cut off by the next.
        let got = framed(&[
            b"$$GPGGA,1*00\r\n",
            b"\xb5\x62\x01\x07$GPRMC,2*00\r\n",
            b"$GPH",
            b"DT,3*00\r\n$GPGG$GPVTG,4*00\n",
            b"\r\n  \r\n$GPZDA",
        ]);
        assert_eq!(
            got,
            [
                "$GPGGA,1*00",
                "junk b5 62 01 07 (4 bytes)",
                "$GPRMC,2*00",
                "$GPHDT,3*00",
                "truncated 24 47 50 47 47 (5 bytes)",
                "$GPVTG,4*00",
                "truncated 24 47 50 5a 44 41 (6 bytes)",
            ]
        );
        // A binary byte inside a sentence makes it junk; the next `$` starts afresh.
        assert_eq!(
            framed(&[b"$GPGGA,1\x00\x01x$GPGGA,2*00\n"]),
            ["junk 24 47 50 47 47 41 2c 31 00 01 78 (11 bytes)", "$GPGGA,2*00"]
        );
        let long = [b"$GP".as_slice(), &[b'A'; 200], b"*00\n$GPGGA,5*00\n"].concat();
        assert_eq!(framed(&[&long]), ["too long (161 bytes)", "$GPGGA,5*00"]);
    }

    proptest! {
        #[test]
        fn the_framer_never_panics_and_keeps_every_sentence_of_a_clean_stream(
            junk in proptest::collection::vec(any::<u8>(), 0..40), split in 0usize..200,
        ) {
            let mut framer = NmeaFramer::new();
            let clean = "$GPGGA,1*00\r\n$GPHDT,2*00\r\n";
            let stream = [junk.as_slice(), b"\n", clean.as_bytes()].concat();
            let (a, b) = stream.split_at(split.min(stream.len()));
            let mut sentences = Vec::new();
            for chunk in [a, b] {
                framer.push(chunk, |f| if let Framed::Sentence(s) = f { sentences.push(s.to_owned()) });
            }
            prop_assert_eq!(&sentences[sentences.len().saturating_sub(2)..], ["$GPGGA,1*00", "$GPHDT,2*00"]);
        }

        #[test]
        fn never_panics_on_any_string(line in "\\PC{0,120}") {
            let _ = parse_sentence(&line);
        }

        #[test]
        fn never_panics_on_checksummed_sentence_like_strings(
            address in prop_oneof![Just("GPGGA"), Just("GNRMC"), Just("HEHDT"), Just("GPVTG"), Just("PUBX"), Just("GNGNS"), Just("INTHS")],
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
