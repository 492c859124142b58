//! The vehicle's pass counter and the closed passes the fleet has not
//! acknowledged yet, in one JSON file replaced atomically on each change:
//! a bridge started again (the next drive, a restart after a crash) goes on
//! counting where it stopped and sends what is still owed.

use std::path::{Path, PathBuf};

use fleet::report::PassReport;
use serde::{Deserialize, Serialize};

/// The most closed passes kept unacknowledged; past it the oldest is let
/// go and counted (`dropped`): a vehicle off the network for a week still
/// sends its newest maps, and its disk does not fill.
pub const MAX_UNACKED: usize = 1000;

/// What is on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct State {
    vehicle: String,
    next_pass: u64,
    dropped: u64,
    unacked: Vec<PassReport>,
}

/// An outbox that cannot be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutboxError {
    /// The file, or its folder, could not be read, made or written.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// The file is not an outbox.
    #[error("{path} is not a fleet-bridge outbox")]
    NotAnOutbox {
        /// The file.
        path: PathBuf,
        /// What did not parse.
        source: serde_json::Error,
    },
    /// The file is another vehicle's outbox.
    #[error("{path} is vehicle {found:?}'s outbox, not {vehicle:?}'s: give each vehicle its own state file")]
    OtherVehicle {
        /// The file.
        path: PathBuf,
        /// The vehicle it belongs to.
        found: String,
        /// The vehicle that opened it.
        vehicle: String,
    },
    /// The state could not be encoded.
    #[error("encoding the outbox")]
    Encode(#[source] serde_json::Error),
    /// The state could not be placed over the file.
    #[error("writing the outbox")]
    Write(#[from] formats::staged::AtomicWriteError),
}

/// The outbox.
#[derive(Debug)]
pub struct Outbox {
    path: PathBuf,
    state: State,
}

impl Outbox {
    /// Open `path` for `vehicle`, or start one there if it does not exist.
    /// A file that is not an outbox, or is another vehicle's, is an error
    /// naming it (never overwritten: it may hold passes owed to the fleet).
    pub fn open(path: &Path, vehicle: &str) -> Result<Self, OutboxError> {
        let state = match std::fs::read(path) {
            Ok(bytes) => {
                let state: State = serde_json::from_slice(&bytes)
                    .map_err(|source| OutboxError::NotAnOutbox { path: path.to_owned(), source })?;
                if state.vehicle != vehicle {
                    return Err(OutboxError::OtherVehicle {
                        path: path.to_owned(),
                        found: state.vehicle,
                        vehicle: vehicle.to_string(),
                    });
                }
                state
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                State { vehicle: vehicle.to_string(), next_pass: 0, dropped: 0, unacked: Vec::new() }
            }
            Err(e) => return Err(formats::IoError::at("reading", path)(e).into()),
        };
        Ok(Self { path: path.to_path_buf(), state })
    }

    /// The number of the pass under way.
    pub fn next_pass(&self) -> u64 {
        self.state.next_pass
    }

    /// Closed passes not yet acknowledged, oldest first.
    pub fn unacked(&self) -> &[PassReport] {
        &self.state.unacked
    }

    /// Closed passes let go unacknowledged ([`MAX_UNACKED`]).
    pub fn dropped(&self) -> u64 {
        self.state.dropped
    }

    /// Keep a closed pass until it is acknowledged; the next pass counts on from it.
    pub fn close_pass(&mut self, report: PassReport) -> Result<(), OutboxError> {
        self.state.next_pass = self.state.next_pass.max(report.pass + 1);
        self.state.unacked.push(report);
        if self.state.unacked.len() > MAX_UNACKED {
            let excess = self.state.unacked.len() - MAX_UNACKED;
            self.state.unacked.drain(..excess);
            self.state.dropped += excess as u64;
            tracing::warn!(excess, "the outbox is full: its oldest closed passes are let go unacknowledged");
        }
        self.save()
    }

    /// The fleet kept every closed pass up to `pass`: forget them. Returns how many.
    pub fn acknowledge(&mut self, pass: u64) -> Result<usize, OutboxError> {
        let before = self.state.unacked.len();
        self.state.unacked.retain(|r| r.pass > pass);
        let gone = before - self.state.unacked.len();
        if gone > 0 {
            self.save()?;
        }
        Ok(gone)
    }

    /// Write the state beside its file, then rename it over: a crash leaves
    /// the old state or the new, never half of one.
    fn save(&self) -> Result<(), OutboxError> {
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(formats::IoError::at("creating", dir))?;
        }
        let bytes = serde_json::to_vec(&self.state).map_err(OutboxError::Encode)?;
        Ok(formats::staged::write_atomically(&self.path, &bytes)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed(pass: u64) -> PassReport {
        PassReport {
            vehicle: "van-1".into(),
            pass,
            closed: true,
            start_unix_nanos: 1,
            end_unix_nanos: 2,
            path: vec![[48.0, 11.0]],
            range_limit_m: 40.0,
            cones: Vec::new(),
        }
    }

    #[test]
    fn passes_owed_and_the_counter_survive_a_reopen_until_acknowledged() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-outbox-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("van-1.json");
        let mut o = Outbox::open(&path, "van-1")?;
        assert_eq!(o.next_pass(), 0);
        o.close_pass(closed(0))?;
        o.close_pass(closed(1))?;
        let mut o = Outbox::open(&path, "van-1")?;
        assert_eq!((o.next_pass(), o.unacked().len()), (2, 2));
        assert_eq!(o.acknowledge(0)?, 1);
        let o2 = Outbox::open(&path, "van-1")?;
        assert_eq!(o2.unacked().iter().map(|r| r.pass).collect::<Vec<_>>(), [1]);
        let err = Outbox::open(&path, "van-2").unwrap_err().to_string();
        assert!(err.contains("van-1") && err.contains("van-2"), "{err}");
        std::fs::write(&path, b"{ not json")?;
        assert!(Outbox::open(&path, "van-1").unwrap_err().to_string().contains("not a fleet-bridge outbox"));
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn a_full_outbox_lets_the_oldest_go_and_counts_them() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-outbox-full-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut o = Outbox::open(&dir.join("o.json"), "van-1")?;
        for p in 0..(MAX_UNACKED as u64 + 3) {
            o.close_pass(closed(p))?;
        }
        assert_eq!(o.dropped(), 3);
        assert_eq!(o.unacked().first().map(|r| r.pass), Some(3));
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    /// The outbox the crash test's child writes to.
    const CRASH_DIR_ENV: &str = "CONEMAP_OUTBOX_CRASH_DIR";

    #[test]
    #[ignore = "the child the crash test starts: it closes pass 1 and dies before the outbox's rename"]
    fn crashing_writer() -> anyhow::Result<()> {
        let Some(dir) = std::env::var_os(CRASH_DIR_ENV) else { return Ok(()) };
        let mut o = Outbox::open(&PathBuf::from(dir).join("van-1.json"), "van-1")?;
        o.close_pass(closed(1))?;
        anyhow::bail!("the write of pass 1 did not crash")
    }

    #[test]
    fn an_outbox_crashed_between_write_and_rename_reopens_as_it_was() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-outbox-crash-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("van-1.json");
        Outbox::open(&path, "van-1")?.close_pass(closed(0))?;
        formats::staged::crash_child(
            "outbox::tests::crashing_writer",
            "van-1.json",
            &[(CRASH_DIR_ENV, dir.as_os_str())],
        )?;
        // The pass closed before the crash is still owed, the one being written is not, and the counter goes on.
        let mut o = Outbox::open(&path, "van-1")?;
        assert_eq!(o.unacked().iter().map(|r| r.pass).collect::<Vec<_>>(), [0]);
        assert_eq!(o.next_pass(), 1);
        o.close_pass(closed(1))?;
        assert_eq!(Outbox::open(&path, "van-1")?.unacked().len(), 2);
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
