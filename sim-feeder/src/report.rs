//! `report`: generate every regime at its preset (paper) size, time it, and
//! write the calibration figures of each test split (the raw input's, and
//! the baselines' against the paper's with their bands, see
//! [`crate::calibration`]), as `calibration.md` and `calibration.json`.

use std::path::Path;
use std::time::Instant;

use indicatif::ProgressBar;
use serde::Serialize;

use crate::calibration::{self, Baselines, CalibrationError, Target};
use crate::generate::{GenerateError, Request, generate};
use crate::preset::{Preset, PresetError, Regime};
use crate::stats::{self, SplitStats};

/// The report could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// A built-in preset did not load.
    #[error(transparent)]
    Preset(#[from] PresetError),
    /// A dataset could not be generated.
    #[error(transparent)]
    Generate(#[from] GenerateError),
    /// A regime's baselines could not be measured.
    #[error("{regime}: {source}")]
    Calibration {
        /// The regime.
        regime: &'static str,
        /// What went wrong.
        source: CalibrationError,
    },
    /// A report file could not be written.
    #[error(transparent)]
    Write(#[from] formats::IoError),
    /// The report does not encode.
    #[error("encoding calibration.json")]
    Encode(#[source] serde_json::Error),
}

/// One regime's entry.
#[derive(Debug, Clone, Serialize)]
pub struct RegimeReport {
    /// Regime name.
    pub regime: &'static str,
    /// Episodes per split.
    pub episodes: [usize; 3],
    /// Wall time of `generate` (simulate, split, write), seconds.
    pub generate_secs: f64,
    /// Test-split statistics of the raw input.
    pub test: SplitStats,
    /// The baselines on the test split (tuned on validation); none for the field regime.
    pub baselines: Option<Baselines>,
    /// The calibration targets against the paper's figures.
    pub targets: Vec<Target>,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Tool and version.
    pub tool: &'static str,
    /// Seed used for every regime.
    pub seed: u64,
    /// `release` or `debug`: timings only mean something for release.
    pub build: &'static str,
    /// Per regime.
    pub regimes: Vec<RegimeReport>,
}

/// Generate all regimes under `data_dir/<regime>` and write the report into `out_dir`.
pub fn report(seed: u64, data_dir: &Path, out_dir: &Path, bar: &ProgressBar) -> Result<Report, ReportError> {
    let mut regimes = Vec::new();
    for regime in [Regime::Challenging, Regime::Clean, Regime::Field] {
        let preset = Preset::builtin(regime)?;
        let request = Request {
            preset: &preset,
            preset_source: format!("built-in presets/{}.toml", regime.name()),
            seed,
            episodes: None,
            target: formats::RangeTarget::Close,
        };
        bar.reset();
        bar.set_prefix(regime.name());
        let started = Instant::now();
        let generated = generate(&request, &data_dir.join(regime.name()), bar)?;
        let generate_secs = started.elapsed().as_secs_f64();
        let test = stats::compute(&generated.test);
        let baselines = match regime {
            Regime::Field => None,
            _ => {
                bar.set_message("baselines");
                Some(
                    calibration::measure(&generated.val, &generated.test)
                        .map_err(|source| ReportError::Calibration { regime: regime.name(), source })?,
                )
            }
        };
        let targets = baselines.as_ref().map(|b| calibration::targets(regime, b)).unwrap_or_default();
        regimes.push(RegimeReport {
            regime: regime.name(),
            episodes: generated.sizes,
            generate_secs,
            test,
            baselines,
            targets,
        });
    }
    let report = Report {
        tool: crate::TOOL_VERSION,
        seed,
        build: if cfg!(debug_assertions) { "debug" } else { "release" },
        regimes,
    };
    std::fs::create_dir_all(out_dir).map_err(formats::IoError::at("creating", out_dir))?;
    let write = |name: &str, text: String| {
        let path = out_dir.join(name);
        std::fs::write(&path, text).map_err(formats::IoError::at("writing", &path))
    };
    let json = serde_json::to_string_pretty(&report).map_err(ReportError::Encode)?;
    write("calibration.json", json + "\n")?;
    write("calibration.md", markdown(&report))?;
    Ok(report)
}

/// The report as Markdown.
pub fn markdown(r: &Report) -> String {
    let mut out = format!(
        "# Simulator calibration\n\nWritten by `cargo run --release -p sim-feeder -- report --seed {} --out reports/simulator` \
         ({}, {} build). Figures are over the observed samples of each regime's test split, raw input \
         (`d_obs - d_gt`), at the presets' full (paper) size, and the baselines' (tuned on the \
         validation split as `eval` tunes them) against the paper's figures for the same baseline: \
         the presets are calibrated on these, never on the proposed model's.\n\n\
         | regime | episodes (train/val/test) | generate (s) | NLOS share | targets in band |\n|---|---|---|---|---|\n",
        r.seed, r.tool, r.build
    );
    for g in &r.regimes {
        let held = g.targets.iter().filter(|t| t.in_band).count();
        let band = if g.targets.is_empty() { "-".to_string() } else { format!("{held} of {}", g.targets.len()) };
        out.push_str(&format!(
            "| {} | {}/{}/{} | {:.2} | {:.3} | {band} |\n",
            g.regime, g.episodes[0], g.episodes[1], g.episodes[2], g.generate_secs, g.test.nlos_share
        ));
    }
    out.push('\n');
    for g in &r.regimes {
        out.push_str(&stats::markdown(&format!("{} (test split)", g.regime), &g.test));
        if let Some(b) = &g.baselines {
            out.push_str(&format!(
                "\nBaselines (test split; Kalman's Q/R = {:.2e}):\n\n{}\n",
                b.kalman_q_over_r,
                baselines_table(b)
            ));
            out.push_str(&format!("Calibration targets:\n\n{}", calibration::markdown(&g.targets)));
        }
        out.push('\n');
    }
    out
}

/// The baselines' range and map figures as a Markdown table.
fn baselines_table(b: &Baselines) -> String {
    let mut out = String::from(
        "| method | MSE LOS (m^2) | MSE NLOS (m^2) | MSE overall (m^2) | IoU | Anchor Error_w (m) |\n|---|---|---|---|---|---|\n",
    );
    let rows = [
        ("raw", &b.raw, Some(&b.raw_map)),
        ("kalman", &b.kalman, Some(&b.kalman_map)),
        ("posekalman", &b.posekalman, None),
    ];
    for (name, mse, map) in rows {
        let (iou, ae) = map.map_or(("-".into(), "-".into()), |m| {
            (format!("{:.3}", m.iou_mean), format!("{:.2}", m.anchor_error_mean_m))
        });
        out.push_str(&format!("| {name} | {:.4} | {:.4} | {:.4} | {iou} | {ae} |\n", mse.los, mse.nlos, mse.overall));
    }
    out
}
