//! The mapper's snapshot: its whole state after the last bin its journal
//! held, written when the journal reaches its cap, so that the journal can
//! start over empty. A mapper started again loads the snapshot, then
//! replays the journal's bins that close after it: the map it had, to the
//! bit, however long the drive, from a journal of bounded size and a
//! replay of bounded time.
//!
//! The file is `MAGIC` then postcard, written to a temporary file and
//! renamed over the last one, so a kill at any moment leaves the old
//! snapshot or the new one whole. A crash between the rename and the
//! journal's truncation leaves bins in the journal that the snapshot
//! already holds: they close no later than the snapshot's `last_close`
//! and are skipped.

use std::path::{Path, PathBuf};

use ipc_types::FrameOrigin;
use serde::{Deserialize, Serialize};

use crate::MapperServiceError;
use mapper::map::MapSnapshot;

/// The first bytes of a snapshot file (format version 2: the passes let go kept as priors).
pub const MAGIC: &[u8; 8] = b"CMSNAP2\n";

/// Everything the mapper rebuilds from its journal, saved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSnapshot {
    /// The map.
    pub map: MapSnapshot,
    /// The timeline digest so far.
    pub digest: u64,
    /// Bins mapped.
    pub mapped: u64,
    /// The last bin index taken in.
    pub last_index: Option<u64>,
    /// Bins that never arrived.
    pub bins_missing: u64,
    /// Of those, sent before this map's first bin.
    pub bins_before_join: u64,
    /// Bins the binner skipped and said so.
    pub bins_skipped: u64,
    /// The map's frame.
    pub origin: Option<FrameOrigin>,
    /// Bins moved into the map's frame.
    pub bins_reframed: u64,
    /// The close of the last bin in the snapshot, sensor ns.
    pub last_close: u64,
}

/// Where the snapshot of the journal at `journal` lives: beside it.
pub fn path_for(journal: &Path) -> PathBuf {
    journal.with_extension("snapshot")
}

/// Write `snapshot` to `path` (whole or not at all); its size in bytes.
pub fn save(path: &Path, snapshot: &TaskSnapshot) -> Result<u64, MapperServiceError> {
    let mut bytes = MAGIC.to_vec();
    bytes = postcard::to_extend(snapshot, bytes).map_err(MapperServiceError::SnapshotEncode)?;
    formats::staged::write_atomically(path, &bytes)?;
    Ok(bytes.len() as u64)
}

/// The snapshot at `path`, `None` if there is none; one that cannot be read
/// is an error naming the file (the journal alone no longer holds the map).
pub fn load(path: &Path) -> Result<Option<TaskSnapshot>, MapperServiceError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(formats::IoError::at("reading the mapper snapshot", path)(e).into()),
    };
    let body =
        bytes.strip_prefix(MAGIC.as_slice()).ok_or_else(|| MapperServiceError::NotASnapshot { path: path.into() })?;
    postcard::from_bytes(body)
        .map(Some)
        .map_err(|source| MapperServiceError::SnapshotDecode { path: path.into(), source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mapper::map::{Heights, OnlineMap};

    #[test]
    fn a_snapshot_reads_back_and_a_damaged_one_is_named() {
        let dir = std::env::temp_dir().join(format!("conemap-snapshot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = path_for(&dir.join("mapper.journal"));
        assert!(load(&path).unwrap().is_none());
        let s = TaskSnapshot {
            map: OnlineMap::new(mapper::SolverOptions::default(), Heights::default()).snapshot(),
            digest: 7,
            mapped: 3,
            last_index: Some(2),
            bins_missing: 0,
            bins_before_join: 0,
            bins_skipped: 1,
            origin: Some(FrameOrigin { lat_deg: 48.0, lon_deg: 11.0 }),
            bins_reframed: 0,
            last_close: 300_000_000,
        };
        assert!(save(&path, &s).unwrap() > MAGIC.len() as u64);
        assert_eq!(load(&path).unwrap(), Some(s));
        std::fs::write(&path, [MAGIC.as_slice(), b"\xff\xff"].concat()).unwrap();
        let e = formats::Chain(&load(&path).unwrap_err()).to_string();
        assert!(e.contains("does not decode") && e.contains("mapper.snapshot"), "{e}");
        std::fs::write(&path, b"hello").unwrap();
        assert!(formats::Chain(&load(&path).unwrap_err()).to_string().contains("not a mapper snapshot"));
        // An older format's snapshot is refused by its first bytes, not misread.
        std::fs::write(&path, b"CMSNAP1\n\x00\x00").unwrap();
        assert!(formats::Chain(&load(&path).unwrap_err()).to_string().contains("not a mapper snapshot"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The snapshot the crash test's child writes over.
    const CRASH_PATH_ENV: &str = "CONEMAP_MAPPER_SNAPSHOT_CRASH_PATH";

    fn snapshot(mapped: u64) -> TaskSnapshot {
        TaskSnapshot {
            map: OnlineMap::new(mapper::SolverOptions::default(), Heights::default()).snapshot(),
            digest: mapped * 31,
            mapped,
            last_index: Some(mapped),
            bins_missing: 0,
            bins_before_join: 0,
            bins_skipped: 0,
            origin: Some(FrameOrigin { lat_deg: 48.0, lon_deg: 11.0 }),
            bins_reframed: 0,
            last_close: mapped * 100_000_000,
        }
    }

    #[test]
    #[ignore = "the child the crash test starts: it dies in the rename of a newer snapshot"]
    fn crashing_save() {
        let Some(path) = std::env::var_os(CRASH_PATH_ENV) else { return };
        let _ = save(std::path::Path::new(&path), &snapshot(20));
        panic!("the save did not crash");
    }

    #[test]
    fn a_snapshot_crashed_between_write_and_rename_leaves_the_one_before_whole() {
        // The compaction writes the snapshot, then empties the journal: a crash in the
        // write leaves the old snapshot and the whole journal, which rebuild the map.
        let dir = std::env::temp_dir().join(format!("conemap-snapshot-crash-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = path_for(&dir.join("mapper.journal"));
        save(&path, &snapshot(10)).unwrap();
        formats::staged::crash_child(
            "snapshot::tests::crashing_save",
            "mapper.snapshot",
            &[(CRASH_PATH_ENV, path.as_os_str())],
        )
        .unwrap();
        assert_eq!(load(&path).unwrap(), Some(snapshot(10)));
        save(&path, &snapshot(30)).unwrap();
        assert_eq!(load(&path).unwrap(), Some(snapshot(30)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
