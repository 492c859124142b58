//! `bounds`: how much of a split's range error geometry alone removes (see
//! `bench::bounds`), beside the methods of an `eval` report on the same data.
//! Writes OUT/report.json and OUT/report.md.

use std::path::PathBuf;

use bench::bounds::{markdown, report, write};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Parser, Debug)]
#[command(version, about = "Geometric yardsticks of a dataset's test split: ranges predicted from localised anchors")]
struct Args {
    /// Dataset directory (test.npz, meta.json).
    #[arg(long)]
    data: PathBuf,
    /// An `eval` report.json on the same dataset, whose methods are tabled beside.
    #[arg(long)]
    eval: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let bar =
        ProgressBar::new(0).with_style(ProgressStyle::with_template("geometry [{bar:40}] {pos}/{len} episodes {eta}")?);
    let r = report(&args.data, args.eval.as_deref(), &bar)?;
    bar.finish_and_clear();
    write(&r, &args.out)?;
    print!("{}", markdown(&r));
    Ok(())
}
