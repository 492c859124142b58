//! The `eval` binary as a user runs it.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use formats::dataset::Dataset;
use indicatif::ProgressBar;
use sim_feeder::generate::{Request, generate};
use sim_feeder::preset::{Preset, Regime};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("conemap-eval-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A path as an argument.
fn utf8(path: &Path) -> &str {
    path.to_str().expect("utf-8")
}

fn dataset(dir: &Path, episodes: u64) {
    let preset = Preset::builtin(Regime::Challenging).expect("preset");
    let request = Request {
        preset: &preset,
        preset_source: "test".into(),
        seed: 5,
        episodes: Some(episodes),
        target: formats::RangeTarget::Close,
    };
    generate(&request, dir, &ProgressBar::hidden()).expect("generate");
}

fn eval(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_eval")).args(args).output().expect("run eval")
}

/// `eval` of `methods` on a fresh 40-episode dataset in the scratch folder
/// `name`, which must succeed: the folder, the data and the output.
fn evaluated(name: &str, methods: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(name);
    let data = dir.join("data");
    dataset(&data, 40);
    let out = dir.join("out");
    let run = eval(&["--data", utf8(&data), "--methods", methods, "--out", utf8(&out)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    (dir, data, out)
}

#[test]
fn evaluates_every_classical_method_and_writes_the_report() {
    let (dir, _, out) = evaluated("ok", "raw,kalman,posekalman");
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
    for m in methods {
        // IoU has a bootstrap interval like MSE, around the canonical mean.
        let ci = &m["eval"]["episode_iou"];
        let (lo, mean, hi) = (ci["lo"].as_f64().unwrap(), ci["mean"].as_f64().unwrap(), ci["hi"].as_f64().unwrap());
        assert!(0.0 <= lo && lo < mean && mean < hi && hi <= 1.0, "{}: IoU CI {ci}", m["name"]);
        let canonical = m["eval"]["map"]["iou_mean"].as_f64().unwrap();
        assert!((mean - canonical).abs() < 1e-12, "{}: {mean} against {canonical}", m["name"]);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| kalman |") && md.contains("(4.1165)"), "paper figure beside ours");
    assert!(md.contains("IoU, ours (non-degenerate episodes)"), "the IoU interval is in the report");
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
    let out = dir.join("out");
    let run = eval(&["--data", utf8(&dir), "--methods", "raw,kalman", "--out", utf8(&out)]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("test.npz") && err.contains("d_gt") && err.contains("[0, 3, 0]"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn learned_baselines_are_trained_once_then_loaded() {
    let dir = scratch("learned");
    let data = dir.join("data");
    dataset(&data, 30);
    let models = dir.join("models");
    let args = |out: &str| {
        vec![
            "--data".to_string(),
            utf8(&data).to_string(),
            "--methods".into(),
            "mlp,posemlp".into(),
            "--models".into(),
            utf8(&models).to_string(),
            "--out".into(),
            utf8(&dir.join(out)).to_string(),
        ]
    };
    let run = |out: &str| {
        let a = args(out);
        eval(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let first = run("first");
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    for m in ["mlp", "posemlp"] {
        assert!(models.join(m).join("model.safetensors").exists(), "{m} saved");
    }
    let second = run("second");
    assert!(second.status.success(), "{}", String::from_utf8_lossy(&second.stderr));
    let report = |out: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(out).join("report.json")).unwrap()).unwrap()
    };
    let (a, b) = (report("first"), report("second"));
    assert!(b["methods"][0]["preparation"]["origin"].as_str().unwrap().starts_with("loaded"));
    assert_eq!(
        a["methods"][0]["eval"]["range"], b["methods"][0]["eval"]["range"],
        "the loaded model is the trained one"
    );
    // A fixed-order network is not permutation invariant.
    assert!(a["methods"][0]["eval"]["permutation_mse"]["std"].as_f64().unwrap() > 0.0);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_missing_proposed_model_says_how_to_train_one() {
    let dir = scratch("no-model");
    dataset(&dir, 20);
    let run = eval(&[
        "--data",
        utf8(&dir),
        "--methods",
        "proposed",
        "--model",
        "/nonexistent/proposed",
        "--out",
        utf8(&dir.join("out")),
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("/nonexistent/proposed") && err.contains("--bin train"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// The live denoiser service, given the method directory `eval` wrote, runs
/// the filter `eval` measured: bin by bin through the service's own input
/// path, it gives `eval`'s denoised test ranges, every value bit for bit.
#[test]
fn the_live_service_runs_the_kalman_filter_eval_tuned() {
    use ipc_types::AlignedBin;
    use ndarray::Array3;
    use ndarray_npy::NpzReader;

    let (dir, data, out) = evaluated("live", "kalman");
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("models/kalman/method.json")).unwrap()).unwrap();
    assert_eq!(file["method"], "kalman");

    let config = denoiser_service::DenoiserServiceConfig {
        method: denoisers::MethodName::Kalman,
        model: Some(out.join("models/kalman")),
        ..Default::default()
    };
    let method = denoiser_service::load_method(&config).unwrap();
    let mut npz = NpzReader::new(std::fs::File::open(out.join("denoised/kalman.npz")).unwrap()).unwrap();
    let evaluated: Array3<f32> = npz.by_name("d_hat").unwrap();
    let test = Dataset::read_npz(&data.join("test.npz")).unwrap();
    let shape = test.shape();
    let mut compared = 0;
    for e in 0..shape.episodes {
        let mut stream = method.streaming(ipc_types::N_MAX_ANCHORS);
        let mut owners = denoiser_service::SlotOwners::default();
        for t in 0..shape.steps {
            let mut bin = AlignedBin { has_pose: 1, ..Default::default() };
            bin.tag_m = [f64::from(test.pose[[e, t, 0]]), f64::from(test.pose[[e, t, 1]])];
            for s in 0..shape.slots {
                bin.owned[s] = test.slot_valid[[e, s]];
                bin.anchor_id[s] = if test.slot_valid[[e, s]] == 1 { 100 + s as u32 } else { 0 };
                bin.mask[s] = test.mask[[e, t, s]];
                bin.range_m[s] = test.d_obs[[e, t, s]];
            }
            let mut live = [0.0f32; ipc_types::N_MAX_ANCHORS];
            let input = owners.step_input(&bin, stream.as_mut());
            stream.step(&input, &mut live);
            for s in 0..shape.slots {
                assert_eq!(live[s].to_bits(), evaluated[[e, t, s]].to_bits(), "episode {e} step {t} slot {s}");
                compared += usize::from(test.mask[[e, t, s]]);
            }
        }
    }
    assert!(compared > 1000, "{compared} observed values compared");
    std::fs::remove_dir_all(dir).unwrap();
}

/// `bounds` beside an `eval` report: the geometric yardsticks, the report's
/// methods by their own figures, and each on the yardsticks' samples; a
/// report of other data is refused by name.
#[test]
fn bounds_sets_the_geometric_yardsticks_beside_an_eval_report() {
    let (dir, data, out) = evaluated("bounds", "raw,posekalman");
    let bounds = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_bounds")).args(args).output().expect("run bounds");
    let report_path = out.join("report.json");
    let yard = dir.join("bounds");
    let run = bounds(&["--data", utf8(&data), "--eval", utf8(&report_path), "--out", utf8(&yard)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(yard.join("report.md").exists());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(yard.join("report.json")).unwrap()).unwrap();
    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 5, "raw and four yardsticks");
    let eval_report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    // The raw row is computed here, the compared one read from eval: the same figure.
    let raw_here = rows[0]["mse_overall_m2"].as_f64().unwrap();
    let raw_eval = eval_report["methods"][0]["eval"]["range"]["overall"]["mse_m2"].as_f64().unwrap();
    assert!((raw_here - raw_eval).abs() < 1e-9, "{raw_here} against {raw_eval}");
    // The oracle over the whole episode beats raw on NLOS.
    assert!(rows[1]["mse_nlos_m2"].as_f64().unwrap() < rows[0]["mse_nlos_m2"].as_f64().unwrap(), "{rows:?}");
    let on = report["on_estimates"].as_array().expect("on_estimates");
    let names: Vec<&str> = on.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names[1..], ["raw", "posekalman"], "every method whose denoised ranges eval wrote");

    let other = dir.join("other");
    dataset(&other, 20);
    let run = bounds(&["--data", utf8(&other), "--eval", utf8(&report_path), "--out", utf8(&yard)]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("report.json") && err.contains("is not"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}
