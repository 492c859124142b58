//! conemap, the product: one command starts the pipeline (every service its
//! own process, talking over iceoryx2), runs it to the end of its source,
//! and summarises what came out; the fleet service; and the data commands a
//! user needs (calibrate, import). The lab's tools (faults, soak, the
//! evaluations, the benches) are the `conemap-lab` crate, on top of this one.
//!
//! * [`cli`]: `conemap run`, `service NAME`, `fleet`, `calibrate`, `import`.
//! * [`pipeline`]: the pipeline's TOML config, one section per service.
//! * [`sources`]: the built-in simulated drives, and the model a run resolves.
//! * [`launch`]: processes started, watched and stopped.
//! * [`summary`]: the summary screen and `summary.json`.
//! * [`failure`]: how a run failed, by kind (`summary.json`'s `failures`).
//! * [`error`]: what stops a product command, typed.
//! * [`range_error`]: a run's ranges against the slant reference.
//! * [`calibrate`]: `conemap calibrate` and `conemap import` (real recordings).
//! * [`fleet`]: `conemap fleet`, the fleet service (the `fleet` crate) in this process.

pub mod calibrate;
pub mod cli;
pub mod error;
pub mod failure;
pub mod fleet;
pub mod launch;
pub mod pipeline;
pub mod range_error;
pub mod sources;
pub mod summary;

pub use error::{Error, Result};
