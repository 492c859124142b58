//! An RTK/INS unit's NMEA output, byte stream to poses; and every line as
//! one sentence.

#![no_main]

mod common;

use device_parsers::nmea;
use device_parsers::decode::PortDecoder;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    common::feed_in_chunks(PortDecoder::nmea(), data);
    if let Ok(text) = std::str::from_utf8(data) {
        for line in text.lines() {
            if let Ok(sentence) = nmea::parse_sentence(line) {
                if let Some(h) = sentence.heading_deg() {
                    assert!(h.is_finite(), "{line}: heading {h}");
                }
                if let Some((lat, lon)) = sentence.position_deg() {
                    assert!((-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon), "{line}");
                }
            }
        }
    }
});
