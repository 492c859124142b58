//! A recorded event log as `--replay` reads it: line by line, bad lines
//! counted, the rest played; every event played prints as a line that reads
//! back as the same line.

#![no_main]

use std::path::Path;

use formats::eventlog;
use ingest_service::source::Replay;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(mut replay) = Replay::from_reader(std::io::Cursor::new(data.to_vec()), Path::new("fuzz.log")) else {
        return;
    };
    let mut played = 0usize;
    for event in replay.by_ref() {
        played += 1;
        let line = event.to_string();
        let again = eventlog::parse_line(1, &line).expect("a played event's line parses");
        assert_eq!(again.map(|e| e.to_string()), Some(line));
    }
    let lines = data.split(|b| *b == b'\n').count();
    assert!(played + replay.take_malformed().len() <= lines, "more events and errors than lines");
});
