//! A recording that rotates keeps its threads: alone in its process, so
//! that no other test's recorder is counted.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{drive_rotating, rotating_recorder, scratch_dir};

/// This process's threads named `name` (Linux truncates names to 15 bytes).
fn threads_named(name: &str) -> usize {
    std::fs::read_dir("/proc/self/task")
        .unwrap()
        .filter(|task| {
            let comm = std::fs::read_to_string(task.as_ref().unwrap().path().join("comm")).unwrap_or_default();
            comm.trim_end() == name
        })
        .count()
}

#[test]
fn rotating_a_recording_leaves_no_threads_behind() {
    let dir = scratch_dir("threads");
    let (mut recorder, _) = rotating_recorder(&dir);
    let opened = threads_named("RecordingStream");
    assert!(opened >= 1, "no recording thread to count");
    let rotations = drive_rotating(&mut recorder);
    assert!(rotations >= 2, "{rotations} rotations");
    // Each segment opens with the layout; sending it used to leave a
    // recording (and its two threads) behind every time.
    assert_eq!(threads_named("RecordingStream"), opened, "after {rotations} rotations");
    recorder.finish().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
