//! The fleet: one map of a work zone from every vehicle that passed it.
//!
//! * [`report`]: what a vehicle sends, one pass's map, and its checks.
//! * [`pass`]: how the vehicle cuts its maps into passes, one per zone
//!   (pure: the fleet bridge runs it on the mapper's maps).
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
pub mod pass;
pub mod report;
pub mod service;
pub mod store;
