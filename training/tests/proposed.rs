//! Training the paper's network: it beats the raw input, is reproducible,
//! resumes bit for bit, and data-parallel workers take the same step as one.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use burn::tensor::Device;
use denoisers::proposed::{PoseEncoding, ProposedConfig};

/// Train and validation splits of `episodes` challenging episodes of `steps` steps.
fn challenging(steps: u64, seed: u64, episodes: usize) -> (formats::dataset::Dataset, formats::dataset::Dataset) {
    use sim_feeder::preset::{EpisodePreset, Regime};
    let mut preset = EpisodePreset::builtin(Regime::Challenging).unwrap();
    preset.dataset.steps = steps;
    let all = sim_feeder::regime::generate(&preset, seed, episodes, || {});
    let split = formats::dataset::split_episodes(episodes, seed);
    (all.select(&split.train), all.select(&split.val))
}

fn small() -> ProposedConfig {
    // The paper's network (absolute pose, the close as target), tiny.
    ProposedConfig { hidden: 16, decoder_hidden: 16, same_step_feature: true, ..ProposedConfig::paper() }
}

#[test]
fn two_stage_training_beats_the_raw_input() {
    use denoisers::proposed::TrainConfig;
    use indicatif::ProgressBar;
    use training::proposed::{train_proposed, validation_mse};
    let (train, val) = challenging(80, 9, 64);
    let cfg = TrainConfig {
        model: ProposedConfig {
            hidden: 16,
            decoder_hidden: 16,
            same_step_feature: false,
            pose_encoding: PoseEncoding::Absolute,
            target: Default::default(),
            range_step: false,
            uncertainty: false,
            calibration_input: false,
        },
        stage1_epochs: 1,
        stage2_epochs: 6,
        batch_episodes: 8,
        learning_rate: 3e-3,
        ..TrainConfig::small()
    };
    let trained = train_proposed(&train, &val, &cfg, None, &ProgressBar::hidden()).unwrap();
    let (model, history) = (trained.best_range, trained.history);
    assert_eq!(history.len(), 7);
    assert!(history.iter().all(|e| e.val_iou.is_some_and(|v| (0.0..=1.0).contains(&v))), "{history:?}");
    assert_eq!(history[0].stage, 1);
    let raw = {
        let (mut sum, mut n) = (0.0f64, 0.0f64);
        for ((o, g), m) in val.d_obs.iter().zip(&val.d_gt).zip(&val.mask) {
            if *m == 1 {
                sum += f64::from(o - g).powi(2);
                n += 1.0;
            }
        }
        sum / n
    };
    let best = history.iter().filter(|e| e.stage == 2).map(|e| e.val_mse_m2).fold(f64::INFINITY, f64::min);
    assert!(best < raw, "best validation MSE {best} against raw {raw}: {history:?}");
    let kept = validation_mse(&model, PoseEncoding::Absolute, &val, &Device::flex());
    assert!((kept - best).abs() < 1e-6 * best.max(1.0), "the kept model is the best epoch: {kept} vs {best}");
    let best_iou = history.iter().filter(|e| e.stage == 2).filter_map(|e| e.val_iou).fold(0.0, f64::max);
    let (_, iou) =
        training::proposed::validate(&trained.best_iou, PoseEncoding::Absolute, &val, &Device::flex()).unwrap();
    assert_eq!(iou, Some(best_iou), "the IoU checkpoint is the best-IoU epoch");
}

#[test]
fn anchor_dropout_changes_training_reproducibly_and_is_checked() {
    use denoisers::proposed::TrainConfig;
    use training::proposed::{TrainError, Trainer};
    let data = sim_feeder::regime::builtin_sample(sim_feeder::preset::Regime::Challenging, 5, 8).unwrap();
    let chunk: Vec<usize> = (0..8).collect();
    let loss = |anchor_dropout: f32, epoch: usize| {
        let cfg = TrainConfig { model: small(), anchor_dropout, ..TrainConfig::small() };
        let mut trainer = Trainer::new(&cfg);
        trainer.start_epoch(epoch);
        trainer.step(&data, &chunk, 2, cfg.learning_rate).unwrap()
    };
    // Same seed and epoch: the same anchors go, the same loss to the bit.
    assert_eq!(loss(0.3, 4).to_bits(), loss(0.3, 4).to_bits());
    // Other anchors go in another epoch, and dropping some changes the loss.
    assert_ne!(loss(0.3, 4), loss(0.3, 5));
    assert_ne!(loss(0.3, 4), loss(0.0, 4));
    // Without dropout the epoch changes nothing.
    assert_eq!(loss(0.0, 4).to_bits(), loss(0.0, 5).to_bits());
    let cfg = TrainConfig { model: small(), anchor_dropout: 1.0, ..TrainConfig::small() };
    let bar = indicatif::ProgressBar::hidden();
    match training::proposed::train_proposed(&data, &data, &cfg, None, &bar) {
        Err(e @ TrainError::AnchorDropout(_)) => assert!(e.to_string().contains("anchor_dropout"), "{e}"),
        other => panic!("expected the setting refused, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn a_resumed_run_ends_with_the_weights_of_an_uninterrupted_one() {
    use denoisers::proposed::TrainConfig;
    use indicatif::ProgressBar;
    use training::proposed::{Checkpoints, TrainError, denoise_split, train_proposed};
    let (train, val) = challenging(40, 10, 24);
    let cfg =
        TrainConfig { model: small(), stage1_epochs: 1, stage2_epochs: 2, batch_episodes: 6, ..TrainConfig::small() };
    let bar = ProgressBar::hidden();
    let whole = train_proposed(&train, &val, &cfg, None, &bar).unwrap();
    let dir = std::env::temp_dir().join(format!("conemap-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let paused = Checkpoints { dir: &dir, resume: false, stop_after_epochs: Some(2) };
    match train_proposed(&train, &val, &cfg, Some(paused), &bar) {
        Err(TrainError::Paused { epochs_done: 2 }) => {}
        other => panic!("expected a pause after 2 epochs, got {other:?}"),
    }
    // Only the latest epoch's state and the two best networks are kept.
    let mut files: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    files.sort();
    assert_eq!(files, ["best-iou-1.bpk", "best-range-1.bpk", "net-2.bpk", "optimizer-2.bpk", "progress.json"]);
    // Other settings are refused, naming the key.
    let other = TrainConfig { learning_rate: 0.5, ..cfg };
    let resume = Checkpoints { dir: &dir, resume: true, stop_after_epochs: None };
    match train_proposed(&train, &val, &other, Some(resume), &bar) {
        Err(e @ TrainError::ResumeMismatch { .. }) => assert!(e.to_string().contains("learning_rate"), "{e}"),
        other => panic!("expected a mismatch, got {other:?}"),
    }
    let resumed = train_proposed(&train, &val, &cfg, Some(resume), &bar).unwrap();
    assert_eq!(resumed.history.len(), 3);
    for (a, b) in resumed.history.iter().zip(&whole.history) {
        // Exactly: the resumed run's earlier epochs come back from progress.json.
        let key = |e: &denoisers::proposed::EpochRecord| (e.stage, e.epoch, e.train_loss, e.val_mse_m2, e.val_iou);
        assert_eq!(key(a), key(b));
    }
    let device = Device::flex();
    for (a, b) in [(&resumed.best_range, &whole.best_range), (&resumed.best_iou, &whole.best_iou)] {
        assert_eq!(
            denoise_split(a, PoseEncoding::Absolute, &val, &device),
            denoise_split(b, PoseEncoding::Absolute, &val, &device),
            "same bits"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();

    // Saved, a finished training keeps its model and loses its checkpoint;
    // it is then found finished under its own settings only.
    let model_dir = std::env::temp_dir().join(format!("conemap-finished-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&model_dir);
    let checkpoint = model_dir.join(training::proposed::CHECKPOINT_DIR);
    assert!(training::proposed::finished(&model_dir, &cfg).unwrap().is_none(), "nothing saved yet");
    let in_checkpoint = Checkpoints { dir: &checkpoint, resume: false, stop_after_epochs: None };
    let trained = train_proposed(&train, &val, &cfg, Some(in_checkpoint), &bar).unwrap();
    assert!(checkpoint.join("progress.json").exists());
    let history = trained.history.clone();
    training::proposed::save_trained(trained, &cfg, denoisers::proposed::Criterion::Iou, &model_dir).unwrap();
    assert!(!checkpoint.exists(), "a finished training's checkpoint is removed");
    assert!(model_dir.join("model.safetensors").exists());
    let found = training::proposed::finished(&model_dir, &cfg).unwrap().expect("finished");
    let key = |e: &denoisers::proposed::EpochRecord| (e.stage, e.epoch, e.train_loss, e.val_mse_m2, e.val_iou);
    assert_eq!(found.iter().map(key).collect::<Vec<_>>(), history.iter().map(key).collect::<Vec<_>>());
    assert!(training::proposed::finished(&model_dir, &other).unwrap().is_none(), "other settings: not this training");
    std::fs::remove_dir_all(&model_dir).unwrap();
}

#[test]
fn data_parallel_workers_take_the_same_step_as_one() {
    use denoisers::proposed::TrainConfig;
    use sim_feeder::preset::Regime;
    use training::proposed::{Trainer, validation_mse};
    let data = sim_feeder::regime::builtin_sample(Regime::Challenging, 8, 6).unwrap();
    let chunk: Vec<usize> = (0..6).collect();
    let after = |workers| {
        let cfg = TrainConfig { workers, model: small(), ..TrainConfig::small() };
        let mut trainer = Trainer::new(&cfg);
        let loss = trainer.step(&data, &chunk, 2, cfg.learning_rate).unwrap();
        (loss, validation_mse(&trainer.net().unwrap(), PoseEncoding::Absolute, &data, &Device::flex()))
    };
    let (one, two, three) = (after(1), after(2), after(3));
    let cfg = TrainConfig { model: small(), ..TrainConfig::small() };
    let before = validation_mse(&Trainer::new(&cfg).net().unwrap(), PoseEncoding::Absolute, &data, &Device::flex());
    assert!((before - one.1).abs() > 1e-3 * before, "the step moved the model: {before} -> {}", one.1);
    for (loss, mse) in [two, three] {
        assert!((loss - one.0).abs() <= 1e-5 * one.0.abs(), "loss {loss} vs {}", one.0);
        assert!((mse - one.1).abs() <= 1e-5 * one.1, "mse {mse} vs {}", one.1);
    }
}

#[test]
fn the_forecast_pretext_learns_in_stage_1_and_every_epoch_records_its_terms() {
    use denoisers::proposed::{Pretext, TrainConfig};
    use indicatif::ProgressBar;
    use training::proposed::{TrainError, train_proposed};
    let (train, val) = challenging(80, 12, 48);
    let cfg = TrainConfig {
        model: small(),
        stage1_epochs: 4,
        stage2_epochs: 1,
        batch_episodes: 4,
        learning_rate: 3e-3,
        pretext: Pretext::Forecast { steps: 10 },
        lambda_var: 1.0,
        ..TrainConfig::small()
    };
    let history = train_proposed(&train, &val, &cfg, None, &ProgressBar::hidden()).unwrap().history;
    let terms: Vec<_> = history.iter().map(|e| e.diagnostics.expect("every epoch measures stage 1's terms")).collect();
    for d in &terms {
        let values = [d.l_pred, d.l_reconstruct, d.l_forecast, d.feature_std, d.live_dims];
        assert!(values.iter().all(|v| v.is_finite() && *v >= 0.0), "{d:?}");
    }
    // Stage 1 learns its objective, and the variance term spreads the features.
    assert!(terms[3].l_forecast < terms[0].l_forecast, "forecast loss over stage 1: {terms:?}");
    assert!(terms[3].feature_std > terms[0].feature_std, "feature spread over stage 1: {terms:?}");

    // A horizon the episodes cannot hold is refused by name.
    let long = TrainConfig { pretext: Pretext::Forecast { steps: 80 }, ..cfg };
    match train_proposed(&train, &val, &long, None, &ProgressBar::hidden()) {
        Err(e @ TrainError::Setting(_)) => assert!(e.to_string().contains("forecast steps = 80"), "{e}"),
        other => panic!("expected a refused horizon, got {other:?}"),
    }
}

#[test]
fn the_uncertainty_output_learns_the_scale_of_the_errors() {
    use denoisers::proposed::TrainConfig;
    use indicatif::ProgressBar;
    use training::nets::ProposedNet;
    use training::proposed::train_proposed;
    let (train, val) = challenging(80, 9, 64);
    let cfg = TrainConfig {
        model: ProposedConfig { uncertainty: true, ..small() },
        stage1_epochs: 1,
        stage2_epochs: 6,
        batch_episodes: 8,
        learning_rate: 3e-3,
        ..TrainConfig::small()
    };
    // The shares of validation errors within one and two predicted sd.
    let coverage = |net: &ProposedNet| -> (f64, f64) {
        let pose = PoseEncoding::Absolute.encode_episodes(val.pose.view());
        let mask = val.mask.mapv(f32::from);
        let (d_hat, log_var) = net.denoise(pose.view(), val.d_obs.view(), mask.view(), None, &Device::flex());
        let log_var = log_var.expect("the network has the output");
        let (mut n, mut one, mut two) = (0.0f64, 0.0f64, 0.0f64);
        for (((&m, &s), &d), &g) in val.mask.iter().zip(&log_var).zip(&d_hat).zip(&val.d_gt) {
            if m != 0 {
                let (error, sigma) = ((d - g).abs(), (0.5 * s).exp());
                n += 1.0;
                one += f64::from(u8::from(error <= sigma));
                two += f64::from(u8::from(error <= 2.0 * sigma));
            }
        }
        (one / n, two / n)
    };
    let untrained = coverage(&ProposedNet::seeded(&cfg.model, &Device::flex(), cfg.seed));
    let net = train_proposed(&train, &val, &cfg, None, &ProgressBar::hidden()).unwrap().best_range;
    let (one, two) = coverage(&net);
    eprintln!("within 1 sd / 2 sd: untrained {untrained:.3?}, trained {one:.3} / {two:.3}");
    // The likelihood teaches the output the errors' scale: one sd covers about
    // the Gaussian's 68 %, two sd most (the errors are heavy-tailed).
    assert!((0.55..=0.8).contains(&one), "one predicted sd covers {one}");
    assert!((0.8..=1.0).contains(&two), "two predicted sd cover {two}");
    assert!((one - 0.683).abs() < (untrained.0 - 0.683).abs(), "trained {one} against untrained {untrained:?}");
}

/// The checkpoint directory the crash test's child trains in.
const CRASH_DIR_ENV: &str = "CONEMAP_TRAIN_CRASH_DIR";

/// The crash test's training: three epochs on a small split.
fn crash_training() -> (formats::dataset::Dataset, formats::dataset::Dataset, denoisers::proposed::TrainConfig) {
    let (train, val) = challenging(40, 11, 24);
    let cfg = denoisers::proposed::TrainConfig {
        model: small(),
        stage1_epochs: 1,
        stage2_epochs: 2,
        batch_episodes: 6,
        ..denoisers::proposed::TrainConfig::small()
    };
    (train, val, cfg)
}

#[test]
#[ignore = "the child the crash test starts: it goes on from epoch 1 and dies in the rename of epoch 2's progress"]
fn crashing_trainer() {
    use training::proposed::{Checkpoints, train_proposed};
    let Some(dir) = std::env::var_os(CRASH_DIR_ENV) else { return };
    let (train, val, cfg) = crash_training();
    let resume = Checkpoints { dir: std::path::Path::new(&dir), resume: true, stop_after_epochs: None };
    let _ = train_proposed(&train, &val, &cfg, Some(resume), &indicatif::ProgressBar::hidden());
    panic!("the checkpoint did not crash");
}

#[test]
fn a_training_crashed_between_a_checkpoint_write_and_rename_resumes_to_the_same_bits() {
    use training::proposed::{Checkpoints, TrainError, denoise_split, train_proposed};
    let (train, val, cfg) = crash_training();
    let bar = indicatif::ProgressBar::hidden();
    let whole = train_proposed(&train, &val, &cfg, None, &bar).unwrap();
    let dir = std::env::temp_dir().join(format!("conemap-train-crash-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let first = Checkpoints { dir: &dir, resume: false, stop_after_epochs: Some(1) };
    assert!(matches!(
        train_proposed(&train, &val, &cfg, Some(first), &bar),
        Err(TrainError::Paused { epochs_done: 1 })
    ));
    formats::staged::crash_child("crashing_trainer", "progress.json", &[(CRASH_DIR_ENV, dir.as_os_str())]).unwrap();
    // Epoch 2's network and optimiser were written beside a progress.json that still says
    // one epoch: going on repeats epoch 2 and ends with the uninterrupted run's weights.
    let resume = Checkpoints { dir: &dir, resume: true, stop_after_epochs: None };
    let resumed = train_proposed(&train, &val, &cfg, Some(resume), &bar).unwrap();
    assert_eq!(resumed.history.len(), whole.history.len());
    let device = Device::flex();
    assert_eq!(
        denoise_split(&resumed.best_range, PoseEncoding::Absolute, &val, &device),
        denoise_split(&whole.best_range, PoseEncoding::Absolute, &val, &device),
        "same bits"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
