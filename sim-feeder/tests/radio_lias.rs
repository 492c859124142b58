//! The simulator's radios against the real ones: every LIAS drive's range
//! errors against the same drive with radios drawn from the fitted model
//! (`presets/radio-lias.toml`), each statistic inside its band; and the
//! shipped fit is what `fit-radio` gives on these recordings.

use std::path::PathBuf;

use calibration::reference::{Pair, TagGeometry, pairs};
use sim_feeder::radio::{RadioFit, compare, fit_radio};

/// The tags' height above the floor (the motion capture's mean, 0.970-0.973 m).
const TAG_HEIGHT_M: f64 = 0.972;

fn here() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The six drives, by run.
fn drives() -> Vec<(String, Vec<Vec<Pair>>)> {
    let data = here().join("../data/lias");
    let read = |name: &str| std::fs::read_to_string(data.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut out = Vec::new();
    for run in ["fast", "mid"] {
        let (uwb, mocap) = (format!("UWB_dynamic_exp_{run}.csv"), format!("motion_capture_dynamic_exp_{run}.csv"));
        let imported = recordings::lias::import(run, &read(&uwb), &uwb, &read(&mocap), &mocap)
            .unwrap_or_else(|e| panic!("import: {e}"));
        let geometry = TagGeometry { lever_arm: formats::LeverArm::default(), tag_height_m: TAG_HEIGHT_M };
        out.push((run.to_string(), imported.iter().map(|d| pairs(&d.events, &d.survey, geometry).0).collect()));
    }
    out
}

#[test]
fn simulated_radios_match_both_lias_runs_within_the_bands() {
    let path = here().join("presets/radio-lias.toml");
    let shipped = RadioFit::from_toml(&std::fs::read_to_string(&path).expect("the shipped fit"), "shipped")
        .unwrap_or_else(|e| panic!("{e}"));
    let drives = drives();
    let mut failed = Vec::new();
    for (run, tags) in &drives {
        let c = compare(tags, &shipped, 7);
        println!("{}", c.markdown(run));
        if !c.holds() {
            failed.push(run.clone());
        }
    }
    assert!(failed.is_empty(), "outside a band: {failed:?}");

    // The shipped fit is the one these recordings give (the logs round
    // ranges to 0.1 mm and places to 1e-9 degrees: equal to a part in a thousand).
    let all: Vec<Vec<Pair>> = drives.into_iter().flat_map(|(_, tags)| tags).collect();
    let fresh = fit_radio(&all);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * a.abs().max(b.abs()) + 1e-6;
    for (what, a, b) in [
        ("bias_mean_m", fresh.radio.bias_mean_m, shipped.radio.bias_mean_m),
        ("bias_sd_m", fresh.radio.bias_sd_m, shipped.radio.bias_sd_m),
        ("scale_mean", fresh.radio.scale_mean, shipped.radio.scale_mean),
        ("scale_sd", fresh.radio.scale_sd, shipped.radio.scale_sd),
        ("los_sigma_m", fresh.los_sigma_m, shipped.los_sigma_m),
        ("outlier_prob", fresh.outlier_prob, shipped.outlier_prob),
    ] {
        assert!(close(a, b), "{what}: fitted {a}, shipped {b}");
    }
}
