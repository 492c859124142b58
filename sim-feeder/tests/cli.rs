//! The `sim-feeder` binary as a user runs it: determinism, numpy
//! compatibility, the stats command, and clear failures on bad input.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sim_feeder(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sim-feeder")).args(args).output().expect("run sim-feeder")
}

/// A path as an argument.
fn utf8(path: &Path) -> &str {
    path.to_str().expect("utf-8")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("conemap-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn failed(out: &Output) -> String {
    assert!(!out.status.success(), "should have failed: {}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn generate(regime: &str, seed: &str, episodes: &str, dir: &Path) -> String {
    ok(&sim_feeder(&["generate", "--regime", regime, "--seed", seed, "--episodes", episodes, "--out", utf8(dir)]))
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .expect("read dir")
        .map(|e| {
            let e = e.expect("entry");
            (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).expect("read"))
        })
        .collect();
    out.sort();
    out
}

#[test]
fn the_same_seed_gives_the_same_bytes() {
    for (regime, episodes, expected) in [("challenging", "40", 4), ("clean", "20", 4), ("field", "12", 5)] {
        let (a, b, c) =
            (scratch(&format!("{regime}-a")), scratch(&format!("{regime}-b")), scratch(&format!("{regime}-c")));
        generate(regime, "3", episodes, &a);
        generate(regime, "3", episodes, &b);
        generate(regime, "4", episodes, &c);
        let (fa, fb, fc) = (files(&a), files(&b), files(&c));
        assert_eq!(fa.len(), expected, "{regime}: {:?}", fa.iter().map(|f| &f.0).collect::<Vec<_>>());
        assert!(fa == fb, "{regime}: same seed, different bytes");
        let test = |f: &[(String, Vec<u8>)]| f.iter().find(|(n, _)| n == "test.npz").map(|(_, b)| b.clone());
        assert_ne!(test(&fa), test(&fc), "{regime}: another seed, same test split");
        for d in [a, b, c] {
            std::fs::remove_dir_all(d).expect("cleanup");
        }
    }
}

/// numpy reads every split with nothing but `numpy.load`, and the arrays obey
/// the documented format. Uses `$CONEMAP_PYTHON` (set by scripts/test.sh) or
/// `python3`; a Python without numpy fails the test rather than skipping it.
#[test]
fn numpy_reads_the_dataset() {
    let dir = scratch("numpy");
    generate("challenging", "5", "30", &dir);
    generate("field", "5", "8", &dir.join("field"));
    let python = std::env::var("CONEMAP_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = r#"
import json, sys
import numpy as np
for d in sys.argv[1:]:
    meta = json.load(open(f"{d}/meta.json"))
    for split in ("train", "val", "test"):
        z = np.load(f"{d}/{split}.npz")
        E, T, N = z["d_obs"].shape
        assert (E, T, N) == tuple(meta["splits"][split][k] for k in ("episodes", "steps", "slots")), split
        want = {"pose": (np.float32, (E, T, 2)), "d_obs": (np.float32, (E, T, N)), "mask": (np.uint8, (E, T, N)),
                "d_gt": (np.float32, (E, T, N)), "nlos": (np.uint8, (E, T, N)), "burst": (np.uint8, (E, T, N)),
                "anchors": (np.float32, (E, N, 2)), "slot_valid": (np.uint8, (E, N)), "n_anchors": (np.uint8, (E,)),
                "layout": (np.uint32, (E,)), "episode": (np.uint32, (E,)), "height": (np.float32, (E, N)),
                "calibrated": (np.uint8, (E, N))}
        for name, (dtype, shape) in want.items():
            assert z[name].dtype == dtype and z[name].shape == shape, (name, z[name].dtype, z[name].shape)
        valid = z["slot_valid"].astype(bool)
        gt = np.hypot(np.hypot(z["pose"][:, :, None, 0].astype(np.float64) - z["anchors"][:, None, :, 0],
                               z["pose"][:, :, None, 1].astype(np.float64) - z["anchors"][:, None, :, 1]),
                      z["height"][:, None, :])
        v3 = np.broadcast_to(valid[:, None, :], (E, T, N))
        assert np.allclose(z["d_gt"][v3], gt[v3], rtol=1e-6, atol=1e-5), "d_gt is the slant range sqrt(|pose - anchor|^2 + height^2)"
        assert (z["d_gt"][~v3] == 0).all() and (z["mask"][~v3] == 0).all()
        assert (z["d_obs"][z["mask"] == 0] == 0).all(), "d_obs is 0 where mask is 0"
        assert (z["n_anchors"] == valid.sum(axis=1)).all()
        assert (z["height"][~valid] == 0).all()
        # The episode regimes are planar; the field site's tag is above its anchors.
        assert (z["height"][valid] > 0).all() if meta["regime"] == "field" else (z["height"] == 0).all()
print("numpy ok")
"#;
    let out =
        Command::new(&python).args(["-c", script, utf8(&dir), utf8(&dir.join("field"))]).output().unwrap_or_else(|e| {
            panic!("cannot run {python} ({e}); scripts/test.sh sets CONEMAP_PYTHON to a venv with numpy")
        });
    assert!(ok(&out).contains("numpy ok"));
    std::fs::remove_dir_all(dir).expect("cleanup");
}

#[test]
fn stats_reports_the_calibration_figures() {
    let dir = scratch("stats");
    let summary = generate("challenging", "7", "60", &dir);
    assert!(summary.contains("NLOS share of observed samples"), "{summary}");
    let json = dir.join("stats.json");
    let text = ok(&sim_feeder(&["stats", "--data", utf8(&dir), "--split", "val", "--json", utf8(&json)]));
    assert!(text.contains("| overall |") && text.contains("| NLOS |") && text.contains("p99"), "{text}");
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
    let share = figures["nlos_share"].as_f64().expect("nlos_share");
    assert!((0.5..1.0).contains(&share), "challenging NLOS share {share}");
    assert!(figures["overall"]["mse_m2"].as_f64().expect("mse") > figures["los"]["mse_m2"].as_f64().expect("mse"));
    std::fs::remove_dir_all(dir).expect("cleanup");
}

#[test]
fn an_unknown_regime_is_refused() {
    let err = failed(&sim_feeder(&["generate", "--regime", "foggy", "--out", "/tmp/never"]));
    assert!(err.contains("foggy") && err.contains("challenging"), "{err}");
}

#[test]
fn a_measured_range_target_outside_the_field_regime_is_refused() {
    let dir = scratch("measured-challenging");
    let out = sim_feeder(
        &["generate", "--regime", "challenging", "--range-target", "measured", "--episodes", "4"]
            .iter()
            .copied()
            .chain(["--out", utf8(&dir)])
            .collect::<Vec<_>>(),
    );
    let err = failed(&out);
    assert!(err.contains("--range-target measured") && err.contains("challenging"), "{err}");
    assert!(!dir.join("meta.json").exists(), "nothing written");
}

#[test]
fn a_field_dataset_at_the_measured_target_says_where_each_range_was_measured() {
    let dir = scratch("measured-field");
    let out = sim_feeder(&[
        "generate",
        "--regime",
        "field",
        "--range-target",
        "measured",
        "--episodes",
        "12",
        "--out",
        utf8(&dir),
    ]);
    ok(&out);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).expect("meta")).expect("json");
    assert_eq!(meta["range_target"], "measured");
    let data = formats::dataset::Dataset::read_npz(&dir.join("train.npz")).expect("read");
    let moved = data
        .mask
        .indexed_iter()
        .filter(|(_, m)| **m == 1)
        .filter(|((e, t, s), _)| data.range_pose_at(*e, *t, *s) != [data.pose[[*e, *t, 0]], data.pose[[*e, *t, 1]]])
        .count();
    assert!(moved > 0, "ranges measured before the bin's close are placed where the tag was then");
}

#[test]
fn a_bad_preset_names_file_key_and_value_and_writes_nothing() {
    let dir = scratch("bad-preset");
    std::fs::create_dir_all(&dir).expect("dir");
    let text = include_str!("../presets/clean.toml").replacen("sigma_base_m = ", "sigma_base_m = -", 1);
    let preset = dir.join("negative.toml");
    std::fs::write(&preset, text).expect("preset");
    let out = dir.join("out");
    let err = failed(&sim_feeder(&["generate", "--regime", "clean", "--preset", utf8(&preset), "--out", utf8(&out)]));
    assert!(err.contains("negative.toml") && err.contains("noise.los.sigma_base_m") && err.contains("= -0."), "{err}");
    assert!(!out.exists(), "nothing written for a bad preset");
    std::fs::remove_dir_all(dir).expect("cleanup");
}

#[test]
fn an_unwritable_output_is_refused_with_its_path() {
    let dir = scratch("unwritable");
    std::fs::create_dir_all(&dir).expect("dir");
    let blocker = dir.join("a-file");
    std::fs::write(&blocker, "").expect("file");
    let out = blocker.join("dataset");
    let err = failed(&sim_feeder(&["generate", "--regime", "clean", "--episodes", "5", "--out", utf8(&out)]));
    assert!(err.contains("a-file"), "{err}");
    std::fs::remove_dir_all(dir).expect("cleanup");
}
