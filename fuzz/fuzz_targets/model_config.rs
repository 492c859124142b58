//! A model directory's `config.json`: parsed and checked as loading does
//! before any tensor is made; what passes makes a network without asking
//! for more than the widest allowed.

#![no_main]

use std::path::Path;

use denoisers::proposed::ModelFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(file) = ModelFile::parse(text, Path::new("config.json"))
    {
        assert!(file.model.hidden <= denoisers::proposed::MAX_WIDTH);
        assert!(file.model.decoder_hidden <= denoisers::proposed::MAX_WIDTH);
    }
});
