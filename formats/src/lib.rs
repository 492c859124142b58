//! What more than one part of conemap reads or writes, and nothing else: the
//! fixed capacities, the raw event log, the npz dataset, the local planar
//! frame and lever arm, planar and slant ranges, the surveyed cones, the seeding scheme, the
//! all-or-nothing file writer and the one masked MSE and percentile.
//!
//! It depends on nothing of conemap's and not on iceoryx2: the simulator
//! writes through it; ingest, the binner, the mapper, the denoisers, training
//! and the evaluation read through it.
//!
//! * [`error`]: a failed file operation, and an error with its causes on one line.
//! * [`eventlog`]: the line-based raw event log.
//! * [`dataset`]: the npz dataset, its split, writer and checked reader.
//! * [`frame`]: latitude/longitude to local east-north metres; the lever arm.
//! * [`range`]: planar and slant ranges.
//! * [`rng`]: the seeded ChaCha8 streams.
//! * [`staged`]: files written under temporary names, renamed into place.
//! * [`stats`]: masked MSE and nearest-rank percentiles.
//! * [`survey`]: the surveyed cones of a recorded drive.

pub mod dataset;
pub mod error;
pub mod eventlog;
pub mod frame;
pub mod range;
pub mod rng;
pub mod staged;
pub mod stats;
pub mod survey;
pub mod throttle;

pub use error::{Chain, IoError};
pub use frame::{LeverArm, LocalFrame};
pub use range::RangeTarget;
pub use rng::rng_for;
pub use throttle::worth_logging;

/// Anchor slots per episode of a dataset and per training batch (the
/// paper's `N_max`): a dataset may use fewer slots, never more. The model is
/// permutation-equivariant over slots, so the live pipeline runs it on
/// [`MAX_SLOTS`].
pub const N_MAX_ANCHORS: usize = 12;

/// Anchor slots of the live pipeline: the cones in range at once that the
/// binner, the denoiser and the mapper carry (a lane-closure taper has tens
/// within a UWB radio's reach). Chosen by cost: the denoiser steps only the
/// slots up to the highest owned one, so a site of eight cones costs what it
/// did at twelve slots (`services/denoisers/benches/stream.rs` measures 12,
/// 32 and 64 anchors, `docs/performance.md`).
pub const MAX_SLOTS: usize = 64;

/// Most distinct anchor ids one 0.1 s bin may hold before the binner refuses
/// more (twice the slot count, so a burst of unknown ids cannot push out the
/// ones that own slots before slot assignment decides).
pub const MAX_ANCHORS_PER_BIN: usize = 2 * MAX_SLOTS;

/// Most cones in a map: the [`MAX_SLOTS`] that own a slot now and those
/// that owned one earlier in the drive (a zone longer than the slots is
/// passed slot by slot: a cone that has been silent for a while gives its
/// slot to a new one and stays in the map).
pub const MAX_MAP_CONES: usize = 256;

/// Most vertices of a work-zone polygon: the convex hull of at most
/// [`MAX_MAP_CONES`] cones.
pub const MAX_POLYGON_VERTICES: usize = MAX_MAP_CONES;
