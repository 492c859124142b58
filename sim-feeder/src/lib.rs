//! The conemap simulator: the paper's UWB observation model (section 2.2 and
//! 4.2) in the `challenging` and `clean` regimes, the paper's field site
//! driven past at road speed (`field`), written in the formats of the
//! `formats` crate, and the statistics that calibrate the presets.
//!
//! * [`preset`]: the regime parameters, one commented TOML file per regime.
//! * [`noise`]: the six-term per-anchor error process.
//! * [`radio`]: the range-error model fitted to real radios, and real against simulated error statistics.
//! * [`regime`]: episodes of the `challenging` and `clean` regimes.
//! * [`field`]: the field drive as raw asynchronous events, and its bins.
//! * [`sites`]: randomised work zones, one drive per layout id, test layouts held out.
//! * [`stats`]: calibration statistics of a dataset split.
//! * [`calibration`]: the baselines' figures on a regime against the paper's, with their bands.
//! * [`generate`]: a regime's dataset written to a directory.
//! * [`report`]: every regime generated, timed and summarised.

pub mod calibration;
pub mod field;
pub mod generate;
pub mod noise;
pub mod preset;
pub mod radio;
pub mod regime;
pub mod report;
pub mod route;
pub mod sites;
pub mod stats;

/// The version written into every dataset's `meta.json`.
pub const TOOL_VERSION: &str = concat!(env!("CARGO_PKG_NAME"), " ", env!("CARGO_PKG_VERSION"));
