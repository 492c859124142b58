//! `report`: generate every regime at its preset (paper) size, time it, and
//! write the calibration figures of each test split against the SPEC's target
//! bands, as `calibration.md` and `calibration.json`.

use std::path::Path;
use std::time::Instant;

use indicatif::ProgressBar;
use serde::Serialize;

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
    /// A report file could not be written.
    #[error("cannot write {path}")]
    Write {
        /// The file.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
}

/// Target band for a regime's NLOS share of observed samples (SPEC section 2).
fn nlos_target(regime: Regime) -> Option<(f64, f64)> {
    match regime {
        Regime::Challenging => Some((0.78, 0.05)),
        Regime::Clean => Some((0.37, 0.05)),
        Regime::Field => None,
    }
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
    /// NLOS-share target `(centre, half-width)`, if the SPEC sets one.
    pub nlos_target: Option<(f64, f64)>,
    /// Whether the NLOS share is inside the target band.
    pub nlos_in_band: Option<bool>,
    /// Test-split statistics.
    pub test: SplitStats,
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
        let target = nlos_target(regime);
        regimes.push(RegimeReport {
            regime: regime.name(),
            episodes: generated.sizes,
            generate_secs,
            nlos_target: target,
            nlos_in_band: target.map(|(c, w)| (test.nlos_share - c).abs() <= w),
            test,
        });
    }
    let report = Report {
        tool: crate::TOOL_VERSION,
        seed,
        build: if cfg!(debug_assertions) { "debug" } else { "release" },
        regimes,
    };
    std::fs::create_dir_all(out_dir)
        .map_err(|source| ReportError::Write { path: out_dir.display().to_string(), source })?;
    let write = |name: &str, text: String| {
        let path = out_dir.join(name);
        std::fs::write(&path, text).map_err(|source| ReportError::Write { path: path.display().to_string(), source })
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| ReportError::Write {
        path: out_dir.join("calibration.json").display().to_string(),
        source: std::io::Error::other(e),
    })?;
    write("calibration.json", json + "\n")?;
    write("calibration.md", markdown(&report))?;
    Ok(report)
}

/// The report as Markdown.
pub fn markdown(r: &Report) -> String {
    let mut out = format!(
        "# Simulator calibration\n\nWritten by `cargo run --release -p sim-feeder -- report --seed {} --out docs/simulator` \
         ({}, {} build). Figures are over the observed samples of each regime's test split, raw input \
         (`d_obs - d_gt`), at the presets' full (paper) size.\n\n\
         | regime | episodes (train/val/test) | generate (s) | NLOS share | target | in band |\n|---|---|---|---|---|---|\n",
        r.seed, r.tool, r.build
    );
    for g in &r.regimes {
        let target = g.nlos_target.map_or("-".to_string(), |(c, w)| format!("{c:.2} +- {w:.2}"));
        let band = g.nlos_in_band.map_or("-", |ok| if ok { "yes" } else { "**no**" });
        out.push_str(&format!(
            "| {} | {}/{}/{} | {:.2} | {:.3} | {target} | {band} |\n",
            g.regime, g.episodes[0], g.episodes[1], g.episodes[2], g.generate_secs, g.test.nlos_share
        ));
    }
    out.push('\n');
    for g in &r.regimes {
        out.push_str(&stats::markdown(&format!("{} (test split)", g.regime), &g.test));
        out.push('\n');
    }
    out
}
