//! The evaluation run behind the `eval` and `results` commands.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::BenchError;
use formats::dataset::{Dataset, npz_writer};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::downstream::Mapped;
use crate::evaluate::{STAGES, Settings, denoise_all, evaluate};
use crate::methods::{Sources, parse_list, prepare};
use crate::plots::{self, Series};
use crate::report::{MethodReport, Report, markdown};

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalArgs {
    /// Dataset directory (val.npz, test.npz, meta.json).
    pub data: PathBuf,
    /// Comma-separated methods.
    pub methods: String,
    /// Output directory.
    pub out: PathBuf,
    /// Seed of the stress tests and the bootstrap.
    pub seed: u64,
    /// Withhold the oracle NLOS labels.
    pub no_oracle: bool,
    /// Learned models: `DIR/<method>/`, loaded if present, else trained and saved there.
    pub models: PathBuf,
    /// The paper's model directory (method `proposed`).
    pub model: PathBuf,
}

/// The array of a method's test output in its `denoised/<method>.npz`.
pub const DENOISED_ARRAY: &str = "d_hat";

/// Where `eval` writes a method's test output [E,T,N] under its output directory `out`.
pub fn denoised_path(out: &Path, method: &str) -> PathBuf {
    out.join("denoised").join(format!("{method}.npz"))
}

/// The regime a dataset directory's `meta.json` names (`unknown` where it names none).
pub fn dataset_regime(data: &Path) -> Result<String, BenchError> {
    let meta_path = data.join("meta.json");
    let text = std::fs::read_to_string(&meta_path).map_err(formats::IoError::at("reading", &meta_path))?;
    let meta: serde_json::Value = serde_json::from_str(&text).map_err(BenchError::json("parsing", &meta_path))?;
    Ok(meta["regime"].as_str().unwrap_or("unknown").to_string())
}

/// Evaluate, write OUT/report.json, OUT/report.md, the plots,
/// OUT/denoised/<method>.npz and OUT/mapped/<method>.npz; return the report.
pub fn run_eval(args: &EvalArgs) -> Result<Report, BenchError> {
    let methods = parse_list(&args.methods)?;
    let regime = dataset_regime(&args.data)?;
    let val = Dataset::read_npz(&args.data.join("val.npz"))?;
    let learns = methods.iter().any(|m| m.contains("mlp"));
    let train = if learns { Dataset::read_npz(&args.data.join("train.npz"))? } else { Dataset::zeros(0, 0, 0) };
    let test = Dataset::read_npz(&args.data.join("test.npz"))?;
    for sub in ["denoised", "mapped"] {
        let dir = args.out.join(sub);
        std::fs::create_dir_all(&dir).map_err(formats::IoError::at("creating", &dir))?;
    }

    let settings = Settings { oracle: !args.no_oracle, seed: args.seed };
    // One bar for the evaluation stages, one below it for training a learned method.
    let bars = MultiProgress::new();
    let bar = bars.add(
        ProgressBar::new(methods.len() as u64 * (STAGES + 2))
            .with_style(ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} {elapsed}")?),
    );
    let train_bar = bars.add(
        ProgressBar::new(0)
            .with_style(ProgressStyle::with_template("    training [{bar:40}] {pos}/{len} batches {eta}")?),
    );
    let mut reports = Vec::new();
    let mut outputs = Vec::new();
    for name in &methods {
        let started = Instant::now();
        bar.set_message(name.clone());
        let sources =
            Sources { train: &train, val: &val, oracle: settings.oracle, models: &args.models, proposed: &args.model };
        let prepared = prepare(name, &sources, &train_bar)?;
        train_bar.reset();
        bar.inc(1);
        let d_hat = denoise_all(prepared.denoiser.as_ref(), &test, &settings);
        let path = denoised_path(&args.out, name);
        let mut npz = npz_writer(&path)?;
        let unwritable = |source| BenchError::NpzWrite { path: path.clone(), source };
        npz.add_array(DENOISED_ARRAY, &d_hat).map_err(unwritable)?;
        npz.finish().map_err(unwritable)?;
        bar.inc(1);
        let (eval, mapped) = evaluate(prepared.denoiser.as_ref(), &test, &d_hat, &settings, || bar.inc(1))?;
        write_mapped(&args.out.join("mapped"), name, &mapped)?;
        reports.push(MethodReport {
            name: name.clone(),
            preparation: prepared.preparation,
            eval,
            seconds: started.elapsed().as_secs_f64(),
        });
        outputs.push(d_hat);
    }
    bar.finish_and_clear();
    train_bar.finish_and_clear();

    let series: Vec<Series> = reports.iter().zip(&outputs).map(|(r, d_hat)| Series { name: &r.name, d_hat }).collect();
    plots::error_distribution(&test, &series, &args.out.join("error_cdf.png"))?;
    let curves: Vec<(String, Vec<(f64, f64)>)> = reports
        .iter()
        .map(|r| {
            let mut pts = vec![(0.0, r.eval.range.overall.mse_m2)];
            pts.extend(r.eval.dropout.iter().map(|p| (p.level, p.mse_m2)));
            (r.name.clone(), pts)
        })
        .collect();
    plots::dropout_curves(&curves, &args.out.join("dropout.png"))?;
    if let Some((e, s)) = plots::telling_stream(&test) {
        plots::time_series(&test, e, s, &series, &args.out.join("timeseries.png"))?;
    }
    let report = Report {
        tool: concat!("bench ", env!("CARGO_PKG_VERSION")).into(),
        data: args.data.display().to_string(),
        regime,
        seed: args.seed,
        oracle: settings.oracle,
        test_episodes: test.shape().episodes,
        methods: reports,
    };
    let json = args.out.join("report.json");
    let text = serde_json::to_string_pretty(&report).map_err(BenchError::json("encoding", &json))?;
    std::fs::write(&json, text + "\n").map_err(formats::IoError::at("writing", &json))?;
    let md = markdown(&report);
    let md_path = args.out.join("report.md");
    std::fs::write(&md_path, &md).map_err(formats::IoError::at("writing", &md_path))?;
    Ok(report)
}

/// `mapped/<method>.npz`: `anchors_hat` f32 [E,N,2] and `status` u8 [E,N].
fn write_mapped(dir: &Path, name: &str, mapped: &Mapped) -> Result<(), BenchError> {
    let path = dir.join(format!("{name}.npz"));
    let mut npz = npz_writer(&path)?;
    let unwritable = |source| BenchError::NpzWrite { path: path.clone(), source };
    npz.add_array("anchors_hat", &mapped.anchors_hat).map_err(unwritable)?;
    npz.add_array("status", &mapped.status).map_err(unwritable)?;
    npz.finish().map_err(unwritable)?;
    Ok(())
}
