//! Where events come from: the field simulator or a recorded log (paced
//! in sensor time), or live serial devices (see [`crate::serial`]).

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use formats::eventlog::{self, Event};

/// A source of timed events: simulated ahead of time, or a recorded log
/// read line by line (never the whole file in memory; a line is at most
/// [`MAX_LINE_BYTES`]).
#[derive(Debug)]
pub struct Replay {
    events: Events,
    /// Lines that did not parse, with the line and what was wrong, since
    /// [`Self::take_malformed`] last took them.
    malformed: Vec<eventlog::ParseError>,
}

#[derive(Debug)]
enum Events {
    /// Made by the simulator (absent from builds without it).
    #[cfg_attr(not(feature = "sim"), allow(dead_code))]
    Made(Made),
    Log {
        reader: LogReader,
        line_no: usize,
        buf: Vec<u8>,
        path: PathBuf,
    },
}

/// The simulator's events as it makes them.
struct Made(Box<dyn Iterator<Item = Event> + Send>);

impl std::fmt::Debug for Made {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Made")
    }
}

/// A log's bytes, from a file or any other reader.
struct LogReader(Box<dyn BufRead + Send>);

impl std::fmt::Debug for LogReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LogReader")
    }
}

/// The longest line a log may hold: a recorded line is under 100 bytes, its
/// `# conemap-run` line a few kB (an antenna height per cone: a route's 180
/// cones take 5 kB, the mapper's most, 256, 7 kB); a longer one is refused
/// (named by its number) and skipped to its end.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// The next line of `reader` into `buf` (without its end), at most
/// [`MAX_LINE_BYTES`]; `Ok(None)` at the end; `Ok(Some(false))` for a line
/// that was longer (skipped to its end).
fn next_line(reader: &mut dyn BufRead, buf: &mut Vec<u8>) -> std::io::Result<Option<bool>> {
    buf.clear();
    let n = (&mut *reader).take(MAX_LINE_BYTES as u64 + 1).read_until(b'\n', buf)?;
    if n == 0 {
        return Ok(None);
    }
    if buf.last() == Some(&b'\n') {
        buf.pop();
        if buf.last() == Some(&b'\r') {
            buf.pop();
        }
        return Ok(Some(buf.len() <= MAX_LINE_BYTES));
    }
    if buf.len() <= MAX_LINE_BYTES {
        // The last line, without an end.
        return Ok(Some(true));
    }
    // Too long: skip to the end of the line a chunk at a time.
    loop {
        let chunk = reader.fill_buf()?;
        if chunk.is_empty() {
            return Ok(Some(false));
        }
        match chunk.iter().position(|b| *b == b'\n') {
            Some(at) => {
                reader.consume(at + 1);
                return Ok(Some(false));
            }
            None => {
                let len = chunk.len();
                reader.consume(len);
            }
        }
    }
}

/// What route to drive ([`Replay::route`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteSpec {
    /// The first zone's layout id.
    pub first_layout: u64,
    /// Work zones.
    pub zones: usize,
    /// Seconds of driving.
    pub duration_s: f64,
    /// Share of the zones with a cone moved between passes.
    pub moved_share: f64,
    /// The radios of this layout's zone only (the others off): the zone
    /// alone, passed as the route passes it
    /// (`sim_feeder::route::Route::stream_alone`).
    pub alone: Option<u64>,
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
    /// A cone to move that the site lacks.
    #[cfg(feature = "sim")]
    #[error("simulated site: {0}")]
    Site(String),
    /// A route the simulator cannot draw.
    #[cfg(feature = "sim")]
    #[error("simulated route: {0}")]
    Route(#[from] sim_feeder::route::RouteError),
    /// The source is the simulator, and this build has none.
    #[cfg(not(feature = "sim"))]
    #[error(
        "the source is the field simulator, but this ingest build has none (built without the `sim` feature): configure a serial or log source"
    )]
    NoSimulator,
}

impl Replay {
    /// `duration_s` seconds of the built-in field drive under `seed`, made
    /// as it plays (`sim_feeder::field::stream`: a drive of days holds no
    /// more memory than a minute's).
    #[cfg(feature = "sim")]
    pub fn simulated(seed: u64, duration_s: f64) -> Result<Self, SourceError> {
        let preset = sim_feeder::preset::FieldPreset::builtin()?;
        let events = sim_feeder::field::stream(&preset, seed, duration_s);
        Ok(Self { events: Events::Made(Made(Box::new(events))), malformed: Vec::new() })
    }

    /// The simulator is not in this build: always [`SourceError::NoSimulator`].
    #[cfg(not(feature = "sim"))]
    pub fn simulated(_seed: u64, _duration_s: f64) -> Result<Self, SourceError> {
        Err(SourceError::NoSimulator)
    }

    /// The whole drive of the randomised site `layout` under `seed` (see `sim_feeder::sites`).
    #[cfg(feature = "sim")]
    pub fn site(
        layout: u64,
        seed: u64,
        moved: &[(u32, [f64; 2])],
        pass_speed_mps: Option<f64>,
    ) -> Result<Self, SourceError> {
        let preset = sim_feeder::preset::FieldPreset::builtin()?;
        let drawn = match pass_speed_mps {
            Some(v) => sim_feeder::sites::draw_at_speed(layout, v, &preset),
            None => sim_feeder::sites::draw(layout, &preset),
        };
        let drive = drawn.with_moved(moved).map_err(SourceError::Site)?;
        let events = drive.simulate(seed);
        Ok(Self { events: Events::Made(Made(Box::new(events.into_iter()))), malformed: Vec::new() })
    }

    /// The route of `spec` under `seed`, made as it plays (see `sim_feeder::route`).
    #[cfg(feature = "sim")]
    pub fn route(spec: RouteSpec, seed: u64) -> Result<Self, SourceError> {
        let preset = sim_feeder::preset::FieldPreset::builtin()?;
        let config = sim_feeder::route::RouteConfig {
            zones: spec.zones,
            first_layout: spec.first_layout,
            duration_s: spec.duration_s,
            moved_share: spec.moved_share,
        };
        let route = sim_feeder::route::Route::draw(&config, &preset)?;
        let stream = match spec.alone {
            Some(layout) => route.stream_alone(seed, layout)?,
            None => route.stream(seed),
        };
        Ok(Self { events: Events::Made(Made(Box::new(stream))), malformed: Vec::new() })
    }

    /// The simulator is not in this build: always [`SourceError::NoSimulator`].
    #[cfg(not(feature = "sim"))]
    pub fn route(_spec: RouteSpec, _seed: u64) -> Result<Self, SourceError> {
        Err(SourceError::NoSimulator)
    }

    /// The simulator is not in this build: always [`SourceError::NoSimulator`].
    #[cfg(not(feature = "sim"))]
    pub fn site(
        _layout: u64,
        _seed: u64,
        _moved: &[(u32, [f64; 2])],
        _pass_speed_mps: Option<f64>,
    ) -> Result<Self, SourceError> {
        Err(SourceError::NoSimulator)
    }

    /// The log at `path`, read as it plays: its first line must be the
    /// format's header. Lines that do not parse (a bad field, bytes that are
    /// not UTF-8, a line over [`MAX_LINE_BYTES`]) are kept for
    /// [`Self::take_malformed`] and skipped; the rest of the log still plays.
    ///
    /// A log that rotated (`events.2.log`, `events.1.log` beside
    /// `events.log`) is read whole, its oldest segment first; each
    /// segment's header is a comment to the segments before it.
    pub fn log(path: &Path) -> Result<Self, SourceError> {
        let open = |p: &Path| File::open(p).map_err(|source| SourceError::Read { path: p.to_path_buf(), source });
        let mut segments = runtime::rotate::segments_oldest_first(path);
        if segments.is_empty() {
            segments.push(path.to_path_buf());
        }
        let mut reader: Box<dyn Read + Send> = Box::new(std::io::empty());
        for segment in &segments {
            reader = Box::new(reader.chain(open(segment)?));
        }
        Self::from_reader(BufReader::new(reader), path)
    }

    /// As [`Self::log`], from any reader (`name` labels it in errors).
    pub fn from_reader(reader: impl BufRead + Send + 'static, name: &Path) -> Result<Self, SourceError> {
        let path = name;
        let read_err = |source| SourceError::Read { path: path.to_path_buf(), source };
        let mut reader = LogReader(Box::new(reader));
        let mut buf = Vec::new();
        let first = next_line(&mut reader.0, &mut buf).map_err(read_err)?;
        let text = String::from_utf8_lossy(&buf);
        if first != Some(true) || text.trim() != eventlog::HEADER {
            return Err(SourceError::NotALog { path: path.to_path_buf(), first: text.chars().take(80).collect() });
        }
        let events = Events::Log { reader, line_no: 1, buf, path: path.to_path_buf() };
        Ok(Self { events, malformed: Vec::new() })
    }

    /// The malformed lines met since the last call.
    pub fn take_malformed(&mut self) -> Vec<eventlog::ParseError> {
        std::mem::take(&mut self.malformed)
    }
}

impl Iterator for Replay {
    type Item = Event;

    fn next(&mut self) -> Option<Event> {
        match &mut self.events {
            Events::Made(events) => events.0.next(),
            Events::Log { reader, line_no, buf, path } => loop {
                *line_no += 1;
                let bad = |problem: String, text: &[u8]| eventlog::ParseError {
                    line: *line_no,
                    text: String::from_utf8_lossy(&text[..text.len().min(80)]).into_owned(),
                    problem,
                };
                match next_line(&mut reader.0, buf) {
                    Ok(None) => return None,
                    Err(e) => {
                        // A read error ends the log where it is, and says so.
                        self.malformed.push(bad(format!("reading {}: {e}; the log ends here", path.display()), b""));
                        return None;
                    }
                    Ok(Some(false)) => self.malformed.push(bad(format!("longer than {MAX_LINE_BYTES} bytes"), buf)),
                    Ok(Some(true)) => match std::str::from_utf8(buf) {
                        Err(e) => self.malformed.push(bad(format!("not UTF-8 ({e})"), buf)),
                        Ok(text) => match eventlog::parse_line(*line_no, text) {
                            Ok(Some(e)) => return Some(e),
                            Ok(None) => {}
                            Err(e) => self.malformed.push(e),
                        },
                    },
                }
            },
        }
    }
}

/// Sensor time of an event, if it has one.
pub fn event_time(event: &Event) -> Option<u64> {
    match event {
        Event::Pose { t_nanos, .. } | Event::Range { t_nanos, .. } => Some(*t_nanos),
        Event::Origin { .. } | Event::Anchor { .. } => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_plays_past_bytes_that_are_not_utf8_and_an_endless_line() {
        let path = std::env::temp_dir().join(format!("conemap-replay-{}.log", std::process::id()));
        let mut bytes = format!("{}\nrange,1,7,3.5,0,0\n", eventlog::HEADER).into_bytes();
        bytes.extend_from_slice(b"range,2,7,\xff\xfe,0,0\n");
        bytes.extend(std::iter::repeat_n(b'x', 100 * MAX_LINE_BYTES));
        bytes.extend_from_slice(b"\nrange,3,7,4.5,0,0");
        std::fs::write(&path, bytes).unwrap();
        let mut replay = Replay::log(&path).unwrap();
        let events: Vec<Event> = replay.by_ref().collect();
        assert_eq!(events.len(), 2, "the lines around the bad ones play: {events:?}");
        let bad = replay.take_malformed();
        assert_eq!(bad.iter().map(|b| b.line).collect::<Vec<_>>(), [3, 4]);
        assert!(bad[0].problem.contains("UTF-8") && bad[1].problem.contains("longer than"), "{bad:?}");
        assert!(bad[1].text.len() <= 80, "a bad line is quoted, not copied");
        std::fs::write(&path, "not a log\n").unwrap();
        assert!(matches!(Replay::log(&path), Err(SourceError::NotALog { .. })));
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_rotated_log_plays_whole_oldest_segment_first() {
        use runtime::rotate::{RotatingFile, Rotation};
        let dir = std::env::temp_dir().join(format!("conemap-replay-rotated-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("events.log");
        let header = format!("{}\n", eventlog::HEADER);
        let rotation = Rotation { segment_bytes: 4096, keep: 100 };
        let mut log = RotatingFile::open(&path, rotation, header.as_bytes()).unwrap();
        let events: Vec<Event> =
            (0..1000).map(|i| Event::Range { t_nanos: i * 1000, anchor_id: 7, range_m: 3.25, labels: None }).collect();
        for e in &events {
            log.write_record(format!("{e}\n").as_bytes()).unwrap();
        }
        assert!(log.counts().rotations >= 5, "{:?}", log.counts());
        let mut replay = Replay::log(&path).unwrap();
        let played: Vec<Event> = replay.by_ref().collect();
        assert_eq!(played, events, "every event, in order, across the segments");
        assert!(replay.take_malformed().is_empty(), "later segments' headers are comments");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
