//! The ingest service's library: sources read ([`source`], [`serial`]; the
//! device formats are parsed by the pure `device-parsers` crate, here as
//! [`parse`]), events checked (`device_parsers::gate`), recorded and published
//! ([`service`]).

pub mod error;
pub mod serial;
pub mod service;
pub mod source;

pub use error::IngestError;

pub use device_parsers as parse;
