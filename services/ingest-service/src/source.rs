//! Where events come from: the field simulator or a recorded log (paced
//! in sensor time), or live serial devices (see [`crate::serial`]).

use std::path::{Path, PathBuf};

use formats::eventlog::{self, Event};

/// A source of timed events read ahead of time.
#[derive(Debug)]
pub struct Replay {
    events: std::vec::IntoIter<Event>,
    /// Lines that did not parse, with the line and what was wrong.
    pub malformed: Vec<eventlog::ParseError>,
}

/// A source that could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The log could not be read.
    #[error("event log {path}: {source}")]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The log does not start with the format header.
    #[error("event log {path}: the first line is `{first}`, not `{}`", eventlog::HEADER)]
    NotALog {
        /// File.
        path: PathBuf,
        /// What the first line is.
        first: String,
    },
    /// The simulator preset is invalid.
    #[cfg(feature = "sim")]
    #[error("field simulator: {0}")]
    Preset(#[from] sim_feeder::preset::PresetError),
    /// The source is the simulator, and this build has none.
    #[cfg(not(feature = "sim"))]
    #[error(
        "the source is the field simulator, but this ingest build has none (built without the `sim` feature): configure a serial or log source"
    )]
    NoSimulator,
}

impl Replay {
    /// `duration_s` seconds of the built-in field drive under `seed`.
    #[cfg(feature = "sim")]
    pub fn simulated(seed: u64, duration_s: f64) -> Result<Self, SourceError> {
        let preset = sim_feeder::preset::FieldPreset::builtin()?;
        let events = sim_feeder::field::simulate(&preset, seed, duration_s);
        Ok(Self { events: events.into_iter(), malformed: Vec::new() })
    }

    /// The simulator is not in this build: always [`SourceError::NoSimulator`].
    #[cfg(not(feature = "sim"))]
    pub fn simulated(_seed: u64, _duration_s: f64) -> Result<Self, SourceError> {
        Err(SourceError::NoSimulator)
    }

    /// The whole drive of the randomised site `layout` under `seed` (see `sim_feeder::sites`).
    #[cfg(feature = "sim")]
    pub fn site(layout: u64, seed: u64) -> Result<Self, SourceError> {
        let preset = sim_feeder::preset::FieldPreset::builtin()?;
        let events = sim_feeder::sites::draw(layout, &preset).simulate(seed);
        Ok(Self { events: events.into_iter(), malformed: Vec::new() })
    }

    /// The simulator is not in this build: always [`SourceError::NoSimulator`].
    #[cfg(not(feature = "sim"))]
    pub fn site(_layout: u64, _seed: u64) -> Result<Self, SourceError> {
        Err(SourceError::NoSimulator)
    }

    /// Every event of the log at `path`. Lines that do not parse are kept in
    /// [`Self::malformed`] (the rest of the log still plays).
    pub fn log(path: &Path) -> Result<Self, SourceError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| SourceError::Read { path: path.to_path_buf(), source })?;
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, first)) if first.trim() == eventlog::HEADER => {}
            other => {
                return Err(SourceError::NotALog {
                    path: path.to_path_buf(),
                    first: other.map(|(_, l)| l.chars().take(80).collect()).unwrap_or_default(),
                });
            }
        }
        let mut events = Vec::new();
        let mut malformed = Vec::new();
        for (i, line) in lines {
            match eventlog::parse_line(i + 1, line) {
                Ok(Some(e)) => events.push(e),
                Ok(None) => {}
                Err(e) => malformed.push(e),
            }
        }
        Ok(Self { events: events.into_iter(), malformed })
    }
}

impl Iterator for Replay {
    type Item = Event;

    fn next(&mut self) -> Option<Event> {
        self.events.next()
    }
}

/// Sensor time of an event, if it has one.
pub fn event_time(event: &Event) -> Option<u64> {
    match event {
        Event::Pose { t_nanos, .. } | Event::Range { t_nanos, .. } => Some(*t_nanos),
        Event::Origin { .. } | Event::Anchor { .. } => None,
    }
}
