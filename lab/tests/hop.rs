//! The IPC hop bench runs between two real processes and reports a
//! histogram of every message it sent.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::time::Duration;

use common::*;

#[test]
fn the_hop_bench_measures_every_message() {
    let mut cmd = conemap();
    cmd.args(["hop", "--rate-hz", "200", "--messages", "50"]);
    let out = run_with_watchdog(cmd, Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("50 messages at 200 Hz (CPU latency limit"), "{stdout}");
    let p50: f64 = stdout.split("p50 ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(p50 > 0.0 && p50 < 100_000.0, "{stdout}");
}
