//! `pose-study`: which pose encoding lets the paper's network generalise to
//! sites it never saw. Each model (one per encoding, trained alike on the
//! same training layouts) denoises the held-out test split twice: as
//! simulated, and with every episode's scene turned 90 degrees about its
//! first pose and moved 500 m, a rigid motion that changes no range. A model
//! that learned where sites are, instead of how ranges go wrong, scores
//! differently on the two. Writes OUT/report.json and OUT/report.md.

use std::path::PathBuf;

use anyhow::Context;
use bench::evaluate::{Settings, denoise_all};
use bench::stress::moved;
use clap::Parser;
use denoisers::proposed::ProposedDenoiser;
use formats::dataset::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::Array3;
use range_filters::{Denoiser, Raw};
use serde::Serialize;

#[derive(Parser, Debug)]
#[command(version, about = "The pose-encoding study: held-out layouts, in place and moved")]
struct Args {
    /// Dataset directory (test.npz: held-out layouts; meta.json).
    #[arg(long)]
    data: PathBuf,
    /// A model directory written by `train`, repeated (its config names its encoding).
    #[arg(long, required = true)]
    model: Vec<PathBuf>,
    /// The turn of the moved scene, degrees.
    #[arg(long, default_value_t = 90.0)]
    turn_deg: f64,
    /// The move of the moved scene, east and north, metres.
    #[arg(long, num_args = 2, default_values_t = [300.0, 400.0])]
    shift_m: Vec<f64>,
    /// Also score each model gated: its output only where it moves a range
    /// by more than this (metres; repeat), the raw range elsewhere.
    #[arg(long)]
    gate_m: Vec<f32>,
    /// Which layouts each model saw in training, for the report (every report says).
    #[arg(long)]
    seen: String,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

/// `d_hat` where it differs from the observed range by more than `gate_m`, else the observed range.
fn gated(d_hat: &Array3<f32>, data: &Dataset, gate_m: f32) -> Array3<f32> {
    let mut out = d_hat.clone();
    for (o, &d) in out.iter_mut().zip(&data.d_obs) {
        if (*o - d).abs() <= gate_m {
            *o = d;
        }
    }
    out
}

/// One method on one placement.
#[derive(Debug, Clone, Serialize)]
struct Scores {
    range_mse_m2: f64,
    range_mae_m: f64,
    /// Mean signed error on LOS samples, metres: a good range moved on average.
    los_bias_m: f64,
    /// Robust (Huber) cone solve without NLOS labels, as the live mapper: mean polygon IoU.
    iou: f64,
    /// Mean Anchor Error, metres.
    anchor_error_m: f64,
}

#[derive(Debug, Clone, Serialize)]
struct Row {
    method: String,
    pose_encoding: String,
    /// The stage-2 loss it was trained with.
    training_loss: String,
    model: Option<String>,
    in_place: Scores,
    moved: Scores,
    /// Moved MSE over in-place MSE, minus 1.
    mse_change: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    tool: String,
    data: String,
    test_episodes: usize,
    test_layouts: Vec<u32>,
    turn_deg: f64,
    shift_m: [f64; 2],
    /// Which layouts the models saw in training.
    seen_in_training: String,
    rows: Vec<Row>,
}

fn scores(data: &Dataset, d_hat: &Array3<f32>) -> anyhow::Result<Scores> {
    let solver = mapper::SolverOptions::default().with_loss(mapper::Loss::Huber);
    let map = mapper::split::map_split_with(data, d_hat, false, &solver)?.summary();
    let (mut abs, mut n, mut bias, mut los) = (0.0, 0usize, 0.0, 0usize);
    for (((&d, &g), &m), &nlos) in d_hat.iter().zip(&data.d_gt).zip(&data.mask).zip(&data.nlos) {
        if m != 0 {
            abs += f64::from((d - g).abs());
            n += 1;
            if nlos == 0 {
                bias += f64::from(d - g);
                los += 1;
            }
        }
    }
    Ok(Scores {
        range_mse_m2: formats::stats::masked_mse(d_hat, &data.d_gt, &data.mask).unwrap_or(f64::NAN),
        range_mae_m: if n == 0 { f64::NAN } else { abs / n as f64 },
        los_bias_m: if los == 0 { f64::NAN } else { bias / los as f64 },
        iou: map.iou_mean,
        anchor_error_m: map.anchor_error_mean_m,
    })
}

fn markdown(r: &Report) -> String {
    let mut md = format!(
        "# The pose-encoding study\n\nWritten by `cargo run --release -p bench --bin pose-study` on `{}` \
         (the test split: {} episodes of layouts {}..={}). Seen in training: {}. \
         \"Moved\": every episode's scene turned {} degrees about its first pose and moved {:.0} m \
         (a rigid motion: every range is the same). Maps: the Huber cone solver without NLOS labels, \
         on each 10 s episode alone (one short stretch of a pass: poorly conditioned, so the map figures \
         are low for every method; whole drives through the live pipeline are `conemap-lab eval-drives`'s).\n\n\
         | method | pose encoding | training loss | range MSE (m^2) | MAE (m) | LOS bias (m) | IoU | Anchor Error (m) | moved: MSE | moved: IoU | moved: Anchor Error (m) | MSE change when moved |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
        r.data,
        r.test_episodes,
        r.test_layouts.first().copied().unwrap_or_default(),
        r.test_layouts.last().copied().unwrap_or_default(),
        r.seen_in_training,
        r.turn_deg,
        r.shift_m[0].hypot(r.shift_m[1]),
    );
    for row in &r.rows {
        let (a, b) = (&row.in_place, &row.moved);
        md += &format!(
            "| {} | {} | {} | {:.4} | {:.4} | {:+.4} | {:.3} | {:.3} | {:.4} | {:.3} | {:.3} | {:+.1} % |\n",
            match &row.model {
                Some(dir) => format!(
                    "{} (`{}`)",
                    row.method,
                    std::path::Path::new(dir).file_name().map_or(dir.clone(), |n| n.to_string_lossy().into_owned())
                ),
                None => row.method.clone(),
            },
            row.pose_encoding,
            row.training_loss,
            a.range_mse_m2,
            a.range_mae_m,
            a.los_bias_m,
            a.iou,
            a.anchor_error_m,
            b.range_mse_m2,
            b.iou,
            b.anchor_error_m,
            100.0 * row.mse_change
        );
    }
    md
}

/// Name, pose encoding, training loss, model directory and the denoiser.
type Method = (String, String, String, Option<String>, Box<dyn Denoiser>);

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let test = Dataset::read_npz(&a.data.join("test.npz"))?;
    let shift = [a.shift_m[0], a.shift_m[1]];
    let elsewhere = moved(&test, a.turn_deg, shift);
    let settings = Settings { oracle: false, seed: 0 };
    let bar = ProgressBar::new(a.model.len() as u64 + 1)
        .with_style(ProgressStyle::with_template("{msg:>24} [{bar:40}] {pos}/{len} {elapsed}")?);
    let mut rows = Vec::new();
    let raw = Raw;
    let mut methods: Vec<Method> = vec![("raw".into(), "-".into(), "-".into(), None, Box::new(raw))];
    for dir in &a.model {
        let model = ProposedDenoiser::load(dir).with_context(|| format!("loading {}", dir.display()))?;
        let encoding = model.file().model.pose_encoding.to_string();
        let loss = model
            .file()
            .training
            .map_or("?".into(), |t| format!("Huber {} m, NLOS weight {}", t.huber_delta_m, t.alpha));
        methods.push(("proposed".into(), encoding, loss, Some(dir.display().to_string()), Box::new(model)));
    }
    for (method, pose_encoding, training_loss, model, denoiser) in methods {
        bar.set_message(format!("{method} {pose_encoding}"));
        let (here, there) =
            (denoise_all(denoiser.as_ref(), &test, &settings), denoise_all(denoiser.as_ref(), &elsewhere, &settings));
        let gates: Vec<Option<f32>> =
            std::iter::once(None).chain(a.gate_m.iter().filter(|_| model.is_some()).map(|g| Some(*g))).collect();
        for gate in gates {
            let kept;
            let (h, t) = match gate {
                None => (&here, &there),
                Some(g) => {
                    kept = (gated(&here, &test, g), gated(&there, &elsewhere, g));
                    (&kept.0, &kept.1)
                }
            };
            let (in_place, moved_scores) = (scores(&test, h)?, scores(&elsewhere, t)?);
            let mse_change = moved_scores.range_mse_m2 / in_place.range_mse_m2 - 1.0;
            rows.push(Row {
                method: gate.map_or(method.clone(), |g| format!("{method} gated at {g} m")),
                pose_encoding: pose_encoding.clone(),
                training_loss: training_loss.clone(),
                model: model.clone(),
                in_place,
                moved: moved_scores,
                mse_change,
            });
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mut layouts: Vec<u32> = test.layout.to_vec();
    layouts.sort_unstable();
    layouts.dedup();
    let report = Report {
        tool: concat!("bench ", env!("CARGO_PKG_VERSION")).into(),
        data: a.data.display().to_string(),
        test_episodes: test.shape().episodes,
        test_layouts: layouts,
        turn_deg: a.turn_deg,
        shift_m: shift,
        seen_in_training: a.seen.clone(),
        rows,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let md = markdown(&report);
    std::fs::write(a.out.join("report.json"), serde_json::to_string_pretty(&report)? + "\n")?;
    std::fs::write(a.out.join("report.md"), &md)?;
    print!("{md}");
    Ok(())
}
