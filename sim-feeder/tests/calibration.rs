//! The built-in presets are calibrated on the paper's baseline figures: every
//! target of `sim_feeder::calibration` is inside its band on the seed-7 test
//! split at the presets' full (paper) size, as `sim-feeder report` measures it.

// A test that cannot go on should stop.
#![allow(clippy::expect_used)]

use sim_feeder::calibration::{markdown, measure_preset, targets};
use sim_feeder::preset::{EpisodePreset, Regime};

fn assert_calibrated(regime: Regime) {
    let preset = EpisodePreset::builtin(regime).expect("built-in preset");
    let baselines = measure_preset(&preset, 7, None, || {}).expect("measured");
    let targets = targets(regime, &baselines);
    assert!(!targets.is_empty());
    let missed: Vec<_> = targets.iter().filter(|t| !t.in_band).map(|t| t.figure).collect();
    assert!(missed.is_empty(), "{}: outside their bands: {missed:?}\n{}", regime.name(), markdown(&targets));
}

#[test]
fn the_challenging_regime_meets_every_calibration_target() {
    assert_calibrated(Regime::Challenging);
}

#[test]
fn the_clean_regime_meets_every_calibration_target() {
    assert_calibrated(Regime::Clean);
}
