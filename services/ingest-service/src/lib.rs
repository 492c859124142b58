//! The ingest service's library: sources read ([`source`], [`serial`]; the
//! device formats are parsed by the pure `device-parsers` crate, here as
//! [`parse`]), events checked ([`event`]), recorded and published
//! ([`service`]).

pub mod event;
pub mod serial;
pub mod service;
pub mod source;

pub use device_parsers as parse;
