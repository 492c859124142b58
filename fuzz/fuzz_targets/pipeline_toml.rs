//! The pipeline's TOML (`conemap run --config`): parsed and checked as the
//! launcher does before starting anything; never a panic.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = conemap::pipeline::PipelineConfig::from_toml(text);
    }
});
