//! The conemap simulator: the paper's UWB observation model (section 2.2 and
//! 4.2) in the `challenging` and `clean` regimes, the paper's field site
//! driven past at road speed (`field`), the dataset format every other part
//! of conemap reads, and the statistics that calibrate the presets.
//!
//! * [`preset`]: the regime parameters, one commented TOML file per regime.
//! * [`noise`]: the six-term per-anchor error process.
//! * [`regime`]: episodes of the `challenging` and `clean` regimes.
//! * [`field`]: the field drive as raw asynchronous events, and its bins.
//! * [`eventlog`]: the line-based raw event log.
//! * [`dataset`]: the npz dataset, its split, writer and checked reader.
//! * [`stats`]: calibration statistics of a dataset split.
//! * [`output`]: all-or-nothing writing of a set of files.
//! * [`generate`]: a regime's dataset written to a directory.
//! * [`report`]: every regime generated, timed and summarised.

pub mod dataset;
pub mod eventlog;
pub mod field;
pub mod generate;
pub mod noise;
pub mod output;
pub mod preset;
pub mod regime;
pub mod report;
pub mod stats;

/// The version written into every dataset's `meta.json`.
pub const TOOL_VERSION: &str = concat!(env!("CARGO_PKG_NAME"), " ", env!("CARGO_PKG_VERSION"));

/// The ChaCha8 generator of `stream` under `seed`: every random draw in the
/// simulator comes from one of these, so any part can be regenerated alone.
pub fn rng_for(seed: u64, stream: u64) -> rand_chacha::ChaCha8Rng {
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}
