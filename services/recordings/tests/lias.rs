//! The LIAS import on the real recordings in `data/lias`, checked against the
//! authors' own calibration: a wrong time alignment, quaternion order or tag
//! offset moves the fitted biases and slopes away from theirs.

use std::path::PathBuf;

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/lias")
}

fn read(name: &str) -> String {
    let path = data().join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn fits_come_out_close_to_the_authors_calibration() {
    let mut drives = Vec::new();
    for run in ["fast", "mid"] {
        let uwb = format!("UWB_dynamic_exp_{run}.csv");
        let mocap = format!("motion_capture_dynamic_exp_{run}.csv");
        let imported = recordings::lias::import(run, &read(&uwb), &uwb, &read(&mocap), &mocap)
            .unwrap_or_else(|e| panic!("import: {e}"));
        assert_eq!(imported.len(), 3);
        for d in imported {
            let ranges = d.events.iter().filter(|e| matches!(e, formats::eventlog::Event::Range { .. })).count();
            assert!(ranges > 90_000, "{}: {ranges} ranges", d.name);
            let h = d.tag_height_m.unwrap_or(f64::NAN);
            assert!((0.9..1.0).contains(&h), "{}: tag height {h}", d.name);
            drives.push((run, d));
        }
    }
    let check = recordings::check::check(&drives, &read("authors-calibration/calibration.csv"), "authors")
        .unwrap_or_else(|e| panic!("check: {e}"));
    assert_eq!(check.pairs.len(), 48, "2 runs x 3 tags x 8 anchors");
    println!(
        "bias diff mean {:+.4} (|.| {:.4}) m, slope diff mean {:+.4} (|.| {:.4}), residual MAD {:.4} m (authors' calibration {:.4}, sigma {:.4})",
        check.bias_diff_mean_m,
        check.bias_diff_mean_abs_m,
        check.slope_diff_mean,
        check.slope_diff_mean_abs,
        check.residual_mad_median_m,
        check.authors_residual_mad_median_m,
        check.authors_sigma_median_m
    );
    // No systematic offset from theirs, and each pair within a few centimetres and a per cent.
    assert!(check.bias_diff_mean_m.abs() < 0.02, "{}", check.bias_diff_mean_m);
    assert!(check.slope_diff_mean.abs() < 0.006, "{}", check.slope_diff_mean);
    assert!(check.bias_diff_mean_abs_m < 0.05, "{}", check.bias_diff_mean_abs_m);
    assert!(check.slope_diff_mean_abs < 0.015, "{}", check.slope_diff_mean_abs);
    // Fitted on one run, ours does at least as well as theirs on the other.
    assert!(check.residual_mad_median_m <= 1.05 * check.authors_residual_mad_median_m, "{check:?}");
}
