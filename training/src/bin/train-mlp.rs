//! Train the MLP or PoseMLP baseline on a generated dataset directory.
//!
//! `train-mlp --data DIR [--pose] --out MODEL_DIR [--epochs N] [--seed S] [--test]`
//! reads `DIR/train.npz` and `DIR/val.npz`, keeps the epoch with the lowest
//! validation masked MSE and writes the model directory; `--test` also
//! scores `DIR/test.npz`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use denoisers::MlpConfig;
use formats::dataset::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use range_filters::Raw;
use training::mlp::train_mlp;

#[derive(Debug, Parser)]
#[command(about = "Train the MLP (or, with --pose, PoseMLP) range denoiser")]
struct Args {
    /// Dataset directory holding train.npz and val.npz.
    #[arg(long)]
    data: PathBuf,
    /// Train PoseMLP (tag pose as extra input) instead of MLP.
    #[arg(long)]
    pose: bool,
    /// Model directory to write.
    #[arg(long)]
    out: PathBuf,
    /// Passes over the training rows.
    #[arg(long)]
    epochs: Option<usize>,
    /// Seed for initialisation and shuffling.
    #[arg(long)]
    seed: Option<u64>,
    /// Also report the masked MSE on DIR/test.npz.
    #[arg(long)]
    test: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let defaults = if args.pose { MlpConfig::pose() } else { MlpConfig::default() };
    let cfg = MlpConfig {
        epochs: args.epochs.unwrap_or(defaults.epochs),
        seed: args.seed.unwrap_or(defaults.seed),
        ..defaults
    };
    let read = |name: &str| {
        let path = args.data.join(name);
        Dataset::read_npz(&path).with_context(|| format!("reading {}", path.display()))
    };
    let (train, val) = (read("train.npz")?, read("val.npz")?);

    let bar = ProgressBar::new(0);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} batches {elapsed_precise} eta {eta} {msg}")?);
    let (model, history) = train_mlp(&train, &val, &cfg, &bar).context("training")?;
    bar.finish_and_clear();
    model.save(&args.out).with_context(|| format!("saving to {}", args.out.display()))?;

    println!("| epoch | train MSE (m^2) | val MSE (m^2) | train s | val s |");
    println!("|---|---|---|---|---|");
    for e in &history.epochs {
        println!(
            "| {} | {:.4} | {:.4} | {:.1} | {:.1} |",
            e.epoch, e.train_mse_m2, e.val_mse_m2, e.train_secs, e.val_secs
        );
    }
    println!(
        "{}: kept epoch {} of {}, val masked MSE {:.4} m^2 (raw {:.4})",
        cfg.method_name(),
        history.best_epoch,
        history.epochs.len(),
        history.best_val_mse_m2,
        history.raw_val_mse_m2
    );
    if args.test {
        let test = read("test.npz")?;
        let started = std::time::Instant::now();
        let test_mse = mse(&model, &test);
        let secs = started.elapsed().as_secs_f64();
        println!(
            "{}: test masked MSE {test_mse:.4} m^2 (raw {:.4}); inference {:.2} ms per episode",
            cfg.method_name(),
            mse(&Raw, &test),
            1e3 * secs / test.shape().episodes.max(1) as f64
        );
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

/// Masked MSE over a whole split (NaN when nothing is observed).
fn mse(denoiser: &dyn range_filters::Denoiser, data: &formats::dataset::Dataset) -> f64 {
    range_filters::dataset_mse(denoiser, data).unwrap_or(f64::NAN)
}
