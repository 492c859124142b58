//! DWM1001 PANS shell `lec` lines: the tag's ranges to its anchors, in CSV.
//!
//! After `lec` is typed in the DWM1001 UART shell (PANS firmware), a tag prints one line per
//! location update:
//!
//! ```text
//! DIST,<n>,AN0,<id>,<x>,<y>,<z>,<d>,AN1,<id>,<x>,<y>,<z>,<d>,...[,POS,<x>,<y>,<z>,<qf>]
//! DIST,4,AN0,022E,7.94,8.03,0.00,3.44,AN1,9280,7.95,0.00,0.00,5.68,AN2,DCAE,0.00,8.03,0.00,7.76,AN3,5431,0.00,0.00,0.00,8.73,POS,6.95,5.37,-1.97,52
//! ```
//!
//! - field 0: `DIST`; field 1: `<n>`, the number of anchor blocks that follow;
//! - anchor block `k` (fields `2 + 6k ..= 7 + 6k`): the label `AN<k>`, the anchor's 16-bit
//!   short address in hex (`022E`; `0x022E` is accepted too), the anchor's configured
//!   position x, y, z in metres and the range `d` in metres (two decimals on the firmware);
//! - optionally `POS,<x>,<y>,<z>,<qf>`: the tag's position from the on-board location
//!   engine, in metres, with its quality factor in percent (0..=100).
//!
//! Lines end in `\r\n`. Sources: the shell command list of the DWM1001 firmware as mirrored
//! by the ROS `localizer_dwm1001` package (`dwm1001_apiCommands.py`: `LEC = b'lec'`), and the
//! sample sessions and field-index tables in public DWM1001 serial readers on GitHub
//! (`dwm> lec` / `DIST,4,AN0,1151,5.00,8.00,2.25,6.44,...,POS,2.55,2.01,1.71,98`, the
//! command's help text "show measurements and positions in CSV format", and the
//! index table `1: count, 2: "AN0", 3: id, 4..6: x y z, 7: distance, 8: "AN1", ...`).
//! The Firmware API Guide itself was not available to check against.
//!
//! Parsing is strict: the anchor labels must run `AN0, AN1, …` and their number must match
//! `<n>`. At high update rates the firmware is known to emit interleaved, "convoluted"
//! lines such as `...,AN3,15BA,0.00,0,AN3,15BA,...`; those are rejected, not repaired.

use thiserror::Error;

use super::{Field, Location, RangeProblem, Reading, check_range_m, fields, trim_line_ending};

/// Largest anchor short address: DWM1001 short ids are 16 bits.
pub const MAX_ANCHOR_ID: u32 = 0xFFFF;

/// The tag's own position from the `POS` block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagPosition {
    /// Metres, in the anchors' frame.
    pub x_m: f32,
    /// Metres.
    pub y_m: f32,
    /// Metres.
    pub z_m: f32,
    /// Position quality factor, percent (0..=100).
    pub quality_pct: u8,
}

/// A rejected `lec` line: what was wrong ([`LecErrorKind`]), where, and the line itself.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("lec line rejected: {kind} ({location}) in {line:?}")]
pub struct LecError {
    /// The offending line, without its line ending.
    pub line: String,
    /// Where in the line.
    pub location: Location,
    /// What was wrong.
    pub kind: LecErrorKind,
}

/// What was wrong with a `lec` line.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum LecErrorKind {
    /// The first field is not `DIST` (shell echo, a prompt, `lep`/`les` output, noise).
    #[error("not a DIST line (first field {found:?})")]
    NotDistLine {
        /// The first field.
        found: String,
    },
    /// The line ends inside an anchor or position block.
    #[error("line ends where the {expected} was expected")]
    MissingField {
        /// Name of the missing field.
        expected: &'static str,
    },
    /// `<n>` is not a decimal integer.
    #[error("anchor count {text:?} is not a decimal integer")]
    BadCount {
        /// The field.
        text: String,
    },
    /// The number of anchor blocks differs from `<n>`.
    #[error("anchor count is {declared} but the line has {found} anchor blocks")]
    CountMismatch {
        /// `<n>`.
        declared: usize,
        /// Anchor blocks present.
        found: usize,
    },
    /// An anchor block does not start with the expected `AN<k>` label.
    #[error("expected anchor label AN{expected_index}, found {found:?}")]
    BadLabel {
        /// `k`.
        expected_index: usize,
        /// The field.
        found: String,
    },
    /// The anchor id is not hexadecimal.
    #[error("anchor id {text:?} is not hexadecimal")]
    BadAnchorId {
        /// The field.
        text: String,
    },
    /// The anchor id is above [`MAX_ANCHOR_ID`].
    #[error("anchor id {text:?} does not fit in 16 bits")]
    AnchorIdOverflow {
        /// The field.
        text: String,
    },
    /// A coordinate, range or quality that is not a number.
    #[error("{what} {text:?} is not a decimal number")]
    BadNumber {
        /// Which value.
        what: &'static str,
        /// The field.
        text: String,
    },
    /// A coordinate that is NaN or infinite.
    #[error("{what} {text:?} is not finite")]
    NonFiniteCoordinate {
        /// Which coordinate.
        what: &'static str,
        /// The field.
        text: String,
    },
    /// A range that is NaN, infinite or negative.
    #[error("range {text:?} m is {problem}")]
    BadRange {
        /// The field.
        text: String,
        /// Why.
        problem: RangeProblem,
    },
    /// The position quality is not an integer in 0..=100.
    #[error("position quality {text:?} is not an integer percentage in 0..=100")]
    BadQuality {
        /// The field.
        text: String,
    },
    /// A field after the anchor blocks that is neither `POS` nor the end of the line, or a
    /// field after the `POS` block.
    #[error("unexpected field {text:?}")]
    UnexpectedField {
        /// The field.
        text: String,
    },
}

type Failure = (Location, LecErrorKind);

/// Parses one `lec` line. `readings` is cleared, then receives one [`Reading`] per anchor
/// block, in the line's order (reuse the same vector: no allocation once it has grown).
/// Returns the tag's position when the line has a `POS` block. A trailing `\r` / `\n` is
/// ignored. On error `readings` is left empty.
pub fn parse_lec_line(line: &str, readings: &mut Vec<Reading>) -> Result<Option<TagPosition>, LecError> {
    let line = trim_line_ending(line);
    readings.clear();
    parse_fields(line, readings).map_err(|(location, kind)| {
        readings.clear();
        LecError { line: line.to_owned(), location, kind }
    })
}

/// The fields of a line, with the location just past its end for "line ends here" errors.
struct Cursor<'a, I: Iterator<Item = Field<'a>>> {
    fields: I,
    line_len: usize,
    taken: usize,
}

impl<'a, I: Iterator<Item = Field<'a>>> Cursor<'a, I> {
    fn end(&self) -> Location {
        Location { byte_offset: self.line_len, field: Some(self.taken) }
    }

    fn next(&mut self) -> Option<Field<'a>> {
        let field = self.fields.next()?;
        self.taken += 1;
        Some(field)
    }

    fn expect(&mut self, expected: &'static str) -> Result<Field<'a>, Failure> {
        let end = self.end();
        self.next().ok_or((end, LecErrorKind::MissingField { expected }))
    }
}

fn parse_fields(line: &str, readings: &mut Vec<Reading>) -> Result<Option<TagPosition>, Failure> {
    let mut cursor = Cursor { fields: fields(line, ','), line_len: line.len(), taken: 0 };
    let first = cursor.expect("DIST tag")?;
    if first.text != "DIST" {
        return Err((Location::field(&first), LecErrorKind::NotDistLine { found: first.text.to_owned() }));
    }
    let count_field = cursor.expect("anchor count")?;
    let declared = parse_decimal(count_field.text)
        .ok_or_else(|| (Location::field(&count_field), LecErrorKind::BadCount { text: count_field.text.to_owned() }))?;

    for index in 0..declared {
        let mismatch = LecErrorKind::CountMismatch { declared, found: index };
        let Some(label) = cursor.next() else {
            return Err((cursor.end(), mismatch));
        };
        if label.text == "POS" {
            return Err((Location::field(&label), mismatch));
        }
        if anchor_label_index(label.text) != Some(index) {
            let kind = LecErrorKind::BadLabel { expected_index: index, found: label.text.to_owned() };
            return Err((Location::field(&label), kind));
        }
        let id_field = cursor.expect("anchor id")?;
        let anchor_id = parse_anchor_id(id_field.text).map_err(|kind| (Location::field(&id_field), kind))?;
        for what in ["anchor x", "anchor y", "anchor z"] {
            parse_coordinate(&cursor.expect(what)?, what)?;
        }
        let range_field = cursor.expect("range")?;
        let range_m = parse_range(&range_field)?;
        readings.push(Reading { anchor_id, range_m });
    }

    let Some(after) = cursor.next() else {
        return Ok(None);
    };
    if anchor_label_index(after.text).is_some() {
        let extra = 1 + std::iter::from_fn(|| cursor.next()).filter(|f| anchor_label_index(f.text).is_some()).count();
        return Err((Location::field(&after), LecErrorKind::CountMismatch { declared, found: declared + extra }));
    }
    if after.text != "POS" {
        return Err((Location::field(&after), LecErrorKind::UnexpectedField { text: after.text.to_owned() }));
    }
    let x_m = parse_coordinate(&cursor.expect("position x")?, "position x")?;
    let y_m = parse_coordinate(&cursor.expect("position y")?, "position y")?;
    let z_m = parse_coordinate(&cursor.expect("position z")?, "position z")?;
    let quality_field = cursor.expect("position quality")?;
    let quality_pct =
        parse_decimal(quality_field.text).and_then(|q| u8::try_from(q).ok()).filter(|&q| q <= 100).ok_or_else(
            || (Location::field(&quality_field), LecErrorKind::BadQuality { text: quality_field.text.to_owned() }),
        )?;
    if let Some(extra) = cursor.next() {
        return Err((Location::field(&extra), LecErrorKind::UnexpectedField { text: extra.text.to_owned() }));
    }
    Ok(Some(TagPosition { x_m, y_m, z_m, quality_pct }))
}

/// `k` of an `AN<k>` label (decimal digits only).
fn anchor_label_index(text: &str) -> Option<usize> {
    parse_decimal(text.strip_prefix("AN")?)
}

/// Plain decimal digits (no sign, no spaces), without overflow.
fn parse_decimal(text: &str) -> Option<usize> {
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    text.parse().ok()
}

/// A 16-bit anchor short address in hex, with or without `0x`.
fn parse_anchor_id(text: &str) -> Result<u32, LecErrorKind> {
    let digits = text.strip_prefix("0x").or_else(|| text.strip_prefix("0X")).unwrap_or(text);
    if digits.is_empty() {
        return Err(LecErrorKind::BadAnchorId { text: text.to_owned() });
    }
    let mut value: u32 = 0;
    for byte in digits.bytes() {
        let Some(digit) = (byte as char).to_digit(16) else {
            return Err(LecErrorKind::BadAnchorId { text: text.to_owned() });
        };
        // Checked per digit, so `value` never exceeds 0xFFFF * 16 + 15.
        value = value * 16 + digit;
        if value > MAX_ANCHOR_ID {
            return Err(LecErrorKind::AnchorIdOverflow { text: text.to_owned() });
        }
    }
    Ok(value)
}

fn parse_coordinate(field: &Field<'_>, what: &'static str) -> Result<f32, Failure> {
    let location = Location::field(field);
    let value: f32 =
        field.text.parse().map_err(|_| (location, LecErrorKind::BadNumber { what, text: field.text.to_owned() }))?;
    if !value.is_finite() {
        return Err((location, LecErrorKind::NonFiniteCoordinate { what, text: field.text.to_owned() }));
    }
    Ok(value)
}

fn parse_range(field: &Field<'_>) -> Result<f32, Failure> {
    let location = Location::field(field);
    let value: f32 = field
        .text
        .parse()
        .map_err(|_| (location, LecErrorKind::BadNumber { what: "range", text: field.text.to_owned() }))?;
    check_range_m(value).map_err(|problem| (location, LecErrorKind::BadRange { text: field.text.to_owned(), problem }))
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    const SAMPLE: &str = "DIST,4,AN0,022E,7.94,8.03,0.00,3.44,AN1,9280,7.95,0.00,0.00,5.68,AN2,DCAE,0.00,8.03,0.00,7.76,\
                          AN3,5431,0.00,0.00,0.00,8.73,POS,6.95,5.37,-1.97,52\r\n";

    fn parse(line: &str) -> Result<(Vec<Reading>, Option<TagPosition>), LecError> {
        let mut readings = Vec::new();
        parse_lec_line(line, &mut readings).map(|pos| (readings, pos))
    }

    fn kind(line: &str) -> LecErrorKind {
        parse(line).unwrap_err().kind
    }

    #[test]
    fn parses_the_firmware_sample() {
        let (readings, pos) = parse(SAMPLE).unwrap();
        assert_eq!(
            readings,
            vec![
                Reading { anchor_id: 0x022E, range_m: 3.44 },
                Reading { anchor_id: 0x9280, range_m: 5.68 },
                Reading { anchor_id: 0xDCAE, range_m: 7.76 },
                Reading { anchor_id: 0x5431, range_m: 8.73 },
            ]
        );
        assert_eq!(pos, Some(TagPosition { x_m: 6.95, y_m: 5.37, z_m: -1.97, quality_pct: 52 }));
    }

    #[test]
    fn position_block_is_optional_and_ids_may_have_0x() {
        let (readings, pos) = parse("DIST,2,AN0,0x1C8A,0.00,0.00,0.00,1.25,AN1,0X00ff,1,2,3,0").unwrap();
        assert_eq!(
            readings,
            vec![Reading { anchor_id: 0x1C8A, range_m: 1.25 }, Reading { anchor_id: 0xFF, range_m: 0.0 }]
        );
        assert_eq!(pos, None);
        assert_eq!(parse("DIST,0").unwrap(), (vec![], None));
        assert_eq!(parse("DIST,0,POS,1.00,2.00,0.50,100").unwrap().1.map(|p| p.quality_pct), Some(100));
    }

    #[test]
    fn reuses_and_clears_the_output() {
        let mut readings = vec![Reading { anchor_id: 9, range_m: 9.0 }; 3];
        parse_lec_line("DIST,1,AN0,0001,0,0,0,2.5", &mut readings).unwrap();
        assert_eq!(readings, vec![Reading { anchor_id: 1, range_m: 2.5 }]);
        assert!(parse_lec_line("DIST,2,AN0,0001,0,0,0,2.5", &mut readings).is_err());
        assert!(readings.is_empty(), "a rejected line leaves no partial readings");
    }

    #[test]
    fn count_mismatches_are_rejected() {
        assert_eq!(kind("DIST,2,AN0,0001,0,0,0,2.5"), LecErrorKind::CountMismatch { declared: 2, found: 1 });
        assert_eq!(
            kind("DIST,2,AN0,0001,0,0,0,2.5,POS,0,0,0,50"),
            LecErrorKind::CountMismatch { declared: 2, found: 1 }
        );
        assert_eq!(
            kind("DIST,1,AN0,0001,0,0,0,2.5,AN1,0002,0,0,0,1,AN2,0003,0,0,0,1"),
            LecErrorKind::CountMismatch { declared: 1, found: 3 }
        );
        assert_eq!(kind("DIST,x,AN0"), LecErrorKind::BadCount { text: "x".into() });
        assert_eq!(kind("DIST,+1,AN0"), LecErrorKind::BadCount { text: "+1".into() });
        assert_eq!(
            kind("DIST,99999999999999999999999"),
            LecErrorKind::BadCount { text: "99999999999999999999999".into() }
        );
    }

    #[test]
    fn convoluted_firmware_line_is_rejected() {
        let line = "DIST,4,AN0,0090,0.00,0.00,0.00,3.25,AN1,D91E,0.00,0.00,0.00,3.33,AN2,0487,0.00,0.00,0.00,0.18,\
                    AN3,15BA,0.00,0,AN3,15BA,0.00,0.00,0.00,0.00";
        let err = parse(line).unwrap_err();
        assert_eq!(err.kind, LecErrorKind::BadNumber { what: "anchor z", text: "AN3".into() });
        assert_eq!(err.location.field, Some(24));
    }

    #[test]
    fn bad_ranges_and_ids_are_rejected_with_their_field() {
        let err = parse("DIST,1,AN0,0001,0,0,0,-0.5").unwrap_err();
        assert_eq!(err.kind, LecErrorKind::BadRange { text: "-0.5".into(), problem: RangeProblem::Negative });
        assert_eq!(err.location, Location { byte_offset: 22, field: Some(7) });
        assert_eq!(err.line, "DIST,1,AN0,0001,0,0,0,-0.5");
        let message = err.to_string();
        assert!(message.contains("field 7 at byte 22") && message.contains("negative"), "{message}");
        for text in ["nan", "NaN", "inf", "-inf", "1e40"] {
            let line = format!("DIST,1,AN0,0001,0,0,0,{text}");
            assert_eq!(
                kind(&line),
                LecErrorKind::BadRange { text: text.into(), problem: RangeProblem::NotFinite },
                "{line}"
            );
        }
        assert_eq!(
            kind("DIST,1,AN0,0001,0,0,0,1.2.3"),
            LecErrorKind::BadNumber { what: "range", text: "1.2.3".into() }
        );
        assert_eq!(kind("DIST,1,AN0,1C8AB,0,0,0,1"), LecErrorKind::AnchorIdOverflow { text: "1C8AB".into() });
        assert_eq!(kind("DIST,1,AN0,0x,0,0,0,1"), LecErrorKind::BadAnchorId { text: "0x".into() });
        assert_eq!(kind("DIST,1,AN0,+1C8,0,0,0,1"), LecErrorKind::BadAnchorId { text: "+1C8".into() });
        assert_eq!(kind("DIST,1,AN0,G123,0,0,0,1"), LecErrorKind::BadAnchorId { text: "G123".into() });
        assert_eq!(
            kind("DIST,1,AN0,0001,inf,0,0,1"),
            LecErrorKind::NonFiniteCoordinate { what: "anchor x", text: "inf".into() }
        );
    }

    #[test]
    fn structure_errors() {
        assert_eq!(kind("dwm> lec"), LecErrorKind::NotDistLine { found: "dwm> lec".into() });
        assert_eq!(kind("POS,1,2,3,50"), LecErrorKind::NotDistLine { found: "POS".into() });
        assert_eq!(kind(""), LecErrorKind::NotDistLine { found: "".into() });
        assert_eq!(kind("DIST"), LecErrorKind::MissingField { expected: "anchor count" });
        let err = parse("DIST,1,AN0,0001,0,0").unwrap_err();
        assert_eq!(err.kind, LecErrorKind::MissingField { expected: "anchor z" });
        assert_eq!(err.location, Location { byte_offset: 19, field: Some(6) });
        assert_eq!(kind("DIST,1,AN1,0001,0,0,0,1"), LecErrorKind::BadLabel { expected_index: 0, found: "AN1".into() });
        assert_eq!(kind("DIST,1,AN0,0001,0,0,0,1,XYZ"), LecErrorKind::UnexpectedField { text: "XYZ".into() });
        assert_eq!(kind("DIST,1,AN0,0001,0,0,0,1,POS,0,0,0,50,7"), LecErrorKind::UnexpectedField { text: "7".into() });
        assert_eq!(kind("DIST,0,POS,0,0,0"), LecErrorKind::MissingField { expected: "position quality" });
        assert_eq!(kind("DIST,0,POS,0,0,0,101"), LecErrorKind::BadQuality { text: "101".into() });
        assert_eq!(kind("DIST,0,POS,0,0,0,-1"), LecErrorKind::BadQuality { text: "-1".into() });
        assert_eq!(kind("DIST,1,AN0,0001,0,0,0,1 "), LecErrorKind::BadNumber { what: "range", text: "1 ".into() });
    }

    fn anchor_block() -> impl Strategy<Value = (u16, [i16; 3], u32)> {
        (any::<u16>(), any::<[i16; 3]>(), 0u32..100_000)
    }

    proptest! {
        #[test]
        fn never_panics_on_any_string(line in "\\PC{0,200}") {
            let mut readings = Vec::new();
            let _ = parse_lec_line(&line, &mut readings);
        }

        #[test]
        fn never_panics_on_lec_like_tokens(
            tokens in proptest::collection::vec(
                prop_oneof![
                    Just("DIST".to_owned()), Just("POS".to_owned()), "AN[0-9]{1,2}", "[0-9]{1,3}",
                    "-?[0-9]{1,3}\\.[0-9]{2}", "(0x)?[0-9A-Fa-f]{1,6}", Just(String::new()), Just("nan".to_owned()),
                ],
                0..40,
            )
        ) {
            let line = tokens.join(",");
            let mut readings = Vec::new();
            if parse_lec_line(&line, &mut readings).is_err() {
                prop_assert!(readings.is_empty());
            }
        }

        #[test]
        fn formatted_lines_parse_back(
            blocks in proptest::collection::vec(anchor_block(), 0..16),
            pos in proptest::option::of((any::<[i16; 3]>(), 0u8..=100)),
            hex_prefix in any::<bool>(),
        ) {
            let mut line = format!("DIST,{}", blocks.len());
            for (k, (id, xyz, range_cm)) in blocks.iter().enumerate() {
                let prefix = if hex_prefix { "0x" } else { "" };
                line += &format!(
                    ",AN{k},{prefix}{id:04X},{:.2},{:.2},{:.2},{}.{:02}",
                    f32::from(xyz[0]) / 100.0, f32::from(xyz[1]) / 100.0, f32::from(xyz[2]) / 100.0,
                    range_cm / 100, range_cm % 100
                );
            }
            if let Some((xyz, qf)) = pos {
                line += &format!(",POS,{:.2},{:.2},{:.2},{qf}", f32::from(xyz[0]) / 100.0, f32::from(xyz[1]) / 100.0,
                                 f32::from(xyz[2]) / 100.0);
            }
            line += "\r\n";
            let (readings, got_pos) = parse(&line).unwrap();
            prop_assert_eq!(readings.len(), blocks.len());
            for (reading, (id, _, range_cm)) in readings.iter().zip(&blocks) {
                prop_assert_eq!(reading.anchor_id, u32::from(*id));
                let text = format!("{}.{:02}", range_cm / 100, range_cm % 100);
                prop_assert_eq!(reading.range_m, text.parse::<f32>().unwrap());
            }
            prop_assert_eq!(got_pos.map(|p| p.quality_pct), pos.map(|(_, qf)| qf));
        }
    }
}
