//! The `eval` binary as a user runs it.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use indicatif::ProgressBar;
use sim_feeder::dataset::Dataset;
use sim_feeder::generate::{Request, generate};
use sim_feeder::preset::{Preset, Regime};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("conemap-eval-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn dataset(dir: &Path, episodes: u64) {
    let preset = Preset::builtin(Regime::Challenging).expect("preset");
    let request = Request { preset: &preset, preset_source: "test".into(), seed: 5, episodes: Some(episodes) };
    generate(&request, dir, &ProgressBar::hidden()).expect("generate");
}

fn eval(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_eval")).args(args).output().expect("run eval")
}

#[test]
fn evaluates_every_classical_method_and_writes_the_report() {
    let dir = scratch("ok");
    dataset(&dir.join("data"), 40);
    let out = dir.join("out");
    let run = eval(&["--data", dir.join("data").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for f in [
        "report.json",
        "report.md",
        "error_cdf.png",
        "dropout.png",
        "timeseries.png",
        "denoised/kalman.npz",
        "mapped/posekalman.npz",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let methods = report["methods"].as_array().expect("methods");
    assert_eq!(methods.len(), 3);
    let mse = |i: usize| methods[i]["eval"]["range"]["overall"]["mse_m2"].as_f64().expect("mse");
    assert!(mse(1) < mse(0), "the tuned Kalman filter beats the raw input");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| kalman |") && md.contains("(4.1165)"), "paper figure beside ours");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn an_unknown_method_is_named() {
    let run = eval(&["--data", "/nonexistent", "--methods", "raw,kalmn", "--out", "/tmp/never"]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("kalmn") && err.contains("known methods"), "{err}");
}

#[test]
fn a_broken_dataset_is_named() {
    let dir = scratch("broken");
    dataset(&dir, 20);
    let mut test = Dataset::read_npz(&dir.join("test.npz")).unwrap();
    test.d_gt[[0, 3, 0]] = f32::NAN;
    test.write_npz(&dir.join("test.npz")).unwrap();
    let run = eval(&["--data", dir.to_str().unwrap(), "--out", dir.join("out").to_str().unwrap()]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("test.npz") && err.contains("d_gt") && err.contains("[0, 3, 0]"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}
