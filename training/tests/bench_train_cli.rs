//! The training binaries re-execute themselves so that mimalloc keeps the
//! memory burn frees every step (`denoisers::allocator`); an explicit
//! setting is left alone.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::process::Command;

fn bench_train(purge: Option<&str>) -> String {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bench-train"));
    cmd.args(["--hidden", "8", "--steps", "1", "--batch", "2"]);
    match purge {
        Some(v) => cmd.env("MIMALLOC_PURGE_DELAY", v),
        None => cmd.env_remove("MIMALLOC_PURGE_DELAY"),
    };
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    stdout
}

#[test]
fn training_binaries_run_with_purging_off_unless_told_otherwise() {
    let stdout = bench_train(None);
    assert!(stdout.contains("| 8 | 2 |"), "{stdout}");
    assert!(stdout.contains("allocator: mimalloc, MIMALLOC_PURGE_DELAY=-1"), "{stdout}");
    assert!(bench_train(Some("10")).contains("MIMALLOC_PURGE_DELAY=10"));
}
