//! `conemap calibrate` and `conemap import`: real recordings in, a range
//! calibration out.
//!
//! The workflow: drive once past surveyed cones (or import a recording
//! that knows where its anchors were), `conemap calibrate --log L --truth T`
//! fits each radio's bias and scale, then `conemap run --calibration FILE`
//! drives anywhere with those radios.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use calibration::fit::FitSettings;
use calibration::reference::{Pair, TagGeometry};
use calibration::{Calibration, Corrector};
use clap::{Parser, Subcommand};
use formats::eventlog::{self, Event};
use formats::stats::{mad, median};
use formats::survey;
use serde::Serialize;

use crate::Error;

/// `conemap calibrate`.
#[derive(Debug, Parser)]
pub struct CalibrateArgs {
    /// A raw event log of a drive past surveyed cones (repeat; each with a --truth).
    #[arg(long, required = true)]
    log: Vec<PathBuf>,
    /// The surveyed cones of the --log in the same position (JSON, see `docs/real-data.md`).
    #[arg(long, required = true)]
    truth: Vec<PathBuf>,
    /// Where the tag sat on the vehicle.
    #[command(flatten)]
    geometry: GeometryArgs,
    /// Where to write the calibration TOML.
    #[arg(long, default_value = "calibration.toml")]
    out: PathBuf,
}

/// Where a recorded drive's tag sat: `--tag-height-m`, `--forward-m`, `--right-m`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct GeometryArgs {
    /// Tag antenna height of the recorded drives, metres.
    #[arg(long, default_value_t = 1.0)]
    pub tag_height_m: f64,
    /// The recorded drives' tag ahead of the GNSS antenna, metres.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub forward_m: f64,
    /// The recorded drives' tag right of the GNSS antenna, metres.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub right_m: f64,
}

impl GeometryArgs {
    /// The lever arm these flags give.
    pub fn lever_arm(&self) -> formats::LeverArm {
        formats::LeverArm { forward_m: self.forward_m, right_m: self.right_m }
    }
}

/// Every range of the drives `logs` (with their `truths`) beside its slant reference.
pub fn drive_pairs(logs: &[PathBuf], truths: &[PathBuf], geometry: TagGeometry) -> crate::Result<Vec<Pair>> {
    if logs.len() != truths.len() {
        return Err(Error::Usage(format!(
            "{} --log but {} --truth: give one truth file per log",
            logs.len(),
            truths.len()
        )));
    }
    let mut all = Vec::new();
    for (log, truth) in logs.iter().zip(truths) {
        let p = calibration::reference::load(log, truth, geometry)?;
        all.extend(p);
    }
    Ok(all)
}

/// Per anchor: the error before and after `calibration`.
fn table(pairs: &[Pair], c: &Calibration) -> String {
    let mut by: std::collections::BTreeMap<u32, (Vec<f64>, Vec<f64>)> = Default::default();
    let mut corrector = Corrector::new(Some(c));
    for p in pairs {
        let e = by.entry(p.anchor_id).or_default();
        e.0.push(p.measured_m - p.reference_m);
        e.1.push(f64::from(corrector.correct(p.anchor_id, p.measured_m as f32).0) - p.reference_m);
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>8} {:>7} {:>14} {:>9} {:>9} {:>8} {:>8} {:>15} {:>10}",
        "anchor", "ranges", "median error", "bias m", "+-", "scale", "+-", "median after", "MAD after"
    );
    for (id, (before, after)) in &by {
        let fit = c.anchor(*id);
        let (bias, bias_se, scale, scale_se) = match fit {
            Some(a) => (
                format!("{:+.4}", a.bias_m),
                format!("{:.4}", a.bias_se_m),
                format!("{:.4}", a.scale),
                format!("{:.4}", a.scale_se),
            ),
            None => ("prior".into(), "-".into(), "-".into(), "-".into()),
        };
        let _ = writeln!(
            s,
            "{id:>8} {:>7} {:>+14.4} {bias:>9} {bias_se:>9} {scale:>8} {scale_se:>8} {:>+15.4} {:>10.4}",
            before.len(),
            median(before),
            median(after),
            mad(after)
        );
    }
    if let Some(p) = &c.prior {
        let _ = writeln!(
            s,
            "prior (pooled over {} anchors): bias {:+.4} m (sd {:.4}), scale {:.4} (sd {:.4})",
            p.anchors, p.bias_m, p.bias_sd_m, p.scale, p.scale_sd
        );
    }
    s
}

/// Fit and write the calibration.
pub fn calibrate(args: &CalibrateArgs) -> crate::Result<Calibration> {
    let geometry = TagGeometry { lever_arm: args.geometry.lever_arm(), tag_height_m: args.geometry.tag_height_m };
    let pairs = drive_pairs(&args.log, &args.truth, geometry)?;
    let from = args.log.iter().map(|l| l.display().to_string()).collect();
    let c = calibration::fit::fit(&pairs, from, FitSettings::default());
    if c.anchors.is_empty() {
        return Err(Error::Usage(format!(
            "no anchor has the {} ranges a fit needs",
            FitSettings::default().min_ranges
        )));
    }
    let header = "# conemap range calibration: d_true = (d_measured - bias_m) / scale, per anchor id.\n\
                  # Written by `conemap calibrate`; apply with `conemap run --calibration FILE`.\n";
    formats::staged::write_atomically(&args.out, format!("{header}{}", c.to_toml()).as_bytes())?;
    print!("{}", table(&pairs, &c));
    println!("calibration of {} anchors written to {}", c.anchors.len(), args.out.display());
    Ok(c)
}

/// `conemap import`.
#[derive(Debug, Parser)]
pub struct ImportArgs {
    #[command(subcommand)]
    what: ImportWhat,
}

#[derive(Debug, Subcommand)]
enum ImportWhat {
    /// The LIAS-CUHKSZ planar dynamic recordings (`data/lias`): six drives,
    /// two runs x three tags, each an event log and a survey.
    Lias {
        /// The folder holding `UWB_dynamic_exp_{fast,mid}.csv` and
        /// `motion_capture_dynamic_exp_{fast,mid}.csv`.
        #[arg(long, default_value = "data/lias")]
        dir: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "out/lias")]
        out: PathBuf,
    },
    /// A recording of your own as CSV: ranges `t_s,anchor_id,range_m`, poses
    /// `t_s,lat_deg,lon_deg,heading_deg` (or `t_s,x_m,y_m,heading_deg` with --origin).
    Csv {
        /// The ranges file.
        #[arg(long)]
        ranges: PathBuf,
        /// The poses file.
        #[arg(long)]
        poses: PathBuf,
        /// `LAT,LON` of the local frame the poses' x_m/y_m are in (x east, y north).
        #[arg(long, value_delimiter = ',', num_args = 2, allow_negative_numbers = true)]
        origin: Option<Vec<f64>>,
        /// The event log to write.
        #[arg(long)]
        out: PathBuf,
    },
}

/// One imported drive, as `drives.json` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct ImportedDrive {
    /// Its name.
    pub name: String,
    /// Its event log.
    pub log: PathBuf,
    /// Its survey.
    pub truth: PathBuf,
    /// Its tag antenna height, metres.
    pub tag_height_m: Option<f64>,
    /// Ranges in the log.
    pub ranges: usize,
    /// What was left out, by reason.
    pub left_out: std::collections::BTreeMap<&'static str, u64>,
}

fn read(path: &Path) -> crate::Result<String> {
    Ok(std::fs::read_to_string(path).map_err(formats::IoError::at("reading", path))?)
}

/// Import the LIAS runs in `dir` into `out`.
pub fn import_lias(dir: &Path, out: &Path) -> crate::Result<Vec<ImportedDrive>> {
    std::fs::create_dir_all(out).map_err(formats::IoError::at("creating", out))?;
    let mut listed = Vec::new();
    let mut imported = Vec::new();
    for run in ["fast", "mid"] {
        let uwb = dir.join(format!("UWB_dynamic_exp_{run}.csv"));
        let mocap = dir.join(format!("motion_capture_dynamic_exp_{run}.csv"));
        let drives = recordings::lias::import(
            run,
            &read(&uwb)?,
            &uwb.display().to_string(),
            &read(&mocap)?,
            &mocap.display().to_string(),
        )?;
        for d in drives {
            let log = out.join(format!("{}.log", d.name));
            let truth = out.join(format!("{}.survey.json", d.name));
            formats::staged::write_atomically(&log, eventlog::to_text(&d.events).as_bytes())?;
            formats::staged::write_atomically(&truth, survey::to_json(&d.survey).as_bytes())?;
            let ranges = d.events.iter().filter(|e| matches!(e, Event::Range { .. })).count();
            listed.push(ImportedDrive {
                name: d.name.clone(),
                log,
                truth,
                tag_height_m: d.tag_height_m,
                ranges,
                left_out: d.left_out.clone(),
            });
            imported.push((run, d));
        }
    }
    let json = |what: &str, source| Error::Json { what: what.into(), source };
    let listed_json = serde_json::to_string_pretty(&listed).map_err(|e| json("drives.json", e))?;
    formats::staged::write_atomically(&out.join("drives.json"), listed_json.as_bytes())?;
    let authors = dir.join("authors-calibration").join("calibration.csv");
    if authors.is_file() {
        let check = recordings::check::check(&imported, &read(&authors)?, &authors.display().to_string())?;
        formats::staged::write_atomically(
            &out.join("import-check.json"),
            serde_json::to_string_pretty(&check).map_err(|e| json("import-check.json", e))?.as_bytes(),
        )?;
        formats::staged::write_atomically(&out.join("import-check.md"), render_check(&check, dir, out).as_bytes())?;
    }
    Ok(listed)
}

fn render_check(c: &recordings::check::LiasCheck, dir: &Path, out: &Path) -> String {
    let mut s = format!(
        "# The LIAS import against the authors' calibration\n\nWritten by `conemap import lias --dir {} --out {}`. \
         Each tag-anchor pair is fitted on one run (`conemap calibrate`'s robust fit: measured = scale d + bias) \
         and compared with the authors' own fit (`data/lias/authors-calibration`, fitted on their separate \
         calibration drives: measured = (1 + slope) d + bias). The residual MAD is the median absolute deviation \
         of the **other** run's ranges from the reference after the calibration; the authors' sigma is the \
         standard deviation of the ranges with the trolley standing still.\n\n",
        dir.display(),
        out.display()
    );
    let _ = writeln!(s, "| figure | value |\n|---|---|");
    let _ = writeln!(s, "| pairs x runs checked | {} |", c.pairs.len());
    let _ = writeln!(
        s,
        "| bias, ours - authors': mean / mean absolute | {:+.4} / {:.4} m |",
        c.bias_diff_mean_m, c.bias_diff_mean_abs_m
    );
    let _ = writeln!(
        s,
        "| slope, ours - authors': mean / mean absolute | {:+.4} / {:.4} |",
        c.slope_diff_mean, c.slope_diff_mean_abs
    );
    let _ = writeln!(
        s,
        "| residual MAD after calibration, other run (median over pairs) | {:.4} m |",
        c.residual_mad_median_m
    );
    let _ = writeln!(s, "| the same with the authors' calibration | {:.4} m |", c.authors_residual_mad_median_m);
    let _ = writeln!(s, "| authors' sigma (median over pairs) | {:.4} m |", c.authors_sigma_median_m);
    let _ = writeln!(s, "| ratio of the two | {:.2} |", c.residual_mad_median_m / c.authors_sigma_median_m);
    let _ = writeln!(
        s,
        "| pairs whose residual MAD is at most 2x their sigma | {:.0} % |",
        100.0 * c.pairs_within_twice_sigma
    );
    let _ = writeln!(
        s,
        "\n| fitted on | tag | anchor | bias (m) | authors' | slope | authors' | residual MAD, other run (m) | with the authors' calibration (m) | authors' sigma (m) |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for p in &c.pairs {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:+.3} | {:+.3} | {:+.4} | {:+.4} | {:.4} | {:.4} | {:.4} |",
            p.fitted_on,
            p.tag,
            p.anchor,
            p.bias_m,
            p.authors_bias_m,
            p.slope,
            p.authors_slope,
            p.other_run_residual_mad_m,
            p.other_run_authors_mad_m,
            p.authors_sigma_m
        );
    }
    s
}

/// Run `conemap import`.
pub fn import(args: &ImportArgs) -> crate::Result<()> {
    match &args.what {
        ImportWhat::Lias { dir, out } => {
            for d in import_lias(dir, out)? {
                println!(
                    "{}: {} ranges, tag height {:.3} m, left out {:?} -> {}",
                    d.name,
                    d.ranges,
                    d.tag_height_m.unwrap_or(f64::NAN),
                    d.left_out,
                    d.log.display()
                );
            }
            println!("drives listed in {}", out.join("drives.json").display());
        }
        ImportWhat::Csv { ranges, poses, origin, out } => {
            let positions = match origin.as_deref() {
                Some([lat, lon]) => recordings::csv::Positions::Local { origin_lat_deg: *lat, origin_lon_deg: *lon },
                Some(other) => return Err(Error::Usage(format!("--origin takes LAT,LON, got {other:?}"))),
                None => recordings::csv::Positions::Geodetic,
            };
            let events = recordings::csv::import(
                &read(ranges)?,
                &ranges.display().to_string(),
                &read(poses)?,
                &poses.display().to_string(),
                positions,
            )?;
            formats::staged::write_atomically(out, eventlog::to_text(&events).as_bytes())?;
            println!("{} events written to {}", events.len(), out.display());
        }
    }
    Ok(())
}
