//! A writer killed mid-write (SIGKILL, over and over) never leaves a file
//! that is not whole under its name: `formats::staged::write_atomically`.
//!
//! The test re-runs its own binary as the writer: with
//! `CONEMAP_DURABLE_CHILD` set, the ignored test `writer` writes
//! numbered files over one path as fast as it can until killed.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const CHILD_ENV: &str = "CONEMAP_DURABLE_CHILD";

/// File number `k`: its number, then a body whose length and bytes depend on it.
fn content(k: u64) -> Vec<u8> {
    let mut bytes = format!("{k}\n").into_bytes();
    let len = 200_000 + (k % 13) as usize * 7_919;
    bytes.extend((0..len).map(|i| b'a' + ((i as u64 + k) % 26) as u8));
    bytes.extend(format!("\nend {k}\n").into_bytes());
    bytes
}

/// The number of the whole file at `path`; an error says what is wrong with it.
fn whole(path: &Path) -> Result<u64, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let first = bytes.iter().position(|&b| b == b'\n').ok_or("no first line")?;
    let k: u64 =
        std::str::from_utf8(&bytes[..first]).map_err(|e| e.to_string())?.parse().map_err(|e| format!("{e}"))?;
    if bytes == content(k) { Ok(k) } else { Err(format!("file {k} is not whole: {} bytes", bytes.len())) }
}

#[test]
#[ignore = "the writer the crash test starts and kills; not a test of its own"]
fn writer() {
    let Some(path) = std::env::var_os(CHILD_ENV).map(PathBuf::from) else { return };
    let mut k = whole(&path).unwrap_or(0);
    loop {
        k += 1;
        formats::staged::write_atomically(&path, &content(k)).unwrap();
    }
}

#[test]
fn a_writer_killed_at_any_moment_leaves_the_old_file_or_the_new_one_whole() {
    let dir = std::env::temp_dir().join(format!("conemap-durable-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("state.bin");
    formats::staged::write_atomically(&path, &content(0)).unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut last = 0;
    let mut advanced = 0;
    // Fixed delays (a seed of their own would add nothing): kills early, late and in between.
    for delay_ms in [5u64, 40, 13, 70, 21, 3, 55, 34, 8, 89] {
        let mut child = Command::new(&exe)
            .args(["--ignored", "--exact", "writer", "--nocapture", "--test-threads", "1"])
            .env(CHILD_ENV, &path)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        child.kill().unwrap();
        child.wait().unwrap();
        let k = whole(&path).unwrap_or_else(|e| panic!("killed after {delay_ms} ms: {e}"));
        assert!(k >= last, "the file went back from {last} to {k}");
        advanced += usize::from(k > last);
        last = k;
    }
    assert!(advanced >= 3, "the writer got some files written between kills: {advanced} of 10 ({last} files)");
    // What a kill leaves beside it is hidden temporary files only.
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(name == "state.bin" || (name.starts_with(".state.bin.") && name.ends_with(".tmp")), "{name}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
