//! The shipped models (the default H = 64 and the full-size H = 256) load and
//! denoise unseen episodes of the regime they were trained on far better than
//! the raw ranges.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::Path;

use denoisers::proposed::ProposedDenoiser;
use ndarray::Axis;
use range_filters::{Denoiser, EpisodeInput};
use sim_feeder::preset::Regime;

#[test]
fn the_shipped_model_halves_the_raw_error_on_unseen_challenging_episodes() {
    halves_the_raw_error("proposed-h64", 64);
}

#[test]
fn the_full_size_model_halves_the_raw_error_on_unseen_challenging_episodes() {
    halves_the_raw_error("proposed-h256", 256);
}

fn halves_the_raw_error(name: &str, hidden: usize) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models").join(name);
    let model = ProposedDenoiser::load(&dir).unwrap();
    assert_eq!(model.file().model.hidden, hidden);
    // Seed 99: not the seed-7 dataset the model was trained on.
    let data = sim_feeder::regime::builtin_sample(Regime::Challenging, 99, 24).unwrap();
    let (mut raw, mut ours, mut n) = (0.0f64, 0.0f64, 0usize);
    each_range(&model, &data, None, |o, h| {
        raw += o.powi(2);
        ours += h.powi(2);
        n += 1;
    });
    let (raw, ours) = (raw / n as f64, ours / n as f64);
    assert!(ours < 0.5 * raw, "{name} MSE {ours:.3} against raw {raw:.3}");
}

/// Every observed range of `data` through `model` (told `calibrated` of each
/// slot where given): `f(raw error, denoised error)` against the truth.
fn each_range(
    model: &ProposedDenoiser,
    data: &formats::dataset::Dataset,
    calibrated: Option<&ndarray::Array2<u8>>,
    mut f: impl FnMut(f64, f64),
) {
    for e in 0..data.shape().episodes {
        let input = EpisodeInput {
            calibrated: calibrated.map(|c| c.index_axis(Axis(0), e)),
            pose: data.pose.index_axis(Axis(0), e),
            d_obs: data.d_obs.index_axis(Axis(0), e),
            mask: data.mask.index_axis(Axis(0), e),
            slot_valid: data.slot_valid.index_axis(Axis(0), e),
            nlos: None,
        };
        let d_hat = model.denoise(&input);
        for ((h, (o, g)), m) in
            d_hat.iter().zip(input.d_obs.iter().zip(data.d_gt.index_axis(Axis(0), e))).zip(input.mask.iter())
        {
            if *m == 1 {
                f(f64::from(o - g), f64::from(h - g));
            }
        }
    }
}

#[test]
fn each_sites_model_says_which_instant_its_outputs_are_the_range_at() {
    let dir = |name: &str| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models").join(name);
    for (name, target) in [
        ("proposed-sites-h64", denoisers::proposed::RangeTarget::Close),
        ("proposed-sites-step-h64", denoisers::proposed::RangeTarget::Measured),
        ("proposed-radio-h64", denoisers::proposed::RangeTarget::Measured),
        ("proposed-h64", denoisers::proposed::RangeTarget::Close),
    ] {
        let model = ProposedDenoiser::load(&dir(name)).unwrap();
        assert_eq!(model.target(), target, "{name}");
    }
}

/// Signed and absolute error of the raw and the denoised ranges against the
/// slant truth over some test-range sites (never trained on, never chosen
/// on), every drive calibrated or none, the model told `flagged` of each
/// slot: `([raw bias, ours bias], [raw MAE, ours MAE])`.
fn radio_errors(model: &ProposedDenoiser, calibrated: bool, flagged: bool) -> ([f64; 2], [f64; 2]) {
    let base = sim_feeder::preset::FieldPreset::builtin().unwrap();
    let (mut bias, mut mae, mut n) = ([0.0f64; 2], [0.0f64; 2], 0usize);
    let from = sim_feeder::sites::FINAL_TEST_LAYOUTS_FROM + 100;
    for layout_id in from..from + 8 {
        let mut drive = sim_feeder::sites::draw(layout_id, &base);
        drive.calibrated = calibrated;
        let (data, _) = sim_feeder::generate::site_episodes(&drive, &base, 3, model.target()).unwrap();
        // The dataset's flags where the model is told them, else every slot as measured.
        let flags = if flagged { data.calibrated.clone() } else { data.calibrated.mapv(|_| 0) };
        each_range(model, &data, Some(&flags), |o, h| {
            for (k, v) in [o, h].into_iter().enumerate() {
                bias[k] += v;
                mae[k] += v.abs();
            }
            n += 1;
        });
    }
    assert!(n > 1000, "only {n} ranges");
    (bias.map(|b| b / n as f64), mae.map(|a| a / n as f64))
}

#[test]
fn the_radio_model_removes_an_uncalibrated_radios_bias_and_leaves_calibrated_ranges_alone() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/proposed-radio-h64");
    let model = ProposedDenoiser::load(&dir).unwrap();
    assert!(model.file().model.calibration_input && model.file().model.uncertainty);
    let (bias, mae) = radio_errors(&model, false, false);
    eprintln!("uncalibrated: bias {bias:?}, MAE {mae:?}");
    assert!(bias[0] > 0.1, "raw bias {:.3}: the sites' radios should read long", bias[0]);
    assert!(bias[1].abs() < 0.3 * bias[0], "uncalibrated: bias {:.3} against raw {:.3}", bias[1], bias[0]);
    assert!(mae[1] < 0.7 * mae[0], "uncalibrated: MAE {:.3} against raw {:.3}", mae[1], mae[0]);
    // Calibrated ranges keep only the NLOS excess: the model must not take
    // the radios' typical bias off them again, as it does when not told.
    let (bias, mae) = radio_errors(&model, true, true);
    let (told_not, _) = radio_errors(&model, true, false);
    eprintln!("calibrated: bias {bias:?}, MAE {mae:?}; not told: bias {told_not:?}");
    assert!(bias[1] > -0.03 && bias[1] < bias[0], "calibrated: bias {:.3} against raw {:.3}", bias[1], bias[0]);
    assert!(mae[1] < mae[0], "calibrated: MAE {:.3} against raw {:.3}", mae[1], mae[0]);
    assert!(told_not[1] < bias[1] - 0.05, "the flag matters: {:.3} not told against {:.3}", told_not[1], bias[1]);
}
