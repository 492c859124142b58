//! What a visualiser has recorded, kept beside its recording
//! (`run.rrd.progress`), so that one restarted after a kill can say what
//! its recording misses: per topic, the messages published between the
//! last one the killed visualiser had flushed and the first one the new
//! one took, and the span of sensor time between them.
//!
//! The file is written at most once a second, after the recording was
//! flushed (what it claims is on disk), and at the end. It is a hint, not
//! a journal: a visualiser killed between two writes claims up to a second
//! less than it had flushed, so a gap is never understated.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// What the recording holds, and what earlier restarts left out of it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Progress {
    /// Per topic, the sequence number of the last message flushed to the recording.
    pub last_seq: BTreeMap<String, u64>,
    /// Sensor time of the last message flushed, ns.
    pub last_t_sensor_nanos: Option<u64>,
    /// Per topic, the messages no visualiser took (published while it was down).
    pub missed: BTreeMap<String, u64>,
    /// The spans of sensor time `[from, to]` (ns) that restarts left out;
    /// `from` is `None` where the killed visualiser had flushed nothing.
    pub gaps: Vec<(Option<u64>, u64)>,
}

/// The progress file of the recording at `rrd`.
pub fn path_for(rrd: &Path) -> PathBuf {
    let mut name = rrd.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".progress");
    rrd.with_file_name(name)
}

impl Progress {
    /// The progress a killed visualiser left at `path`; `None` where there
    /// is none (a first start) or it cannot be read (named in the log).
    pub fn read(path: &Path) -> Option<Self> {
        let bytes = std::fs::read(path).ok()?;
        match serde_json::from_slice(&bytes) {
            Ok(p) => Some(p),
            Err(error) => {
                tracing::warn!(path = %path.display(), %error, "the recording's progress file does not parse: what a restart missed is not known");
                None
            }
        }
    }

    /// Write it to `path`, whole or not at all ([`formats::staged::write_atomically`]).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let bytes = serde_json::to_vec(self).map_err(std::io::Error::other)?;
        formats::staged::write_atomically(path, &bytes).map_err(std::io::Error::other)
    }

    /// Messages missed on every topic, together.
    pub fn missed_total(&self) -> u64 {
        self.missed.values().sum()
    }
}

/// What this visualiser has taken, against what a killed one had flushed.
#[derive(Debug, Default)]
pub struct Tracker {
    /// The killed visualiser's progress; `None` on a first start.
    earlier: Option<Progress>,
    /// What this one has taken: first and last sequence number per topic.
    seen: BTreeMap<&'static str, (u64, u64)>,
    first_t_sensor_nanos: Option<u64>,
    last_t_sensor_nanos: Option<u64>,
}

impl Tracker {
    /// A tracker that goes on from `earlier` (a restart) or from nothing.
    pub fn new(earlier: Option<Progress>) -> Self {
        Self { earlier, ..Self::default() }
    }

    /// Whether this visualiser was started again over an earlier one's recording.
    pub fn restarted(&self) -> bool {
        self.earlier.is_some()
    }

    /// One message of `topic` taken.
    pub fn took(&mut self, topic: &'static str, seq: u64, t_sensor_nanos: u64) {
        self.seen.entry(topic).and_modify(|(_, last)| *last = (*last).max(seq)).or_insert((seq, seq));
        // Sensor time 0 is a message without one (an end of stream, a frame origin).
        if t_sensor_nanos > 0 {
            self.first_t_sensor_nanos.get_or_insert(t_sensor_nanos);
            self.last_t_sensor_nanos = Some(self.last_t_sensor_nanos.map_or(t_sensor_nanos, |t| t.max(t_sensor_nanos)));
        }
    }

    /// The progress to write now: earlier restarts' gaps, this one's (the
    /// messages between the killed visualiser's last flushed and this one's
    /// first, per topic), and what this one has taken.
    pub fn progress(&self) -> Progress {
        let mut out = self.earlier.clone().unwrap_or_default();
        if let Some(earlier) = &self.earlier {
            let mut missed_any = false;
            for (topic, (first, _)) in &self.seen {
                // Sequence numbers start at 0: a killed visualiser that flushed
                // nothing of a topic missed every message before this one's first.
                let from = earlier.last_seq.get(*topic).map_or(0, |last| last + 1);
                let missed = first.saturating_sub(from);
                if missed > 0 {
                    *out.missed.entry((*topic).to_string()).or_default() += missed;
                    missed_any = true;
                }
            }
            if missed_any && let Some(to) = self.first_t_sensor_nanos {
                out.gaps.push((earlier.last_t_sensor_nanos, to));
            }
        }
        for (topic, (_, last)) in &self.seen {
            out.last_seq.insert((*topic).to_string(), *last);
        }
        if self.last_t_sensor_nanos.is_some() {
            out.last_t_sensor_nanos = self.last_t_sensor_nanos;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restart_names_what_it_missed_and_when() {
        // The first visualiser flushed ranges 0..=9 and maps 0..=4, up to 1.0 s.
        let mut first = Tracker::new(None);
        for k in 0..10 {
            first.took("ranges", k, 100_000_000 * (k + 1));
        }
        for k in 0..5 {
            first.took("map", k, 200_000_000 * (k + 1));
        }
        let flushed = first.progress();
        assert!(!first.restarted() && flushed.missed.is_empty() && flushed.gaps.is_empty(), "{flushed:?}");
        assert_eq!(flushed.last_t_sensor_nanos, Some(1_000_000_000));
        let dir = std::env::temp_dir().join(format!("vis-progress-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = path_for(&dir.join("run.rrd"));
        assert_eq!(path.file_name().unwrap(), "run.rrd.progress");
        flushed.write(&path).unwrap();

        // Killed; the new one's first range is 15, its first map 8, at 1.6 s.
        let mut second = Tracker::new(Progress::read(&path));
        assert!(second.restarted());
        second.took("ranges", 15, 1_600_000_000);
        second.took("map", 8, 1_600_000_000);
        second.took("ranges", 16, 1_700_000_000);
        let p = second.progress();
        assert_eq!(p.missed, BTreeMap::from([("ranges".to_string(), 5), ("map".to_string(), 3)]));
        assert_eq!((p.missed_total(), p.gaps.clone()), (8, vec![(Some(1_000_000_000), 1_600_000_000)]));
        assert_eq!(p.last_seq["ranges"], 16);

        // Killed before it took anything, the next one misses nothing if nothing was sent.
        let mut quiet = Tracker::new(Some(Progress::default()));
        quiet.took("ranges", 0, 100_000_000);
        assert!(quiet.progress().gaps.is_empty() && quiet.progress().missed_total() == 0);
        std::fs::write(&path, b"not json").unwrap();
        assert_eq!(Progress::read(&path), None, "a bad file is no progress");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
