//! Binning: raw asynchronous range and pose events in, 0.1 s aligned bins out.
//!
//! This is the pure algorithm that the live binner service wraps; the field
//! simulator uses the same code to turn its raw event stream into datasets, so
//! what the models train on is what the pipeline feeds them.
//!
//! * [`slots`]: stable anchor-id-to-slot assignment for an episode.
//! * [`binning`]: the binner itself.

pub mod binning;
pub mod slots;

pub use binning::{
    Bin, BinPose, Binner, BinnerConfig, BinnerCounters, Labels, MAX_EMPTY_RUN_NANOS, PoseSample, RangeSample, Rejected,
    SlotReading, bin_all,
};
pub use slots::SlotTable;
