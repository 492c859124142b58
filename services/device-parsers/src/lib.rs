//! Pure parsers for the devices' wire formats: bytes in, typed values or typed errors out.
//! No I/O, no IPC, no clocks: the service reads a port or a log, pushes the bytes here and
//! publishes what comes back, so a recorded byte stream replays to the same results.
//!
//! - [`lec`]: Qorvo/Decawave DWM1001 PANS shell `lec` CSV lines (ranges to anchors).
//! - [`nodeframe`]: Nooploop LinkTrack NodeFrame2 binary frames, with a streaming framer.
//! - [`nmea`]: NMEA 0183 GGA / HDT / RMC sentences (pose from the RTK/INS receiver).
//! - [`csv`]: plain `anchor_id,range_m` lines (logs, hand-made test inputs).
//! - [`decode`]: a port's byte stream to events ([`decode::PortDecoder`]), as the ingest
//!   service's reader threads run it: framing, parsing, the GNSS gates, counts of what
//!   was refused or ignored.
//! - [`gate`]: the checks every event passes before it is published (a range is a
//!   distance, a fix on the globe, neither stream backwards or ahead unconfirmed).
//!
//! The text formats arrive through [`LineDecoder`], which turns chunks of any size into
//! lines. Every parser rejects bad input with an error that carries the offending line or
//! bytes and says what was wrong and where, so the service can log it, count it and go on.
//! No input makes any of them panic (property-tested on arbitrary bytes and strings).

pub mod csv;
pub mod decode;
pub mod gate;
pub mod lec;
pub mod nmea;
pub mod nodeframe;

use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Longest text line [`LineDecoder`] accepts by default, in bytes (without the line ending).
/// A `lec` line with 15 anchors and a position is under 500 bytes, an NMEA sentence under 100.
pub const MAX_LINE_BYTES: usize = 1024;

/// How many bytes of an offending line or byte run an error keeps ([`ByteExcerpt`]).
pub const EXCERPT_BYTES: usize = 64;

/// One range from the tag to an anchor, as every range format reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reading {
    /// The anchor's id as the device reports it (DWM1001: 16-bit short address; LinkTrack: node id).
    pub anchor_id: u32,
    /// Range in metres: finite and `>= 0` (the parsers reject anything else).
    pub range_m: f32,
}

impl Reading {
    /// A reading whose range passed [`check_range_m`].
    pub fn new(anchor_id: u32, range_m: f32) -> Result<Self, RangeProblem> {
        Ok(Self { anchor_id, range_m: check_range_m(range_m)? })
    }
}

/// Why a range value was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum RangeProblem {
    /// NaN or infinite.
    #[error("not finite")]
    NotFinite,
    /// Below zero.
    #[error("negative")]
    Negative,
}

/// A range must be finite and `>= 0`; `-0.0` is accepted and returned as `0.0`.
pub fn check_range_m(range_m: f32) -> Result<f32, RangeProblem> {
    if !range_m.is_finite() {
        Err(RangeProblem::NotFinite)
    } else if range_m < 0.0 {
        Err(RangeProblem::Negative)
    } else {
        // -0.0 + 0.0 == +0.0: one zero, so equal inputs give equal outputs bit for bit.
        Ok(range_m + 0.0)
    }
}

/// The first [`EXCERPT_BYTES`] bytes of an offending line or byte run, and its whole length.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ByteExcerpt {
    head: Vec<u8>,
    total_len: usize,
}

impl ByteExcerpt {
    /// Keeps the first [`EXCERPT_BYTES`] of `bytes`.
    pub fn new(bytes: &[u8]) -> Self {
        let mut excerpt = Self::default();
        excerpt.extend(bytes);
        excerpt
    }

    /// Appends to the run; only the first [`EXCERPT_BYTES`] are kept.
    pub fn extend(&mut self, bytes: &[u8]) {
        let room = EXCERPT_BYTES.saturating_sub(self.head.len());
        self.head.extend_from_slice(&bytes[..room.min(bytes.len())]);
        self.total_len = self.total_len.saturating_add(bytes.len());
    }

    /// The kept bytes (at most [`EXCERPT_BYTES`]).
    pub fn head(&self) -> &[u8] {
        &self.head
    }

    /// Length of the whole run, kept or not.
    pub fn total_len(&self) -> usize {
        self.total_len
    }

    /// Whether bytes were left out.
    pub fn is_truncated(&self) -> bool {
        self.total_len > self.head.len()
    }

    /// Whether the run is empty.
    pub fn is_empty(&self) -> bool {
        self.total_len == 0
    }
}

/// Hex bytes, then `…` if cut, then the run's length: `55 04 7d 00 … (125 bytes)`.
impl fmt::Display for ByteExcerpt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, byte) in self.head.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{byte:02x}")?;
        }
        if self.is_truncated() {
            f.write_str(" …")?;
        }
        if !self.head.is_empty() {
            f.write_str(" ")?;
        }
        write!(f, "({} bytes)", self.total_len)
    }
}

/// Where in a text line something went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// Byte offset in the line (after the line ending was removed).
    pub byte_offset: usize,
    /// Index of the comma-separated field (0 = the first), where the error is in one.
    pub field: Option<usize>,
}

impl Location {
    pub(crate) fn field(field: &Field<'_>) -> Self {
        Self { byte_offset: field.byte_offset, field: Some(field.index) }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.field {
            Some(field) => write!(f, "field {field} at byte {}", self.byte_offset),
            None => write!(f, "byte {}", self.byte_offset),
        }
    }
}

/// Errors of [`LineDecoder`]. Stream offsets count every byte pushed since the decoder was made.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum LineError {
    /// A line grew past the cap; it is reported once, as soon as it crosses the cap, and the
    /// rest of it (through its `\n`) is dropped. `head.total_len()` is how much had arrived then.
    #[error(
        "line starting at stream byte {stream_offset} is longer than {max_bytes} bytes, skipped to its end: {head}"
    )]
    TooLong {
        /// Stream offset of the line's first byte.
        stream_offset: u64,
        /// The cap.
        max_bytes: usize,
        /// The line's first bytes.
        head: ByteExcerpt,
    },
    /// A line that is not UTF-8; it is skipped.
    #[error("line starting at stream byte {stream_offset} is not UTF-8 (valid up to line byte {valid_up_to}): {bytes}")]
    InvalidUtf8 {
        /// Stream offset of the line's first byte.
        stream_offset: u64,
        /// Length of the line's valid UTF-8 prefix.
        valid_up_to: usize,
        /// The line.
        bytes: ByteExcerpt,
    },
}

/// Splits a byte stream into text lines: push chunks of any size as they come from the
/// port, then call [`LineDecoder::next_line`] until it returns `None`.
///
/// Lines end at `\n`; one `\r` before it is removed too. Empty lines are skipped (no format
/// gives them a meaning). A line longer than the cap, or not UTF-8, is an error and is
/// skipped; the next line is decoded normally. Memory stays within the cap plus the
/// largest chunk pushed, provided the caller drains `next_line` after each push.
#[derive(Debug, Clone)]
pub struct LineDecoder {
    /// The bytes held; `finished`: a last line without `\n` is complete.
    stream: StreamBuffer,
    /// Bytes of the buffer (from its `start`) known to hold no `\n`.
    scanned: usize,
    /// Inside an over-long line, dropping bytes up to its `\n`.
    discarding: bool,
    max_line_bytes: usize,
}

/// The bytes a streaming decoder holds: chunks appended as they come, the
/// consumed front dropped on the next push, offsets counted from the start
/// of the stream (so errors can say where in the stream they are).
#[derive(Debug, Clone, Default)]
pub(crate) struct StreamBuffer {
    pub(crate) buf: Vec<u8>,
    /// Bytes of `buf` already handed out or skipped.
    pub(crate) start: usize,
    /// Bytes dropped from the front of `buf` so far: `buf[i]` is stream byte `dropped + i`.
    pub(crate) dropped: u64,
    /// The decoder's `finish` was called (cleared by the next push).
    pub(crate) finished: bool,
}

impl StreamBuffer {
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self { buf: Vec::with_capacity(capacity), ..Self::default() }
    }

    /// Append a chunk (and reopen a finished stream).
    pub(crate) fn push(&mut self, bytes: &[u8]) {
        self.finished = false;
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.dropped += self.start as u64;
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes pushed but not yet consumed.
    pub(crate) fn pending_len(&self) -> usize {
        self.buf.len() - self.start
    }
}

impl Default for LineDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl LineDecoder {
    /// A decoder with the default cap, [`MAX_LINE_BYTES`].
    pub fn new() -> Self {
        Self::with_max_line_bytes(MAX_LINE_BYTES)
    }

    /// A decoder that refuses lines longer than `max_line_bytes` (without the line ending).
    pub fn with_max_line_bytes(max_line_bytes: usize) -> Self {
        Self {
            stream: StreamBuffer::with_capacity(max_line_bytes.saturating_add(2)),
            scanned: 0,
            discarding: false,
            max_line_bytes,
        }
    }

    /// Appends bytes from the device. Bytes pushed after [`LineDecoder::finish`] start a new stream
    /// segment: the decoder is reopened.
    pub fn push(&mut self, bytes: &[u8]) {
        self.stream.push(bytes);
    }

    /// Marks the end of the input: a last line without a `\n` is then returned as a line.
    pub fn finish(&mut self) {
        self.stream.finished = true;
    }

    /// Bytes pushed but not yet returned or skipped.
    pub fn pending_len(&self) -> usize {
        self.stream.pending_len()
    }

    /// The next complete line (without its line ending) or line error; `None` when more
    /// bytes are needed.
    pub fn next_line(&mut self) -> Option<Result<&str, LineError>> {
        loop {
            let pending = &self.stream.buf[self.stream.start..];
            let newline = pending[self.scanned..].iter().position(|&b| b == b'\n').map(|i| i + self.scanned);
            if self.discarding {
                match newline {
                    Some(end) => {
                        self.consume(end + 1);
                        self.discarding = false;
                        continue;
                    }
                    None => {
                        let len = pending.len();
                        self.consume(len);
                        return None;
                    }
                }
            }
            let (line_len, consumed) = match newline {
                Some(end) => (end, end + 1),
                None if self.stream.finished && !pending.is_empty() => (pending.len(), pending.len()),
                None => {
                    self.scanned = pending.len();
                    // One byte of slack: a line of exactly the cap may be waiting for its "\n" after its "\r".
                    if pending.len() > self.max_line_bytes.saturating_add(1) {
                        let error = LineError::TooLong {
                            stream_offset: self.stream_offset(),
                            max_bytes: self.max_line_bytes,
                            head: ByteExcerpt::new(pending),
                        };
                        let len = pending.len();
                        self.consume(len);
                        self.discarding = true;
                        return Some(Err(error));
                    }
                    return None;
                }
            };
            let mut line_end = line_len;
            if line_end > 0 && pending[line_end - 1] == b'\r' {
                line_end -= 1;
            }
            let line_start = self.stream.start;
            let stream_offset = self.stream_offset();
            self.consume(consumed);
            if line_end == 0 {
                continue;
            }
            // From here every path returns: the borrow of `buf` may flow out.
            let line = &self.stream.buf[line_start..line_start + line_end];
            if line.len() > self.max_line_bytes {
                return Some(Err(LineError::TooLong {
                    stream_offset,
                    max_bytes: self.max_line_bytes,
                    head: ByteExcerpt::new(line),
                }));
            }
            return Some(std::str::from_utf8(line).map_err(|e| LineError::InvalidUtf8 {
                stream_offset,
                valid_up_to: e.valid_up_to(),
                bytes: ByteExcerpt::new(line),
            }));
        }
    }

    fn consume(&mut self, len: usize) {
        self.stream.start += len;
        self.scanned = 0;
    }

    fn stream_offset(&self) -> u64 {
        self.stream.dropped + self.stream.start as u64
    }
}

/// Any parse error of this module, for callers that handle them alike (log, count, skip).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum ParseError {
    /// From [`LineDecoder`].
    #[error(transparent)]
    Line(#[from] LineError),
    /// From [`lec::parse_lec_line`].
    #[error(transparent)]
    Lec(#[from] lec::LecError),
    /// From [`nodeframe::NodeFrameDecoder`] or [`nodeframe::decode`].
    #[error(transparent)]
    NodeFrame(#[from] nodeframe::FrameError),
    /// From [`nmea::parse_sentence`].
    #[error(transparent)]
    Nmea(#[from] nmea::NmeaError),
    /// From [`csv::parse_csv_line`].
    #[error(transparent)]
    Csv(#[from] csv::CsvError),
}

/// One comma-separated field of a text line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Field<'a> {
    pub(crate) index: usize,
    pub(crate) byte_offset: usize,
    pub(crate) text: &'a str,
}

/// The fields of `line` split at `separator`, with their indices and byte offsets.
pub(crate) fn fields(line: &str, separator: char) -> impl Iterator<Item = Field<'_>> {
    let mut byte_offset = 0;
    line.split(separator).enumerate().map(move |(index, text)| {
        let field = Field { index, byte_offset, text };
        byte_offset += text.len() + separator.len_utf8();
        field
    })
}

/// `line` without its trailing `\r` / `\n` characters (for callers that bypass [`LineDecoder`]).
pub(crate) fn trim_line_ending(line: &str) -> &str {
    line.trim_end_matches(['\r', '\n'])
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn lines_of(decoder: &mut LineDecoder) -> Vec<Result<String, LineError>> {
        let mut out = Vec::new();
        while let Some(item) = decoder.next_line() {
            out.push(item.map(str::to_owned));
        }
        out
    }

    fn decode_chunked(bytes: &[u8], chunk: usize, max: usize) -> Vec<Result<String, LineError>> {
        let mut decoder = LineDecoder::with_max_line_bytes(max);
        let mut out = Vec::new();
        for piece in bytes.chunks(chunk.max(1)) {
            decoder.push(piece);
            out.extend(lines_of(&mut decoder));
        }
        decoder.finish();
        out.extend(lines_of(&mut decoder));
        out
    }

    #[test]
    fn splits_crlf_and_lf_and_skips_empty_lines() {
        let got = decode_chunked(b"a,1\r\nb,2\n\r\n\nc", 3, 16);
        assert_eq!(got, vec![Ok("a,1".to_owned()), Ok("b,2".to_owned()), Ok("c".to_owned())]);
    }

    #[test]
    fn last_line_without_newline_waits_for_finish() {
        let mut decoder = LineDecoder::new();
        decoder.push(b"DIST,0");
        assert!(decoder.next_line().is_none());
        decoder.push(b",POS,1,2,3,4");
        assert!(decoder.next_line().is_none());
        decoder.finish();
        assert_eq!(decoder.next_line(), Some(Ok("DIST,0,POS,1,2,3,4")));
        assert_eq!(decoder.next_line(), None);
    }

    #[test]
    fn too_long_line_is_reported_once_and_skipped() {
        let mut input = vec![b'x'; 100];
        input.extend_from_slice(b"\nok\n");
        for chunk in [1, 7, 200] {
            let got = decode_chunked(&input, chunk, 10);
            assert_eq!(got.len(), 2, "chunk {chunk}: {got:?}");
            let Err(LineError::TooLong { stream_offset: 0, max_bytes: 10, head }) = &got[0] else {
                panic!("chunk {chunk}: {got:?}")
            };
            assert!(head.head().iter().all(|&b| b == b'x'));
            assert_eq!(got[1], Ok("ok".to_owned()));
        }
    }

    #[test]
    fn line_of_exactly_the_cap_with_crlf_is_accepted() {
        let mut input = vec![b'y'; 10];
        input.extend_from_slice(b"\r\n");
        for chunk in 1..=12 {
            assert_eq!(decode_chunked(&input, chunk, 10), vec![Ok("y".repeat(10))], "chunk {chunk}");
        }
        let mut input = vec![b'y'; 11];
        input.push(b'\n');
        let got = decode_chunked(&input, 12, 10);
        assert!(matches!(got.as_slice(), [Err(LineError::TooLong { .. })]), "{got:?}");
    }

    #[test]
    fn invalid_utf8_is_reported_with_offset_and_bytes() {
        let got = decode_chunked(b"ok\nab\xffc\nnext\n", 2, 64);
        assert_eq!(got[0], Ok("ok".to_owned()));
        assert_eq!(
            got[1],
            Err(LineError::InvalidUtf8 { stream_offset: 3, valid_up_to: 2, bytes: ByteExcerpt::new(b"ab\xffc") })
        );
        assert_eq!(got[2], Ok("next".to_owned()));
        let message = got[1].clone().unwrap_err().to_string();
        assert!(message.contains("61 62 ff 63 (4 bytes)"), "{message}");
    }

    #[test]
    fn excerpt_keeps_the_head_and_the_length() {
        let bytes: Vec<u8> = (0..=255).collect();
        let excerpt = ByteExcerpt::new(&bytes);
        assert_eq!(excerpt.head(), &bytes[..EXCERPT_BYTES]);
        assert_eq!(excerpt.total_len(), 256);
        assert!(excerpt.is_truncated());
        assert!(excerpt.to_string().ends_with("3f … (256 bytes)"));
        assert_eq!(ByteExcerpt::new(b"").to_string(), "(0 bytes)");
    }

    #[test]
    fn range_check() {
        assert_eq!(check_range_m(1.5), Ok(1.5));
        assert_eq!(check_range_m(-0.0).map(f32::to_bits), Ok(0.0_f32.to_bits()));
        assert_eq!(check_range_m(-0.01), Err(RangeProblem::Negative));
        assert_eq!(check_range_m(f32::NAN), Err(RangeProblem::NotFinite));
        assert_eq!(check_range_m(f32::INFINITY), Err(RangeProblem::NotFinite));
        assert_eq!(check_range_m(f32::NEG_INFINITY), Err(RangeProblem::NotFinite));
    }

    #[test]
    fn fields_carry_index_and_offset() {
        let got: Vec<_> = fields("ab,,c", ',').map(|f| (f.index, f.byte_offset, f.text)).collect();
        assert_eq!(got, vec![(0, 0, "ab"), (1, 3, ""), (2, 4, "c")]);
    }

    proptest! {
        #[test]
        fn line_decoder_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600),
                                     chunk in 1usize..40, max in 0usize..80) {
            let got = decode_chunked(&bytes, chunk, max);
            for line in got.iter().flatten() {
                prop_assert!(line.len() <= max);
                prop_assert!(!line.is_empty());
                prop_assert!(!line.contains('\n'));
            }
        }

        #[test]
        fn line_decoder_output_does_not_depend_on_chunking(
            lines in proptest::collection::vec("[ -~]{0,30}", 0..20),
            crlf in any::<bool>(),
            chunk in 1usize..50,
        ) {
            let ending = if crlf { "\r\n" } else { "\n" };
            let text: String = lines.iter().map(|l| format!("{l}{ending}")).collect();
            let expected: Vec<Result<String, LineError>> =
                lines.iter().filter(|l| !l.is_empty()).map(|l| Ok(l.clone())).collect();
            prop_assert_eq!(decode_chunked(text.as_bytes(), chunk, 64), expected.clone());
            prop_assert_eq!(decode_chunked(text.as_bytes(), text.len().max(1), 64), expected);
        }
    }
}
