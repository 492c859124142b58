//! The fleet: one map of a work zone from every vehicle that passed it.
//!
//! * [`report`]: what a vehicle sends, one pass's map, and its checks.
//! * [`fusion`]: association across passes, information-form fusion, moved
//!   and removed cones.
//! * [`store`]: the map's snapshot and journal: a restart loses nothing.

pub mod fusion;
pub mod report;
pub mod store;
