//! `reproduce`: the paper's tables from scratch. Generates both simulated
//! regimes, trains the paper's model (both decoder variants on the
//! challenging regime, the better one on validation also on the clean regime
//! and without pretraining), evaluates all six methods on each regime, runs
//! the component ablation, runs the paper's field evaluation (section 5.1)
//! on held-out randomised sites and the paper's trapezoid (see
//! `bench::field_table`; `--field-only` runs just that and rewrites its
//! section), and writes reports/RESULTS.md with each regime's full report and
//! plots under reports/eval/<regime>/.
//!
//! `--quick` runs the same chain on small data and a small model (minutes,
//! for CI); its figures say nothing about the method.

use std::path::{Path, PathBuf};

use anyhow::Context;
use bench::field_table::{FieldRequest, field_evaluation};
use bench::orderings;
use bench::range_metrics::range_metrics;
use bench::report::markdown;
use bench::run::{EvalArgs, run_eval};
use clap::Parser;
use denoisers::proposed::{Criterion, Kept, Pretext, ProposedConfig, ProposedDenoiser, TrainConfig};
use formats::dataset::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use range_filters::Denoiser;
use serde::Serialize;
use sim_feeder::generate::{Request, generate};
use sim_feeder::preset::{Preset, Regime};
use training::proposed::{Checkpoints, train_proposed};

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser, Debug)]
#[command(version, about = "Reproduce the paper's tables on both simulated regimes into reports/")]
struct Args {
    /// Small data, small model, few epochs: the whole chain in minutes.
    #[arg(long)]
    quick: bool,
    /// Seed of the datasets, the training, the stress tests and the bootstrap.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Hidden width of the paper's model (the paper: 256).
    #[arg(long, default_value_t = 256)]
    hidden: usize,
    /// Stage-1 epochs.
    #[arg(long, default_value_t = 2)]
    stage1_epochs: usize,
    /// Stage-2 epochs.
    #[arg(long, default_value_t = 40)]
    stage2_epochs: usize,
    /// Trainings of the full model and of the w/o-pretraining ablation, with
    /// seeds `--seed`, `--seed + 1`, ...: their spread is the noise the
    /// ablation's difference must beat.
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Trainings of the w/o-pretraining ablation (default: `--seeds`): at
    /// full size one, beside a smaller width's seeds, saves hours while the
    /// full model keeps all of its seeds.
    #[arg(long)]
    ablation_seeds: Option<u64>,
    /// Also train this many seeds of the evaluated variant with a stage 1
    /// that learns (beyond the paper): forecast each range 25 steps ahead,
    /// with VICReg's variance term (`train --pretext forecast --lambda-var
    /// 1`), set beside the paper's stage 1 in the seeds table.
    #[arg(long, default_value_t = 0)]
    forecast_seeds: u64,
    /// Which checkpoint of each training is evaluated.
    #[arg(long, value_enum, default_value_t = Criterion::Range)]
    keep: Criterion,
    /// Give the paper's model the per-range log-variance output (beyond the
    /// paper), so that `eval` also maps its ranges weighted by it.
    #[arg(long)]
    uncertainty: bool,
    /// Go on with trainings left unfinished in WORK/models/; a training
    /// already finished there with the same settings is kept as it is.
    #[arg(long)]
    resume: bool,
    /// Where datasets and trained models go. The default's `models/` is kept
    /// in the repository while a full-size run is unfinished, so that it goes
    /// on (`--resume`) in a later sitting on another machine.
    #[arg(long, default_value = "runs/reproduce")]
    work: PathBuf,
    /// Reports directory: writes RESULTS.md and eval/<regime>/.
    #[arg(long, default_value = "reports")]
    reports: PathBuf,
    /// The engineers' notes that RESULTS.md carries (prose, in docs/).
    #[arg(long, default_value = "docs/results-notes.md")]
    notes: PathBuf,
    /// Rewrite only the prose section of REPORTS/RESULTS.md from the notes,
    /// leaving every table as the last run wrote it; trains and evaluates nothing.
    #[arg(long)]
    refresh_notes: bool,
    /// Run only the field evaluation (paper section 5.1) and rewrite its
    /// section of REPORTS/RESULTS.md, leaving the rest of the page as it is.
    #[arg(long)]
    field_only: bool,
    /// The proposed model of the field evaluation (trained on randomised sites).
    #[arg(long, default_value = "models/proposed-sites-step-h64")]
    field_model: PathBuf,
    /// Which layouts trained the field model, said in the report.
    #[arg(
        long,
        default_value = "sites layouts 0..300 of seed 7 at the measured target, validation 300..340, by the command in its README"
    )]
    field_model_seen: String,
}

const NOTES_HEADING: &str = "\n## Why ours differs where it does\n";
/// Where the field section begins: it ends at the notes or the reports.
const FIELD_HEADING: &str = "\n## Field evaluation";
/// Where the first regime's report begins: the notes section ends there.
const REPORTS_START: &str = "\n---\n\n## Evaluation";

/// The engineers' notes as RESULTS.md carries them (nothing when there are none).
fn notes_section(notes: &str) -> String {
    if notes.trim().is_empty() { String::new() } else { format!("{NOTES_HEADING}\n{}\n", notes.trim()) }
}

/// `page` with its notes section (present or not) replaced by `notes`.
fn with_notes(page: &str, notes: &str) -> anyhow::Result<String> {
    let end = page
        .find(REPORTS_START)
        .context("no report section (a line `---` then `## Evaluation`) to put the notes before")?;
    let start = page[..end].find(NOTES_HEADING).unwrap_or(end);
    Ok(format!("{}{}{}", &page[..start], notes_section(notes), &page[end..]))
}

/// `page` with its field section (present or not) replaced by `section`,
/// which goes before the notes (or the reports) when there was none.
fn with_field(page: &str, section: &str) -> anyhow::Result<String> {
    let reports = page
        .find(REPORTS_START)
        .context("no report section (a line `---` then `## Evaluation`) to put the field section before")?;
    let end = page[..reports].find(NOTES_HEADING).unwrap_or(reports);
    let start = page[..end].find(FIELD_HEADING).unwrap_or(end);
    let head = page[..start].trim_end_matches('\n');
    Ok(format!("{head}\n\n{}\n{}", section.trim_end(), &page[end..]))
}

/// The field evaluation: writes DOCS/eval/field/report.{json,md}; returns its section.
fn field_section(a: &Args, command: &str) -> anyhow::Result<String> {
    let bar = ProgressBar::new_spinner().with_style(ProgressStyle::with_template("{spinner} {msg} {elapsed}")?);
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let request = FieldRequest {
        work: a.work.clone(),
        model: a.field_model.clone(),
        model_seen: a.field_model_seen.clone(),
        seed: a.seed,
        quick: a.quick,
    };
    let report = field_evaluation(&request, &bar)?;
    bar.finish_and_clear();
    let dir = a.reports.join("eval").join("field");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = dir.join("report.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    let section = bench::field_table::markdown(&report, command);
    let md = dir.join("report.md");
    std::fs::write(&md, section.replacen("## ", "# ", 1).replace("\n### ", "\n## ").replace("\n#### ", "\n### "))
        .with_context(|| format!("writing {}", md.display()))?;
    Ok(section)
}

fn field_only(a: &Args) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let command = format!(
        "cargo run --release -p bench --bin reproduce -- --field-only --seed {}{}",
        a.seed,
        if a.quick { " --quick" } else { "" }
    );
    let section = field_section(a, &command)?;
    let path = a.reports.join("RESULTS.md");
    let page = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let page = with_field(&page, &section).with_context(|| format!("in {}", path.display()))?;
    std::fs::write(&path, page).with_context(|| format!("writing {}", path.display()))?;
    println!("rewrote the field section of {} in {:.1} min", path.display(), started.elapsed().as_secs_f64() / 60.0);
    Ok(())
}

fn refresh_notes(reports: &Path, notes_path: &Path) -> anyhow::Result<()> {
    let path = reports.join("RESULTS.md");
    let page = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let notes = std::fs::read_to_string(notes_path).with_context(|| format!("reading {}", notes_path.display()))?;
    let page = with_notes(&page, &notes).with_context(|| format!("in {}", path.display()))?;
    std::fs::write(&path, page).with_context(|| format!("writing {}", path.display()))?;
    println!("rewrote the notes in {} from {}", path.display(), notes_path.display());
    Ok(())
}

/// One training's outcome, for the decoder table.
#[derive(Debug, Clone, Serialize)]
struct Variant {
    name: String,
    same_step_feature: bool,
    kept: Option<Kept>,
    dir: PathBuf,
}

/// The full model's name in the ablation and seed tables.
const FULL: &str = "Full model";
/// The pretraining ablation's.
const NO_PRETRAINING: &str = "w/o pretraining";
/// The full model pretrained with the forecast pretext.
const FORECAST: &str = "Full model, forecast pretext (beyond the paper)";
/// The forecast pretext's weight of VICReg's variance term.
const FORECAST_LAMBDA_VAR: f32 = 1.0;

/// One row of the component ablation.
#[derive(Debug, Clone, Serialize)]
struct AblationRow {
    variant: &'static str,
    mse_overall_m2: f64,
    mse_nlos_m2: f64,
    iou: f64,
    paper: [f64; 3],
}

/// One row of the protocol table: a decoder variant's checkpoint, kept by
/// one validation criterion, scored on the test split.
#[derive(Debug, Clone, Serialize)]
struct ProtocolRow {
    decoder: String,
    kept_by: &'static str,
    epoch: Option<usize>,
    mse_overall_m2: f64,
    mse_nlos_m2: f64,
    iou: f64,
    anchor_error_m: f64,
}

/// Both decoder variants, each checkpoint (by validation MSE and by
/// validation IoU, the paper's), scored on `test` with the oracle weights.
fn protocol(variants: &[Variant], keep: Criterion, test: &Dataset) -> anyhow::Result<Vec<ProtocolRow>> {
    let settings = bench::evaluate::Settings { oracle: true, seed: 0 };
    let mut rows = Vec::new();
    for v in variants {
        let (other, sub) = match keep {
            Criterion::Range => (Criterion::Iou, "best-iou"),
            Criterion::Iou => (Criterion::Range, "best-range"),
        };
        for (criterion, dir) in [(keep, v.dir.clone()), (other, v.dir.join(sub))] {
            let model = ProposedDenoiser::load(&dir)?;
            let d_hat = bench::evaluate::denoise_all(&model, test, &settings);
            let r = range_metrics(test, &d_hat);
            let map = mapper::split::map_split(test, &d_hat, true)?.summary();
            rows.push(ProtocolRow {
                decoder: v.name.clone(),
                kept_by: match criterion {
                    Criterion::Range => "validation MSE",
                    Criterion::Iou => "validation IoU (the paper's)",
                },
                epoch: model.file().kept.map(|k| k.epoch),
                mse_overall_m2: r.overall.mse_m2,
                mse_nlos_m2: r.nlos.mse_m2,
                iou: map.iou_mean,
                anchor_error_m: map.anchor_error_mean_m,
            });
        }
    }
    Ok(rows)
}

/// One seed's training of a variant, scored on the test split.
#[derive(Debug, Clone, Serialize)]
struct SeedRow {
    variant: &'static str,
    seed: u64,
    mse_overall_m2: f64,
    mse_nlos_m2: f64,
    iou: f64,
}

/// The model in `dir` scored on `test` (oracle weights): overall MSE, NLOS MSE, IoU.
fn score(dir: &Path, test: &Dataset) -> anyhow::Result<(f64, f64, f64)> {
    let model = ProposedDenoiser::load(dir)?;
    let settings = bench::evaluate::Settings { oracle: true, seed: 0 };
    let d_hat = bench::evaluate::denoise_all(&model, test, &settings);
    let r = range_metrics(test, &d_hat);
    let iou = mapper::split::map_split(test, &d_hat, true)?.summary().iou_mean;
    Ok((r.overall.mse_m2, r.nlos.mse_m2, iou))
}

/// Stage 1 of a training: its epochs (0: none), pretext and weight of
/// VICReg's variance term.
#[derive(Debug, Clone, Copy)]
struct Stage1 {
    epochs: usize,
    pretext: Pretext,
    lambda_var: f32,
}

impl Stage1 {
    /// The paper's stage 1 for `epochs` epochs.
    fn paper(epochs: usize) -> Self {
        Self { epochs, pretext: Pretext::Reconstruct, lambda_var: TrainConfig::small().lambda_var }
    }

    /// The forecast pretext (beyond the paper) for `epochs` epochs.
    fn forecast(epochs: usize) -> Self {
        Self { epochs, pretext: Pretext::FORECAST, lambda_var: FORECAST_LAMBDA_VAR }
    }
}

fn train(
    a: &Args,
    data: &Path,
    model: ProposedConfig,
    stage1: Stage1,
    seed: u64,
    dir: &Path,
    bar: &ProgressBar,
) -> anyhow::Result<Option<Kept>> {
    let cfg = TrainConfig {
        model,
        stage1_epochs: stage1.epochs,
        stage2_epochs: if a.quick { 2 } else { a.stage2_epochs },
        seed,
        pretext: stage1.pretext,
        lambda_var: stage1.lambda_var,
        ..TrainConfig::small()
    };
    bar.set_prefix(dir.display().to_string());
    if a.resume
        && let Some(history) = training::proposed::finished(dir, &cfg)?
    {
        bar.println(format!("{}: finished in an earlier sitting, kept as it is", dir.display()));
        return Ok(Kept::select(&history, a.keep));
    }
    let train = Dataset::read_npz(&data.join("train.npz"))?;
    let val = Dataset::read_npz(&data.join("val.npz"))?;
    let checkpoint = dir.join(training::proposed::CHECKPOINT_DIR);
    let checkpoints = Checkpoints { dir: &checkpoint, resume: a.resume, stop_after_epochs: None };
    let trained = train_proposed(&train, &val, &cfg, Some(checkpoints), bar)?;
    Ok(training::proposed::save_trained(trained, &cfg, a.keep, dir)?)
}

/// The test split with the model's pose input zeroed (truth and mapping keep the real pose).
fn without_pose(test: &Dataset) -> Dataset {
    let mut d = test.clone();
    d.pose.fill(0.0);
    d
}

fn ablation(full: &Path, no_pretraining: &Path, test: &Dataset) -> anyhow::Result<Vec<AblationRow>> {
    let model = ProposedDenoiser::load(full)?;
    let settings = bench::evaluate::Settings { oracle: true, seed: 0 };
    let score = |variant, d_hat: ndarray::Array3<f32>, paper| -> anyhow::Result<AblationRow> {
        let r = range_metrics(test, &d_hat);
        let iou = mapper::split::map_split(test, &d_hat, true)?.summary().iou_mean;
        Ok(AblationRow { variant, mse_overall_m2: r.overall.mse_m2, mse_nlos_m2: r.nlos.mse_m2, iou, paper })
    };
    let run = |m: &dyn Denoiser, data: &Dataset| bench::evaluate::denoise_all(m, data, &settings);
    Ok(vec![
        score(FULL, run(&model, test), [0.669, 0.707, 0.315])?,
        score(NO_PRETRAINING, run(&ProposedDenoiser::load(no_pretraining)?, test), [0.937, 1.008, 0.286])?,
        score("w/o context (runtime)", run(&model.without_context(), test), [1.079, 1.064, 0.244])?,
        score("w/o pose (runtime)", run(&model, &without_pose(test)), [6.810, 7.741, 0.131])?,
    ])
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    if a.refresh_notes {
        return refresh_notes(&a.reports, &a.notes);
    }
    training::allocator::keep_freed_memory()?;
    if a.field_only {
        return field_only(&a);
    }
    let started = std::time::Instant::now();
    let episodes = a.quick.then_some(48u64);
    let hidden = if a.quick { 16 } else { a.hidden };
    let stage1 = if a.quick { 1 } else { a.stage1_epochs };
    let bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("{prefix} {msg} [{bar:30}] {pos}/{len} {elapsed} (eta {eta})")?);
    let mut dirs = Vec::new();
    for regime in [Regime::Challenging, Regime::Clean] {
        let preset = Preset::builtin(regime)?;
        let dir = a.work.join("datasets").join(regime.name());
        let request = Request {
            preset: &preset,
            preset_source: format!("built-in presets/{}.toml", regime.name()),
            seed: a.seed,
            episodes,
            target: formats::RangeTarget::Close,
        };
        generate(&request, &dir, &ProgressBar::hidden())?;
        dirs.push(dir);
    }
    let models = a.work.join("models");
    let config = |same_step_feature| ProposedConfig {
        hidden,
        decoder_hidden: hidden,
        same_step_feature,
        pose_encoding: Default::default(),
        target: Default::default(),
        range_step: false,
        uncertainty: a.uncertainty,
        calibration_input: false,
    };
    // The decoder question: both variants on the challenging regime.
    let mut variants = Vec::new();
    for (name, same) in [("as written (hh, c, p)", false), ("with the same-step feature (hh, c, p, h)", true)] {
        let dir = models.join(format!("challenging-{}", if same { "same-step" } else { "as-written" }));
        let kept = train(&a, &dirs[0], config(same), Stage1::paper(stage1), a.seed, &dir, &bar)?;
        variants.push(Variant { name: name.into(), same_step_feature: same, kept, dir });
    }
    let better = variants
        .iter()
        .min_by(|x, y| {
            let v = |k: &Option<Kept>| k.map_or(f64::INFINITY, |k| k.val_mse_m2);
            v(&x.kept).total_cmp(&v(&y.kept))
        })
        .map(|v| v.same_step_feature)
        .unwrap_or(false);
    let chosen = config(better);
    let full_dir = variants.iter().find(|v| v.same_step_feature == better).map(|v| v.dir.clone()).unwrap_or_default();
    let no_pretraining = models.join("challenging-no-pretraining");
    train(&a, &dirs[0], chosen, Stage1::paper(0), a.seed, &no_pretraining, &bar)?;
    // More seeds of the full model and of w/o pretraining (the first is the one trained above).
    let mut seeded = vec![(FULL, a.seed, full_dir.clone()), (NO_PRETRAINING, a.seed, no_pretraining.clone())];
    for k in 1..a.seeds.max(1) {
        let seed = a.seed + k;
        let full = models.join(format!("challenging-chosen-seed-{seed}"));
        train(&a, &dirs[0], chosen, Stage1::paper(stage1), seed, &full, &bar)?;
        seeded.push((FULL, seed, full));
        if k < a.ablation_seeds.unwrap_or(a.seeds).max(1) {
            let without = models.join(format!("challenging-no-pretraining-seed-{seed}"));
            train(&a, &dirs[0], chosen, Stage1::paper(0), seed, &without, &bar)?;
            seeded.push((NO_PRETRAINING, seed, without));
        }
    }
    for k in 0..a.forecast_seeds {
        let seed = a.seed + k;
        let dir = models.join(format!("challenging-forecast-seed-{seed}"));
        train(&a, &dirs[0], chosen, Stage1::forecast(stage1), seed, &dir, &bar)?;
        seeded.push((FORECAST, seed, dir));
    }
    let clean_dir = models.join("clean");
    train(&a, &dirs[1], chosen, Stage1::paper(stage1), a.seed, &clean_dir, &bar)?;
    bar.finish_and_clear();

    let methods = "raw,kalman,mlp,posemlp,posekalman,proposed";
    let mut reports = Vec::new();
    for (regime, data, model) in [(Regime::Challenging, &dirs[0], &full_dir), (Regime::Clean, &dirs[1], &clean_dir)] {
        let args = EvalArgs {
            data: data.clone(),
            methods: methods.into(),
            out: a.reports.join("eval").join(regime.name()),
            seed: a.seed,
            no_oracle: false,
            models: a.work.join("baselines").join(regime.name()),
            model: model.clone(),
        };
        reports.push(run_eval(&args)?);
    }
    let test = Dataset::read_npz(&dirs[0].join("test.npz"))?;
    let rows = ablation(&full_dir, &no_pretraining, &test)?;
    let mut decoder_rows = Vec::new();
    for v in &variants {
        // The evaluated variant's test MSE is the ablation's full-model row.
        let test_mse = if v.same_step_feature == better {
            rows[0].mse_overall_m2
        } else {
            let m = ProposedDenoiser::load(&v.dir)?;
            let settings = bench::evaluate::Settings { oracle: true, seed: 0 };
            bench::range_metrics::overall_mse(&test, &bench::evaluate::denoise_all(&m, &test, &settings))
        };
        let (val_mse, val_iou) = v.kept.map_or((f64::NAN, None), |k| (k.val_mse_m2, k.val_iou));
        decoder_rows.push((v.clone(), val_mse, val_iou, test_mse));
    }

    let protocol_rows = protocol(&variants, a.keep, &test)?;
    let mut seed_rows = Vec::new();
    for (variant, seed, dir) in &seeded {
        let (mse_overall_m2, mse_nlos_m2, iou) = score(dir, &test)?;
        seed_rows.push(SeedRow { variant, seed: *seed, mse_overall_m2, mse_nlos_m2, iou });
    }
    let of = |variant: &str, f: fn(&SeedRow) -> f64| -> Vec<f64> {
        seed_rows.iter().filter(|r| r.variant == variant).map(f).collect()
    };
    let mut checks = orderings::checks(&reports[0], &reports[1]);
    let figures: Vec<orderings::Figures> = reports[0].methods.iter().map(orderings::Figures::of).collect();
    let ablated: Vec<(&str, f64)> = rows.iter().map(|r| (r.variant, r.mse_overall_m2)).collect();
    checks.extend(orderings::proposed_checks(&figures, &ablated));
    checks.push(orderings::seeds_check(&of(FULL, |r| r.mse_overall_m2), &of(NO_PRETRAINING, |r| r.mse_overall_m2)));
    checks.extend(orderings::margin_checks(&figures, &of(FULL, |r| r.mse_overall_m2), &of(FULL, |r| r.iou)));
    checks.push(orderings::weights_check(&reports[0]));
    if a.forecast_seeds > 0 {
        checks.push(orderings::forecast_check(&of(FULL, |r| r.mse_overall_m2), &of(FORECAST, |r| r.mse_overall_m2)));
    }
    let notes = std::fs::read_to_string(&a.notes).unwrap_or_default();
    let command = if a.quick {
        "cargo run --release -p bench --bin reproduce -- --quick".to_string()
    } else {
        format!(
            "cargo run --release -p bench --bin reproduce -- --seed {} --hidden {} --stage1-epochs {} --stage2-epochs {} --keep {:?}{}",
            a.seed,
            a.hidden,
            a.stage1_epochs,
            a.stage2_epochs,
            a.keep,
            if a.uncertainty { " --uncertainty" } else { "" }
        )
        .to_lowercase()
            + &if a.seeds == 3 { String::new() } else { format!(" --seeds {}", a.seeds) }
            + &a.ablation_seeds.map_or(String::new(), |k| format!(" --ablation-seeds {k}"))
            + &if a.forecast_seeds == 0 { String::new() } else { format!(" --forecast-seeds {}", a.forecast_seeds) }
    };
    let mut page = format!(
        "# Results\n\nWritten by `{command}`{} in {:.0} min from freshly generated datasets ({}), with the paper's \
         model trained here at H = {hidden}. Each regime's full report, JSON and plots are under \
         `reports/eval/<regime>/`; the paper's figures are in parentheses.\n\n## The paper's orderings on our data\n\n{}\n",
        if a.resume { " (its last sitting, going on from the checkpoints of earlier ones)" } else { "" },
        started.elapsed().as_secs_f64() / 60.0,
        episodes.map_or("paper size".into(), |n| format!("{n} episodes per regime: a smoke run, not a result")),
        orderings::markdown(&checks)
    );
    page.push_str("\n## The paper's model\n\n### The decoder question (SPEC section 3)\n\n");
    page.push_str(
        "Both variants trained with the same seed and epochs on the challenging regime; the better one on \
         validation range MSE is the one evaluated below.\n\n| decoder inputs | val MSE (m^2) | val IoU | test MSE (m^2) | kept |\n|---|---|---|---|---|\n",
    );
    for (v, val_mse, val_iou, test_mse) in &decoder_rows {
        page.push_str(&format!(
            "| {} | {val_mse:.3} | {} | {test_mse:.3} | {} |\n",
            v.name,
            val_iou.map_or("-".into(), |x| format!("{x:.3}")),
            if v.same_step_feature == better { "**yes**" } else { "no" }
        ));
    }
    page.push_str(
        "\n### The paper's protocol beside ours (challenging test split)\n\nEach decoder variant's two \
         checkpoints: the stage-2 epoch with the lowest validation MSE and the one with the highest validation \
         IoU (the paper keeps the latter); the tables below evaluate the variant and checkpoint named above.\n\n\
         | decoder | kept by | stage-2 epoch | MSE overall (m^2) | MSE NLOS (m^2) | IoU | Anchor Error (m) |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in &protocol_rows {
        page.push_str(&format!(
            "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.2} |\n",
            r.decoder,
            r.kept_by,
            r.epoch.map_or("-".into(), |e| e.to_string()),
            r.mse_overall_m2,
            r.mse_nlos_m2,
            r.iou,
            r.anchor_error_m
        ));
    }
    page.push_str(
        "\n### Training seeds (challenging test split)\n\nThe full model, the w/o-pretraining ablation and \
         (where trained) the forecast pretext over their training seeds: mean ± sample standard deviation (0 for \
         one seed).\n\n\
         | variant | seeds | MSE overall (m^2) | MSE NLOS (m^2) | IoU |\n|---|---|---|---|---|\n",
    );
    for variant in [FULL, NO_PRETRAINING, FORECAST] {
        let seeds: Vec<String> =
            seed_rows.iter().filter(|r| r.variant == variant).map(|r| r.seed.to_string()).collect();
        if seeds.is_empty() {
            continue;
        }
        let cell = |values: Vec<f64>, decimals: usize| {
            let (m, sd) = bench::statistics::mean_sd(&values);
            format!("{m:.decimals$} ± {sd:.decimals$}")
        };
        page.push_str(&format!(
            "| {variant} | {} | {} | {} | {} |\n",
            seeds.join(", "),
            cell(of(variant, |r| r.mse_overall_m2), 3),
            cell(of(variant, |r| r.mse_nlos_m2), 3),
            cell(of(variant, |r| r.iou), 3)
        ));
    }
    page.push_str("\n### Component ablation (challenging test split; paper in parentheses)\n\n| variant | MSE overall (m^2) | MSE NLOS (m^2) | IoU |\n|---|---|---|---|\n");
    for r in &rows {
        page.push_str(&format!(
            "| {} | {:.3} ({}) | {:.3} ({}) | {:.3} ({}) |\n",
            r.variant, r.mse_overall_m2, r.paper[0], r.mse_nlos_m2, r.paper[1], r.iou, r.paper[2]
        ));
    }
    let challenging_eval = a.reports.join("eval").join("challenging");
    let geometry_bar = ProgressBar::new(0)
        .with_style(ProgressStyle::with_template("geometric yardsticks [{bar:40}] {pos}/{len} {eta}")?);
    let yardsticks = bench::bounds::report(&dirs[0], Some(&challenging_eval.join("report.json")), &geometry_bar)?;
    geometry_bar.finish_and_clear();
    bench::bounds::write(&yardsticks, &challenging_eval.join("bounds"))?;
    page.push_str(&format!(
        "\n{}\nFull figures: `reports/eval/challenging/bounds/report.json`.\n",
        bench::bounds::markdown(&yardsticks).replacen(
            "# Geometric yardsticks: challenging regime",
            "### Geometric yardsticks (challenging test split, beyond the paper)",
            1
        )
    ));
    let history = a.reports.join("eval").join("challenging").join("proposed-history.png");
    std::fs::copy(full_dir.join("history.png"), &history).with_context(|| format!("writing {}", history.display()))?;
    page.push_str("\n![training history](eval/challenging/proposed-history.png)\n");
    page.push_str(&format!("\n{}\n", field_section(&a, &command)?.trim_end()));
    page.push_str(&notes_section(&notes));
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
    let json = serde_json::json!({ "decoder": decoder_rows.iter().map(|(v, m, i, t)| serde_json::json!({"variant": v, "val_mse_m2": m, "val_iou": i, "test_mse_m2": t})).collect::<Vec<_>>(), "protocol": protocol_rows, "seeds": seed_rows, "ablation": rows });
    let path = a.reports.join("eval").join("proposed.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    let path = a.reports.join("RESULTS.md");
    std::fs::write(&path, &page).with_context(|| format!("writing {}", path.display()))?;
    print!("{}", orderings::markdown(&checks));
    println!("wrote {} in {:.1} min", path.display(), started.elapsed().as_secs_f64() / 60.0);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAGE: &str = "# Results\n\ntables\n\n![training history](h.png)\n\n## Why ours differs where it does\n\nold notes\n\n---\n\n## Evaluation: challenging\n\nreport\n\n---\n\n## Evaluation: clean\n";

    #[test]
    fn refreshed_notes_replace_only_the_notes() {
        let page = with_notes(PAGE, "new notes\n").unwrap();
        assert!(page.contains("\n\nnew notes\n\n---\n\n## Evaluation: challenging\n\nreport"), "{page}");
        assert!(!page.contains("old notes"));
        assert!(page.starts_with("# Results\n\ntables\n\n![training history](h.png)\n\n## Why ours differs"));
        assert!(page.ends_with("## Evaluation: clean\n"));
        // Idempotent, and empty notes drop the section.
        assert_eq!(with_notes(&page, "new notes").unwrap(), page);
        assert!(!with_notes(PAGE, "  \n").unwrap().contains("Why ours differs"));
    }

    #[test]
    fn notes_go_in_where_there_were_none() {
        let bare = with_notes(PAGE, "").unwrap();
        let page = with_notes(&bare, "added").unwrap();
        assert!(
            page.contains("(h.png)\n\n## Why ours differs where it does\n\nadded\n\n---\n\n## Evaluation: challenging")
        );
    }

    #[test]
    fn the_field_section_goes_before_the_notes_and_is_replaced_in_place() {
        let page = with_field(PAGE, "## Field evaluation (x)\n\nfirst\n").unwrap();
        assert!(page.contains("(h.png)\n\n## Field evaluation (x)\n\nfirst\n\n## Why ours differs"), "{page}");
        let again = with_field(&page, "## Field evaluation (x)\n\nsecond\n").unwrap();
        assert!(!again.contains("first") && again.contains("\n\nsecond\n\n## Why ours differs"), "{again}");
        assert_eq!(with_field(&again, "## Field evaluation (x)\n\nsecond").unwrap(), again);
        // Notes refreshed after keep the field section.
        assert!(with_notes(&again, "new").unwrap().contains("second\n\n## Why ours differs where it does\n\nnew"));
        let bare = with_notes(PAGE, "").unwrap();
        assert!(
            with_field(&bare, "## Field evaluation\n\nf")
                .unwrap()
                .contains("(h.png)\n\n## Field evaluation\n\nf\n\n---\n\n## Evaluation")
        );
    }

    #[test]
    fn a_page_without_reports_is_refused() {
        let err = with_notes("# Results\n\ntables only\n", "notes").unwrap_err();
        assert!(format!("{err:#}").contains("no report section"), "{err:#}");
    }
}
