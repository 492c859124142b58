//! Append-only output files with a size cap: the event log, the service
//! logs, the recording.
//!
//! `DIR/STEM.EXT` is the file being written. Before a record would take it
//! past [`Rotation::segment_bytes`], it is closed and renamed
//! `DIR/STEM.1.EXT` (the older segments shift up: `.1` becomes `.2`, ...),
//! and a new `STEM.EXT` begins, with the format's header when it has one.
//! Segments beyond [`Rotation::keep`] are deleted, oldest first, and
//! counted. Records are never split between segments, and a file is only
//! ever opened to append: a restarted writer goes on where its predecessor
//! stopped.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// When a file rotates and how many closed segments are kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotation {
    /// Bytes a segment may reach before the next record starts a new one.
    pub segment_bytes: u64,
    /// Closed segments kept beside the one being written; older ones are
    /// deleted (counted). The cap on disk is about `(keep + 1) * segment_bytes`.
    pub keep: usize,
}

impl Rotation {
    /// 64 MiB segments, 15 kept: at most about 1 GiB.
    pub const LARGE: Self = Self { segment_bytes: 64 << 20, keep: 15 };
    /// 8 MiB segments, 3 kept: at most about 32 MiB (a service's log).
    pub const SMALL: Self = Self { segment_bytes: 8 << 20, keep: 3 };

    /// What is wrong with the policy, if anything.
    pub fn check(&self) -> Result<(), String> {
        if self.segment_bytes < 4096 {
            return Err(format!("segment_bytes = {}: give at least 4096", self.segment_bytes));
        }
        if self.keep > 10_000 {
            return Err(format!("keep = {}: give at most 10000 segments", self.keep));
        }
        Ok(())
    }
}

impl Default for Rotation {
    fn default() -> Self {
        Self::LARGE
    }
}

/// `DIR/STEM.N.EXT`, segment `n` of `path` (`n = 0` is `path` itself).
pub fn segment_path(path: &Path, n: usize) -> PathBuf {
    if n == 0 {
        return path.to_path_buf();
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match path.extension() {
        Some(ext) => format!("{stem}.{n}.{}", ext.to_string_lossy()),
        None => format!("{stem}.{n}"),
    };
    path.with_file_name(name)
}

/// The segments of `path` that exist, oldest first (`STEM.K.EXT` ...
/// `STEM.1.EXT`, then `path`): the order to read them in. A gap in the
/// numbering ends the search.
pub fn segments_oldest_first(path: &Path) -> Vec<PathBuf> {
    let mut closed: Vec<PathBuf> = (1..).map(|n| segment_path(path, n)).take_while(|p| p.exists()).collect();
    closed.reverse();
    if path.exists() {
        closed.push(path.to_path_buf());
    }
    closed
}

/// Remove `path` and every closed segment of it (an earlier run's).
pub fn remove_segments(path: &Path) {
    for p in segments_oldest_first(path) {
        let _ = std::fs::remove_file(p);
    }
}

/// What rotation did, for a service's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RotationCounts {
    /// Segments closed.
    pub rotations: u64,
    /// Closed segments deleted for the cap.
    pub segments_deleted: u64,
    /// Their bytes.
    pub bytes_deleted: u64,
}

/// A file written in whole records, rotated by a [`Rotation`].
#[derive(Debug)]
pub struct RotatingFile {
    path: PathBuf,
    file: File,
    len: u64,
    rotation: Rotation,
    header: Vec<u8>,
    counts: RotationCounts,
}

impl RotatingFile {
    /// Open `path` to append (created if missing); a new or empty file
    /// starts with `header` (empty for none), as does every later segment.
    pub fn open(path: &Path, rotation: Rotation, header: &[u8]) -> std::io::Result<Self> {
        rotation.check().map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let mut file = OpenOptions::new().create(true).append(true).open(path)?;
        let mut len = file.metadata()?.len();
        if len == 0 && !header.is_empty() {
            file.write_all(header)?;
            len = header.len() as u64;
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            len,
            rotation,
            header: header.to_vec(),
            counts: RotationCounts::default(),
        })
    }

    /// Whether the file held records before this writer opened it (a restart).
    pub fn held_records(&self) -> bool {
        self.len > self.header.len() as u64
    }

    /// Append one whole record with a single write (so that a writer killed
    /// at any moment leaves whole records, bar the last, in the file),
    /// rotating first if the record would take the segment past its cap.
    pub fn write_record(&mut self, record: &[u8]) -> std::io::Result<()> {
        let held = self.len > self.header.len() as u64;
        if held && self.len + record.len() as u64 > self.rotation.segment_bytes {
            self.rotate()?;
        }
        if let Err(e) = self.file.write_all(record) {
            // Whole records only: what part of this one reached the file is cut off again.
            let _ = self.file.set_len(self.len);
            return Err(e);
        }
        self.len += record.len() as u64;
        Ok(())
    }

    /// Bytes in the segment being written.
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether the segment being written holds nothing, not even a header.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// What rotation did so far.
    pub fn counts(&self) -> RotationCounts {
        self.counts
    }

    fn rotate(&mut self) -> std::io::Result<()> {
        self.file.flush()?;
        let closed = close_segment(&self.path, self.rotation.keep)?;
        self.counts.segments_deleted += closed.segments_deleted;
        self.counts.bytes_deleted += closed.bytes_deleted;
        self.file = OpenOptions::new().create(true).append(true).open(&self.path)?;
        self.len = 0;
        if !self.header.is_empty() {
            self.file.write_all(&self.header)?;
            self.len = self.header.len() as u64;
        }
        self.counts.rotations += 1;
        Ok(())
    }
}

/// Close `path` as a segment: it becomes `STEM.1.EXT` and the older
/// segments shift up, those beyond `keep` deleted (with `keep = 0`, `path`
/// itself is). A missing `path` closes nothing. What was deleted is in the
/// counts (`rotations` is 1 when `path` was closed).
pub fn close_segment(path: &Path, keep: usize) -> std::io::Result<RotationCounts> {
    let mut counts = RotationCounts::default();
    let Ok(meta) = std::fs::metadata(path) else { return Ok(counts) };
    // The oldest beyond the cap go; the others shift up by one.
    let closed = (1..).take_while(|n| segment_path(path, *n).exists()).count();
    for n in (keep.max(1)..=closed).rev() {
        let old = segment_path(path, n);
        let bytes = std::fs::metadata(&old).map(|m| m.len()).unwrap_or(0);
        std::fs::remove_file(&old)?;
        counts.segments_deleted += 1;
        counts.bytes_deleted += bytes;
    }
    for n in (1..keep.max(1).min(closed + 1)).rev() {
        std::fs::rename(segment_path(path, n), segment_path(path, n + 1))?;
    }
    if keep == 0 {
        counts.segments_deleted += 1;
        counts.bytes_deleted += meta.len();
        std::fs::remove_file(path)?;
    } else {
        std::fs::rename(path, segment_path(path, 1))?;
    }
    counts.rotations = 1;
    Ok(counts)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("conemap-rotate-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn segments_are_named_before_the_extension_and_read_oldest_first() {
        assert_eq!(segment_path(Path::new("o/events.log"), 0), PathBuf::from("o/events.log"));
        assert_eq!(segment_path(Path::new("o/events.log"), 3), PathBuf::from("o/events.3.log"));
        assert_eq!(segment_path(Path::new("o/journal"), 2), PathBuf::from("o/journal.2"));
        let dir = scratch("order");
        let path = dir.join("run.rrd");
        let rotation = Rotation { segment_bytes: 4096, keep: 2 };
        let mut f = RotatingFile::open(&path, rotation, b"H\n").unwrap();
        let record = [b'x'; 1000];
        for _ in 0..20 {
            f.write_record(&record).unwrap();
        }
        // Four records a segment: five segments written, two closed kept beside the current one.
        let counts = f.counts();
        assert_eq!(counts.rotations, 4);
        assert_eq!(counts.segments_deleted, 2);
        assert_eq!(counts.bytes_deleted, 2 * 4002);
        let segments = segments_oldest_first(&path);
        assert_eq!(segments, vec![dir.join("run.2.rrd"), dir.join("run.1.rrd"), path.clone()]);
        for s in &segments {
            let bytes = std::fs::read(s).unwrap();
            assert!(bytes.starts_with(b"H\n") && bytes.len() <= 4096, "{}: {} bytes", s.display(), bytes.len());
            assert_eq!((bytes.len() - 2) % 1000, 0, "whole records only");
        }
        remove_segments(&path);
        assert!(segments_oldest_first(&path).is_empty());
    }

    #[test]
    fn a_reopened_file_is_appended_to_never_truncated() {
        let dir = scratch("append");
        let path = dir.join("events.log");
        let rotation = Rotation { segment_bytes: 1 << 20, keep: 1 };
        let mut f = RotatingFile::open(&path, rotation, b"# header\n").unwrap();
        assert!(!f.held_records());
        f.write_record(b"one\n").unwrap();
        drop(f);
        let mut f = RotatingFile::open(&path, rotation, b"# header\n").unwrap();
        assert!(f.held_records());
        f.write_record(b"two\n").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "# header\none\ntwo\n");
    }

    #[test]
    fn a_policy_that_would_rotate_every_record_is_refused() {
        let dir = scratch("policy");
        let err = RotatingFile::open(&dir.join("x.log"), Rotation { segment_bytes: 10, keep: 1 }, b"").unwrap_err();
        assert!(err.to_string().contains("segment_bytes = 10"), "{err}");
    }
}
