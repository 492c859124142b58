//! The mapper service: denoised bins in, the map out after every bin (cone
//! estimates with covariance, the work-zone polygon) on iceoryx2, a WZDx
//! v4.2 device feed on disk, and the pipeline's latency measured from the
//! stamps every bin carries. The map itself is `mapper::map::OnlineMap`
//! (pure); this crate is its shell:
//! - `config`: the settings, the flags `conemap run` shares, their checks;
//! - `task`: the stage on iceoryx2, its journal ([`journal`]) and snapshot
//!   ([`snapshot`]) so that a restart rebuilds the map to the bit, the range
//!   record ([`range_log`]) and the latency spans;
//! - `feeds`: both WZDx feeds, written and schema-checked off the real-time path;
//! - `error`: what stops it.

mod config;
mod error;
mod feeds;
pub mod journal;
pub mod range_log;
pub mod snapshot;
mod task;

pub use config::*;
pub use error::*;
pub use feeds::*;
pub use task::*;
