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
    for e in 0..24 {
        let input = EpisodeInput {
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
                raw += f64::from(o - g).powi(2);
                ours += f64::from(h - g).powi(2);
                n += 1;
            }
        }
    }
    let (raw, ours) = (raw / n as f64, ours / n as f64);
    assert!(ours < 0.5 * raw, "{name} MSE {ours:.3} against raw {raw:.3}");
}

#[test]
fn each_sites_model_says_which_instant_its_outputs_are_the_range_at() {
    let dir = |name: &str| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models").join(name);
    for (name, target) in [
        ("proposed-sites-h64", denoisers::proposed::RangeTarget::Close),
        ("proposed-sites-measured-h64", denoisers::proposed::RangeTarget::Measured),
        ("proposed-sites-step-h64", denoisers::proposed::RangeTarget::Measured),
        ("proposed-h64", denoisers::proposed::RangeTarget::Close),
    ] {
        let model = ProposedDenoiser::load(&dir(name)).unwrap();
        assert_eq!(model.target(), target, "{name}");
    }
}
