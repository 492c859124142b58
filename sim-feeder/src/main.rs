//! `sim-feeder`: generate simulated datasets and summarise them.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use formats::dataset::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use sim_feeder::generate::{Request, SitesRequest, generate, generate_sites};
use sim_feeder::preset::{Preset, Regime};
use sim_feeder::stats;

#[derive(Parser, Debug)]
#[command(version, about = "conemap's simulator: datasets of the paper's observation model")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate a regime's dataset: DIR/{train,val,test}.npz and DIR/meta.json
    /// (field: also DIR/events.log).
    Generate {
        /// Which regime.
        #[arg(long, value_enum)]
        regime: Regime,
        /// Read the parameters from this TOML file instead of the built-in preset.
        #[arg(long)]
        preset: Option<PathBuf>,
        #[command(flatten)]
        target: Target,
        /// Episodes to generate instead of the preset's (the paper's) count.
        #[arg(long)]
        episodes: Option<u64>,
        /// Field only: where `d_gt` is taken for a slot with a range (as `sites --range-target`).
        #[arg(long, default_value_t = formats::RangeTarget::Close)]
        range_target: formats::RangeTarget,
    },
    /// Generate a randomised-sites dataset (one field drive per layout id, each
    /// its own work zone, vehicle, radios and noise): train layouts 0..TRAIN,
    /// validation TRAIN..TRAIN+VAL, held-out test layouts from 1000000.
    Sites {
        /// Training layouts.
        #[arg(long, default_value_t = 300)]
        train_layouts: u64,
        /// Validation layouts.
        #[arg(long, default_value_t = 40)]
        val_layouts: u64,
        /// Held-out test layouts.
        #[arg(long, default_value_t = 60)]
        test_layouts: u64,
        /// The field preset the drives vary (bin width, episode length, base noise).
        #[arg(long)]
        preset: Option<PathBuf>,
        /// Where `d_gt` is taken for a slot with a range: at the bin's close
        /// (`close`, the paper's grid) or where the tag was when the range was
        /// measured (`measured`).
        #[arg(long, default_value_t = formats::RangeTarget::Close)]
        range_target: formats::RangeTarget,
        #[command(flatten)]
        target: Target,
    },
    /// Generate every regime at full size, time it, and write the calibration
    /// report (OUT/calibration.md and OUT/calibration.json). With --compare:
    /// a recording's range errors against the same drive with simulated
    /// radios (the --radio fit), each statistic with its band.
    Report {
        /// Seed of every random draw.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Where the datasets go.
        #[arg(long, default_value = "out/datasets")]
        data: PathBuf,
        /// Where the report goes.
        #[arg(long, default_value = "reports/simulator")]
        out: PathBuf,
        /// A recorded drive's event log and its survey (JSON) to compare
        /// (repeat for several drives: their ranges are pooled, as one
        /// recording's run of several tags).
        #[arg(long, num_args = 2, value_names = ["LOG", "TRUTH"])]
        compare: Vec<PathBuf>,
        /// The radio fit the simulated radios come from.
        #[arg(long, default_value = "sim-feeder/presets/radio-lias.toml")]
        radio: PathBuf,
        /// The recorded drive's tag antenna height, metres.
        #[arg(long, default_value_t = 1.0)]
        tag_height_m: f64,
    },
    /// Fit the range-error model of real radios to recorded drives past
    /// surveyed anchors (the lever arm 0: the log's poses are the tag's);
    /// writes the fit as TOML (`sim-feeder/presets/radio-lias.toml`).
    FitRadio {
        /// A recorded drive's event log (repeat; each with a --truth).
        #[arg(long, required = true)]
        log: Vec<PathBuf>,
        /// Its survey (JSON).
        #[arg(long, required = true)]
        truth: Vec<PathBuf>,
        /// The drives' tag antenna height, metres.
        #[arg(long, default_value_t = 1.0)]
        tag_height_m: f64,
        /// Where the fit goes.
        #[arg(long)]
        out: PathBuf,
    },
    /// Generate a regime in memory and measure its calibration targets: the
    /// baselines tuned on validation and scored on test, against the paper's
    /// figures and their bands (for tuning a preset).
    Calibrate {
        /// Which regime (challenging or clean).
        #[arg(long, value_enum)]
        regime: Regime,
        /// Read the parameters from this TOML file instead of the built-in preset.
        #[arg(long)]
        preset: Option<PathBuf>,
        /// Seed of every random draw.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Episodes to generate instead of the preset's (the paper's) count.
        #[arg(long)]
        episodes: Option<usize>,
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Print calibration statistics of a dataset split.
    Stats {
        /// Dataset directory.
        #[arg(long)]
        data: PathBuf,
        /// Which split.
        #[arg(long, value_enum, default_value_t = SplitName::Test)]
        split: SplitName,
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// Where a generated dataset goes and what it is drawn from.
#[derive(clap::Args, Debug)]
struct Target {
    /// Seed of every random draw (sites: of the drives' noise and radio
    /// timing; the layouts come from their ids): the same seed gives the same bytes.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SplitName {
    Train,
    Val,
    Test,
}

impl SplitName {
    fn file(self) -> &'static str {
        match self {
            SplitName::Train => "train.npz",
            SplitName::Val => "val.npz",
            SplitName::Test => "test.npz",
        }
    }
}

fn progress_bar() -> anyhow::Result<ProgressBar> {
    let style = ProgressStyle::with_template("{prefix} {msg:>9} [{bar:40}] {pos}/{len} {elapsed}")
        .context("progress bar template")?;
    Ok(ProgressBar::new(0).with_style(style))
}

/// A recorded drive's ranges beside their slant references (lever arm 0).
fn recorded_pairs(
    log: &std::path::Path,
    truth: &std::path::Path,
    tag_height_m: f64,
) -> anyhow::Result<Vec<calibration::reference::Pair>> {
    let geometry = calibration::reference::TagGeometry { lever_arm: formats::LeverArm::default(), tag_height_m };
    Ok(calibration::reference::load(log, truth, geometry)?)
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Generate { regime, preset, target: Target { seed, out }, episodes, range_target } => {
            let (preset, source) = match &preset {
                Some(path) => (Preset::from_file(path, regime)?, path.display().to_string()),
                None => (Preset::builtin(regime)?, format!("built-in presets/{}.toml", regime.name())),
            };
            let bar = progress_bar()?;
            let started = Instant::now();
            let request = Request { preset: &preset, preset_source: source, seed, episodes, target: range_target };
            let generated = generate(&request, &out, &bar)?;
            let [train, val, test] = generated.sizes;
            println!(
                "wrote {} ({} regime, seed {seed}): {train} train, {val} val, {test} test episodes in {:.2} s\n",
                out.display(),
                regime.name(),
                started.elapsed().as_secs_f64()
            );
            print!("{}", stats::markdown(&format!("{} test split", regime.name()), &stats::compute(&generated.test)));
        }
        Command::Sites {
            train_layouts,
            val_layouts,
            test_layouts,
            preset,
            range_target,
            target: Target { seed, out },
        } => {
            let (base, source) = match &preset {
                Some(path) => (sim_feeder::preset::FieldPreset::from_file(path)?, path.display().to_string()),
                None => (sim_feeder::preset::FieldPreset::builtin()?, "built-in presets/field.toml".to_string()),
            };
            let bar = progress_bar()?;
            let started = Instant::now();
            let request =
                SitesRequest { train: train_layouts, val: val_layouts, test: test_layouts, seed, target: range_target };
            let generated = generate_sites(&base, &source, request, &out, &bar)?;
            let [train, val, test] = generated.sizes;
            println!(
                "wrote {} (sites, seed {seed}): {train} train, {val} val, {test} test episodes in {:.2} s\n",
                out.display(),
                started.elapsed().as_secs_f64()
            );
            print!("{}", stats::markdown("sites test split (held-out layouts)", &stats::compute(&generated.test)));
        }
        Command::Report { compare: files, radio, tag_height_m, seed, .. } if !files.is_empty() => {
            let fit = sim_feeder::radio::RadioFit::load(&radio)?;
            let mut drives = Vec::new();
            let mut names = Vec::new();
            for pair in files.chunks(2) {
                drives.push(recorded_pairs(&pair[0], &pair[1], tag_height_m)?);
                names.push(pair[0].display().to_string());
            }
            let c = sim_feeder::radio::compare(&drives, &fit, seed);
            print!("{}", c.markdown(&format!("{} against {} (seed {seed})", names.join(", "), radio.display())));
            if !c.holds() {
                anyhow::bail!("a statistic of the simulated radios is outside its band");
            }
        }
        Command::FitRadio { log, truth, tag_height_m, out } => {
            if log.len() != truth.len() {
                anyhow::bail!("{} --log but {} --truth: give one survey per log", log.len(), truth.len());
            }
            let drives = log
                .iter()
                .zip(&truth)
                .map(|(l, t)| recorded_pairs(l, t, tag_height_m))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let fit = sim_feeder::radio::fit_radio(&drives);
            let mut command = String::from("sim-feeder fit-radio");
            for (l, t) in log.iter().zip(&truth) {
                command.push_str(&format!(" --log {} --truth {}", l.display(), t.display()));
            }
            command.push_str(&format!(" --tag-height-m {tag_height_m} --out {}", out.display()));
            formats::staged::write_atomically(&out, fit.to_toml(&command).as_bytes())?;
            println!("{fit:#?}\nwritten to {}", out.display());
        }
        Command::Report { seed, data, out, .. } => {
            let report = sim_feeder::report::report(seed, &data, &out, &progress_bar()?)?;
            print!("{}", sim_feeder::report::markdown(&report));
            println!("wrote {}/calibration.md and calibration.json", out.display());
        }
        Command::Calibrate { regime, preset, seed, episodes, json } => {
            let preset = match &preset {
                Some(path) => Preset::from_file(path, regime)?,
                None => Preset::builtin(regime)?,
            };
            let Preset::Episodes(preset) = preset else {
                anyhow::bail!("calibrate: the field regime has no calibration targets (use `stats` on its dataset)");
            };
            let bar = progress_bar()?;
            bar.set_prefix(regime.name());
            bar.set_length(episodes.unwrap_or(preset.dataset.episodes as usize) as u64);
            let baselines = sim_feeder::calibration::measure_preset(&preset, seed, episodes, || bar.inc(1))?;
            bar.finish_and_clear();
            let targets = sim_feeder::calibration::targets(regime, &baselines);
            print!("{}", sim_feeder::calibration::markdown(&targets));
            if let Some(json) = json {
                let text =
                    serde_json::to_string_pretty(&serde_json::json!({"baselines": baselines, "targets": targets}))?;
                std::fs::write(&json, text + "\n").with_context(|| format!("writing {}", json.display()))?;
            }
        }
        Command::Stats { data, split, json } => {
            let path = data.join(split.file());
            let dataset = Dataset::read_npz(&path)?;
            let figures = stats::compute(&dataset);
            print!("{}", stats::markdown(&path.display().to_string(), &figures));
            if let Some(json) = json {
                let text = serde_json::to_string_pretty(&figures)?;
                std::fs::write(&json, text + "\n").with_context(|| format!("writing {}", json.display()))?;
            }
        }
    }
    Ok(())
}
