//! A Nooploop LinkTrack module's NodeFrame2 frames, byte stream to events;
//! every frame decoded encodes to bytes that decode and encode to the same
//! bytes (compared as bytes: the IMU fields are f32 as sent, and a NaN is
//! never equal to itself).

#![no_main]

mod common;

use device_parsers::nodeframe::{self, NodeFrameDecoder};
use device_parsers::decode::{PortDecoder, UwbFormat};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    common::feed_in_chunks(PortDecoder::uwb(UwbFormat::Nodeframe2), data);
    let mut decoder = NodeFrameDecoder::new();
    decoder.push(data);
    decoder.finish();
    while let Some(frame) = decoder.next_frame() {
        if let Ok(frame) = frame {
            let bytes = nodeframe::encode(&frame).expect("a decoded frame encodes");
            let again = nodeframe::decode(&bytes).expect("an encoded frame decodes");
            assert_eq!(nodeframe::encode(&again).ok(), Some(bytes), "encode(decode(encode(frame))) != encode(frame)");
        }
    }
    assert_eq!(decoder.pending_len(), 0, "bytes left after finish");
});
