//! A UWB module's `csv` output, byte stream to events.

#![no_main]

mod common;

use device_parsers::decode::{PortDecoder, UwbFormat};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| common::feed_in_chunks(PortDecoder::uwb(UwbFormat::Csv), data));
