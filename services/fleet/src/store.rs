//! The fleet map on disk: a snapshot and a journal, so that a fleet
//! service killed at any moment and started again has the map it had.
//!
//! * `journal`: every report taken, before it is applied, as a
//!   little-endian `u32` length and that many bytes of postcard of
//!   `(sequence, report)`, written with one `write` call. A torn last record
//!   (a kill mid-write) is cut off on opening, and counted.
//! * `snapshot`: `MAGIC` then postcard of the map and the sequence number
//!   of the last report it holds, written to a temporary file and renamed
//!   over the last one. Written every [`Store::compact_every`] reports; the
//!   journal then starts over. A kill between the rename and the journal's
//!   truncation leaves records the snapshot already holds: their sequence
//!   numbers say so, and they are skipped.

use std::fs::{File, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::fusion::{FleetMap, FleetOptions};
use crate::report::PassReport;

/// The first bytes of a snapshot file (format version 2: tracks keep
/// their first sighting and the path by them).
pub const MAGIC: &[u8; 8] = b"CMFLEET2";

/// The first bytes of a format version 1 snapshot, still read.
const MAGIC_V1: &[u8; 8] = b"CMFLEET1";

/// Longest journal record accepted, bytes.
const MAX_RECORD_BYTES: u32 = 4 << 20;

#[derive(Debug, Serialize, Deserialize)]
struct Snapshot<M = FleetMap> {
    map: M,
    last_sequence: u64,
}

/// The map and last sequence number of the snapshot `bytes` (from `path`), either version.
/// A fleet store that cannot be opened or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// A file or folder of the store could not be read, made or written.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// The snapshot begins as one and does not decode.
    #[error("{path} is damaged: cannot decode it")]
    Damaged {
        /// The snapshot.
        path: PathBuf,
        /// What did not decode.
        source: postcard::Error,
    },
    /// The file is no fleet snapshot.
    #[error("{path} is not a fleet snapshot (its first bytes are not {MAGIC:?} or {MAGIC_V1:?})")]
    NotASnapshot {
        /// The file.
        path: PathBuf,
    },
    /// A journal record or the snapshot could not be encoded.
    #[error("encoding {what}")]
    Encode {
        /// A journal record, or the snapshot.
        what: &'static str,
        /// Why.
        source: postcard::Error,
    },
    /// The snapshot could not be placed over the old one.
    #[error("writing the fleet snapshot")]
    Write(#[from] formats::staged::AtomicWriteError),
}

/// `what` of `path` failed with the OS's `source`.
fn io<'a>(what: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> StoreError + 'a {
    move |source| StoreError::Io(formats::IoError::at(what, path)(source))
}

fn decode(bytes: &[u8], path: &Path) -> Result<(FleetMap, u64), StoreError> {
    let damaged = |source| StoreError::Damaged { path: path.to_owned(), source };
    if let Some(body) = bytes.strip_prefix(MAGIC.as_slice()) {
        let s: Snapshot = postcard::from_bytes(body).map_err(damaged)?;
        return Ok((s.map, s.last_sequence));
    }
    if let Some(body) = bytes.strip_prefix(MAGIC_V1.as_slice()) {
        let s: Snapshot<crate::fusion::v1::FleetMap> = postcard::from_bytes(body).map_err(damaged)?;
        tracing::info!(path = %path.display(), "a version 1 fleet snapshot: read, and written as version 2 at the next snapshot");
        return Ok((crate::fusion::v1::upgrade(s.map), s.last_sequence));
    }
    Err(StoreError::NotASnapshot { path: path.to_owned() })
}

/// What opening the store found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Recovered {
    /// Whether a snapshot was loaded.
    pub from_snapshot: bool,
    /// Journal records replayed.
    pub replayed: u64,
    /// Journal records skipped, already in the snapshot.
    pub skipped: u64,
    /// Bytes of a torn last record, cut off.
    pub torn_bytes: u64,
}

/// The snapshot and journal of one fleet map.
#[derive(Debug)]
pub struct Store {
    dir: PathBuf,
    journal: File,
    sequence: u64,
    since_snapshot: u64,
    /// Reports between snapshots.
    pub compact_every: u64,
    buffer: Vec<u8>,
}

impl Store {
    /// Open (or create) the store in `dir` and rebuild the map it holds; a
    /// new store starts an empty map with `options`.
    pub fn open(dir: &Path, options: FleetOptions) -> Result<(Self, FleetMap, Recovered), StoreError> {
        std::fs::create_dir_all(dir).map_err(io("creating the fleet store", dir))?;
        let mut recovered = Recovered::default();
        let snapshot_path = dir.join("snapshot");
        let (mut map, mut sequence) = match std::fs::read(&snapshot_path) {
            Ok(bytes) => {
                let decoded = decode(&bytes, &snapshot_path)?;
                recovered.from_snapshot = true;
                decoded
            }
            Err(e) if e.kind() == ErrorKind::NotFound => (FleetMap::new(options), 0),
            Err(e) => return Err(io("reading", &snapshot_path)(e)),
        };
        let journal_path = dir.join("journal");
        let mut bytes = Vec::new();
        match File::open(&journal_path) {
            Ok(mut f) => {
                f.read_to_end(&mut bytes).map_err(io("reading", &journal_path))?;
            }
            Err(e) if e.kind() == ErrorKind::NotFound => {}
            Err(e) => return Err(io("opening", &journal_path)(e)),
        }
        let mut at = 0usize;
        let mut records = 0u64;
        while let Some(len) = bytes.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])) {
            let end = at + 4 + len as usize;
            let record = (len <= MAX_RECORD_BYTES).then(|| bytes.get(at + 4..end)).flatten();
            let Some(Ok((seq, report))) = record.map(postcard::from_bytes::<(u64, PassReport)>) else { break };
            if seq <= sequence {
                recovered.skipped += 1;
            } else {
                // A report the running service refused is refused again, alike.
                let _ = map.apply(&report);
                sequence = seq;
                recovered.replayed += 1;
            }
            records += 1;
            at = end;
        }
        recovered.torn_bytes = (bytes.len() - at) as u64;
        let journal =
            OpenOptions::new().create(true).append(true).open(&journal_path).map_err(io("opening", &journal_path))?;
        if recovered.torn_bytes > 0 {
            journal.set_len(at as u64).map_err(io("cutting the torn tail of", &journal_path))?;
        }
        let store = Self {
            dir: dir.to_path_buf(),
            journal,
            sequence,
            since_snapshot: records,
            compact_every: 10_000,
            buffer: Vec::new(),
        };
        Ok((store, map, recovered))
    }

    /// Journal `report` (before the map takes it).
    pub fn record(&mut self, report: &PassReport) -> Result<(), StoreError> {
        self.sequence += 1;
        self.buffer.clear();
        self.buffer.extend_from_slice(&[0; 4]);
        let body = postcard::to_extend(&(self.sequence, report), std::mem::take(&mut self.buffer))
            .map_err(|source| StoreError::Encode { what: "a journal record", source })?;
        self.buffer = body;
        let len = (self.buffer.len() - 4) as u32;
        self.buffer[..4].copy_from_slice(&len.to_le_bytes());
        self.journal.write_all(&self.buffer).map_err(io("writing", &self.dir.join("journal")))?;
        self.since_snapshot += 1;
        Ok(())
    }

    /// Make what the journal took durable (on disk, not only in the page
    /// cache): before a vehicle is told its pass is kept.
    pub fn sync(&mut self) -> Result<(), StoreError> {
        self.journal.sync_data().map_err(io("syncing", &self.dir.join("journal")))
    }

    /// Whether the journal has grown enough to fold into a snapshot.
    pub fn wants_snapshot(&self) -> bool {
        self.since_snapshot >= self.compact_every
    }

    /// Write `map` (which holds every report recorded so far) as the
    /// snapshot, then start the journal over.
    pub fn snapshot(&mut self, map: &FleetMap) -> Result<(), StoreError> {
        let path = self.dir.join("snapshot");
        let mut bytes = MAGIC.to_vec();
        let snapshot = Snapshot { map: map.clone(), last_sequence: self.sequence };
        bytes = postcard::to_extend(&snapshot, bytes)
            .map_err(|source| StoreError::Encode { what: "the fleet snapshot", source })?;
        formats::staged::write_atomically(&path, &bytes)?;
        self.journal.set_len(0).map_err(io("emptying", &self.dir.join("journal")))?;
        self.since_snapshot = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::ConeReport;

    fn report(vehicle: &str, pass: u64, east: f64) -> PassReport {
        PassReport {
            vehicle: vehicle.into(),
            pass,
            closed: pass % 2 == 1,
            start_unix_nanos: pass,
            end_unix_nanos: pass + 1,
            path: vec![[40.0, -3.0], [40.0, -2.9999]],
            range_limit_m: 50.0,
            cones: vec![ConeReport {
                anchor_id: Some(3),
                lat_deg: 40.00001,
                lon_deg: -3.0 + east * 1e-7,
                cov_m2: [0.01, 0.0, 0.01],
                observations: 9,
            }],
        }
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("conemap-fleet-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_store_opened_again_rebuilds_the_map_from_snapshot_and_journal() -> anyhow::Result<()> {
        let dir = temp("reopen");
        let (mut store, mut map, recovered) = Store::open(&dir, FleetOptions::default())?;
        assert_eq!(recovered, Recovered::default());
        store.compact_every = 5;
        for k in 0..12 {
            let r = report(&format!("v{}", k % 2), k / 2, k as f64);
            store.record(&r)?;
            map.apply(&r)?;
            if store.wants_snapshot() {
                store.snapshot(&map)?;
            }
        }
        drop(store);
        let (_, again, recovered) = Store::open(&dir, FleetOptions::default())?;
        assert!(recovered.from_snapshot);
        assert_eq!(recovered.replayed, 2);
        assert_eq!(again, map);

        // A kill mid-write: a torn record is cut off, and the map is the one before it.
        let mut bytes = std::fs::read(dir.join("journal"))?;
        let whole = bytes.len();
        bytes.extend_from_slice(&[40, 0, 0, 0, 1, 2, 3]);
        std::fs::write(dir.join("journal"), &bytes)?;
        let (_, torn, recovered) = Store::open(&dir, FleetOptions::default())?;
        assert_eq!((recovered.torn_bytes, torn == map), (7, true));
        assert_eq!(std::fs::metadata(dir.join("journal"))?.len() as usize, whole);

        // A kill between the snapshot's rename and the journal's truncation.
        let (mut store, map, _) = Store::open(&dir, FleetOptions::default())?;
        let journal = std::fs::read(dir.join("journal"))?;
        store.snapshot(&map)?;
        std::fs::write(dir.join("journal"), journal)?;
        let (_, again, recovered) = Store::open(&dir, FleetOptions::default())?;
        assert_eq!((recovered.skipped, recovered.replayed), (2, 0));
        assert_eq!(again, map);

        // A snapshot an older conemap wrote (version 1) is read: the same
        // map, its tracks without a path until a pass reports them again.
        let mut old = MAGIC_V1.to_vec();
        old = postcard::to_extend(&Snapshot { map: crate::fusion::v1::of(&map), last_sequence: 99 }, old)?;
        std::fs::write(dir.join("snapshot"), old)?;
        std::fs::write(dir.join("journal"), b"")?;
        let (_, migrated, recovered) = Store::open(&dir, FleetOptions::default())?;
        assert!(recovered.from_snapshot);
        assert_eq!(migrated.cones(), map.cones());
        assert!(
            migrated.tracks().iter().all(|t| t.path_m.is_empty() && t.first_seen_unix_nanos == t.last_seen_unix_nanos)
        );
        assert!(map.tracks().iter().all(|t| !t.path_m.is_empty()), "version 2 keeps the paths");

        std::fs::write(dir.join("snapshot"), b"CMFLEET2garbage")?;
        let e = Store::open(&dir, FleetOptions::default()).expect_err("damaged");
        assert!(format!("{e:#}").contains("damaged"), "{e:#}");
        std::fs::write(dir.join("snapshot"), b"PK\x03\x04")?;
        let e = Store::open(&dir, FleetOptions::default()).expect_err("not a snapshot");
        assert!(format!("{e:#}").contains("not a fleet snapshot"), "{e:#}");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    /// The store the crash test's child writes to.
    const CRASH_DIR_ENV: &str = "CONEMAP_FLEET_STORE_CRASH_DIR";

    /// The reports the crash test records: six of two vehicles.
    fn reports() -> Vec<PassReport> {
        (0..6).map(|k| report(&format!("v{}", k % 2), k / 2, k as f64)).collect()
    }

    #[test]
    #[ignore = "the child the crash test starts: it records two more reports and dies in the snapshot's rename"]
    fn crashing_snapshot() -> anyhow::Result<()> {
        let Some(dir) = std::env::var_os(CRASH_DIR_ENV) else { return Ok(()) };
        let (mut store, mut map, _) = Store::open(Path::new(&dir), FleetOptions::default())?;
        for r in &reports()[4..] {
            store.record(r)?;
            map.apply(r)?;
        }
        store.sync()?;
        store.snapshot(&map)?;
        anyhow::bail!("the snapshot did not crash")
    }

    #[test]
    fn a_store_crashed_between_its_snapshot_write_and_rename_rebuilds_every_report() -> anyhow::Result<()> {
        let dir = temp("crash");
        let mut whole = FleetMap::new(FleetOptions::default());
        let (mut store, mut map, _) = Store::open(&dir, FleetOptions::default())?;
        for (k, r) in reports().iter().enumerate() {
            whole.apply(r)?;
            if k < 4 {
                store.record(r)?;
                map.apply(r)?;
                if k == 1 {
                    store.snapshot(&map)?;
                }
            }
        }
        store.sync()?;
        drop(store);
        formats::staged::crash_child(
            "store::tests::crashing_snapshot",
            "snapshot",
            &[(CRASH_DIR_ENV, dir.as_os_str())],
        )?;
        // The old snapshot (two reports) and the whole journal (four more) hold all six.
        let (_, again, recovered) = Store::open(&dir, FleetOptions::default())?;
        assert!(recovered.from_snapshot);
        assert_eq!((recovered.replayed, recovered.skipped, recovered.torn_bytes), (4, 0, 0));
        assert_eq!(again, whole);
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
