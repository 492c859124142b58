//! Per-anchor range calibration.
//!
//! Every real UWB radio pair has a systematic error of its own: an antenna
//! delay (a bias of decimetres) and a clock or propagation scale error (a few
//! per cent). Neither is observable from one pass of one cone, so it comes
//! from a calibration: one drive past surveyed cones fits, per anchor id,
//!
//! ```text
//! d_measured = scale * d_true + bias_m      so      d_true = (d_measured - bias_m) / scale
//! ```
//!
//! with a pooled prior (the radios' typical bias and scale) for anchors that
//! have no fit of their own.
//!
//! * [`file`]: the calibration TOML, checked on load with named errors.
//! * [`apply`]: correcting ranges as they arrive, counting anchors by how
//!   they were corrected.
//! * [`reference`]: each range of a drive beside its slant reference from
//!   the surveyed cones.
//! * [`fit`]: the robust per-anchor affine fit and the pooled prior.
//!
//! Pure: no IPC, no files but the ones a caller names.

pub mod apply;
pub mod file;
pub mod fit;
pub mod reference;

pub use apply::{Corrected, Corrector};
pub use file::{AnchorFit, Calibration, CalibrationError, Prior};
