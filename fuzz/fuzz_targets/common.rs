//! What every device-port target checks: the bytes are cut into chunks the
//! way a serial port hands them over (the first byte picks the chunk
//! length), fed through the port's real decoder, and every event that comes
//! out must be one the pipeline can take.

use formats::eventlog::Event;
use device_parsers::decode::PortDecoder;

/// Feed `data` (after its first byte) to `decoder` in chunks; check what
/// comes out.
pub fn feed_in_chunks(mut decoder: PortDecoder, data: &[u8]) {
    let Some((&first, bytes)) = data.split_first() else { return };
    let chunk = usize::from(first % 64) + 1;
    let mut out = Vec::new();
    for (i, part) in bytes.chunks(chunk).enumerate() {
        decoder.feed(part, i as u64, &mut out);
        for event in out.drain(..) {
            check(&event);
        }
    }
}

fn check(event: &Event) {
    match *event {
        Event::Range { range_m, .. } => {
            assert!(range_m.is_finite() && range_m >= 0.0, "range {range_m} passed the parser");
        }
        Event::Pose { lat_deg, lon_deg, heading_deg, .. } => {
            assert!(lat_deg.is_finite() && lon_deg.is_finite() && heading_deg.is_finite(), "{event}");
            assert!((-90.0..=90.0).contains(&lat_deg) && (-180.0..=180.0).contains(&lon_deg), "{event}");
        }
        Event::Origin { .. } | Event::Anchor { .. } => {}
    }
}
