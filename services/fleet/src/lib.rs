//! The fleet: one map of a work zone from every vehicle that passed it.
//!
//! * [`report`]: what a vehicle sends, one pass's map, and its checks.
//! * [`fusion`]: association across passes, information-form fusion, moved
//!   and removed cones.
//! * [`store`]: the map's snapshot and journal: a restart loses nothing.
//! * [`feed`]: the fused map as a WZDx device feed and as the page's data.
//! * [`http`]: `/wzdx`, `/health`, `/cones.json` and the page (axum).
//! * [`browser`]: a real headless Chromium, for checking the page.
//! * [`service`]: reports from Zenoh into the map, the map served over HTTP.

pub mod browser;
pub mod error;
pub mod feed;
pub mod fusion;
pub mod http;
pub mod report;
pub mod service;
pub mod store;
