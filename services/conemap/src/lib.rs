//! conemap's launcher: one command starts the pipeline (every service its
//! own process, talking over iceoryx2), runs it to the end of its source,
//! and summarises what came out.
//!
//! * [`cli`]: `conemap run` and `conemap service NAME`.
//! * [`pipeline`]: the pipeline's TOML config, one section per service.
//! * [`launch`]: processes started, watched and stopped.
//! * [`hop`]: the IPC hop alone, between two processes.
//! * [`latency`]: the latency bench at twelve anchors and H = 256.
//! * [`summary`]: the summary screen and `summary.json`.
//! * [`range_error`]: a run's ranges against the slant reference.
//! * [`calibrate`]: `conemap calibrate` and `conemap import` (real recordings).
//! * [`drives`]: `conemap eval-drives`.
//! * [`faults`]: `conemap faults`, the reliability table.
//! * [`soak`]: `conemap soak`, hours of running with memory, files and outputs sampled.
//! * [`fleet`]: `conemap fleet`, the fleet service (the `fleet` crate) in this process.
//! * [`fleet_sim`]: `conemap fleet-sim`, simulated vehicles into one fleet, scored.

pub mod calibrate;
pub mod cli;
pub mod drives;
pub mod faults;
pub mod fleet;
pub mod fleet_sim;
pub mod hop;
pub mod latency;
pub mod launch;
pub mod pipeline;
pub mod range_error;
pub mod route_zones;
pub mod soak;
pub mod summary;
