//! `train`: two-stage training of the paper's model on a dataset directory
//! (DIR/train.npz, DIR/val.npz).
//!
//! Writes MODEL_DIR/{config.json, model.safetensors, history.json,
//! history.png}: the kept checkpoint (`--keep`, by default the stage-2 epoch
//! with the best validation polygon IoU, as the paper keeps). The other
//! checkpoint is in MODEL_DIR/best-range/ or MODEL_DIR/best-iou/, and
//! MODEL_DIR/checkpoint/ holds what `--resume` needs until the training
//! finishes, when it is removed.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use denoisers::proposed::{Criterion, LrSchedule, PoseEncoding, Pretext, ProposedConfig, TrainConfig};
use formats::dataset::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use training::proposed::{Checkpoints, TrainError, train_proposed};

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
    /// Feed the encoder each range's step from its stream's previous range
    /// too (a fifth input; see docs/models.md).
    #[arg(long)]
    range_step: bool,
    /// Also output each range's log-variance, trained in stage 2 by the
    /// Gaussian likelihood of its error: the weight the mapper can give it.
    #[arg(long)]
    uncertainty: bool,
    /// Feed the encoder each slot's calibrated flag (the dataset's
    /// `calibrated`: 1 where a range calibration corrected its ranges), so
    /// that a model trained on radios with systematic errors removes a
    /// typical radio's error only where no calibration did.
    #[arg(long)]
    calibration_input: bool,
    /// How the pose enters the network: absolute (the paper's), start,
    /// velocity or motion (speed and turn rate only; see docs/models.md).
    #[arg(long, default_value_t = PoseEncoding::Absolute)]
    pose_encoding: PoseEncoding,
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
    /// Stage 1's objective beside L_pred: `forecast` (each range from the
    /// stream's previous one, the history and the pose) or `reconstruct`
    /// (the paper's, which a zero correction already minimises).
    #[arg(long, value_enum, default_value_t = PretextArg::Reconstruct)]
    pretext: PretextArg,
    /// With `--pretext forecast`: the horizon, in steps.
    #[arg(long, default_value_t = default_forecast_steps())]
    forecast_steps: usize,
    /// Weight of the anti-collapse variance term in stage 1 (0: none).
    #[arg(long, default_value_t = TrainConfig::small().lambda_var)]
    lambda_var: f32,
    /// How the learning rate moves within each stage.
    #[arg(long, value_enum, default_value_t = RateSchedule::WarmupCosine)]
    lr_schedule: RateSchedule,
    /// With `warmup-cosine`: the share of each stage's steps spent warming up.
    #[arg(long, default_value_t = 0.05)]
    warmup_share: f64,
    /// With `warmup-cosine`: the rate at each stage's end, as a share of `--learning-rate`.
    #[arg(long, default_value_t = 0.05)]
    final_lr_share: f64,
    /// End stage 2 once this many epochs in a row improved neither the
    /// validation MSE nor the IoU (default: run every epoch).
    #[arg(long)]
    patience: Option<usize>,
    /// Threads sharing each batch.
    #[arg(long, default_value_t = TrainConfig::small().workers)]
    workers: usize,
    /// Seed of weights and batch order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Remove each anchor of a training episode with this probability, for
    /// the whole episode, drawn afresh every epoch (not in the paper).
    #[arg(long, default_value_t = 0.0)]
    anchor_dropout: f32,
    /// Stage-2 weight of an NLOS-labelled sample (the paper: 0.3).
    #[arg(long, default_value_t = TrainConfig::small().alpha)]
    alpha: f32,
    /// Stage-2 Huber threshold, metres (the paper: 1; small values make the
    /// loss nearly L1, whose optimum leaves good ranges as they are).
    #[arg(long, default_value_t = TrainConfig::small().huber_delta_m)]
    huber_delta_m: f32,
    /// Which checkpoint MODEL_DIR holds.
    #[arg(long, value_enum, default_value_t = Criterion::Iou)]
    keep: Criterion,
    /// Go on from MODEL_DIR/checkpoint/ (a training already finished in
    /// MODEL_DIR with the same settings is left as it is).
    #[arg(long)]
    resume: bool,
    /// Stop once this many epochs are done in all (resume later).
    #[arg(long)]
    stop_after_epochs: Option<usize>,
    /// Model directory to write.
    #[arg(long)]
    out: PathBuf,
}

/// The learning-rate schedules the command offers ([`LrSchedule`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RateSchedule {
    /// The same rate throughout.
    Constant,
    /// Linear warm-up, then a half cosine down.
    WarmupCosine,
}

/// The horizon of [`Pretext::FORECAST`].
fn default_forecast_steps() -> usize {
    match Pretext::FORECAST {
        Pretext::Forecast { steps } => steps,
        Pretext::Reconstruct => 1,
    }
}

/// Stage 1's objectives ([`Pretext`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum PretextArg {
    /// Forecast each range from the previous one, the history and the pose.
    Forecast,
    /// The paper's: reconstruct the observed range.
    Reconstruct,
}

/// The instant the dataset's `d_gt` is at (its `meta.json`'s
/// `range_target`; absent: the bin's close), which the model's outputs are.
fn range_target(data: &std::path::Path) -> anyhow::Result<denoisers::proposed::RangeTarget> {
    let path = data.join("meta.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Default::default()),
        Err(e) => return Err(anyhow::Error::new(e).context(format!("reading {}", path.display()))),
    };
    let meta: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{} is not JSON: {e}", path.display()))?;
    match meta.get("range_target") {
        None => Ok(Default::default()),
        Some(v) => serde_json::from_value(v.clone())
            .map_err(|e| anyhow::anyhow!("{}: range_target {v} is not close or measured: {e}", path.display())),
    }
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    anyhow::ensure!((0.0..=1.0).contains(&a.alpha), "--alpha {} is not a weight in [0, 1]", a.alpha);
    anyhow::ensure!(a.forecast_steps >= 1, "--forecast-steps {}: must be at least 1", a.forecast_steps);
    anyhow::ensure!(
        a.lambda_var >= 0.0 && a.lambda_var.is_finite(),
        "--lambda-var {} is not a weight >= 0",
        a.lambda_var
    );
    anyhow::ensure!(
        a.huber_delta_m > 0.0 && a.huber_delta_m.is_finite(),
        "--huber-delta-m {} is not a positive length",
        a.huber_delta_m
    );
    training::allocator::keep_freed_memory()?;
    let model = ProposedConfig {
        hidden: a.hidden,
        decoder_hidden: a.decoder_hidden.unwrap_or(a.hidden),
        same_step_feature: a.same_step_feature,
        pose_encoding: a.pose_encoding,
        target: range_target(&a.data)?,
        range_step: a.range_step,
        uncertainty: a.uncertainty,
        calibration_input: a.calibration_input,
    };
    let cfg = TrainConfig {
        model,
        stage1_epochs: a.stage1_epochs,
        stage2_epochs: a.stage2_epochs,
        batch_episodes: a.batch,
        learning_rate: a.learning_rate,
        workers: a.workers,
        seed: a.seed,
        anchor_dropout: a.anchor_dropout,
        alpha: a.alpha,
        huber_delta_m: a.huber_delta_m,
        lr_schedule: match a.lr_schedule {
            RateSchedule::Constant => LrSchedule::Constant,
            RateSchedule::WarmupCosine => {
                LrSchedule::WarmupCosine { warmup_share: a.warmup_share, final_share: a.final_lr_share }
            }
        },
        patience: a.patience,
        pretext: match a.pretext {
            PretextArg::Forecast => Pretext::Forecast { steps: a.forecast_steps },
            PretextArg::Reconstruct => Pretext::Reconstruct,
        },
        lambda_var: a.lambda_var,
        ..TrainConfig::small()
    };
    cfg.lr_schedule.check().map_err(|e| anyhow::anyhow!("--warmup-share/--final-lr-share: {e}"))?;
    let bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} batches {elapsed} (eta {eta})")?);
    if a.resume
        && let Some(history) = training::proposed::finished(&a.out, &cfg)?
    {
        println!("{} already holds this training, finished ({} epochs); nothing to do", a.out.display(), history.len());
        return Ok(());
    }
    let train = Dataset::read_npz(&a.data.join("train.npz"))?;
    let val = Dataset::read_npz(&a.data.join("val.npz"))?;
    let checkpoint_dir = a.out.join(training::proposed::CHECKPOINT_DIR);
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
    let kept = training::proposed::save_trained(trained, &cfg, a.keep, &a.out)
        .with_context(|| format!("saving {}", a.out.display()))?;
    if let Some(k) = kept {
        println!(
            "kept stage-2 epoch {} ({:?}): val MSE {:.4} m^2, IoU {:?}",
            k.epoch, k.criterion, k.val_mse_m2, k.val_iou
        );
    }
    println!("wrote {}", a.out.display());
    Ok(())
}
