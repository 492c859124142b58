//! Nooploop LinkTrack NodeFrame2 binary frames, and a streaming framer for a serial port.
//!
//! A LinkTrack node in NodeFrame2 output mode sends one frame per ranging cycle. All
//! integers are little-endian; `int24` is a signed 24-bit integer (two's complement, LE).
//!
//! ```text
//! offset  size  field
//!      0     2  header: 0x55 (frame header), 0x04 (function mark: NodeFrame2)
//!      2     2  frame_length u16: the whole frame, header and checksum included = 120 + 13 n
//!      4     1  role (0 node, 1 anchor, 2 tag, 3 console, 4 DT master, 5 DT slave, 6 monitor)
//!      5     1  id
//!      6     4  system_time u32, ms
//!     10     3  eop_3d u8 x3: position error estimate, x 0.01 m
//!     13     9  pos_3d int24 x3: x 0.001 m
//!     22     9  vel_3d int24 x3: x 0.0001 m/s
//!     31     9  reserved
//!     40    12  imu_gyro_3d f32 x3
//!     52    12  imu_acc_3d f32 x3
//!     64    12  reserved
//!     76     6  angle_3d i16 x3: x 0.01 deg
//!     82    16  quaternion f32 x4
//!     98     4  reserved
//!    102     4  local_time u32, ms
//!    106    10  reserved
//!    116     2  voltage u16: x 0.001 V
//!    118     1  valid_node_count n
//!    119  13 n  node blocks, each:
//!                 +0 role u8, +1 id u8, +2 dis int24 (x 0.001 m),
//!                 +5 fp_rssi u8 and +6 rx_rssi u8 (dBm = value / -2),
//!                 +7 system_time u32 (ms), +11 reserved 2
//! 119+13n    1  checksum: sum of all preceding bytes, mod 256
//! ```
//!
//! Source: Nooploop's own unpacking code, `nooploop-dev/nlink_unpack`
//! (`nlink_linktrack_nodeframe2.c`: packed `nlt_nodeframe2_raw_t`, fixed part 119 bytes,
//! 13-byte `nlt_nodeframe2_node_raw_t`, header 0x55 / mark 0x04; `nlink_utils.{c,h}`: the
//! length at bytes 2..4, the additive checksum over all bytes but the last, the int24 decode
//! and the scale factors `MULTIPLY_DIS 1000`, `MULTIPLY_RSSI -2`, `MULTIPLY_POS 1000`,
//! `MULTIPLY_VEL 10000`, `MULTIPLY_ANGLE 100`, `MULTIPLY_EOP 100`, `MULTIPLY_VOLTAGE 1000`),
//! cross-checked with an older copy of the same unpacker (`RawNode2_t`, "header 55 04",
//! fixed part 119 bytes with reserved3..reserved4 as one 18-byte block). The IMU fields'
//! units are not stated there (LinkTrack documents gyro rad/s and accelerometer m/s², not
//! verified here); they are passed through as sent. Fields are stored raw (integers as
//! sent) so that encode → decode is exact; the accessors convert to SI units.

use thiserror::Error;

use super::{ByteExcerpt, Reading, StreamBuffer};

/// The two bytes that start every NodeFrame2: frame header and function mark.
pub const HEADER: [u8; 2] = [0x55, 0x04];
/// Bytes before the first node block.
pub const FIXED_PART_LEN: usize = 119;
/// Bytes per node block.
pub const NODE_LEN: usize = 13;
/// Most node blocks a frame can hold (`valid_node_count` is one byte).
pub const MAX_NODES: usize = 255;
/// Length of a frame without nodes.
pub const MIN_FRAME_LEN: usize = FIXED_PART_LEN + 1;
/// Length of a frame with [`MAX_NODES`] nodes.
pub const MAX_FRAME_LEN: usize = MIN_FRAME_LEN + NODE_LEN * MAX_NODES;

const INT24_MIN: i32 = -(1 << 23);
const INT24_MAX: i32 = (1 << 23) - 1;

/// A LinkTrack role byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Role {
    /// 0.
    #[default]
    Node,
    /// 1.
    Anchor,
    /// 2.
    Tag,
    /// 3.
    Console,
    /// 4: data-transmission master.
    DtMaster,
    /// 5: data-transmission slave.
    DtSlave,
    /// 6.
    Monitor,
    /// Any other value, kept so that it encodes back to the same byte.
    Unknown(u8),
}

impl From<u8> for Role {
    fn from(byte: u8) -> Self {
        match byte {
            0 => Self::Node,
            1 => Self::Anchor,
            2 => Self::Tag,
            3 => Self::Console,
            4 => Self::DtMaster,
            5 => Self::DtSlave,
            6 => Self::Monitor,
            other => Self::Unknown(other),
        }
    }
}

impl From<Role> for u8 {
    fn from(role: Role) -> Self {
        match role {
            Role::Node => 0,
            Role::Anchor => 1,
            Role::Tag => 2,
            Role::Console => 3,
            Role::DtMaster => 4,
            Role::DtSlave => 5,
            Role::Monitor => 6,
            Role::Unknown(other) => other,
        }
    }
}

/// One node block of a NodeFrame2: the range from the sending node to node `id`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeRange2 {
    /// The other node's role.
    pub role: Role,
    /// The other node's id.
    pub id: u8,
    /// Range, millimetres (int24 on the wire; [`NodeFrameDecoder`] rejects negative values).
    pub distance_mm: i32,
    /// First-path power as sent: dBm = value / -2 (see [`NodeRange2::fp_rssi_dbm`]).
    pub fp_rssi_raw: u8,
    /// Received power as sent: dBm = value / -2.
    pub rx_rssi_raw: u8,
    /// The node's system time, ms.
    pub system_time_ms: u32,
}

impl NodeRange2 {
    /// Range in metres.
    pub fn distance_m(&self) -> f32 {
        self.distance_mm as f32 / 1000.0
    }

    /// First-path power, dBm.
    pub fn fp_rssi_dbm(&self) -> f32 {
        f32::from(self.fp_rssi_raw) / -2.0
    }

    /// Received power, dBm.
    pub fn rx_rssi_dbm(&self) -> f32 {
        f32::from(self.rx_rssi_raw) / -2.0
    }
}

/// A decoded NodeFrame2 (see the module docs for the wire layout and units).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NodeFrame2 {
    /// The sending node's role.
    pub role: Role,
    /// The sending node's id.
    pub id: u8,
    /// System time, ms.
    pub system_time_ms: u32,
    /// Position error estimate, centimetres.
    pub eop_3d_cm: [u8; 3],
    /// Position, millimetres (int24 each).
    pub pos_3d_mm: [i32; 3],
    /// Velocity in units of 0.0001 m/s (int24 each); see [`NodeFrame2::vel_3d_m_s`].
    pub vel_3d_raw: [i32; 3],
    /// Gyroscope, as sent (f32).
    pub imu_gyro_3d: [f32; 3],
    /// Accelerometer, as sent (f32).
    pub imu_acc_3d: [f32; 3],
    /// Euler angles, centidegrees.
    pub angle_3d_cdeg: [i16; 3],
    /// Orientation quaternion, as sent (f32; order as on the wire).
    pub quaternion: [f32; 4],
    /// Local time, ms.
    pub local_time_ms: u32,
    /// Supply voltage, millivolts.
    pub voltage_mv: u16,
    /// One entry per node block, in frame order.
    pub nodes: Vec<NodeRange2>,
}

impl NodeFrame2 {
    /// Length of this frame on the wire.
    pub fn wire_len(&self) -> usize {
        MIN_FRAME_LEN + NODE_LEN * self.nodes.len()
    }

    /// Position, metres.
    pub fn pos_3d_m(&self) -> [f32; 3] {
        self.pos_3d_mm.map(|v| v as f32 / 1000.0)
    }

    /// Velocity, m/s.
    pub fn vel_3d_m_s(&self) -> [f32; 3] {
        self.vel_3d_raw.map(|v| v as f32 / 10_000.0)
    }

    /// Euler angles, degrees.
    pub fn angle_3d_deg(&self) -> [f32; 3] {
        self.angle_3d_cdeg.map(|v| f32::from(v) / 100.0)
    }

    /// Supply voltage, volts.
    pub fn voltage_v(&self) -> f32 {
        f32::from(self.voltage_mv) / 1000.0
    }

    /// Clears `out`, then appends one [`Reading`] per node block (anchor id = node id), in
    /// frame order. A frame from [`NodeFrameDecoder`] or [`decode`] has only ranges `>= 0`.
    pub fn readings(&self, out: &mut Vec<Reading>) {
        out.clear();
        out.extend(self.nodes.iter().map(|node| Reading { anchor_id: u32::from(node.id), range_m: node.distance_m() }));
    }
}

/// Why bytes from the device were skipped. Every byte pushed into a [`NodeFrameDecoder`] ends
/// up either in a returned frame or in exactly one of these errors' `skipped` runs;
/// `stream_offset` is the run's first byte, counted from the decoder's first byte.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum FrameError {
    /// Bytes that are not part of any frame, up to the next frame header (or the end of input).
    #[error("skipped {} bytes of garbage at stream byte {stream_offset}: {skipped}", .skipped.total_len())]
    Garbage {
        /// First byte of the run.
        stream_offset: u64,
        /// The run.
        skipped: ByteExcerpt,
    },
    /// A header whose length field cannot be a NodeFrame2 (not 120 + 13 n, n <= 255); its two
    /// header bytes are skipped and the search goes on from the length field.
    #[error("frame header at stream byte {stream_offset} declares impossible length {declared_len}: {skipped}")]
    BadLength {
        /// First byte of the header.
        stream_offset: u64,
        /// The length field.
        declared_len: u16,
        /// The two header bytes.
        skipped: ByteExcerpt,
    },
    /// The input ended inside a frame (after [`NodeFrameDecoder::finish`], or in [`decode`]).
    #[error(
        "frame at stream byte {stream_offset} is truncated: {} of {} bytes: {skipped}",
        .skipped.total_len(),
        .declared_len.map_or("unknown".to_owned(), |len| len.to_string())
    )]
    Truncated {
        /// First byte of the frame.
        stream_offset: u64,
        /// The length field, if it arrived.
        declared_len: Option<u16>,
        /// The frame's bytes (up to the next header inside it, if any).
        skipped: ByteExcerpt,
    },
    /// The checksum byte differs from the sum of the frame's other bytes. The frame is skipped
    /// up to the next header inside it, if any (a frame cut short by the next one looks like
    /// this), else to its declared end.
    #[error(
        "frame at stream byte {stream_offset} (length {declared_len}) fails its checksum: stated {stated:#04x}, \
         computed {computed:#04x}{}: {skipped}",
        .next_header_at.map_or(String::new(), |at| format!("; another header starts at frame byte {at}, so it was probably cut short"))
    )]
    ChecksumMismatch {
        /// First byte of the frame.
        stream_offset: u64,
        /// The length field.
        declared_len: u16,
        /// The frame's last byte.
        stated: u8,
        /// Sum of the other bytes, mod 256.
        computed: u8,
        /// Frame byte where the next header candidate starts, if inside the frame.
        next_header_at: Option<usize>,
        /// The skipped bytes.
        skipped: ByteExcerpt,
    },
    /// The length field and `valid_node_count` disagree.
    #[error(
        "frame at stream byte {stream_offset} has length {declared_len} but {node_count} nodes \
         (which needs {}): {skipped}",
        MIN_FRAME_LEN + NODE_LEN * usize::from(*.node_count)
    )]
    NodeCountMismatch {
        /// First byte of the frame.
        stream_offset: u64,
        /// The length field.
        declared_len: u16,
        /// `valid_node_count`.
        node_count: u8,
        /// The skipped bytes.
        skipped: ByteExcerpt,
    },
    /// A node block with a negative distance.
    #[error(
        "frame at stream byte {stream_offset}: node block {node_index} has negative distance {distance_mm} mm: {skipped}"
    )]
    NegativeDistance {
        /// First byte of the frame.
        stream_offset: u64,
        /// Index of the node block (0 = first).
        node_index: usize,
        /// The distance field.
        distance_mm: i32,
        /// The skipped bytes.
        skipped: ByteExcerpt,
    },
    /// [`decode`] only: bytes after the end of the frame.
    #[error("{} bytes after the frame's end at byte {stream_offset}: {skipped}", .skipped.total_len())]
    TrailingBytes {
        /// Offset of the first byte after the frame.
        stream_offset: u64,
        /// The extra bytes.
        skipped: ByteExcerpt,
    },
}

/// Why [`encode`] cannot write a frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// More than [`MAX_NODES`] node blocks.
    #[error("{count} node blocks, a frame holds at most {MAX_NODES}")]
    TooManyNodes {
        /// `nodes.len()`.
        count: usize,
    },
    /// A value that does not fit in its 24-bit field.
    #[error("{field} = {value} does not fit in a signed 24-bit field")]
    Int24OutOfRange {
        /// Which field.
        field: &'static str,
        /// The value.
        value: i32,
    },
}

/// Writes `frame` as NodeFrame2 bytes (reserved bytes zero, checksum computed).
pub fn encode(frame: &NodeFrame2) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(frame.wire_len());
    encode_into(frame, &mut out)?;
    Ok(out)
}

/// Like [`encode`], appending to `out` (nothing is appended on error).
pub fn encode_into(frame: &NodeFrame2, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    if frame.nodes.len() > MAX_NODES {
        return Err(EncodeError::TooManyNodes { count: frame.nodes.len() });
    }
    for &value in &frame.pos_3d_mm {
        int24_bytes(value, "pos_3d_mm")?;
    }
    for &value in &frame.vel_3d_raw {
        int24_bytes(value, "vel_3d_raw")?;
    }
    for node in &frame.nodes {
        int24_bytes(node.distance_mm, "distance_mm")?;
    }
    let begin = out.len();
    let len = frame.wire_len();
    out.extend_from_slice(&HEADER);
    // Checked above: len <= MAX_FRAME_LEN < 65536.
    out.extend_from_slice(&(len as u16).to_le_bytes());
    out.push(frame.role.into());
    out.push(frame.id);
    out.extend_from_slice(&frame.system_time_ms.to_le_bytes());
    out.extend_from_slice(&frame.eop_3d_cm);
    for value in frame.pos_3d_mm.iter().chain(&frame.vel_3d_raw) {
        out.extend_from_slice(&int24_bytes(*value, "")?);
    }
    out.extend_from_slice(&[0; 9]);
    for value in frame.imu_gyro_3d.iter().chain(&frame.imu_acc_3d) {
        out.extend_from_slice(&value.to_le_bytes());
    }
    out.extend_from_slice(&[0; 12]);
    for value in &frame.angle_3d_cdeg {
        out.extend_from_slice(&value.to_le_bytes());
    }
    for value in &frame.quaternion {
        out.extend_from_slice(&value.to_le_bytes());
    }
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(&frame.local_time_ms.to_le_bytes());
    out.extend_from_slice(&[0; 10]);
    out.extend_from_slice(&frame.voltage_mv.to_le_bytes());
    out.push(frame.nodes.len() as u8);
    for node in &frame.nodes {
        out.push(node.role.into());
        out.push(node.id);
        out.extend_from_slice(&int24_bytes(node.distance_mm, "")?);
        out.push(node.fp_rssi_raw);
        out.push(node.rx_rssi_raw);
        out.extend_from_slice(&node.system_time_ms.to_le_bytes());
        out.extend_from_slice(&[0; 2]);
    }
    let checksum = checksum(&out[begin..]);
    out.push(checksum);
    debug_assert_eq!(out.len() - begin, len);
    Ok(())
}

/// Decodes exactly one frame: `bytes` must start with [`HEADER`] and end with the checksum.
pub fn decode(bytes: &[u8]) -> Result<NodeFrame2, FrameError> {
    if bytes.len() < 2 || bytes[..2] != HEADER {
        let skipped = ByteExcerpt::new(bytes);
        return Err(if bytes.is_empty() {
            FrameError::Truncated { stream_offset: 0, declared_len: None, skipped }
        } else {
            FrameError::Garbage { stream_offset: 0, skipped }
        });
    }
    let Some(declared_len) = length_field(bytes) else {
        return Err(FrameError::Truncated { stream_offset: 0, declared_len: None, skipped: ByteExcerpt::new(bytes) });
    };
    if !plausible_len(declared_len) {
        return Err(FrameError::BadLength { stream_offset: 0, declared_len, skipped: ByteExcerpt::new(&bytes[..2]) });
    }
    let len = usize::from(declared_len);
    if bytes.len() < len {
        return Err(FrameError::Truncated {
            stream_offset: 0,
            declared_len: Some(declared_len),
            skipped: ByteExcerpt::new(bytes),
        });
    }
    let frame =
        parse_frame(&bytes[..len]).map_err(|rejection| rejection.into_error(0, declared_len, &bytes[..len], None))?;
    if bytes.len() > len {
        return Err(FrameError::TrailingBytes { stream_offset: len as u64, skipped: ByteExcerpt::new(&bytes[len..]) });
    }
    Ok(frame)
}

/// Finds NodeFrame2 frames in a byte stream that may start mid-frame, drop bytes or carry
/// noise: push chunks of any size as they come from the port, then call
/// [`NodeFrameDecoder::next_frame`] until it returns `None`.
///
/// It resynchronises on the header after garbage, an impossible length, a bad checksum or an
/// inconsistent frame, reporting each skipped run once, in stream order. A rejected frame is
/// skipped only up to the next header candidate inside it, so a valid frame that begins
/// inside garbage that looked like a frame is still found. (A frame can be lost only if
/// garbage before it forms a false frame that also passes the checksum and the length and
/// node count checks.) A garbage run is reported when the next header arrives, or at
/// [`NodeFrameDecoder::finish`]. Memory stays within one maximal frame ([`MAX_FRAME_LEN`])
/// plus the largest chunk pushed, provided the caller drains `next_frame` after each push.
#[derive(Debug, Clone, Default)]
pub struct NodeFrameDecoder {
    /// The bytes held.
    stream: StreamBuffer,
    /// The garbage run being collected: its stream offset and bytes.
    garbage: Option<(u64, ByteExcerpt)>,
}

impl NodeFrameDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self { stream: StreamBuffer::with_capacity(2 * MAX_FRAME_LEN), ..Self::default() }
    }

    /// Appends bytes from the device (reopens the decoder after [`NodeFrameDecoder::finish`]).
    pub fn push(&mut self, bytes: &[u8]) {
        self.stream.push(bytes);
    }

    /// Marks the end of the input: a frame still incomplete is then reported as
    /// [`FrameError::Truncated`] (after which any header inside it is tried), and trailing
    /// garbage as [`FrameError::Garbage`].
    pub fn finish(&mut self) {
        self.stream.finished = true;
    }

    /// Bytes pushed but not yet returned or reported.
    pub fn pending_len(&self) -> usize {
        self.stream.pending_len()
    }

    /// The next frame or skipped run; `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Result<NodeFrame2, FrameError>> {
        let pending_len = self.pending_len();
        let header_at = find_header(&self.stream.buf[self.stream.start..], 0);
        let garbage_len = header_at.unwrap_or(pending_len);
        if garbage_len > 0 {
            self.collect_garbage(garbage_len);
        }
        // `pending` is now empty, a lone 0x55 at the end, or starts with the full header.
        if self.pending_len() < HEADER.len() {
            if !self.stream.finished {
                return None;
            }
            let rest = self.pending_len();
            if rest > 0 {
                self.collect_garbage(rest);
            }
            return self.take_garbage().map(Err);
        }
        if let Some(garbage) = self.take_garbage() {
            return Some(Err(garbage));
        }
        self.frame_at_start()
    }

    /// `pending` starts with [`HEADER`]: a frame, a rejection, or `None` for more bytes.
    fn frame_at_start(&mut self) -> Option<Result<NodeFrame2, FrameError>> {
        let stream_offset = self.stream_offset();
        let pending = &self.stream.buf[self.stream.start..];
        let Some(declared_len) = length_field(pending) else {
            return self.stream.finished.then(|| Err(self.reject_truncated(None)));
        };
        if !plausible_len(declared_len) {
            let skipped = ByteExcerpt::new(&pending[..HEADER.len()]);
            self.stream.start += HEADER.len();
            return Some(Err(FrameError::BadLength { stream_offset, declared_len, skipped }));
        }
        let len = usize::from(declared_len);
        if pending.len() < len {
            return self.stream.finished.then(|| Err(self.reject_truncated(Some(declared_len))));
        }
        match parse_frame(&pending[..len]) {
            Ok(frame) => {
                self.stream.start += len;
                Some(Ok(frame))
            }
            Err(rejection) => {
                // A header inside the frame (or one starting at its last byte) may begin a valid frame.
                let next_header = find_header(&pending[..(len + 1).min(pending.len())], 1).filter(|&at| at < len);
                let run = next_header.unwrap_or(len);
                let error = rejection.into_error(stream_offset, declared_len, &pending[..run], next_header);
                self.stream.start += run;
                Some(Err(error))
            }
        }
    }

    fn reject_truncated(&mut self, declared_len: Option<u16>) -> FrameError {
        let stream_offset = self.stream_offset();
        let pending = &self.stream.buf[self.stream.start..];
        let run = find_header(pending, 1).unwrap_or(pending.len());
        let skipped = ByteExcerpt::new(&pending[..run]);
        self.stream.start += run;
        FrameError::Truncated { stream_offset, declared_len, skipped }
    }

    fn collect_garbage(&mut self, len: usize) {
        let stream_offset = self.stream_offset();
        let bytes = &self.stream.buf[self.stream.start..self.stream.start + len];
        match &mut self.garbage {
            Some((_, run)) => run.extend(bytes),
            None => self.garbage = Some((stream_offset, ByteExcerpt::new(bytes))),
        }
        self.stream.start += len;
    }

    fn take_garbage(&mut self) -> Option<FrameError> {
        self.garbage.take().map(|(stream_offset, skipped)| FrameError::Garbage { stream_offset, skipped })
    }

    fn stream_offset(&self) -> u64 {
        self.stream.dropped + self.stream.start as u64
    }
}

/// First index `>= from` where a header starts, counting a 0x55 in the last byte (its 0x04
/// may be still to come).
fn find_header(bytes: &[u8], from: usize) -> Option<usize> {
    let tail = bytes.get(from..)?;
    tail.iter()
        .enumerate()
        .position(|(i, &b)| b == HEADER[0] && tail.get(i + 1).is_none_or(|&next| next == HEADER[1]))
        .map(|i| i + from)
}

fn length_field(frame: &[u8]) -> Option<u16> {
    Some(u16::from_le_bytes([*frame.get(2)?, *frame.get(3)?]))
}

/// Whether a length field can be a NodeFrame2's: 120 + 13 n with n <= 255.
fn plausible_len(len: u16) -> bool {
    let len = usize::from(len);
    (MIN_FRAME_LEN..=MAX_FRAME_LEN).contains(&len) && (len - MIN_FRAME_LEN).is_multiple_of(NODE_LEN)
}

fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |sum, &b| sum.wrapping_add(b))
}

/// Why a complete, plausibly long frame was refused.
enum Rejection {
    Checksum { stated: u8, computed: u8 },
    NodeCount { node_count: u8 },
    NegativeDistance { node_index: usize, distance_mm: i32 },
}

impl Rejection {
    fn into_error(
        self,
        stream_offset: u64,
        declared_len: u16,
        skipped: &[u8],
        next_header_at: Option<usize>,
    ) -> FrameError {
        let skipped = ByteExcerpt::new(skipped);
        match self {
            Self::Checksum { stated, computed } => {
                FrameError::ChecksumMismatch { stream_offset, declared_len, stated, computed, next_header_at, skipped }
            }
            Self::NodeCount { node_count } => {
                FrameError::NodeCountMismatch { stream_offset, declared_len, node_count, skipped }
            }
            Self::NegativeDistance { node_index, distance_mm } => {
                FrameError::NegativeDistance { stream_offset, node_index, distance_mm, skipped }
            }
        }
    }
}

/// Little-endian reads at fixed offsets of a frame whose length was checked.
struct Reader<'a> {
    bytes: &'a [u8],
}

impl Reader<'_> {
    fn u8(&self, at: usize) -> u8 {
        self.bytes.get(at).copied().unwrap_or_default()
    }

    fn array<const N: usize>(&self, at: usize) -> [u8; N] {
        let mut out = [0; N];
        if let Some(src) = self.bytes.get(at..at + N) {
            out.copy_from_slice(src);
        }
        out
    }

    fn u16(&self, at: usize) -> u16 {
        u16::from_le_bytes(self.array(at))
    }

    fn i16(&self, at: usize) -> i16 {
        i16::from_le_bytes(self.array(at))
    }

    fn u32(&self, at: usize) -> u32 {
        u32::from_le_bytes(self.array(at))
    }

    fn f32(&self, at: usize) -> f32 {
        f32::from_le_bytes(self.array(at))
    }

    fn i24(&self, at: usize) -> i32 {
        let [b0, b1, b2] = self.array(at);
        // Place the 24 bits at the top, then shift back arithmetically to sign-extend.
        i32::from_le_bytes([0, b0, b1, b2]) >> 8
    }
}

/// Validates and decodes one frame; `frame.len()` is its length field, already plausible.
fn parse_frame(frame: &[u8]) -> Result<NodeFrame2, Rejection> {
    let Some((&stated, body)) = frame.split_last() else {
        return Err(Rejection::Checksum { stated: 0, computed: 0 });
    };
    let computed = checksum(body);
    if computed != stated {
        return Err(Rejection::Checksum { stated, computed });
    }
    let r = Reader { bytes: frame };
    let node_count = r.u8(118);
    if frame.len() != MIN_FRAME_LEN + NODE_LEN * usize::from(node_count) {
        return Err(Rejection::NodeCount { node_count });
    }
    let mut nodes = Vec::with_capacity(usize::from(node_count));
    for node_index in 0..usize::from(node_count) {
        let at = FIXED_PART_LEN + NODE_LEN * node_index;
        let distance_mm = r.i24(at + 2);
        if distance_mm < 0 {
            return Err(Rejection::NegativeDistance { node_index, distance_mm });
        }
        nodes.push(NodeRange2 {
            role: r.u8(at).into(),
            id: r.u8(at + 1),
            distance_mm,
            fp_rssi_raw: r.u8(at + 5),
            rx_rssi_raw: r.u8(at + 6),
            system_time_ms: r.u32(at + 7),
        });
    }
    Ok(NodeFrame2 {
        role: r.u8(4).into(),
        id: r.u8(5),
        system_time_ms: r.u32(6),
        eop_3d_cm: r.array(10),
        pos_3d_mm: [r.i24(13), r.i24(16), r.i24(19)],
        vel_3d_raw: [r.i24(22), r.i24(25), r.i24(28)],
        imu_gyro_3d: [r.f32(40), r.f32(44), r.f32(48)],
        imu_acc_3d: [r.f32(52), r.f32(56), r.f32(60)],
        angle_3d_cdeg: [r.i16(76), r.i16(78), r.i16(80)],
        quaternion: [r.f32(82), r.f32(86), r.f32(90), r.f32(94)],
        local_time_ms: r.u32(102),
        voltage_mv: r.u16(116),
        nodes,
    })
}

fn int24_bytes(value: i32, field: &'static str) -> Result<[u8; 3], EncodeError> {
    if !(INT24_MIN..=INT24_MAX).contains(&value) {
        return Err(EncodeError::Int24OutOfRange { field, value });
    }
    let [b0, b1, b2, _] = value.to_le_bytes();
    Ok([b0, b1, b2])
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn sample_frame() -> NodeFrame2 {
        NodeFrame2 {
            role: Role::Tag,
            id: 7,
            system_time_ms: 123_456,
            eop_3d_cm: [3, 4, 10],
            pos_3d_mm: [1234, -5678, 900],
            vel_3d_raw: [100, -200, 0],
            imu_gyro_3d: [0.01, -0.02, 0.5],
            imu_acc_3d: [0.1, 0.2, 9.81],
            angle_3d_cdeg: [150, -300, 17_999],
            quaternion: [1.0, 0.0, 0.0, 0.0],
            local_time_ms: 99,
            voltage_mv: 4_950,
            nodes: vec![
                NodeRange2 {
                    role: Role::Anchor,
                    id: 0,
                    distance_mm: 3_456,
                    fp_rssi_raw: 170,
                    rx_rssi_raw: 160,
                    system_time_ms: 123_450,
                },
                NodeRange2 {
                    role: Role::Anchor,
                    id: 1,
                    distance_mm: INT24_MAX,
                    fp_rssi_raw: 0,
                    rx_rssi_raw: 255,
                    system_time_ms: 0,
                },
            ],
        }
    }

    fn drain(decoder: &mut NodeFrameDecoder) -> Vec<Result<NodeFrame2, FrameError>> {
        std::iter::from_fn(|| decoder.next_frame()).collect()
    }

    fn decode_chunked(bytes: &[u8], chunks: &[usize]) -> Vec<Result<NodeFrame2, FrameError>> {
        let mut decoder = NodeFrameDecoder::new();
        let mut out = Vec::new();
        let mut rest = bytes;
        let mut sizes = chunks.iter().copied().cycle();
        while !rest.is_empty() {
            let size = sizes.next().unwrap_or(rest.len()).clamp(1, rest.len());
            let (piece, tail) = rest.split_at(size);
            decoder.push(piece);
            out.extend(drain(&mut decoder));
            rest = tail;
        }
        decoder.finish();
        out.extend(drain(&mut decoder));
        out
    }

    /// Bytes in frames plus bytes in error runs.
    fn accounted_len(events: &[Result<NodeFrame2, FrameError>]) -> usize {
        events
            .iter()
            .map(|event| match event {
                Ok(frame) => frame.wire_len(),
                Err(
                    FrameError::Garbage { skipped, .. }
                    | FrameError::BadLength { skipped, .. }
                    | FrameError::Truncated { skipped, .. }
                    | FrameError::ChecksumMismatch { skipped, .. }
                    | FrameError::NodeCountMismatch { skipped, .. }
                    | FrameError::NegativeDistance { skipped, .. }
                    | FrameError::TrailingBytes { skipped, .. },
                ) => skipped.total_len(),
            })
            .sum()
    }

    #[test]
    fn layout_offsets_match_the_protocol() {
        let bytes = encode(&sample_frame()).unwrap();
        assert_eq!(bytes.len(), 120 + 2 * 13);
        assert_eq!(&bytes[..4], &[0x55, 0x04, 146, 0]);
        assert_eq!(bytes[4], 2, "role tag");
        assert_eq!(bytes[5], 7);
        assert_eq!(&bytes[6..10], &123_456u32.to_le_bytes());
        assert_eq!(&bytes[13..16], &[0xD2, 0x04, 0x00], "pos x 1234 mm");
        assert_eq!(&bytes[16..19], &[0xD2, 0xE9, 0xFF], "pos y -5678 mm");
        assert_eq!(&bytes[116..118], &4_950u16.to_le_bytes());
        assert_eq!(bytes[118], 2);
        assert_eq!(&bytes[119..124], &[1, 0, 0x80, 0x0D, 0x00], "anchor 0 at 3456 mm");
        assert_eq!(bytes[124], 170);
        assert_eq!(&bytes[121 + 13..124 + 13], &[0xFF, 0xFF, 0x7F]);
        let sum = bytes[..bytes.len() - 1].iter().map(|&b| u32::from(b)).sum::<u32>();
        assert_eq!(u32::from(bytes[bytes.len() - 1]), sum % 256);
    }

    #[test]
    fn decodes_and_converts_units() {
        let frame = decode(&encode(&sample_frame()).unwrap()).unwrap();
        assert_eq!(frame, sample_frame());
        assert_eq!(frame.nodes[0].distance_m(), 3.456);
        assert_eq!(frame.nodes[0].fp_rssi_dbm(), -85.0);
        assert_eq!(frame.nodes[0].rx_rssi_dbm(), -80.0);
        assert_eq!(frame.pos_3d_m(), [1.234, -5.678, 0.9]);
        assert_eq!(frame.voltage_v(), 4.95);
        let mut readings = vec![Reading { anchor_id: 99, range_m: 0.0 }];
        frame.readings(&mut readings);
        assert_eq!(
            readings,
            vec![Reading { anchor_id: 0, range_m: 3.456 }, Reading { anchor_id: 1, range_m: 8_388.607 }]
        );
    }

    #[test]
    fn int24_sign_extension() {
        let r = Reader { bytes: &[0xFF, 0xFF, 0xFF, 0x00, 0x00, 0x80, 0xFF, 0xFF, 0x7F] };
        assert_eq!((r.i24(0), r.i24(3), r.i24(6)), (-1, INT24_MIN, INT24_MAX));
    }

    #[test]
    fn one_shot_decode_errors() {
        let bytes = encode(&sample_frame()).unwrap();
        assert!(matches!(decode(&bytes[..50]), Err(FrameError::Truncated { declared_len: Some(146), .. })));
        assert!(matches!(decode(&bytes[..3]), Err(FrameError::Truncated { declared_len: None, .. })));
        assert!(matches!(decode(&[]), Err(FrameError::Truncated { declared_len: None, .. })));
        assert!(matches!(decode(&bytes[1..]), Err(FrameError::Garbage { .. })));
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(decode(&long), Err(FrameError::TrailingBytes { stream_offset: 146, .. })));
        let mut bad = bytes.clone();
        bad[30] ^= 0x01;
        let Err(FrameError::ChecksumMismatch { stated, computed, declared_len: 146, .. }) = decode(&bad) else {
            panic!()
        };
        assert_eq!(computed, stated.wrapping_add(1));
        let mut bad = bytes;
        bad[2] = 121;
        assert!(matches!(decode(&bad), Err(FrameError::BadLength { declared_len: 121, .. })));
    }

    #[test]
    fn rejects_negative_distance_and_count_mismatch() {
        let mut frame = sample_frame();
        frame.nodes[1].distance_mm = -1;
        let err = decode(&encode(&frame).unwrap()).unwrap_err();
        assert!(matches!(err, FrameError::NegativeDistance { node_index: 1, distance_mm: -1, .. }), "{err}");
        let mut bytes = encode(&sample_frame()).unwrap();
        bytes[118] = 1;
        let last = bytes.len() - 1;
        bytes[last] = bytes[last].wrapping_sub(1);
        let err = decode(&bytes).unwrap_err();
        assert!(matches!(err, FrameError::NodeCountMismatch { node_count: 1, declared_len: 146, .. }), "{err}");
        assert!(err.to_string().contains("which needs 133"), "{err}");
    }

    #[test]
    fn encode_refuses_what_does_not_fit() {
        let mut frame = sample_frame();
        frame.pos_3d_mm[2] = INT24_MAX + 1;
        assert_eq!(encode(&frame), Err(EncodeError::Int24OutOfRange { field: "pos_3d_mm", value: INT24_MAX + 1 }));
        let mut frame = sample_frame();
        frame.nodes = vec![NodeRange2::default(); 256];
        assert_eq!(encode(&frame), Err(EncodeError::TooManyNodes { count: 256 }));
        let mut out = vec![1, 2];
        assert!(encode_into(&frame, &mut out).is_err());
        assert_eq!(out, vec![1, 2]);
    }

    #[test]
    fn resyncs_after_garbage_and_reports_it() {
        let frame = encode(&sample_frame()).unwrap();
        let mut stream = b"\x00\x13garbage\x55".to_vec();
        stream.extend_from_slice(&frame);
        stream.extend_from_slice(&frame);
        let events = decode_chunked(&stream, &[1]);
        assert_eq!(events.len(), 3, "{events:?}");
        assert_eq!(
            events[0],
            Err(FrameError::Garbage { stream_offset: 0, skipped: ByteExcerpt::new(b"\x00\x13garbage\x55") })
        );
        assert_eq!(events[1], Ok(sample_frame()));
        assert_eq!(events[2], Ok(sample_frame()));
    }

    #[test]
    fn false_header_in_garbage_does_not_swallow_the_next_frame() {
        let frame = encode(&sample_frame()).unwrap();
        // A false header declaring 133 bytes, then the real frame after 10 bytes.
        let mut stream = vec![0x55, 0x04, 133, 0, 1, 2, 3, 4, 5, 6];
        stream.extend_from_slice(&frame);
        for chunks in [&[1][..], &[7, 3], &[4096]] {
            let events = decode_chunked(&stream, chunks);
            assert!(
                matches!(
                    events[0],
                    Err(FrameError::ChecksumMismatch { next_header_at: Some(10), stream_offset: 0, .. })
                ),
                "{events:?}"
            );
            assert_eq!(events[1], Ok(sample_frame()));
            assert_eq!(events.len(), 2);
        }
    }

    #[test]
    fn cut_frame_followed_by_a_frame() {
        let frame = encode(&sample_frame()).unwrap();
        let mut stream = frame[..60].to_vec();
        stream.extend_from_slice(&frame);
        let events = decode_chunked(&stream, &[13]);
        assert!(matches!(&events[0], Err(FrameError::ChecksumMismatch { next_header_at: Some(60), .. })), "{events:?}");
        assert_eq!(events[1..], [Ok(sample_frame())]);
        assert!(events[0].as_ref().unwrap_err().to_string().contains("probably cut short"));
    }

    #[test]
    fn truncated_at_end_of_input() {
        let frame = encode(&sample_frame()).unwrap();
        let mut stream = frame.clone();
        stream.extend_from_slice(&frame[..40]);
        let events = decode_chunked(&stream, &[64]);
        assert_eq!(events[0], Ok(sample_frame()));
        assert_eq!(
            events[1],
            Err(FrameError::Truncated {
                stream_offset: 146,
                declared_len: Some(146),
                skipped: ByteExcerpt::new(&frame[..40])
            })
        );
        assert_eq!(events.len(), 2);
        let mut decoder = NodeFrameDecoder::new();
        decoder.push(&frame[..40]);
        assert_eq!(decoder.next_frame(), None, "waits for the rest until told the input ended");
    }

    #[test]
    fn impossible_length_skips_only_the_header() {
        let frame = encode(&sample_frame()).unwrap();
        let mut stream = vec![0x55, 0x04, 0x55, 0x04];
        stream.extend_from_slice(&frame);
        let events = decode_chunked(&stream, &[2]);
        assert_eq!(
            events,
            vec![
                Err(FrameError::BadLength {
                    stream_offset: 0,
                    declared_len: 0x0455,
                    skipped: ByteExcerpt::new(&[0x55, 0x04])
                }),
                Err(FrameError::BadLength {
                    stream_offset: 2,
                    declared_len: u16::from_le_bytes([frame[0], frame[1]]),
                    skipped: ByteExcerpt::new(&[0x55, 0x04])
                }),
                Ok(sample_frame()),
            ]
        );
    }

    fn finite() -> impl Strategy<Value = f32> {
        -1.0e6f32..1.0e6f32
    }

    fn node() -> impl Strategy<Value = NodeRange2> {
        (any::<u8>(), any::<u8>(), 0..=INT24_MAX, any::<u8>(), any::<u8>(), any::<u32>()).prop_map(
            |(role, id, distance_mm, fp_rssi_raw, rx_rssi_raw, system_time_ms)| NodeRange2 {
                role: role.into(),
                id,
                distance_mm,
                fp_rssi_raw,
                rx_rssi_raw,
                system_time_ms,
            },
        )
    }

    fn frame() -> impl Strategy<Value = NodeFrame2> {
        let int24 = INT24_MIN..=INT24_MAX;
        (
            (any::<u8>(), any::<u8>(), any::<u32>(), any::<[u8; 3]>(), [int24.clone(), int24.clone(), int24.clone()]),
            ([int24.clone(), int24.clone(), int24], [finite(), finite(), finite()], [finite(), finite(), finite()]),
            (any::<[i16; 3]>(), [finite(), finite(), finite(), finite()], any::<u32>(), any::<u16>()),
            proptest::collection::vec(node(), 0..12),
        )
            .prop_map(
                |(
                    (role, id, system_time_ms, eop_3d_cm, pos_3d_mm),
                    (vel_3d_raw, imu_gyro_3d, imu_acc_3d),
                    (angle_3d_cdeg, quaternion, local_time_ms, voltage_mv),
                    nodes,
                )| NodeFrame2 {
                    role: role.into(),
                    id,
                    system_time_ms,
                    eop_3d_cm,
                    pos_3d_mm,
                    vel_3d_raw,
                    imu_gyro_3d,
                    imu_acc_3d,
                    angle_3d_cdeg,
                    quaternion,
                    local_time_ms,
                    voltage_mv,
                    nodes,
                },
            )
    }

    proptest! {
        #[test]
        fn never_panics_and_accounts_for_every_byte(
            bytes in proptest::collection::vec(any::<u8>(), 0..2000),
            chunks in proptest::collection::vec(1usize..300, 1..8),
        ) {
            let events = decode_chunked(&bytes, &chunks);
            prop_assert_eq!(accounted_len(&events), bytes.len());
            let _ = decode(&bytes);
        }

        #[test]
        fn header_rich_noise_never_panics(
            bytes in proptest::collection::vec(prop_oneof![Just(0x55u8), Just(0x04), Just(120), Just(133), Just(0), any::<u8>()], 0..3000),
            chunks in proptest::collection::vec(1usize..200, 1..8),
        ) {
            let events = decode_chunked(&bytes, &chunks);
            prop_assert_eq!(accounted_len(&events), bytes.len());
        }

        #[test]
        fn encode_decode_round_trip_with_random_chunking(
            frames in proptest::collection::vec(frame(), 1..5),
            // Garbage before each frame, without 0x55 so that it cannot fake a header.
            garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>().prop_filter("no header byte", |b| *b != 0x55), 0..40), 5),
            chunks in proptest::collection::vec(1usize..400, 1..8),
        ) {
            let mut stream = Vec::new();
            for (frame, junk) in frames.iter().zip(&garbage) {
                stream.extend_from_slice(junk);
                stream.extend_from_slice(&encode(frame).unwrap());
            }
            let events = decode_chunked(&stream, &chunks);
            let decoded: Vec<NodeFrame2> = events.iter().filter_map(|e| e.as_ref().ok().cloned()).collect();
            prop_assert_eq!(&decoded, &frames);
            let garbage_runs = events.iter().filter(|e| matches!(e, Err(FrameError::Garbage { .. }))).count();
            prop_assert_eq!(garbage_runs, garbage.iter().take(frames.len()).filter(|g| !g.is_empty()).count());
            prop_assert_eq!(events.len(), decoded.len() + garbage_runs);
            for frame in &frames {
                prop_assert_eq!(&decode(&encode(frame).unwrap()).unwrap(), frame);
            }
        }

        #[test]
        fn a_corrupted_frame_does_not_cost_the_next_one(
            first in frame(),
            second in frame(),
            at in any::<prop::sample::Index>(),
            flip in 1u8..=255,
            chunks in proptest::collection::vec(1usize..400, 1..8),
        ) {
            let mut stream = encode(&first).unwrap();
            let at = at.index(stream.len());
            stream[at] ^= flip;
            stream.extend_from_slice(&encode(&second).unwrap());
            let events = decode_chunked(&stream, &chunks);
            prop_assert_eq!(accounted_len(&events), stream.len());
            prop_assert_eq!(events.last(), Some(&Ok(second)));
        }
    }
}
