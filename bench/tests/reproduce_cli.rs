//! `reproduce --quick`, the whole chain on small data, as CI runs it.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::process::Command;

#[test]
fn the_quick_reproduction_trains_evaluates_and_writes_every_table() {
    let dir = std::env::temp_dir().join(format!("conemap-reproduce-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (work, docs) = (dir.join("work"), dir.join("docs"));
    // `reproduce --quick` with `extra` flags, into `work` and `docs`; it must succeed.
    let reproduce = |extra: &[&str]| {
        let run = Command::new(env!("CARGO_BIN_EXE_reproduce"))
            .args(extra)
            .args(["--quick", "--work", work.to_str().unwrap(), "--reports", docs.to_str().unwrap()])
            .arg("--field-model")
            .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/proposed-sites-h64"))
            .output()
            .expect("run reproduce");
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    };
    reproduce(&["--forecast-seeds", "2"]);
    let page = std::fs::read_to_string(docs.join("RESULTS.md")).unwrap();
    for needle in [
        "--quick",
        "The decoder question",
        "as written (hh, c, p)",
        "with the same-step feature (hh, c, p, h)",
        "The paper's protocol beside ours",
        "### Training seeds",
        "pretraining lowers the overall MSE by more than the spread over training seeds",
        "| validation IoU (the paper's) |",
        "overall MSE is at most 0.35x PoseKalman's",
        "IoU is above the raw ranges' by more than the spread over training seeds",
        "learned weights map at least as well as oracle weights",
        "| Full model, forecast pretext (beyond the paper) | 7, 8 |",
        "a stage 1 that forecasts lowers the overall MSE below the paper's stage 1",
        "Component ablation",
        "### Geometric yardsticks (challenging test split, beyond the paper)",
        "| geometric | causal | oracle |",
        "by how many LOS ranges the sample's stream had had",
        "| proposed |",
        "the proposed model has the lowest overall MSE of all methods",
        "removing pose hurts most, then context, then pretraining",
        "w/o pretraining",
        "w/o context (runtime)",
        "w/o pose (runtime)",
        "| proposed |",
        "## Evaluation: challenging",
        "## Evaluation: clean",
        "## Field evaluation (paper section 5.1)",
        "| Raw (calibrated input) |",
        "| Proposed method (field-calibrated) |",
        "The paper's trapezoid (never trained on)",
        "lane-closure-taper",
    ] {
        assert!(page.contains(needle), "RESULTS.md lacks `{needle}`:\n{page}");
    }
    // Every method is also mapped with the robust (Huber) loss, beside least squares.
    for regime in ["challenging", "clean"] {
        let report = std::fs::read_to_string(docs.join("eval").join(regime).join("report.md")).unwrap();
        assert!(report.contains("With a robust mapper (Huber IRLS"), "{regime}: no robust-mapper table");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(docs.join("eval").join(regime).join("report.json")).unwrap())
                .unwrap();
        for m in json["methods"].as_array().unwrap() {
            let iou = m["eval"]["map_robust"]["iou_mean"].as_f64();
            assert!(iou.is_some_and(|v| (0.0..=1.0).contains(&v)), "{regime} {}: robust IoU {iou:?}", m["name"]);
        }
    }
    let bounds: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(docs.join("eval/challenging/bounds/report.json")).unwrap())
            .unwrap();
    let on: Vec<&str> =
        bounds["on_estimates"].as_array().unwrap().iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert!(on.contains(&"proposed") && on.contains(&"posekalman"), "{on:?}");
    // The field section comes before the notes and the per-regime reports, and its JSON has every method.
    let field_at = page.find("## Field evaluation").unwrap();
    assert!(field_at < page.find("## Evaluation: challenging").unwrap());
    let field: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(docs.join("eval/field/report.json")).unwrap()).unwrap();
    for m in ["raw", "kalman", "mlp", "posemlp", "posekalman", "proposed"] {
        let mse = field["held_out"][0]["huber"][m]["mse_m2"].as_f64();
        assert!(mse.is_some_and(|v| v.is_finite() && v > 0.0), "field {m}: {mse:?}");
    }
    assert!(field["trapezoid_calibrated"]["scored_episodes"].as_u64().unwrap() > 0);
    // --field-only rewrites that section alone, in place.
    let before = page.clone();
    reproduce(&["--field-only"]);
    let page = std::fs::read_to_string(docs.join("RESULTS.md")).unwrap();
    assert!(page.contains("reproduce -- --field-only --seed 7 --quick"), "{page}");
    assert_eq!(page[..field_at], before[..field_at], "the page before the field section is kept");
    assert_eq!(page.matches("## Field evaluation").count(), 1);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(docs.join("eval/proposed.json")).unwrap()).unwrap();
    let protocol = json["protocol"].as_array().unwrap();
    assert_eq!(protocol.len(), 4, "two decoders, two checkpoints each");
    assert!(protocol.iter().all(|r| r["iou"].as_f64().is_some_and(|v| (0.0..=1.0).contains(&v))), "{protocol:?}");
    let seeds = json["seeds"].as_array().unwrap();
    assert_eq!(seeds.len(), 8, "three seeds of the full model and of w/o pretraining, two of the forecast pretext");
    let mut seen: Vec<u64> = seeds.iter().map(|r| r["seed"].as_u64().unwrap()).collect();
    seen.sort_unstable();
    assert_eq!(seen, [7, 7, 7, 8, 8, 8, 9, 9]);
    let ablation = json["ablation"].as_array().unwrap();
    assert_eq!(ablation.len(), 4);
    assert!(ablation.iter().all(|r| r["mse_overall_m2"].as_f64().is_some_and(|v| v.is_finite() && v > 0.0)));
    for regime in ["challenging", "clean"] {
        for f in ["report.json", "report.md", "denoised/proposed.npz", "mapped/proposed.npz"] {
            assert!(docs.join("eval").join(regime).join(f).is_file(), "{regime}/{f}");
        }
    }
    // Each training kept both checkpoints, and, finished, not its resume state.
    let model = work.join("models/challenging-as-written");
    for f in ["config.json", "model.safetensors", "history.json", "history.png", "best-iou/model.safetensors"] {
        assert!(model.join(f).is_file(), "{f}");
    }
    assert!(!model.join("checkpoint").exists(), "a finished training keeps no checkpoint");
    std::fs::remove_dir_all(&dir).unwrap();
}
