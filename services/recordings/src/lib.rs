//! Real recordings into conemap's own formats: a raw event log
//! ([`formats::eventlog`]) and, where the recording knows where the cones
//! were, a survey ([`formats::survey`]).
//!
//! * [`lias`]: the LIAS-CUHKSZ planar dynamic UWB recordings (eight
//!   anchors, three tags on a trolley, motion-capture truth): one drive per
//!   run and tag.
//! * [`check`]: the LIAS import checked against the authors' own calibration.
//! * [`csv`]: a user's own recording as two CSV files, ranges
//!   (`t_s,anchor_id,range_m`) and poses (`t_s,lat_deg,lon_deg,heading_deg`
//!   or local `t_s,x_m,y_m,heading_deg`).
//!
//! Pure: text in, events out; the caller reads and writes the files.

pub mod check;
pub mod csv;
pub mod lias;

use formats::eventlog::Event;
use formats::survey::SurveyedCone;

/// What went wrong importing, and where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImportError {
    /// A row that does not parse.
    #[error("{file}:{line}: {problem}")]
    Row {
        /// The file.
        file: String,
        /// 1-based line number.
        line: u64,
        /// What is wrong, naming the column.
        problem: String,
    },
    /// The file as a whole cannot be used.
    #[error("{file}: {problem}")]
    File {
        /// The file.
        file: String,
        /// What is wrong.
        problem: String,
    },
}

/// One imported drive.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// A name for its files (`lias-fast-tag0`).
    pub name: String,
    /// Its events in time order (origin first).
    pub events: Vec<Event>,
    /// Where its cones were, if the recording knows.
    pub survey: Vec<SurveyedCone>,
    /// Tag antenna height above the ground, metres, if the recording knows.
    pub tag_height_m: Option<f64>,
    /// What was left out, by reason (`missing_range`, `outside_truth`, ...).
    pub left_out: std::collections::BTreeMap<&'static str, u64>,
}

/// Sort events by time, poses before ranges of the same time, the untimed first.
pub(crate) fn sort_events(events: &mut [Event]) {
    let key = |e: &Event| match *e {
        Event::Origin { .. } => (0, 0, 0),
        Event::Anchor { .. } => (1, 0, 0),
        Event::Pose { t_nanos, .. } => (2, t_nanos, 0),
        Event::Range { t_nanos, .. } => (2, t_nanos, 1),
    };
    events.sort_by_key(key);
}
