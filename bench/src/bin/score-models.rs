//! `score-models`: every shipped model scored on data of today's simulator
//! it never saw, written beside it as `models/<name>/score.json`
//! (`bench::model_score`); a test holds each model to the figure written.

use std::path::PathBuf;

use bench::model_score::{ScoreData, read, score, write};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use sim_feeder::preset::Regime;
use sim_feeder::sites::FINAL_TEST_LAYOUTS_FROM;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Score every shipped model on unseen data of today's simulator; write models/<name>/score.json"
)]
struct Args {
    /// The models' folder.
    #[arg(long, default_value = concat!(env!("CARGO_MANIFEST_DIR"), "/../models"))]
    models: PathBuf,
    /// Score this model only (its folder's name).
    #[arg(long)]
    only: Option<String>,
}

/// What each model is scored on: the kind of data it was trained for, from
/// a seed or layouts it never saw. The challenging-regime models on the
/// regime's episodes under seed 99 (trained on seed 7); the models of the
/// randomised sites on the drives past eight final test sites (from layout
/// 2000100), as the live pipeline meets a new site; the field model on its
/// one site, the field drive, under seed 99 (trained on seed 11).
fn data_of(model: &str) -> Option<ScoreData> {
    let challenging = ScoreData::Regime { regime: Regime::Challenging, seed: 99, episodes: 24 };
    let sites = ScoreData::Sites { from: FINAL_TEST_LAYOUTS_FROM + 100, count: 8, seed: 3 };
    match model {
        "proposed-h64" | "proposed-h256" => Some(challenging),
        "proposed-radio-h64" | "proposed-sites-step-h64" | "proposed-sites-h64" => Some(sites),
        "proposed-field-h64" => Some(ScoreData::Field { seed: 99, episodes: 24 }),
        _ => None,
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut all: Vec<String> = std::fs::read_dir(&args.models)?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("config.json").is_file())
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    all.sort();
    let names: Vec<&String> = all.iter().filter(|n| args.only.as_ref().is_none_or(|o| o == *n)).collect();
    anyhow::ensure!(!names.is_empty(), "no model folder (with config.json) in {}", args.models.display());
    let bar = ProgressBar::new(names.len() as u64)
        .with_style(ProgressStyle::with_template("{msg:>28} [{bar:30}] {pos}/{len} models {elapsed}")?);
    for name in names {
        bar.set_message(name.clone());
        let data = data_of(name).ok_or_else(|| anyhow::anyhow!("{name}: no score data is named for this model"))?;
        let dir = args.models.join(name);
        write(&dir, &score(&dir, name, &data)?)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    // The table of every model's score, those scored before included.
    let mut table = String::from(
        "# The shipped models' own scores\n\nWritten by `cargo run --release -p bench --bin score-models`; \
         `bench/tests/model_scores.rs` scores every model again and holds it to these figures. Each model \
         is scored on data of today's simulator it never saw (`score.json` beside it says which): range \
         MSE against the truth over the observed ranges, beside the raw ranges'.\n\n\
         | model | scored on | ranges | raw MSE (m^2) | model MSE (m^2) | ratio |\n|---|---|---|---|---|---|\n",
    );
    for name in &all {
        let Ok(s) = read(&args.models.join(name)) else { continue };
        let on = match &s.data {
            ScoreData::Regime { regime, seed, episodes } => format!("{regime:?}, seed {seed}, {episodes} episodes"),
            ScoreData::Field { seed, episodes } => format!("field drive, seed {seed}, {episodes} episodes"),
            ScoreData::Sites { from, count, seed } => format!("final test sites {from}..{}, seed {seed}", from + count),
        };
        table += &format!(
            "| [`{0}`]({0}/) | {on} | {1} | {2:.4} | {3:.4} | {4:.3} |\n",
            s.model, s.ranges, s.raw_mse_m2, s.mse_m2, s.ratio
        );
    }
    formats::staged::write_atomically(&args.models.join("scores.md"), table.as_bytes())?;
    print!("{table}");
    Ok(())
}
