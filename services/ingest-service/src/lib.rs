//! The ingest service's library: device formats parsed ([`parse`]), sources
//! read ([`source`], [`serial`]), events checked ([`event`]), recorded and
//! published ([`service`]).

pub mod event;
pub mod parse;
pub mod serial;
pub mod service;
pub mod source;
