//! A model's range MSE on each split of a dataset, beside the raw ranges'.
//!
//! Shows how far a model's fit on the split it was trained on is from its
//! score on the held-out ones (`runs/experiments/README.md`):
//!
//! ```text
//! cargo run --release -p bench --example split_mse -- \
//!   --model MODEL_DIR --data DATA_DIR --splits train,val
//! ```
//!
//! With `--iou` it also maps each split with oracle weights, as `reproduce`
//! scores a training seed, and prints the mean polygon IoU.
use anyhow::Context;
use bench::evaluate::{Settings, denoise_all};
use bench::range_metrics::range_metrics;
use clap::Parser;
use denoisers::proposed::ProposedDenoiser;
use formats::dataset::Dataset;
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    /// The paper's model directory.
    #[arg(long)]
    model: PathBuf,
    /// Dataset directory (SPLIT.npz).
    #[arg(long)]
    data: PathBuf,
    /// Comma-separated splits.
    #[arg(long, value_delimiter = ',', default_value = "train,val")]
    splits: Vec<String>,
    /// Also map each split (least squares, oracle weights) and print its mean polygon IoU.
    #[arg(long)]
    iou: bool,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let model = ProposedDenoiser::load(&a.model).with_context(|| format!("loading {}", a.model.display()))?;
    let settings = Settings { oracle: true, seed: 7 };
    println!(
        "| split | model overall | model LOS | model NLOS | raw overall |{}",
        if a.iou { " model IoU |" } else { "" }
    );
    println!("|---|---|---|---|---|{}", if a.iou { "---|" } else { "" });
    for split in &a.splits {
        let path = a.data.join(format!("{split}.npz"));
        let data = Dataset::read_npz(&path).with_context(|| format!("reading {}", path.display()))?;
        let d_hat = denoise_all(&model, &data, &settings);
        let m = range_metrics(&data, &d_hat);
        let raw = range_metrics(&data, &data.d_obs);
        let iou = if a.iou {
            let summary = mapper::split::map_split(&data, &d_hat, true)
                .with_context(|| format!("mapping {}", path.display()))?
                .summary();
            format!(" {:.4} |", summary.iou_mean)
        } else {
            String::new()
        };
        println!(
            "| {split} | {:.4} | {:.4} | {:.4} | {:.4} |{iou}",
            m.overall.mse_m2, m.los.mse_m2, m.nlos.mse_m2, raw.overall.mse_m2
        );
    }
    Ok(())
}
