//! MLP / PoseMLP through the public API: training, the model directory, the
//! denoiser trait.

// Helpers outside `#[test]` functions unwrap too (clippy.toml only covers the tests).
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::PathBuf;

use denoisers::model_files::FileError;
use denoisers::weights_file::WeightsError;
use denoisers::{MlpConfig, MlpDenoiser, MlpError};
use formats::dataset::{Dataset, split_episodes};
use indicatif::ProgressBar;
use ndarray::{Array2, Axis};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use range_filters::{Denoiser, EpisodeInput, Raw};
use sim_feeder::preset::{EpisodePreset, Regime};
use training::mlp::train_mlp;

/// Episodes with a constant +1.5 m bias and small noise on every range, some
/// slots padded and some steps dropped: the raw MSE is about 2.3 m^2 and a
/// MLP learns most of it away in a few dozen epochs.
fn biased(episodes: usize, steps: usize, seed: u64) -> Dataset {
    let slots = 6;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Dataset::zeros(episodes, steps, slots);
    for e in 0..episodes {
        let real = 3 + e % 4;
        for s in 0..real {
            data.slot_valid[[e, s]] = 1;
            data.anchors[[e, s, 0]] = rng.random_range(-30.0..30.0);
            data.anchors[[e, s, 1]] = rng.random_range(-30.0..30.0);
        }
        data.n_anchors[e] = real as u8;
        let (mut x, mut y) = (0.0f32, 0.0f32);
        for t in 0..steps {
            x += rng.random_range(-0.1..0.12);
            y += rng.random_range(-0.1..0.12);
            data.pose[[e, t, 0]] = x;
            data.pose[[e, t, 1]] = y;
            for s in 0..real {
                let d_gt = (x - data.anchors[[e, s, 0]]).hypot(y - data.anchors[[e, s, 1]]);
                data.d_gt[[e, t, s]] = d_gt;
                if rng.random_range(0.0..1.0) < 0.85 {
                    data.mask[[e, t, s]] = 1;
                    data.d_obs[[e, t, s]] = d_gt + 4.0 + rng.random_range(-0.1..0.1);
                }
            }
        }
    }
    data
}

fn small(with_pose: bool) -> MlpConfig {
    MlpConfig { with_pose, hidden: 64, layers: 2, epochs: 40, batch_size: 64, learning_rate: 3e-3, seed: 11 }
}

fn episode(data: &Dataset, e: usize) -> EpisodeInput<'_> {
    range_filters::split::episode(data, e, false)
}

/// A fresh directory for one test.
fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("denoiser-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn trained(with_pose: bool) -> MlpDenoiser {
    let (model, _) = train_mlp(&biased(12, 60, 1), &biased(4, 60, 2), &small(with_pose), &ProgressBar::hidden())
        .expect("training succeeds");
    model
}

#[test]
fn training_beats_the_raw_input_on_validation() {
    for with_pose in [false, true] {
        let (train, val) = (biased(12, 60, 1), biased(4, 60, 2));
        let (model, history) = train_mlp(&train, &val, &small(with_pose), &ProgressBar::hidden()).unwrap();
        assert_eq!(model.name(), if with_pose { "posemlp" } else { "mlp" });
        assert_eq!(history.epochs.len(), 40);
        assert!(history.raw_val_mse_m2 > 10.0, "raw {}", history.raw_val_mse_m2);
        assert!(
            history.best_val_mse_m2 < 0.8 * history.raw_val_mse_m2,
            "best {} vs raw {}",
            history.best_val_mse_m2,
            history.raw_val_mse_m2
        );
        // The kept checkpoint is the best epoch, and it is what the model scores.
        let best = history.epochs.iter().map(|e| e.val_mse_m2).fold(f64::INFINITY, f64::min);
        assert_eq!(history.best_val_mse_m2, best);
        assert_eq!(history.epochs[history.best_epoch - 1].val_mse_m2, best);
        let scored = mse(&model, &val);
        assert!((scored - best).abs() < 1e-3 * best, "trait path {scored} vs training {best}");
    }
}

#[test]
fn training_beats_the_raw_input_on_simulated_challenging_episodes() {
    let mut preset = EpisodePreset::builtin(Regime::Challenging).expect("builtin preset");
    preset.dataset.steps = 100;
    let all = sim_feeder::regime::generate(&preset, 7, 160, || {});
    let split = split_episodes(160, 7);
    let (train, val) = (all.select(&split.train), all.select(&split.val));
    let cfg = MlpConfig { hidden: 64, epochs: 20, batch_size: 128, learning_rate: 3e-3, ..small(false) };
    let (model, history) = train_mlp(&train, &val, &cfg, &ProgressBar::hidden()).unwrap();
    assert!(history.best_val_mse_m2 < history.raw_val_mse_m2, "{history:?}");
    assert!(mse(&model, &val) < mse(&Raw, &val));
}

/// Bitwise-equal outputs on a few episodes.
fn same_outputs(a: &MlpDenoiser, b: &MlpDenoiser) -> bool {
    let data = biased(3, 40, 4);
    (0..3).all(|e| {
        let (x, y) = (a.denoise(&episode(&data, e)), b.denoise(&episode(&data, e)));
        x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits())
    })
}

#[test]
fn the_same_seed_gives_the_same_model() {
    let (a, b) = (trained(true), trained(true));
    assert!(same_outputs(&a, &b));
    let losses = |m: &MlpDenoiser| -> Vec<(f64, f64)> {
        m.history().unwrap().epochs.iter().map(|e| (e.train_mse_m2, e.val_mse_m2)).collect()
    };
    assert_eq!(losses(&a), losses(&b));
    let other = train_mlp(
        &biased(12, 60, 1),
        &biased(4, 60, 2),
        &MlpConfig { seed: 12, ..small(true) },
        &ProgressBar::hidden(),
    )
    .unwrap()
    .0;
    assert!(!same_outputs(&a, &other));
}

#[test]
fn a_model_is_a_shareable_trait_object() {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<MlpDenoiser>();
    let boxed: Box<dyn Denoiser> = Box::new(trained(false));
    let data = biased(1, 10, 3);
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..2).map(|_| s.spawn(|| boxed.denoise(&episode(&data, 0)))).collect();
        let outs: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        assert_eq!(outs[0], outs[1]);
    });
}

#[test]
fn masked_slots_come_out_exactly_zero() {
    let model = trained(true);
    let data = biased(3, 40, 9);
    for e in 0..3 {
        let input = episode(&data, e);
        let out = model.denoise(&input);
        for ((o, m), d) in out.iter().zip(input.mask).zip(input.d_obs) {
            if *m == 0 {
                assert_eq!(o.to_bits(), 0.0f32.to_bits());
            } else {
                assert!(o.is_finite() && (o - d).abs() < 10.0, "observed slot {o} far from {d}");
            }
        }
    }
}

#[test]
fn streaming_gives_the_batch_numbers() {
    for with_pose in [false, true] {
        let model = trained(with_pose);
        let data = biased(2, 50, 5);
        for e in 0..2 {
            let input = episode(&data, e);
            let batch = model.denoise(&input);
            let mut stream = model.streaming(input.slots());
            let mut row = vec![0.0f32; input.slots()];
            for t in 0..input.steps() {
                stream.step(&input.step(t), &mut row);
                for (s, v) in row.iter().enumerate() {
                    assert!((v - batch[[t, s]]).abs() <= 1e-5, "step {t} slot {s}: {v} vs {}", batch[[t, s]]);
                }
            }
        }
    }
}

#[test]
fn fewer_slots_read_as_unobserved_and_extra_slots_are_zero() {
    let model = trained(false);
    let data = biased(1, 30, 3);
    let full = model.denoise(&episode(&data, 0));
    // Drop the last slot (always padded in `biased`'s first episode).
    let narrow = data.d_obs.index_axis(Axis(0), 0).slice_move(ndarray::s![.., ..5]).to_owned();
    let narrow_mask = data.mask.index_axis(Axis(0), 0).slice_move(ndarray::s![.., ..5]).to_owned();
    let valid = data.slot_valid.index_axis(Axis(0), 0).slice_move(ndarray::s![..5]).to_owned();
    let out = model.denoise(&EpisodeInput::new(
        data.pose.index_axis(Axis(0), 0),
        narrow.view(),
        narrow_mask.view(),
        valid.view(),
    ));
    assert_eq!(out, full.slice(ndarray::s![.., ..5]).to_owned());
    // A wider episode than the model: the extra slot is not estimated.
    let mut wide_obs = Array2::<f32>::zeros((30, 7));
    let mut wide_mask = Array2::<u8>::zeros((30, 7));
    wide_obs.slice_mut(ndarray::s![.., ..6]).assign(&data.d_obs.index_axis(Axis(0), 0));
    wide_mask.slice_mut(ndarray::s![.., ..6]).assign(&data.mask.index_axis(Axis(0), 0));
    wide_obs.column_mut(6).fill(10.0);
    wide_mask.column_mut(6).fill(1);
    let valid = ndarray::Array1::<u8>::ones(7);
    let out = model.denoise(&EpisodeInput::new(
        data.pose.index_axis(Axis(0), 0),
        wide_obs.view(),
        wide_mask.view(),
        valid.view(),
    ));
    assert_eq!(out.slice(ndarray::s![.., ..6]), full);
    assert!(out.column(6).iter().all(|v| *v == 0.0));
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let model = trained(true);
    let dir = scratch_dir("roundtrip");
    model.save(&dir).unwrap();
    for file in ["model.safetensors", "config.json", "history.json"] {
        assert!(dir.join(file).is_file(), "{file} written");
    }
    let loaded = MlpDenoiser::load(&dir).unwrap();
    assert_eq!(loaded.config(), model.config());
    assert_eq!(loaded.slots(), 6);
    assert_eq!(loaded.name(), "posemlp");
    assert!(same_outputs(&model, &loaded));
    let (h, g) = (model.history().unwrap(), loaded.history().unwrap());
    assert_eq!((h.best_epoch, h.epochs.len(), h.train_rows), (g.best_epoch, g.epochs.len(), g.train_rows));
    assert!((h.best_val_mse_m2 - g.best_val_mse_m2).abs() <= 1e-12 * h.best_val_mse_m2);
    // Saving again over the same directory works, and gives the same bytes.
    let weights = std::fs::read(dir.join("model.safetensors")).unwrap();
    for _ in 0..4 {
        loaded.save(&dir).unwrap();
        assert!(std::fs::read(dir.join("model.safetensors")).unwrap() == weights, "saving again gives the same bytes");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Save `model`, then rewrite one key of `config.json` to `value`.
fn with_config_key(model: &MlpDenoiser, test: &str, key: &str, value: serde_json::Value) -> PathBuf {
    let dir = scratch_dir(test);
    model.save(&dir).unwrap();
    let path = dir.join("config.json");
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    json["config"][key] = value;
    std::fs::write(&path, json.to_string()).unwrap();
    dir
}

#[test]
fn loading_with_the_wrong_config_names_the_tensor() {
    let model = trained(false);

    let dir = with_config_key(&model, "hidden", "hidden", 48.into());
    match MlpDenoiser::load(&dir) {
        Err(MlpError::Weights(WeightsError::TensorShape { tensor, expected, found, .. })) => {
            assert!(tensor.starts_with("hidden.0."), "{tensor}");
            assert_ne!(expected, found);
        }
        other => panic!("expected a shape error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = with_config_key(&model, "pose", "with_pose", true.into());
    match MlpDenoiser::load(&dir) {
        Err(e @ MlpError::Weights(WeightsError::TensorShape { .. })) => {
            let text = e.to_string();
            assert!(
                text.contains("hidden.0.weight") && text.contains("[14, 64]") && text.contains("[12, 64]"),
                "{text}"
            );
        }
        other => panic!("expected a shape error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = with_config_key(&model, "layers", "layers", 3.into());
    match MlpDenoiser::load(&dir) {
        Err(MlpError::Weights(WeightsError::MissingTensor { tensor, .. })) => {
            assert!(tensor.starts_with("hidden.2."), "{tensor}")
        }
        other => panic!("expected a missing tensor, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = with_config_key(&model, "fewer-layers", "layers", 1.into());
    match MlpDenoiser::load(&dir) {
        Err(MlpError::Weights(
            WeightsError::UnexpectedTensor { tensor, .. } | WeightsError::TensorShape { tensor, .. },
        )) => {
            assert!(tensor.starts_with("hidden.1.") || tensor.starts_with("head."), "{tensor}")
        }
        other => panic!("expected an unexpected tensor, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = with_config_key(&model, "unknown-key", "dropout", 0.1.into());
    match MlpDenoiser::load(&dir) {
        Err(e @ MlpError::File(FileError::Json { .. })) => {
            let text = format!("{e}: {}", std::error::Error::source(&e).map(|s| s.to_string()).unwrap_or_default());
            assert!(text.contains("dropout"), "{text}");
        }
        other => panic!("expected a JSON error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn loading_reports_missing_files() {
    let model = trained(false);
    let dir = scratch_dir("missing");
    assert!(
        matches!(MlpDenoiser::load(&dir), Err(MlpError::File(FileError::Missing { path })) if path.ends_with("config.json"))
    );
    model.save(&dir).unwrap();
    std::fs::remove_file(dir.join("model.safetensors")).unwrap();
    assert!(
        matches!(MlpDenoiser::load(&dir), Err(MlpError::File(FileError::Missing { path })) if path.ends_with("model.safetensors"))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_nan_loss_stops_training_naming_epoch_and_batch() {
    let mut train = biased(4, 20, 1);
    train.d_obs.iter_mut().zip(&train.mask).filter(|(_, m)| **m == 1).for_each(|(d, _)| *d = f32::NAN);
    let result = train_mlp(&train, &biased(2, 20, 2), &small(false), &ProgressBar::hidden());
    match result {
        Err(e @ MlpError::NonFiniteLoss { epoch: 1, batch: 0, .. }) => {
            assert!(e.to_string().contains("epoch 1, batch 0"), "{e}")
        }
        other => panic!("expected a NaN loss error, got {other:?}"),
    }
}

#[test]
fn bad_configs_and_splits_are_rejected() {
    let (train, val) = (biased(2, 10, 1), biased(1, 10, 2));
    let bar = ProgressBar::hidden();
    let cfg = MlpConfig { epochs: 0, ..small(false) };
    assert!(matches!(train_mlp(&train, &val, &cfg, &bar), Err(MlpError::Config { key: "epochs", .. })));
    let cfg = MlpConfig { learning_rate: f64::NAN, ..small(false) };
    assert!(matches!(train_mlp(&train, &val, &cfg, &bar), Err(MlpError::Config { key: "learning_rate", .. })));
    let empty = Dataset::zeros(0, 10, 6);
    assert!(matches!(train_mlp(&train, &empty, &small(false), &bar), Err(MlpError::EmptySplit { split: "val" })));
    let narrow = Dataset::zeros(1, 10, 5);
    assert!(matches!(
        train_mlp(&train, &narrow, &small(false), &bar),
        Err(MlpError::SlotMismatch { train: 6, val: 5 })
    ));
}

/// Masked MSE over a whole split (NaN when nothing is observed).
fn mse(denoiser: &dyn range_filters::Denoiser, data: &formats::dataset::Dataset) -> f64 {
    range_filters::dataset_mse(denoiser, data).unwrap_or(f64::NAN)
}
