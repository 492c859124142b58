//! `eval`: every denoiser on a dataset's test split, through the same
//! metrics, solver and stress tests. Writes OUT/report.json, OUT/report.md,
//! PNG plots, OUT/denoised/<method>.npz and OUT/mapped/<method>.npz.

use std::path::PathBuf;

use bench::report::markdown;
use bench::run::{EvalArgs, run_eval};
use clap::Parser;

#[derive(Parser, Debug)]
#[command(version, about = "Evaluate denoisers on a dataset's test split")]
struct Args {
    /// Dataset directory (train.npz, val.npz, test.npz, meta.json).
    #[arg(long)]
    data: PathBuf,
    /// Comma-separated methods.
    #[arg(long, default_value = "raw,kalman,mlp,posemlp,posekalman")]
    methods: String,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the stress tests and the bootstrap.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Withhold the oracle NLOS labels from the methods (as on field data).
    #[arg(long)]
    no_oracle: bool,
    /// Learned models: DIR/<method>/ is loaded if present, else trained on the
    /// train split and saved there (default: OUT/models).
    #[arg(long)]
    models: Option<PathBuf>,
    /// The paper's model directory, for method `proposed`.
    #[arg(long, default_value = "models/proposed-h64")]
    model: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let models = a.models.unwrap_or_else(|| a.out.join("models"));
    let args = EvalArgs {
        data: a.data,
        methods: a.methods,
        out: a.out,
        seed: a.seed,
        no_oracle: a.no_oracle,
        models,
        model: a.model,
    };
    let report = run_eval(&args)?;
    print!("{}", markdown(&report));
    Ok(())
}
