//! `train`: two-stage training of the paper's model on a dataset directory
//! (DIR/train.npz, DIR/val.npz).
//!
//! Writes MODEL_DIR/{config.json, model.safetensors, history.json,
//! history.png}: the kept checkpoint (`--keep`, by default the stage-2 epoch
//! with the best validation polygon IoU, as the paper keeps). The other
//! checkpoint is in MODEL_DIR/best-range/ or MODEL_DIR/best-iou/, and
//! MODEL_DIR/checkpoint/ holds what `--resume` needs.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Parser;
use denoiser::proposed::{
    Checkpoints, Criterion, EpochRecord, Kept, ProposedConfig, ProposedDenoiser, ProposedNet, TrainConfig, TrainError,
    plot_history, train_proposed,
};
use indicatif::{ProgressBar, ProgressStyle};
use sim_feeder::dataset::Dataset;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser, Debug)]
#[command(version, about = "Train the paper's denoiser (two stages)")]
struct Args {
    /// Dataset directory (train.npz, val.npz).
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
    #[arg(long, default_value_t = TrainConfig::small().stage1_epochs)]
    stage1_epochs: usize,
    /// Stage-2 epochs.
    #[arg(long, default_value_t = TrainConfig::small().stage2_epochs)]
    stage2_epochs: usize,
    /// Episodes per Adam step.
    #[arg(long, default_value_t = TrainConfig::small().batch_episodes)]
    batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = TrainConfig::small().learning_rate)]
    learning_rate: f64,
    /// Threads sharing each batch.
    #[arg(long, default_value_t = TrainConfig::small().workers)]
    workers: usize,
    /// Seed of weights and batch order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which checkpoint MODEL_DIR holds.
    #[arg(long, value_enum, default_value_t = Criterion::Iou)]
    keep: Criterion,
    /// Go on from MODEL_DIR/checkpoint/.
    #[arg(long)]
    resume: bool,
    /// Stop once this many epochs are done in all (resume later).
    #[arg(long)]
    stop_after_epochs: Option<usize>,
    /// Model directory to write.
    #[arg(long)]
    out: PathBuf,
}

/// The kept record of `criterion` among the stage-2 epochs.
fn kept(history: &[EpochRecord], criterion: Criterion) -> Option<Kept> {
    let stage2 = history.iter().filter(|e| e.stage == 2);
    let best = match criterion {
        Criterion::Range => stage2.min_by(|a, b| a.val_mse_m2.total_cmp(&b.val_mse_m2)),
        Criterion::Iou => stage2
            .filter(|e| e.val_iou.is_some())
            .max_by(|a, b| a.val_iou.unwrap_or(0.0).total_cmp(&b.val_iou.unwrap_or(0.0)))
            .or_else(|| history.iter().filter(|e| e.stage == 2).min_by(|a, b| a.val_mse_m2.total_cmp(&b.val_mse_m2))),
    }?;
    Some(Kept { criterion, epoch: best.epoch, val_mse_m2: best.val_mse_m2, val_iou: best.val_iou })
}

fn save(
    net: ProposedNet,
    cfg: &TrainConfig,
    history: &[EpochRecord],
    criterion: Criterion,
    dir: &Path,
) -> anyhow::Result<()> {
    let mut model = ProposedDenoiser::new(net, cfg.model, Some(*cfg), history.to_vec());
    if let Some(k) = kept(history, criterion) {
        model = model.with_kept(k);
    }
    model.save(dir).with_context(|| format!("saving {}", dir.display()))?;
    plot_history(history, &dir.join("history.png"))?;
    Ok(())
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
        batch_episodes: a.batch,
        learning_rate: a.learning_rate,
        workers: a.workers,
        seed: a.seed,
        ..TrainConfig::small()
    };
    let bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} batches {elapsed} (eta {eta})")?);
    let checkpoint_dir = a.out.join("checkpoint");
    let checkpoints = Checkpoints { dir: &checkpoint_dir, resume: a.resume, stop_after_epochs: a.stop_after_epochs };
    let trained = match train_proposed(&train, &val, &cfg, Some(checkpoints), &bar) {
        Err(TrainError::Paused { epochs_done }) => {
            bar.finish_and_clear();
            println!("paused after {epochs_done} epochs; go on with the same command and --resume");
            return Ok(());
        }
        other => other?,
    };
    bar.finish_and_clear();
    println!("| stage | epoch | train loss | val MSE (m^2) | val IoU | seconds |\n|---|---|---|---|---|---|");
    for e in &trained.history {
        let iou = e.val_iou.map_or("-".into(), |v| format!("{v:.4}"));
        println!(
            "| {} | {} | {:.4} | {:.4} | {iou} | {:.1} |",
            e.stage, e.epoch, e.train_loss, e.val_mse_m2, e.train_secs
        );
    }
    let (keep, other, other_criterion, other_dir) = match a.keep {
        Criterion::Iou => (trained.best_iou, trained.best_range, Criterion::Range, "best-range"),
        Criterion::Range => (trained.best_range, trained.best_iou, Criterion::Iou, "best-iou"),
    };
    save(keep, &cfg, &trained.history, a.keep, &a.out)?;
    save(other, &cfg, &trained.history, other_criterion, &a.out.join(other_dir))?;
    if let Some(k) = kept(&trained.history, a.keep) {
        println!(
            "kept stage-2 epoch {} ({:?}): val MSE {:.4} m^2, IoU {:?}",
            k.epoch, k.criterion, k.val_mse_m2, k.val_iou
        );
    }
    println!("wrote {}", a.out.display());
    Ok(())
}
