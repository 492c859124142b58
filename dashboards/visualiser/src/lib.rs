//! The visualiser: every pipeline topic into a Rerun recording, an `.rrd`
//! file or a live viewer, for looking at a run (tag path, raw and denoised
//! ranges, cone estimates with covariance ellipses, the work-zone polygon and
//! the simulator's truth).
//!
//! * [`record`]: payloads to Rerun entities (pure: no iceoryx2), the
//!   covariance ellipse included.
//! * [`series`]: the scalar series, sent as columns.
//! * [`service`]: the service loop over the topics.
//! * [`progress`]: what the recording holds, kept beside it, so that a
//!   visualiser restarted after a kill names what its recording misses.
//! * [`viewer`]: a Rerun viewer started for a run to stream to (native, or
//!   the web viewer served over HTTP).
//!
//! It is the only crate that depends on `rerun`, so the rest of the
//! workspace builds without it.

pub mod progress;
pub mod record;
pub mod series;
pub mod service;
pub mod viewer;

pub use record::{APPLICATION_ID, DEFAULT_VIEWER_URL, Ellipse, RecordError, Recorder, RecorderCounters, SENSOR_TIME};
pub use service::{VisualiserConfig, VisualiserError, run};
