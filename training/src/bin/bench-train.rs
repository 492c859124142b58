//! `bench-train`: seconds per training step of the paper's model (B episodes
//! of T = 250 bins in 12 padded slots, forward + backward + Adam), beside the
//! PyTorch 2.15 CPU figures the issue quotes for the same model on this
//! machine. Prints a Markdown table; `--json` also writes it as JSON.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use denoisers::proposed::{ProposedConfig, TrainConfig};
use serde::Serialize;
use sim_feeder::preset::Regime;
use training::proposed::Trainer;

/// PyTorch 2.15, 2 CPU threads, idle machine, B=16, T=250, 12 slots (the figures), s/step.
fn pytorch_s_per_step(hidden: usize) -> Option<f64> {
    match hidden {
        64 => Some(0.23),
        256 => Some(1.66),
        _ => None,
    }
}

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser, Debug)]
#[command(version, about = "Training-step speed of the paper's model")]
struct Args {
    /// Hidden widths to measure (decoder hidden = H).
    #[arg(long, value_delimiter = ',', default_value = "64,256")]
    hidden: Vec<usize>,
    /// Timed steps per width (after one warm-up step).
    #[arg(long, default_value_t = 5)]
    steps: usize,
    /// Episodes per step.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Training episodes per epoch (the paper's split: 1008).
    #[arg(long, default_value_t = 1008)]
    epoch_episodes: usize,
    /// Seed of the synthetic episodes (challenging regime) and the weights.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Stage to time (1: pretraining loss, 2: supervised loss).
    #[arg(long, default_value_t = 2)]
    stage: u8,
    /// Also write the table as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct Row {
    hidden: usize,
    batch: usize,
    valid_slot_share: f64,
    steps: usize,
    s_per_step: f64,
    s_per_epoch: f64,
    pytorch_s_per_step: Option<f64>,
    pytorch_s_per_epoch: Option<f64>,
    workers: usize,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    training::allocator::keep_freed_memory()?;
    let data = sim_feeder::regime::builtin_sample(Regime::Challenging, a.seed, a.batch)?;
    let chunk: Vec<usize> = (0..a.batch).collect();
    let valid = data.slot_valid.iter().filter(|&&v| v == 1).count() as f64 / data.slot_valid.len() as f64;
    let steps_per_epoch = a.epoch_episodes.div_ceil(a.batch) as f64;
    let mut rows = Vec::new();
    for &hidden in &a.hidden {
        let cfg = TrainConfig {
            model: ProposedConfig {
                hidden,
                decoder_hidden: hidden,
                same_step_feature: false,
                pose_encoding: Default::default(),
                target: Default::default(),
                range_step: false,
                uncertainty: false,
                calibration_input: false,
            },
            seed: a.seed,
            ..TrainConfig::small()
        };
        let mut trainer = Trainer::new(&cfg);
        trainer.step(&data, &chunk, a.stage, cfg.learning_rate).map_err(|l| anyhow::anyhow!("warm-up loss {l}"))?;
        let started = Instant::now();
        for k in 0..a.steps {
            trainer
                .step(&data, &chunk, a.stage, cfg.learning_rate)
                .map_err(|l| anyhow::anyhow!("step {k}: loss {l}"))?;
        }
        let s_per_step = started.elapsed().as_secs_f64() / a.steps.max(1) as f64;
        let torch = pytorch_s_per_step(hidden).filter(|_| a.batch == 16);
        rows.push(Row {
            hidden,
            batch: a.batch,
            valid_slot_share: valid,
            steps: a.steps,
            s_per_step,
            s_per_epoch: s_per_step * steps_per_epoch,
            pytorch_s_per_step: torch,
            pytorch_s_per_epoch: torch.map(|t| t * steps_per_epoch),
            workers: cfg.workers,
        });
    }
    println!(
        "| H | B | valid slots | s/step | s/epoch ({} episodes) | PyTorch s/step | PyTorch s/epoch | burn/PyTorch |",
        a.epoch_episodes
    );
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let (ts, te, ratio) = match r.pytorch_s_per_step {
            Some(t) => (format!("{t:.2}"), format!("{:.0}", t * steps_per_epoch), format!("{:.2}", r.s_per_step / t)),
            None => ("-".into(), "-".into(), "-".into()),
        };
        println!(
            "| {} | {} | {:.2} | {:.3} | {:.1} | {ts} | {te} | {ratio} |",
            r.hidden, r.batch, r.valid_slot_share, r.s_per_step, r.s_per_epoch
        );
    }
    let purge = std::env::var(training::allocator::PURGE_DELAY_VAR).unwrap_or_default();
    println!("\nallocator: mimalloc, {}={purge}", training::allocator::PURGE_DELAY_VAR);
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
