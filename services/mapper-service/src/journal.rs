//! The mapper's journal: every bin it took in, as it arrived, and a mark
//! once its input ended. The map is a pure function of those bins
//! ([`mapper::map::OnlineMap`]), so a mapper killed mid-run and started
//! again replays its journal into the very map it had (the same timeline
//! digest), then goes on where it stopped; one started again after its
//! input had ended writes its outputs and stops.
//!
//! Each record is a little-endian `u32` length and that many bytes of
//! postcard, written with one `write` call and no user-space buffer: a
//! process killed outright loses at most the record it was writing (the
//! page cache keeps the rest; a power cut is another matter: no `fsync`).
//! A torn last record is cut off when the journal is opened again, and
//! counted.

use std::fs::{File, OpenOptions};
use std::io::{BufReader, ErrorKind, Read, Write};
use std::path::{Path, PathBuf};

use ipc_types::DenoisedBin;
use serde::{Deserialize, Serialize};

use crate::MapperServiceError;

/// One journal record, as read back.
#[derive(Debug, Clone, PartialEq, Deserialize)]
enum Record {
    /// A bin as it arrived (before it is moved into the map's frame).
    Bin(Box<DenoisedBin>),
    /// The input's end of stream arrived: nothing follows.
    End,
}

/// [`Record`] as written: the same encoding, borrowing the bin.
#[derive(Debug, Serialize)]
pub enum RecordRef<'a> {
    /// A bin as it arrived (before it is moved into the map's frame).
    Bin(&'a DenoisedBin),
    /// The input's end of stream arrived: nothing follows.
    End,
}

/// Longest record accepted, bytes (a bin is under 1 KiB in postcard).
const MAX_RECORD_BYTES: u32 = 64 * 1024;

/// What an existing journal held.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Recovered {
    /// Bins replayed.
    pub bins: u64,
    /// Whether the end mark was read.
    pub ended: bool,
    /// Bytes of a torn or unreadable tail, cut off.
    pub torn_bytes: u64,
}

/// An open journal, appending.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
    /// The record being written, reused: nothing is allocated per bin.
    buf: Vec<u8>,
    /// Appends that failed (the journal no longer holds every bin).
    pub failed: u64,
    /// Bytes in the file.
    bytes: u64,
}

impl Journal {
    /// Open the journal at `path`, creating it if absent; every bin an
    /// existing one holds is handed to `replay` in order first, and a torn
    /// tail is cut off before anything is appended.
    pub fn open(path: &Path, mut replay: impl FnMut(&DenoisedBin)) -> Result<(Self, Recovered), MapperServiceError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(formats::IoError::at("creating", dir))?;
        }
        let mut recovered = Recovered::default();
        let mut good_bytes = 0u64;
        let total = match File::open(path) {
            Ok(f) => {
                let total = f.metadata().map_err(formats::IoError::at("reading", path))?.len();
                let mut reader = BufReader::new(f);
                let mut buf = Vec::new();
                while let Some(record) = read_record(&mut reader, &mut buf).map_err(|source| {
                    MapperServiceError::JournalRead { path: path.to_path_buf(), byte: good_bytes, source }
                })? {
                    good_bytes += 4 + buf.len() as u64;
                    match record {
                        Record::Bin(bin) => {
                            recovered.bins += 1;
                            replay(&bin);
                        }
                        Record::End => {
                            recovered.ended = true;
                            break;
                        }
                    }
                }
                total
            }
            Err(e) if e.kind() == ErrorKind::NotFound => 0,
            Err(e) => return Err(formats::IoError::at("opening", path)(e).into()),
        };
        recovered.torn_bytes = total - good_bytes;
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(formats::IoError::at("opening to append", path))?;
        if recovered.torn_bytes > 0 {
            tracing::warn!(path = %path.display(), bytes = recovered.torn_bytes, "the journal's torn tail was cut off");
            file.set_len(good_bytes).map_err(formats::IoError::at("cutting the torn tail of", path))?;
        }
        Ok((
            Self { path: path.to_path_buf(), file, buf: Vec::with_capacity(1024), failed: 0, bytes: good_bytes },
            recovered,
        ))
    }

    /// Append `record` (counted in `failed` and logged, not returned, when
    /// it cannot be: the map goes on without the journal).
    pub fn append(&mut self, record: &RecordRef<'_>) {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        buf.extend_from_slice(&[0; 4]);
        let result = postcard::to_extend(record, buf).map_err(std::io::Error::other).and_then(|mut bytes| {
            let len = (bytes.len() - 4) as u32;
            bytes[..4].copy_from_slice(&len.to_le_bytes());
            let written = self.file.write_all(&bytes);
            if written.is_ok() {
                self.bytes += bytes.len() as u64;
            }
            self.buf = bytes;
            written
        });
        if let Err(e) = result {
            self.failed += 1;
            if runtime::worth_logging(self.failed) {
                tracing::error!(path = %self.path.display(), error = %e, failed = self.failed, "journal not written: a restart would not recover this map");
            }
        }
    }
}

impl Journal {
    /// Bytes the journal holds.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Empty the journal (what it held is in a snapshot now); appends go on from its start.
    pub fn clear(&mut self) -> std::io::Result<()> {
        self.file.set_len(0)?;
        self.bytes = 0;
        Ok(())
    }
}

/// The next record, its body left in `buf`; `None` at the end or at a torn
/// or unreadable tail (whose bytes the caller counts).
fn read_record(reader: &mut impl Read, buf: &mut Vec<u8>) -> std::io::Result<Option<Record>> {
    let mut len = [0u8; 4];
    if !read_full(reader, &mut len)? {
        return Ok(None);
    }
    let len = u32::from_le_bytes(len);
    if len > MAX_RECORD_BYTES {
        return Ok(None);
    }
    buf.resize(len as usize, 0);
    if !read_full(reader, buf)? {
        return Ok(None);
    }
    Ok(postcard::from_bytes(buf).ok())
}

/// Fill `buf`; false where the input ends first.
fn read_full(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<bool> {
    match reader.read_exact(buf) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == ErrorKind::UnexpectedEof => Ok(false),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bin(index: u64) -> DenoisedBin {
        let mut b = DenoisedBin::default();
        b.bin.index = index;
        b.bin.header.t_sensor_nanos = index * 100_000_000;
        b.bin.mask[2] = 1;
        b.denoised_m[2] = 3.25 + index as f32;
        b.bin.range_tag_m[2] = [1.5, -2.0];
        b
    }

    fn replayed(path: &Path) -> (Vec<DenoisedBin>, Recovered, Journal) {
        let mut bins = Vec::new();
        let (journal, recovered) = Journal::open(path, |b| bins.push(*b)).unwrap();
        (bins, recovered, journal)
    }

    #[test]
    fn bins_come_back_in_order_and_a_torn_tail_is_cut_off() {
        let dir = std::env::temp_dir().join(format!("conemap-journal-{}", std::process::id()));
        let path = dir.join("state/mapper.journal");
        let _ = std::fs::remove_dir_all(&dir);
        let (bins, recovered, mut journal) = replayed(&path);
        assert!(bins.is_empty());
        assert_eq!(recovered, Recovered::default());
        for i in 0..3 {
            journal.append(&RecordRef::Bin(&bin(i)));
        }
        drop(journal);
        // A process killed in the middle of a write: half a record.
        let whole = std::fs::metadata(&path).unwrap().len();
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(&600u32.to_le_bytes()).unwrap();
        f.write_all(&[7u8; 100]).unwrap();
        drop(f);

        let (bins, recovered, mut journal) = replayed(&path);
        assert_eq!(bins, vec![bin(0), bin(1), bin(2)]);
        assert_eq!(recovered, Recovered { bins: 3, ended: false, torn_bytes: 104 });
        assert_eq!(std::fs::metadata(&path).unwrap().len(), whole, "the torn tail was cut");
        journal.append(&RecordRef::Bin(&bin(3)));
        journal.append(&RecordRef::End);
        journal.append(&RecordRef::Bin(&bin(99)));
        drop(journal);

        let (bins, recovered, _) = replayed(&path);
        assert_eq!(bins.len(), 4, "nothing after the end mark is replayed");
        assert_eq!(bins[3], bin(3));
        assert!(recovered.ended);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_length_beyond_any_record_is_a_torn_tail_not_an_allocation() {
        let dir = std::env::temp_dir().join(format!("conemap-journal-huge-{}", std::process::id()));
        let path = dir.join("j");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(&path, u32::MAX.to_le_bytes()).unwrap();
        let (bins, recovered, _) = replayed(&path);
        assert!(bins.is_empty());
        assert_eq!(recovered.torn_bytes, 4);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
