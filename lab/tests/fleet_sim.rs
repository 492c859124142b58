//! `conemap-lab fleet-sim`: simulated vehicles, each a whole pipeline with
//! its fleet bridge, pass after pass into one fleet service; the fused map
//! scored after each pass.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::time::Duration;

use common::{conemap, out_dir};

#[test]
fn a_simulated_fleet_fuses_follows_moved_cones_and_moves_no_other() {
    let dir = out_dir("fleet-sim");
    let out = common::run_with_watchdog(
        {
            let mut c = conemap();
            c.args(["fleet-sim", "--vehicles", "3", "--passes", "13", "--move-every", "10", "--out"]).arg(&dir);
            c
        },
        Duration::from_secs(900),
    );
    assert!(out.status.success(), "fleet-sim failed: {}", String::from_utf8_lossy(&out.stderr));
    let r = common::json(&dir.join("fleet-sim.json"));
    assert!(dir.join("fleet-sim.md").exists());
    assert_eq!(r["passes"].as_array().unwrap().len(), 13);
    let ratio = r["fused_over_single_at_10"].as_f64().unwrap();
    // Every pass ranges the same cones' radios, each with its own bias and
    // scale error (uncalibrated): fusing passes averages their noise, not
    // that, so the fused map is about as good as one pass (1.15x here when
    // the radios began to err), not better; a quarter worse at most.
    assert!(ratio <= 1.25, "fused after 10 passes {ratio} of the single-pass error: {r}");
    let moves = r["moves"].as_array().unwrap();
    assert_eq!(moves.len(), 1, "{r}");
    let followed = moves[0]["passes_to_new_place"].as_u64();
    assert!(followed.is_some_and(|n| n <= 3), "the moved cone reported at its new place within 3 passes: {r}");
    assert_eq!(r["stationary_moved"], 0, "{r}");
    assert_eq!(r["fleet"]["counters"]["refused"], 0);
    std::fs::remove_dir_all(&dir).unwrap();
}
