//! Every shipped model against its own recorded score (`score.json`,
//! written by `score-models`): scored again on the same unseen data of
//! today's simulator, it must give the same figures, and beat the raw ranges.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::Path;

use bench::model_score::{SCORE_FILE, read, score};

/// Relative agreement asked of a figure scored again: the same code on the
/// same data gives the same bits on one machine; another CPU may round a
/// few operations differently.
const AGREE: f64 = 1e-5;

#[test]
fn every_shipped_model_gives_its_recorded_score_and_beats_the_raw_ranges() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut checked = 0;
    for entry in std::fs::read_dir(&models).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.join("config.json").is_file() {
            continue;
        }
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        assert!(dir.join(SCORE_FILE).is_file(), "{name} has no {SCORE_FILE}: run `score-models --only {name}`");
        let recorded = read(&dir).unwrap();
        assert_eq!(recorded.model, name);
        let again = score(&dir, &name, &recorded.data).unwrap();
        assert_eq!(again.ranges, recorded.ranges, "{name}: ranges scored");
        for (what, a, r) in
            [("raw MSE", again.raw_mse_m2, recorded.raw_mse_m2), ("model MSE", again.mse_m2, recorded.mse_m2)]
        {
            assert!((a - r).abs() <= AGREE * r.abs(), "{name}: {what} {a} now, {r} recorded");
        }
        assert!(recorded.ratio < 1.0, "{name}: MSE {:.4} against raw {:.4}", recorded.mse_m2, recorded.raw_mse_m2);
        eprintln!("{name}: {:.4} m^2 against raw {:.4} ({:.3}x)", again.mse_m2, again.raw_mse_m2, again.ratio);
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} models found in {}", models.display());
}
