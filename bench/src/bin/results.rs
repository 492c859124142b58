//! `results`: generate both simulated regimes, evaluate every method on
//! each, and write docs/RESULTS.md with the paper's orderings checked, plus
//! each regime's full report and plots under docs/eval/<regime>/.

use std::path::PathBuf;

use anyhow::Context;
use bench::orderings;
use bench::report::markdown;
use bench::run::{EvalArgs, run_eval};
use clap::Parser;
use indicatif::ProgressBar;
use sim_feeder::generate::{Request, generate};
use sim_feeder::preset::{Preset, Regime};

#[derive(Parser, Debug)]
#[command(version, about = "Reproduce the evaluation of both simulated regimes into docs/")]
struct Args {
    /// Seed of the datasets, the stress tests and the bootstrap.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Comma-separated methods.
    #[arg(long, default_value = "raw,kalman,mlp,posemlp,posekalman")]
    methods: String,
    /// Where the datasets (and the learned models trained on them) go.
    #[arg(long, default_value = "out/datasets")]
    data: PathBuf,
    /// Documentation directory: writes RESULTS.md and eval/<regime>/.
    #[arg(long, default_value = "docs")]
    docs: PathBuf,
    /// The paper's model directory, for method `proposed`.
    #[arg(long, default_value = "models/proposed-h64")]
    model: PathBuf,
    /// Episodes per regime instead of the paper's counts (quick runs).
    #[arg(long)]
    episodes: Option<u64>,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let mut reports = Vec::new();
    for regime in [Regime::Challenging, Regime::Clean] {
        let preset = Preset::builtin(regime)?;
        let dir = a.data.join(regime.name());
        let request = Request {
            preset: &preset,
            preset_source: format!("built-in presets/{}.toml", regime.name()),
            seed: a.seed,
            episodes: a.episodes,
        };
        generate(&request, &dir, &ProgressBar::hidden())?;
        let args = EvalArgs {
            data: dir,
            methods: a.methods.clone(),
            out: a.docs.join("eval").join(regime.name()),
            seed: a.seed,
            no_oracle: false,
            models: a.data.join("models").join(regime.name()),
            model: a.model.clone(),
        };
        reports.push(run_eval(&args)?);
    }
    let checks = orderings::checks(&reports[0], &reports[1]);
    let notes_path = a.docs.join("results-notes.md");
    let notes = std::fs::read_to_string(&notes_path).unwrap_or_default();
    let mut page = format!(
        "# Results\n\nWritten by `cargo run --release -p bench --bin results -- --seed {} --methods {}` \
         from freshly generated datasets (paper-size unless `--episodes` was given: {}). Each regime's full report, \
         JSON and plots are under `docs/eval/<regime>/`.\n\n## The paper's orderings on our data\n\n{}\n",
        a.seed,
        a.methods,
        a.episodes.map_or("paper size".into(), |n| format!("{n} episodes per regime")),
        orderings::markdown(&checks)
    );
    if !notes.trim().is_empty() {
        page.push_str(&format!("\n## Why ours differs where it does\n\n{}\n", notes.trim()));
    }
    for r in &reports {
        page.push_str(&format!(
            "\n---\n\n{}",
            markdown(r).replacen("# Evaluation", "## Evaluation", 1).replace("\n## ", "\n### ")
        ));
        page.push_str(&format!(
            "\n![error CDF](eval/{0}/error_cdf.png)\n![dropout](eval/{0}/dropout.png)\n![one anchor](eval/{0}/timeseries.png)\n",
            r.regime
        ));
    }
    let path = a.docs.join("RESULTS.md");
    std::fs::write(&path, &page).with_context(|| format!("writing {}", path.display()))?;
    print!("{}", orderings::markdown(&checks));
    println!("wrote {}", path.display());
    Ok(())
}
