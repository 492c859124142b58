//! `train`: two-stage training of the paper's model on a dataset directory
//! (DIR/train.npz, DIR/val.npz); writes MODEL_DIR/{config.json,
//! model.safetensors, history.json}.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use denoiser::proposed::{ProposedConfig, ProposedDenoiser, TrainConfig, train_proposed};
use indicatif::{ProgressBar, ProgressStyle};
use sim_feeder::dataset::Dataset;

#[derive(Parser, Debug)]
#[command(version, about = "Train the paper's denoiser (two stages)")]
struct Args {
    /// Dataset directory.
    #[arg(long)]
    data: PathBuf,
    /// Hidden width H (the paper: 256).
    #[arg(long, default_value_t = 64)]
    hidden: usize,
    /// Decoder hidden width (default: H).
    #[arg(long)]
    decoder_hidden: Option<usize>,
    /// Feed the same-step local feature to the decoder too.
    #[arg(long)]
    same_step_feature: bool,
    /// Stage-1 epochs (0: no pretraining).
    #[arg(long, default_value_t = 2)]
    stage1_epochs: usize,
    /// Stage-2 epochs.
    #[arg(long, default_value_t = 6)]
    stage2_epochs: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Model directory to write.
    #[arg(long)]
    out: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let train = Dataset::read_npz(&a.data.join("train.npz"))?;
    let val = Dataset::read_npz(&a.data.join("val.npz"))?;
    let model = ProposedConfig {
        hidden: a.hidden,
        decoder_hidden: a.decoder_hidden.unwrap_or(a.hidden),
        same_step_feature: a.same_step_feature,
    };
    let cfg = TrainConfig {
        model,
        stage1_epochs: a.stage1_epochs,
        stage2_epochs: a.stage2_epochs,
        seed: a.seed,
        ..TrainConfig::small()
    };
    let bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} batches {elapsed} (eta {eta})")?);
    let (net, history) = train_proposed(&train, &val, &cfg, &bar)?;
    bar.finish_and_clear();
    println!("| stage | epoch | train loss | val MSE (m^2) | seconds |\n|---|---|---|---|---|");
    for e in &history {
        println!("| {} | {} | {:.4} | {:.4} | {:.1} |", e.stage, e.epoch, e.train_loss, e.val_mse_m2, e.train_secs);
    }
    let denoiser = ProposedDenoiser::new(net, model, Some(cfg), history);
    denoiser.save(&a.out).with_context(|| format!("saving {}", a.out.display()))?;
    println!("wrote {}", a.out.display());
    Ok(())
}
