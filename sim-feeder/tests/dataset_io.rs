//! The dataset format on simulated episodes: written, read back and
//! validated through `formats`, with the simulator as the source of data.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use formats::dataset::Dataset;
use ndarray::Array3;
use sim_feeder::preset::Regime;

fn small() -> Dataset {
    sim_feeder::regime::builtin_sample(Regime::Challenging, 21, 6).expect("preset")
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("conemap-dataset-{}-{name}", std::process::id()))
}

#[test]
fn npz_round_trip() {
    let data = small();
    let path = temp("rt.npz");
    data.write_npz(&path).expect("write");
    let back = Dataset::read_npz(&path).expect("read");
    assert_eq!(back, data);
    std::fs::remove_file(path).expect("cleanup");
}

#[test]
fn permuted_slots_still_read_correctly() {
    let data = small();
    let perm: Vec<usize> = (0..12).rev().collect();
    let permuted = data.permute_slots(&perm);
    permuted.validate(Path::new("permuted")).expect("valid after permutation");
    // Real anchors now sit in the last slots; slot_valid says so.
    assert_eq!(permuted.slot_valid[[0, 11]], 1);
    assert_eq!(permuted.d_obs[[0, 7, 11]], data.d_obs[[0, 7, 0]]);
    let (a, b) = (sim_feeder::stats::compute(&permuted), sim_feeder::stats::compute(&data));
    assert_eq!(
        (a.nlos_share, a.coverage, a.overall.samples, a.overall.p99_m),
        (b.nlos_share, b.coverage, b.overall.samples, b.overall.p99_m)
    );
    // Only the summation order differs.
    assert!((a.overall.mse_m2 - b.overall.mse_m2).abs() < 1e-9 * b.overall.mse_m2);
}

#[test]
fn broken_data_is_named() {
    let data = small();
    let p = Path::new("broken.npz");
    let mut d = data.clone();
    d.d_obs[[1, 2, 0]] = f32::NAN;
    let err = d.validate(p).expect_err("NaN").to_string();
    assert!(err.contains("broken.npz") && err.contains("d_obs") && err.contains("[1, 2, 0]"), "{err}");

    let mut d = data.clone();
    let (e, t, s) = (0, 3, 1);
    d.mask[[e, t, s]] = 0;
    d.d_obs[[e, t, s]] = 5.0;
    let err = d.validate(p).expect_err("range without mask").to_string();
    assert!(err.contains("where mask is 0"), "{err}");

    let mut d = data.clone();
    d.nlos = Array3::zeros((6, 10, 12));
    let err = d.validate(p).expect_err("shape").to_string();
    assert!(err.contains("`nlos`") && err.contains("[6, 10, 12]"), "{err}");

    let mut d = data.clone();
    d.n_anchors[2] += 1;
    assert!(d.validate(p).expect_err("count").to_string().contains("n_anchors"));

    let mut d = data;
    d.mask[[0, 0, 11]] = 1;
    assert!(d.validate(p).expect_err("padded").to_string().contains("padded slot"));
}
