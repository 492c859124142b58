//! Plain range logs: one `anchor_id,range_m` per line.
//!
//! ```text
//! anchor_id,range_m
//! # cone 3 moved at 14:02
//! 7372,3.44
//! 37504, 5.68   # spaces around fields are allowed
//! ```
//!
//! - `anchor_id`: decimal, `0..=u32::MAX` (no sign);
//! - `range_m`: a decimal number of metres, finite and `>= 0`;
//! - `#` starts a comment, to the end of the line; blank lines and the header line
//!   `anchor_id,range_m` (anywhere, so concatenated logs read fine) are skipped.

use thiserror::Error;

use super::{Field, Location, RangeProblem, Reading, check_range_m, fields, trim_line_ending};

/// The optional header line.
pub const HEADER: &str = "anchor_id,range_m";

/// A rejected CSV line: what was wrong ([`CsvErrorKind`]), where, and the line itself.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("CSV line rejected: {kind} ({location}) in {line:?}")]
pub struct CsvError {
    /// The offending line, without its line ending.
    pub line: String,
    /// Where in the line.
    pub location: Location,
    /// What was wrong.
    pub kind: CsvErrorKind,
}

/// What was wrong with a CSV line.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum CsvErrorKind {
    /// Only one field.
    #[error("no range field")]
    MissingRange,
    /// More than two fields.
    #[error("unexpected third field {text:?}")]
    TooManyFields {
        /// The first extra field.
        text: String,
    },
    /// The anchor id is not a decimal integer.
    #[error("anchor id {text:?} is not a decimal integer")]
    BadAnchorId {
        /// The field, trimmed.
        text: String,
    },
    /// The anchor id is above `u32::MAX`.
    #[error("anchor id {text:?} does not fit in 32 bits")]
    AnchorIdOverflow {
        /// The field, trimmed.
        text: String,
    },
    /// The range is not a number.
    #[error("range {text:?} is not a decimal number")]
    BadNumber {
        /// The field, trimmed.
        text: String,
    },
    /// The range is NaN, infinite or negative.
    #[error("range {text:?} m is {problem}")]
    BadRange {
        /// The field, trimmed.
        text: String,
        /// Why.
        problem: RangeProblem,
    },
}

/// Parses one line: `Ok(Some(reading))`, or `Ok(None)` for a blank, comment or header line.
/// A trailing `\r` / `\n` is ignored.
pub fn parse_csv_line(line: &str) -> Result<Option<Reading>, CsvError> {
    let line = trim_line_ending(line);
    parse(line).map_err(|(location, kind)| CsvError { line: line.to_owned(), location, kind })
}

fn parse(line: &str) -> Result<Option<Reading>, (Location, CsvErrorKind)> {
    let data = line.split_once('#').map_or(line, |(data, _comment)| data);
    if data.trim().is_empty() {
        return Ok(None);
    }
    let mut parts = fields(data, ',');
    let (Some(id_field), range_field) = (parts.next(), parts.next()) else {
        return Ok(None);
    };
    let Some(range_field) = range_field else {
        return Err((Location { byte_offset: data.len(), field: Some(1) }, CsvErrorKind::MissingRange));
    };
    if let Some(extra) = parts.next() {
        return Err((Location::field(&extra), CsvErrorKind::TooManyFields { text: extra.text.trim().to_owned() }));
    }
    let (id_text, range_text) = (id_field.text.trim(), range_field.text.trim());
    if id_text == "anchor_id" && range_text == "range_m" {
        return Ok(None);
    }
    let anchor_id = parse_anchor_id(&id_field, id_text)?;
    let range_m: f32 = range_text
        .parse()
        .map_err(|_| (Location::field(&range_field), CsvErrorKind::BadNumber { text: range_text.to_owned() }))?;
    let range_m = check_range_m(range_m).map_err(|problem| {
        (Location::field(&range_field), CsvErrorKind::BadRange { text: range_text.to_owned(), problem })
    })?;
    Ok(Some(Reading { anchor_id, range_m }))
}

fn parse_anchor_id(field: &Field<'_>, text: &str) -> Result<u32, (Location, CsvErrorKind)> {
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err((Location::field(field), CsvErrorKind::BadAnchorId { text: text.to_owned() }));
    }
    // All digits, so the only way to fail is overflow.
    text.parse().map_err(|_| (Location::field(field), CsvErrorKind::AnchorIdOverflow { text: text.to_owned() }))
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn kind(line: &str) -> CsvErrorKind {
        parse_csv_line(line).unwrap_err().kind
    }

    #[test]
    fn readings_headers_comments_and_blanks() {
        assert_eq!(parse_csv_line("7372,3.44\r\n"), Ok(Some(Reading { anchor_id: 7372, range_m: 3.44 })));
        assert_eq!(parse_csv_line(" 37504 , 5.68 # moved"), Ok(Some(Reading { anchor_id: 37504, range_m: 5.68 })));
        assert_eq!(parse_csv_line("4294967295,0"), Ok(Some(Reading { anchor_id: u32::MAX, range_m: 0.0 })));
        assert_eq!(parse_csv_line("anchor_id,range_m"), Ok(None));
        assert_eq!(parse_csv_line("anchor_id, range_m\r"), Ok(None));
        assert_eq!(parse_csv_line("# comment, with, commas"), Ok(None));
        assert_eq!(parse_csv_line("   "), Ok(None));
        assert_eq!(parse_csv_line(""), Ok(None));
    }

    #[test]
    fn rejections_say_what_and_where() {
        let err = parse_csv_line("12,-1.5").unwrap_err();
        assert_eq!(err.kind, CsvErrorKind::BadRange { text: "-1.5".into(), problem: RangeProblem::Negative });
        assert_eq!(err.location, Location { byte_offset: 3, field: Some(1) });
        assert_eq!(err.line, "12,-1.5");
        assert_eq!(
            err.to_string(),
            "CSV line rejected: range \"-1.5\" m is negative (field 1 at byte 3) in \"12,-1.5\""
        );
        assert_eq!(kind("12,NaN"), CsvErrorKind::BadRange { text: "NaN".into(), problem: RangeProblem::NotFinite });
        assert_eq!(kind("12,inf"), CsvErrorKind::BadRange { text: "inf".into(), problem: RangeProblem::NotFinite });
        assert_eq!(kind("12,abc"), CsvErrorKind::BadNumber { text: "abc".into() });
        assert_eq!(kind("12,"), CsvErrorKind::BadNumber { text: "".into() });
        assert_eq!(kind("12"), CsvErrorKind::MissingRange);
        assert_eq!(kind("12,1.0,3"), CsvErrorKind::TooManyFields { text: "3".into() });
        assert_eq!(kind("4294967296,1"), CsvErrorKind::AnchorIdOverflow { text: "4294967296".into() });
        assert_eq!(kind("-3,1"), CsvErrorKind::BadAnchorId { text: "-3".into() });
        assert_eq!(kind("+3,1"), CsvErrorKind::BadAnchorId { text: "+3".into() });
        assert_eq!(kind("0x1C,1"), CsvErrorKind::BadAnchorId { text: "0x1C".into() });
        assert_eq!(kind(",1"), CsvErrorKind::BadAnchorId { text: "".into() });
    }

    proptest! {
        #[test]
        fn never_panics_on_any_string(line in "\\PC{0,100}") {
            let _ = parse_csv_line(&line);
        }

        #[test]
        fn formatted_readings_parse_back(anchor_id in any::<u32>(), range_m in 0.0f32..1.0e4) {
            let line = format!("{anchor_id},{range_m}\r\n");
            prop_assert_eq!(parse_csv_line(&line), Ok(Some(Reading { anchor_id, range_m })));
        }
    }
}
