//! `conemap-lab eval-drives`: every method, through the live pipeline, on drives
//! it has never seen: randomised simulated sites (held-out layout ids) or
//! recorded event logs with a file of surveyed cone positions.
//!
//! Each drive is replayed (`conemap run --replay LOG --speed S`) once per
//! method and mapper loss: the figures are those of the real processes, the
//! real binner, denoiser and mapper, not of an offline copy. The report
//! gives each drive's cone errors, polygon IoU and the error of the ranges
//! the mapper was given against the slant reference (the replay records
//! them: `conemap run --record-ranges`), and per site family the median and
//! 90th-percentile cone error, the mean IoU and the range MSE and MAE.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};
use clap::Parser;
use formats::eventlog::{Event, to_text};
use mapper::map::Ranges;
use serde::Serialize;
use sim_feeder::sites::{self, FINAL_TEST_LAYOUTS_FROM, NEAR_CLEAN_SEVERITY, TEST_LAYOUTS_FROM};

use conemap::range_error::RangeError;

/// `conemap-lab eval-drives`.
#[derive(Debug, Parser)]
pub struct EvalDrivesArgs {
    /// Simulated held-out sites to drive (layout ids from --first-layout on).
    #[arg(long, default_value_t = 0)]
    sites: u64,
    /// First layout id: the test range (from 2000000, scored for reports)
    /// by default; the validation range (1000000..2000000) is where
    /// choices are made.
    #[arg(long, default_value_t = FINAL_TEST_LAYOUTS_FROM)]
    first_layout: u64,
    /// Seed of the drives' noise and radio timing (each site's own from it and its layout id).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// A recorded raw event log to evaluate (repeat for several; each needs a --truth).
    #[arg(long)]
    log: Vec<PathBuf>,
    /// Surveyed cones of the --log of the same position: JSON
    /// `[{"anchor_id": 17, "lat_deg": .., "lon_deg": .., "height_m": 0.5}, ..]`.
    #[arg(long)]
    truth: Vec<PathBuf>,
    /// Where the recorded drives' tag sat (the simulated ones know theirs).
    #[command(flatten)]
    geometry: conemap::calibrate::GeometryArgs,
    /// Methods (comma-separated); `NAME@DIR` runs NAME with the model in
    /// DIR (`proposed@models/proposed-sites-step-h64`: an earlier model
    /// beside the shipped one), shown as NAME@ and DIR's last component.
    #[arg(long, default_value = "raw,proposed", value_delimiter = ',')]
    methods: Vec<String>,
    /// Also map every drive with all heights taken as equal (the planar model).
    #[arg(long)]
    planar: bool,
    /// Mapper losses (comma-separated).
    #[arg(long, default_value = "squared,huber", value_delimiter = ',')]
    losses: Vec<mapper::Loss>,
    /// Which ranges fix the cones (comma-separated: denoised, best-fit,
    /// best-fit-held; the best-fit ones are run for the methods other than
    /// raw, the first of them for the geometry variants).
    #[arg(long, default_value = "denoised,best-fit", value_delimiter = ',')]
    ranges: Vec<Ranges>,
    /// best-fit's margin (default: the mapper's, see `conemap run --best-fit-margin`).
    #[arg(long)]
    best_fit_margin: Option<f64>,
    /// The mapper's side gate (default: the mapper's, see `conemap run
    /// --side-min-chi2`; 0 publishes every fit, so that the report's
    /// side-gate table can weigh any threshold).
    #[arg(long)]
    side_min_chi2: Option<f64>,
    /// Also drive every simulated site cut to its first this many seconds
    /// (repeat for several): a drive that ends on its first, straight pass,
    /// where the sides of the road may not be told apart yet.
    #[arg(long)]
    cut_s: Vec<f64>,
    /// Model directory of the learned methods (default: the shipped model).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Also replay every drive with this range calibration (`conemap
    /// calibrate`'s TOML): once for all drives, or once per --log in order
    /// (then the simulated sites, if any, get none). The report gives both
    /// rows, uncalibrated and calibrated.
    #[arg(long)]
    calibration: Vec<PathBuf>,
    /// Also replay every simulated site calibrated: with the calibration a
    /// drive past its cones would have given (each radio's fit, off by the
    /// site's drawn calibration error, and its radio kind's prior).
    #[arg(long)]
    calibrated_sites: bool,
    /// Also map every drive with the lever arm's forward offset off by this
    /// much (metres; repeat), to show what a wrong lever arm costs.
    #[arg(long)]
    lever_arm_error_m: Vec<f64>,
    /// Also map every drive with the tag height off by this much (metres;
    /// repeat), to show what a wrong height costs.
    #[arg(long)]
    height_error_m: Vec<f64>,
    /// Replay speed against sensor time (the live mapper's cost grows with
    /// a drive's length: too fast and its input buffer overflows, which
    /// fails the run rather than score a map made of part of the data).
    #[arg(long, default_value_t = 20.0)]
    speed: f64,
    /// Replays at once (each is its own pipeline of processes, paced in
    /// sensor time, so a few share the cores well).
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Keep the replays an earlier, interrupted evaluation into the same
    /// --out finished (their summary.json), and run only the rest.
    #[arg(long)]
    resume: bool,
    /// Output directory.
    #[arg(long, default_value = "out/eval-drives")]
    out: PathBuf,
}

/// The iceoryx2 instance of one replay: unique per evaluation process,
/// drive and variant, and at most 64 bytes (iceoryx2's limit), with the
/// variant's label shortened to a hash of it where the whole would be longer.
fn instance_name(pid: u32, drive: &str, label: &str) -> String {
    const MAX: usize = 64;
    let clean = |s: &str| -> String { s.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect() };
    let full = clean(&format!("evd-{pid}-{drive}-{label}"));
    if full.len() <= MAX {
        return full;
    }
    // FNV-1a: stable, and enough to tell one run's variants apart.
    let hash = label.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    let mut short = clean(&format!("evd-{pid}-{drive}"));
    short.truncate(MAX - 17);
    format!("{short}-{hash:016x}")
}

/// One drive made ready: its log (truth in the header) and heights.
struct Drive {
    name: String,
    family: String,
    /// `near-clean` or `noisy` (simulated, by severity), `recorded`.
    noise: &'static str,
    log: PathBuf,
    lever_arm: formats::LeverArm,
    tag_height_m: f64,
    cone_heights_m: BTreeMap<u32, f64>,
    /// The true (or surveyed) cones `(id, lat, lon)`, read once.
    truth: Vec<(u32, f64, f64)>,
    /// The calibration its calibrated replays apply.
    calibration: Option<PathBuf>,
    /// Cut to its first this many seconds (`--cut-s`).
    cut_s: Option<f64>,
}

/// One replay's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Run {
    /// The drive.
    pub drive: String,
    /// Its site family (`recorded` for logs).
    pub family: String,
    /// How noisy its ranges are: `near-clean` (a simulated drive of severity
    /// below 0.1: a few centimetres, as good LOS ranges are), `noisy`, or
    /// `recorded` (unknown).
    pub noise: String,
    /// The denoiser.
    pub method: String,
    /// The mapper's loss.
    pub loss: String,
    /// Which ranges fixed the cones (`denoised` or `best-fit`).
    pub ranges: String,
    /// Tag height error the mapper was given, metres (`None`: the true heights; NaN: planar).
    pub height_error_m: Option<f64>,
    /// Whether the replay applied the drive's range calibration.
    #[serde(default)]
    pub calibrated: bool,
    /// The drive was cut to its first this many seconds (`--cut-s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut_s: Option<f64>,
    /// Lever arm error (forward) the mapper was given, metres (`None`: the true one).
    #[serde(default)]
    pub lever_arm_error_m: Option<f64>,
    /// Error of every true cone, metres (`None`: not published: pending,
    /// or held back as `side_unknown`).
    pub cone_errors_m: Vec<Option<f64>>,
    /// The same cones' fits, held back or not, with their mirror tests.
    #[serde(default)]
    pub cone_fits: Vec<Option<ConeFit>>,
    /// Polygon IoU against the true work zone.
    pub iou: Option<f64>,
    /// The ranges the mapper was given against the slant reference, at the
    /// drive's true heights.
    pub range_error: RangeError,
    /// The vehicle impact of every work zone the map made of the drive's
    /// cones (a site is one zone: more is a zone split).
    #[serde(default)]
    pub zone_impacts: Vec<String>,
}

/// One cone's fit at the end of a replay, published or held back.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct ConeFit {
    /// Distance from the true place, metres.
    pub error_m: f64,
    /// The map file's mirror test (`None`: not worked out).
    pub mirror_delta_chi2: Option<f64>,
    /// Whether the fit lies on the other side of the tag path's principal
    /// line from the truth (`None`: the truth within [`SIDE_MARGIN_M`] of
    /// the line, or no ranges to draw it from).
    pub wrong_side: Option<bool>,
    /// Whether the replay published it (`localised` or `failed`), or held
    /// it back (`side_unknown`).
    #[serde(default)]
    pub published: bool,
}

/// A true cone nearer the tag path's line than this has no side, metres.
const SIDE_MARGIN_M: f64 = 1.5;

/// The signed offset of `point` from the principal line of `tags` (through
/// their mean, along their major axis; positive to one side), metres.
/// `None` for fewer than two distinct tag positions.
fn side_offset_m(tags: &[[f64; 2]], point: [f64; 2]) -> Option<f64> {
    let (centre, [ux, uy]) = formats::stats::principal_axis(tags)?;
    let (dx, dy) = (point[0] - centre[0], point[1] - centre[1]);
    Some(ux * dy - uy * dx)
}

/// Per family and variant.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Site family, or `all`.
    pub family: String,
    /// `method / loss [/ height]`.
    pub variant: String,
    /// Drives.
    pub drives: usize,
    /// Cones scored (localised ones).
    pub cones: usize,
    /// Share of true cones localised.
    pub localised_share: f64,
    /// Median cone error, metres.
    pub median_m: f64,
    /// Its 95 % interval, resampling drives (1000 resamples, seeded).
    #[serde(default)]
    pub median_ci_m: [f64; 2],
    /// 90th percentile, metres.
    pub p90_m: f64,
    /// Mean IoU over drives with a polygon.
    pub iou_mean: f64,
    /// Its 95 % interval, resampling drives.
    #[serde(default)]
    pub iou_ci: [f64; 2],
    /// Ranges scored against the slant reference.
    pub ranges: u64,
    /// Their mean squared error, square metres.
    pub range_mse_m2: f64,
    /// Their mean absolute error, metres.
    pub range_mae_m: f64,
    /// Their mean signed error (positive: too long), metres.
    pub range_bias_m: f64,
}

fn variant(r: &Run) -> String {
    let ranges = if r.ranges == Ranges::Denoised.to_string() { String::new() } else { format!(" / {}", r.ranges) };
    let ranges = if r.calibrated { format!("{ranges} / calibrated") } else { ranges };
    let ranges = match r.lever_arm_error_m {
        Some(e) => format!("{ranges} / lever arm {e:+} m"),
        None => ranges,
    };
    match r.height_error_m {
        None => format!("{} / {}{ranges}", r.method, r.loss),
        Some(h) if h.is_nan() => format!("{} / {}{ranges} / planar", r.method, r.loss),
        Some(h) => format!("{} / {}{ranges} / tag height {h:+} m", r.method, r.loss),
    }
}

/// Bootstrap resamples of the drive-level intervals.
const RESAMPLES: usize = 1000;

/// The median of every localised cone's error of `runs`, and their mean IoU.
fn median_and_iou(runs: &[&Run]) -> (f64, f64) {
    let mut errors: Vec<f64> = runs.iter().flat_map(|r| r.cone_errors_m.iter().flatten().copied()).collect();
    errors.sort_by(f64::total_cmp);
    let ious: Vec<f64> = runs.iter().filter_map(|r| r.iou).collect();
    (
        formats::stats::percentile_sorted(&errors, 0.5).unwrap_or(f64::NAN),
        if ious.is_empty() { f64::NAN } else { ious.iter().sum::<f64>() / ious.len() as f64 },
    )
}

/// 95 % intervals of `figure` over drives resampled with replacement
/// (the same resamples, seeded by the group's name, for every figure).
fn drive_intervals<const N: usize>(runs: &[&Run], figure: impl Fn(&[&Run]) -> [f64; N]) -> [[f64; 2]; N] {
    use rand::RngExt;
    if runs.len() < 2 {
        return [[f64::NAN; 2]; N];
    }
    let seed = runs.iter().map(|r| r.drive.bytes().map(u64::from).sum::<u64>()).sum::<u64>();
    let mut rng = formats::rng_for(seed, 0xB007);
    let mut draws: Vec<[f64; N]> = (0..RESAMPLES)
        .map(|_| {
            let pick: Vec<&Run> = (0..runs.len()).map(|_| runs[rng.random_range(0..runs.len())]).collect();
            figure(&pick)
        })
        .collect();
    let mut out = [[f64::NAN; 2]; N];
    for (k, slot) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = draws.iter_mut().map(|d| d[k]).filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        *slot = [
            formats::stats::percentile_sorted(&v, 0.025).unwrap_or(f64::NAN),
            formats::stats::percentile_sorted(&v, 0.975).unwrap_or(f64::NAN),
        ];
    }
    out
}

/// A variant's median cone error over raw ranges' on the same drives, with
/// its 95 % interval from resampling drives (paired: each resample takes
/// both methods' replays of the drives it draws).
#[derive(Debug, Clone, Serialize)]
pub struct VersusRaw {
    /// Site family, or `all`.
    pub family: String,
    /// The variant.
    pub variant: String,
    /// The raw variant it is divided by.
    pub raw: String,
    /// Drives.
    pub drives: usize,
    /// Median cone error over raw's.
    pub ratio: f64,
    /// Its 95 % interval.
    pub ratio_ci: [f64; 2],
}

/// Every variant against raw ranges of the same loss and calibration, per family.
fn versus_raw(runs: &[Run]) -> Vec<VersusRaw> {
    let mut out = Vec::new();
    let mut families: Vec<String> = vec!["all".into()];
    for r in runs {
        if !families.contains(&r.family) {
            families.push(r.family.clone());
        }
    }
    for family in &families {
        let of = |r: &&Run| family == "all" || &r.family == family;
        let mut variants: Vec<String> = runs.iter().filter(of).map(variant).collect();
        variants.sort();
        variants.dedup();
        for v in variants.iter().filter(|v| !v.starts_with("raw ")) {
            let Some(sample) = runs.iter().filter(of).find(|r| &variant(r) == v) else { continue };
            // Against raw ranges with the same geometry error and calibration.
            let raw_name =
                variant(&Run { method: "raw".into(), ranges: Ranges::Denoised.to_string(), ..sample.clone() });
            // Drives that have both replays, paired by drive.
            let pairs: Vec<(&Run, &Run)> = runs
                .iter()
                .filter(of)
                .filter(|r| &variant(r) == v)
                .filter_map(|r| runs.iter().find(|q| q.drive == r.drive && variant(q) == raw_name).map(|q| (r, q)))
                .collect();
            if pairs.is_empty() {
                continue;
            }
            let ratio = |ps: &[(&Run, &Run)]| {
                let (a, b): (Vec<&Run>, Vec<&Run>) = ps.iter().copied().unzip();
                median_and_iou(&a).0 / median_and_iou(&b).0
            };
            // Resample the pairs through the drive-interval helper (its runs are the variant's).
            let index: BTreeMap<&str, &Run> = pairs.iter().map(|(a, b)| (a.drive.as_str(), *b)).collect();
            let own: Vec<&Run> = pairs.iter().map(|(a, _)| *a).collect();
            let [ci] = drive_intervals(&own, |pick| {
                let ps: Vec<(&Run, &Run)> = pick.iter().map(|a| (*a, index[a.drive.as_str()])).collect();
                [ratio(&ps)]
            });
            out.push(VersusRaw {
                family: family.clone(),
                variant: v.clone(),
                raw: raw_name,
                drives: pairs.len(),
                ratio: ratio(&pairs),
                ratio_ci: ci,
            });
        }
    }
    out
}

fn rows(runs: &[Run]) -> Vec<Row> {
    // All drives first, then by noise, then by family.
    let mut groups: BTreeMap<(u8, String, String), Vec<&Run>> = BTreeMap::new();
    for r in runs {
        // A drive cut short is a drive of its own kind: its rows say so.
        let cut = r.cut_s.map_or_else(String::new, |c| format!(" (first {c} s)"));
        groups.entry((0, format!("all{cut}"), variant(r))).or_default().push(r);
        groups.entry((1, format!("noise: {}{cut}", r.noise), variant(r))).or_default().push(r);
        groups.entry((2, format!("{}{cut}", r.family), variant(r))).or_default().push(r);
    }
    groups
        .into_iter()
        .map(|((_, family, variant), rs)| {
            let cis = drive_intervals(&rs, |pick| {
                let (m, iou) = median_and_iou(pick);
                [m, iou]
            });
            let all: Vec<Option<f64>> = rs.iter().flat_map(|r| r.cone_errors_m.iter().copied()).collect();
            let mut errors: Vec<f64> = all.iter().flatten().copied().collect();
            errors.sort_by(f64::total_cmp);
            let ious: Vec<f64> = rs.iter().filter_map(|r| r.iou).collect();
            let mut range_error = RangeError::default();
            for r in &rs {
                range_error.merge(&r.range_error);
            }
            Row {
                family,
                variant,
                drives: rs.len(),
                cones: errors.len(),
                localised_share: errors.len() as f64 / all.len().max(1) as f64,
                median_m: formats::stats::percentile_sorted(&errors, 0.5).unwrap_or(f64::NAN),
                median_ci_m: cis[0],
                iou_ci: cis[1],
                p90_m: formats::stats::percentile_sorted(&errors, 0.9).unwrap_or(f64::NAN),
                iou_mean: if ious.is_empty() { f64::NAN } else { ious.iter().sum::<f64>() / ious.len() as f64 },
                ranges: range_error.ranges,
                range_mse_m2: range_error.mse_m2(),
                range_mae_m: range_error.mae_m(),
                range_bias_m: range_error.bias_m(),
            }
        })
        .collect()
}

/// The simulated held-out drives, written under `dir`.
fn simulated(args: &EvalDrivesArgs, dir: &Path) -> anyhow::Result<Vec<Drive>> {
    let base = sim_feeder::preset::FieldPreset::builtin()?;
    let mut drives = Vec::new();
    for layout_id in args.first_layout..args.first_layout + args.sites {
        if !sites::is_test_layout(layout_id) {
            bail!(
                "layout {layout_id} is a training layout: eval-drives scores held-out layouts (from {TEST_LAYOUTS_FROM}) only"
            );
        }
        let site = sites::draw(layout_id, &base);
        let events = site.simulate(args.seed);
        let cuts = std::iter::once(None).chain(args.cut_s.iter().map(|&c| Some(c)));
        for cut_s in cuts {
            let name = match cut_s {
                None => format!("site-{layout_id}"),
                Some(c) => format!("site-{layout_id}-first-{c}s"),
            };
            let at = dir.join(&name);
            std::fs::create_dir_all(&at)?;
            let log = at.join("events.log");
            let events = match cut_s {
                None => events.clone(),
                Some(c) => cut(&events, c)?,
            };
            formats::staged::write_atomically(&log, to_text(&events).as_bytes())?;
            formats::staged::write_atomically(&at.join("site.json"), serde_json::to_string_pretty(&site)?.as_bytes())?;
            let truth = conemap::summary::anchors_in_log(&log)?;
            let calibration = if args.calibrated_sites {
                let file = at.join("calibration.toml");
                formats::staged::write_atomically(&file, site.calibration().to_toml().as_bytes())?;
                Some(file)
            } else {
                (args.calibration.len() == 1).then(|| args.calibration[0].clone())
            };
            drives.push(Drive {
                name,
                family: site.family.name().into(),
                noise: if site.severity < NEAR_CLEAN_SEVERITY { "near-clean" } else { "noisy" },
                log,
                lever_arm: site.lever_arm,
                tag_height_m: site.tag_height_m,
                cone_heights_m: site.cones.iter().map(|c| (c.anchor_id, c.height_m)).collect(),
                truth,
                calibration,
                cut_s,
            });
        }
    }
    Ok(drives)
}

/// `events` up to `seconds` after their first timed event (the header
/// records, origin and true cones, all kept).
fn cut(events: &[Event], seconds: f64) -> anyhow::Result<Vec<Event>> {
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--cut-s {seconds}: a drive is cut to a positive number of seconds");
    }
    let time = |e: &Event| match e {
        Event::Pose { t_nanos, .. } | Event::Range { t_nanos, .. } => Some(*t_nanos),
        Event::Origin { .. } | Event::Anchor { .. } => None,
    };
    let Some(start) = events.iter().filter_map(time).min() else { return Ok(events.to_vec()) };
    let end = start.saturating_add((seconds * 1e9) as u64);
    Ok(events.iter().filter(|e| time(e).is_none_or(|t| t <= end)).cloned().collect())
}

/// The recorded drives: each log copied with its surveyed cones as header records.
fn recorded(args: &EvalDrivesArgs, dir: &Path) -> anyhow::Result<Vec<Drive>> {
    if args.log.len() != args.truth.len() {
        bail!("{} --log but {} --truth: give one truth file per log", args.log.len(), args.truth.len());
    }
    if args.calibration.len() > 1 && args.calibration.len() != args.log.len() {
        bail!(
            "{} --calibration for {} --log: give one calibration for every drive, or one per log",
            args.calibration.len(),
            args.log.len()
        );
    }
    let mut drives = Vec::new();
    for (k, (log, truth)) in args.log.iter().zip(&args.truth).enumerate() {
        let cones = formats::survey::load(truth)?;
        let calibration = match args.calibration.len() {
            0 => None,
            1 => Some(args.calibration[0].clone()),
            _ => Some(args.calibration[k].clone()),
        };
        if let Some(c) = &calibration {
            calibration::Calibration::load(c)?;
        }
        let events: Vec<Event> = cones
            .iter()
            .map(|c| Event::Anchor { anchor_id: c.anchor_id, lat_deg: c.lat_deg, lon_deg: c.lon_deg })
            .collect();
        let body = std::fs::read_to_string(log).with_context(|| format!("reading {}", log.display()))?;
        // A recorded drive is its own family: its rows say which drive they are.
        let stem = log.file_stem().map_or_else(|| format!("log-{k}"), |s| s.to_string_lossy().into_owned());
        let name = format!("log-{k}");
        let at = dir.join(&name);
        std::fs::create_dir_all(&at)?;
        let copy = at.join("events.log");
        formats::staged::write_atomically(&copy, (to_text(&events) + &body).as_bytes())?;
        drives.push(Drive {
            name,
            family: stem,
            noise: "recorded",
            log: copy,
            lever_arm: args.geometry.lever_arm(),
            tag_height_m: args.geometry.tag_height_m,
            cone_heights_m: cones.iter().map(|c| (c.anchor_id, c.height_m)).collect(),
            truth: cones.iter().map(|c| (c.anchor_id, c.lat_deg, c.lon_deg)).collect(),
            calibration,
            cut_s: None,
        });
    }
    Ok(drives)
}

/// Replay `drive` once with `method`, `loss` and the tag height off by
/// `height_error_m` (NaN: every height equal, the planar model).
fn replay(args: &EvalDrivesArgs, drive: &Drive, v: &Variant, dir: &Path) -> anyhow::Result<Run> {
    let Variant { method, loss, ranges, height_error_m, calibrated, lever_arm_error_m } = v.clone();
    let (method, model) = method_and_model(&method);
    let shown = shown_method(&v.method);
    let shown = shown.as_str();
    let suffix = if ranges == Ranges::Denoised { String::new() } else { format!("-{ranges}") };
    let suffix = if calibrated { format!("{suffix}-calibrated") } else { suffix };
    let suffix = match lever_arm_error_m {
        Some(e) => format!("{suffix}-lever{e:+}"),
        None => suffix,
    };
    let label = match height_error_m {
        None => format!("{shown}-{loss}{suffix}"),
        Some(h) if h.is_nan() => format!("{shown}-{loss}{suffix}-planar"),
        Some(h) => format!("{shown}-{loss}{suffix}-height{h:+}"),
    };
    let label: String = label.chars().map(|c| if c == '@' { '_' } else { c }).collect();
    let out = dir.join(&drive.name).join(&label);
    let heights = if height_error_m.is_some_and(f64::is_nan) {
        mapper::map::Heights::default()
    } else {
        mapper::map::Heights {
            tag_m: drive.tag_height_m + height_error_m.unwrap_or(0.0),
            cone_m: mapper::map::DEFAULT_ANTENNA_HEIGHT_M,
            cones_m: drive.cone_heights_m.clone(),
        }
    };
    // A failed replay leaves its summary behind (it says what went wrong)
    // and a `failed` marker, so that --resume runs it again.
    let failed = out.join("failed");
    if args.resume && out.join("summary.json").is_file() && out.join("ranges.csv").is_file() && !failed.exists() {
        return score(drive, v, &out);
    }
    std::fs::create_dir_all(&out)?;
    if failed.exists() {
        std::fs::remove_file(&failed)?;
    }
    let config = out.join("pipeline.toml");
    let mut toml = format!(
        "[binner.lever_arm]\nforward_m = {:?}\nright_m = {:?}\n\n[mapper.heights]\ntag_m = {:?}\ncone_m = {:?}\n\n[mapper.heights.cones_m]\n",
        drive.lever_arm.forward_m + lever_arm_error_m.unwrap_or(0.0),
        drive.lever_arm.right_m,
        heights.tag_m,
        heights.cone_m
    );
    for (id, h) in &heights.cones_m {
        let _ = writeln!(toml, "{id} = {h:?}");
    }
    std::fs::write(&config, toml)?;
    let exe = std::env::current_exe().context("locating the conemap executable")?;
    let mut cmd = Command::new(exe);
    cmd.arg("run").arg("--config").arg(&config).arg("--replay").arg(&drive.log);
    cmd.args(["--speed", &args.speed.to_string(), "--no-visualiser", "--no-event-log", "--no-cpu-latency-limit"]);
    cmd.arg("--record-ranges");
    cmd.args(["--method", method, "--loss", &loss.to_string(), "--ranges", &ranges.to_string()]);
    if let Some(margin) = args.best_fit_margin {
        cmd.args(["--best-fit-margin", &margin.to_string()]);
    }
    if let Some(v) = args.side_min_chi2 {
        cmd.args(["--side-min-chi2", &v.to_string()]);
    }
    let instance = instance_name(std::process::id(), &drive.name, &label);
    cmd.args(["--instance", &instance]);
    if let Some(model) = model.map(Path::new).or(args.model.as_deref()) {
        cmd.arg("--model").arg(model);
    }
    if calibrated {
        let Some(file) = &drive.calibration else { bail!("{}: a calibrated replay without a calibration", drive.name) };
        cmd.arg("--calibration").arg(file);
    }
    cmd.arg("--out").arg(&out);
    let done = cmd.output().context("starting conemap run")?;
    std::fs::write(out.join("run.log"), [done.stdout.as_slice(), done.stderr.as_slice()].concat())?;
    // Incomplete (refused input, say) is scored: the summary counts it.
    if !(done.status.success() || done.status.code() == Some(i32::from(conemap::cli::EXIT_INCOMPLETE))) {
        std::fs::write(&failed, format!("conemap run exited with {}\n", done.status))?;
        bail!("{} {label}: conemap run failed (see {})", drive.name, out.join("run.log").display());
    }
    score(drive, v, &out)
}

/// A `--methods` entry's method and model directory (`NAME@DIR`).
fn method_and_model(spec: &str) -> (&str, Option<&str>) {
    match spec.split_once('@') {
        Some((name, dir)) => (name, Some(dir)),
        None => (spec, None),
    }
}

/// How a `--methods` entry is shown: `NAME`, or `NAME@` and its model directory's last component.
fn shown_method(spec: &str) -> String {
    match method_and_model(spec) {
        (name, Some(dir)) => {
            let last = Path::new(dir).file_name().map_or_else(|| dir.to_string(), |f| f.to_string_lossy().into_owned());
            format!("{name}@{last}")
        }
        (name, None) => name.to_string(),
    }
}

/// The figures of a finished replay in `out`.
fn score(drive: &Drive, v: &Variant, out: &Path) -> anyhow::Result<Run> {
    let summary = conemap::summary::Summary::read(&out.join("summary.json"))?;
    let found: BTreeMap<u32, &conemap::summary::ConeRow> = summary.cones.iter().map(|c| (c.anchor_id, c)).collect();
    let published = |c: &conemap::summary::ConeRow| conemap::summary::PUBLISHED_STATUSES.contains(&c.status.as_str());
    let cone_errors_m =
        drive.cone_heights_m.keys().map(|id| found.get(id).filter(|c| published(c)).and_then(|c| c.error_m)).collect();
    let heights = mapper::map::Heights {
        tag_m: drive.tag_height_m,
        cone_m: mapper::map::DEFAULT_ANTENNA_HEIGHT_M,
        cones_m: drive.cone_heights_m.clone(),
    };
    let records = mapper_service::range_log::read(&out.join("ranges.csv"))?;
    // Which side of the path each fit and its cone are on, in the map's frame.
    let map: mapper::map_file::MapFile = serde_json::from_slice(&std::fs::read(out.join("map.json"))?)?;
    let [lat0, lon0] = map.origin_lat_lon_deg;
    let frame = formats::LocalFrame::new(lat0, lon0);
    let mut tags: BTreeMap<u32, Vec<[f64; 2]>> = BTreeMap::new();
    for r in records.iter().filter(|r| r.origin_lat_deg == lat0 && r.origin_lon_deg == lon0) {
        tags.entry(r.anchor_id).or_default().push([r.tag_east_m, r.tag_north_m]);
    }
    let cone_fits = drive
        .cone_heights_m
        .keys()
        .map(|id| {
            let c = found.get(id)?;
            let error_m = c.error_m?;
            let fit = map.cones.iter().find(|m| m.anchor_id == *id)?;
            let wrong_side = drive.truth.iter().find(|t| t.0 == *id).and_then(|&(_, lat, lon)| {
                let path = tags.get(id)?;
                let truth = side_offset_m(path, frame.to_local(lat, lon))?;
                let at = side_offset_m(path, fit.position_m)?;
                (truth.abs() > SIDE_MARGIN_M).then_some(truth * at < 0.0)
            });
            Some(ConeFit { error_m, mirror_delta_chi2: c.mirror_delta_chi2, wrong_side, published: published(c) })
        })
        .collect();
    let range_error = RangeError::score(&records, &drive.truth, &heights);
    Ok(Run {
        drive: drive.name.clone(),
        family: drive.family.clone(),
        noise: drive.noise.into(),
        method: shown_method(&v.method),
        loss: v.loss.to_string(),
        ranges: v.ranges.to_string(),
        height_error_m: v.height_error_m,
        calibrated: v.calibrated,
        cut_s: drive.cut_s,
        lever_arm_error_m: v.lever_arm_error_m,
        cone_errors_m,
        cone_fits,
        iou: summary.polygon_iou,
        range_error,
        zone_impacts: map.zones.iter().map(|z| impact_name(z.impact)).collect(),
    })
}

/// A zone's vehicle impact as WZDx writes it.
fn impact_name(impact: wzdx::VehicleImpact) -> String {
    serde_json::to_value(impact).ok().and_then(|v| v.as_str().map(str::to_owned)).unwrap_or_default()
}

/// The work-zone table: per family of whole drives, how many were mapped as
/// one zone (a site is one) and the vehicle impact judged of each.
fn zone_table(runs: &[Run]) -> String {
    let mut s = String::new();
    let mut families: BTreeMap<(String, String), Vec<&Run>> = BTreeMap::new();
    for r in runs.iter().filter(|r| r.cut_s.is_none()) {
        families.entry((variant(r), r.family.clone())).or_default().push(r);
    }
    if families.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "\n## Work zones\n\nEach whole drive's map made into work zones (`map.json` `zones`: published cones less than \
         {} m apart): a site is one zone, so more is a zone split and none a site with no cone published; and the \
         vehicle impact judged of each zone from its cones against the vehicle's path (`mapper::zones`).\n\n\
         | variant | family | drives | one zone | split | none | vehicle impacts |\n|---|---|---|---|---|---|---|",
        mapper::zones::ZONE_GAP_M
    );
    for ((variant, family), rs) in &families {
        let one = rs.iter().filter(|r| r.zone_impacts.len() == 1).count();
        let split = rs.iter().filter(|r| r.zone_impacts.len() > 1).count();
        let none = rs.iter().filter(|r| r.zone_impacts.is_empty()).count();
        let mut impacts: BTreeMap<&str, usize> = BTreeMap::new();
        for i in rs.iter().flat_map(|r| &r.zone_impacts) {
            *impacts.entry(i.as_str()).or_default() += 1;
        }
        let impacts: Vec<String> = impacts.iter().map(|(k, n)| format!("{k} {n}")).collect();
        let _ =
            writeln!(s, "| {variant} | {family} | {} | {one} | {split} | {none} | {} |", rs.len(), impacts.join(", "));
    }
    s
}

/// Thresholds the side-gate table weighs.
const SIDE_GATE_THRESHOLDS: [f64; 9] = [0.0, 1.0, 4.0, 9.0, 16.0, 25.0, 100.0, 1000.0, 10000.0];

/// A fit this far from its cone is grossly off (a mirror flip moves a cone
/// metres; a good fit is within centimetres to decimetres).
const WRONG_SIDE_M: f64 = 1.0;

/// The side-gate table: for each variant and kind of drive (whole, or cut
/// short) and each threshold, the fits it would hold back and the fits it
/// would publish that are metres off. Weighs a threshold only where the
/// replays published every fit (`--side-min-chi2 0`), else says what the
/// mapper's own gate did.
fn side_gate(runs: &[Run]) -> String {
    let mut s = String::new();
    let mut groups: BTreeMap<(String, String), Vec<ConeFit>> = BTreeMap::new();
    for r in runs {
        let kind = r.cut_s.map_or_else(|| "whole".to_string(), |c| format!("first {c} s"));
        groups.entry((variant(r), kind)).or_default().extend(r.cone_fits.iter().flatten().copied());
    }
    if groups.values().all(Vec::is_empty) {
        return s;
    }
    let _ = writeln!(
        s,
        "\n## Which side of the path\n\nEvery fit with its mirror test (`mirror_delta_chi2`: how much worse its mirror \
         image across the tag path fits the ranges, in units of their noise). At each threshold, the fits a gate there \
         holds back (`side_unknown`) and the fits it publishes on the wrong side of the path (the other side of the \
         tag positions' principal line from the true cone; cones within {SIDE_MARGIN_M} m of the line have no side). \
         A test that could not be worked out counts as 0. Off > {WRONG_SIDE_M} m: fits that far from their cone, \
         on either side (a fit from part of a pass can be off along the path too).\n\n\
         As run: what the replays' own gate held back and published on the wrong side (`--side-min-chi2` at each \
         update; it also publishes a fit within a metre of its mirror on a path that is no line, a loop).\n\n\
         | variant | drives | fits | off > {WRONG_SIDE_M} m | wrong side | as run: held / wrong side published | {} |\n|---|---|---|---|---|---|{}",
        SIDE_GATE_THRESHOLDS
            .iter()
            .map(|t| format!("< {t}: held / wrong side published"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(SIDE_GATE_THRESHOLDS.len())
    );
    for ((variant, kind), fits) in &groups {
        let off = fits.iter().filter(|f| f.error_m > WRONG_SIDE_M).count();
        let wrong = |f: &&ConeFit| f.wrong_side == Some(true);
        let n_wrong = fits.iter().filter(wrong).count();
        let cells: Vec<String> = SIDE_GATE_THRESHOLDS
            .iter()
            .map(|&t| {
                let held = |f: &&ConeFit| f.mirror_delta_chi2.unwrap_or(0.0) < t;
                let n_held = fits.iter().filter(held).count();
                let wrong_published = fits.iter().filter(|f| !held(f) && wrong(f)).count();
                format!("{n_held} / {wrong_published}")
            })
            .collect();
        let as_run = format!(
            "{} / {}",
            fits.iter().filter(|f| !f.published).count(),
            fits.iter().filter(|f| f.published && wrong(f)).count()
        );
        let _ = writeln!(
            s,
            "| {variant} | {kind} | {} | {off} | {n_wrong} | {as_run} | {} |",
            fits.len(),
            cells.join(" | ")
        );
    }
    s
}

fn render(args: &EvalDrivesArgs, rows: &[Row], versus: &[VersusRaw], runs: &[Run]) -> String {
    let mut s = String::new();
    let joined = |v: Vec<String>| v.join(",");
    // Every argument that changes what is scored, so that the line reruns it.
    let mut command = String::new();
    if args.sites > 0 {
        let _ = write!(command, " --sites {} --seed {}", args.sites, args.seed);
        if args.first_layout != FINAL_TEST_LAYOUTS_FROM {
            let _ = write!(command, " --first-layout {}", args.first_layout);
        }
    }
    for (log, truth) in args.log.iter().zip(&args.truth) {
        let _ = write!(command, " --log {} --truth {}", log.display(), truth.display());
    }
    if !args.log.is_empty() {
        let _ = write!(
            command,
            " --tag-height-m {} --forward-m {} --right-m {}",
            args.geometry.tag_height_m, args.geometry.forward_m, args.geometry.right_m
        );
    }
    let _ = write!(
        command,
        " --methods {} --losses {} --ranges {}",
        args.methods.join(","),
        joined(args.losses.iter().map(ToString::to_string).collect()),
        joined(args.ranges.iter().map(ToString::to_string).collect()),
    );
    if let Some(model) = &args.model {
        let _ = write!(command, " --model {}", model.display());
    }
    for h in &args.height_error_m {
        let _ = write!(command, " --height-error-m {h}");
    }
    if args.planar {
        command.push_str(" --planar");
    }
    for e in &args.lever_arm_error_m {
        let _ = write!(command, " --lever-arm-error-m {e}");
    }
    if args.calibrated_sites {
        command.push_str(" --calibrated-sites");
    }
    for c in &args.cut_s {
        let _ = write!(command, " --cut-s {c}");
    }
    if let Some(v) = args.side_min_chi2 {
        let _ = write!(command, " --side-min-chi2 {v}");
    }
    if let Some(m) = args.best_fit_margin {
        let _ = write!(command, " --best-fit-margin {m}");
    }
    for c in &args.calibration {
        let _ = write!(command, " --calibration {}", c.display());
    }
    let _ = writeln!(
        s,
        "# Drives the models never saw\n\nWritten by `conemap-lab eval-drives{command}`: every method through the live \
         pipeline (`conemap run --replay`), on {} held-out simulated sites (layout ids {}..{}, the {} range; none seen in \
         training: training draws ids below {TEST_LAYOUTS_FROM}; every radio with a systematic error of its own, \
         uncalibrated unless a row says calibrated) and {} recorded drives. Cone error: the \
         distance of each localised cone from its true (or surveyed) place; IoU: the work-zone polygon's; \
         range MSE/MAE/bias (mean signed error, positive: too long): the ranges the mapper was given (the method's output; raw ranges for `raw`) against \
         the slant reference, the 3D distance from the tag where each was solved to the true cone, at the \
         drive's antenna heights (the best-fit rows' ranges are the same as the method's: best-fit chooses \
         between fits, not ranges).\n",
        args.sites,
        args.first_layout,
        args.first_layout + args.sites,
        if args.first_layout >= FINAL_TEST_LAYOUTS_FROM {
            "test (scored for reports, never used for a choice)"
        } else {
            "validation (where choices are made)"
        },
        args.log.len()
    );
    let mut family = String::new();
    for r in rows {
        if r.family != family {
            family.clone_from(&r.family);
            let _ = writeln!(
                s,
                "\n## {family}\n\n| method / loss | drives | cones localised | median cone error (m) (95 % CI) | p90 (m) | mean IoU (95 % CI) | range MSE (m^2) | range MAE (m) | range bias (m) |\n|---|---|---|---|---|---|---|---|---|"
            );
        }
        let ci = |c: [f64; 2]| if c[0].is_finite() { format!(" ({:.3}-{:.3})", c[0], c[1]) } else { String::new() };
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} % | {:.3}{} | {:.3} | {:.3}{} | {:.4} | {:.4} | {:+.4} |",
            r.variant,
            r.drives,
            100.0 * r.localised_share,
            r.median_m,
            ci(r.median_ci_m),
            r.p90_m,
            r.iou_mean,
            ci(r.iou_ci),
            r.range_mse_m2,
            r.range_mae_m,
            r.range_bias_m
        );
    }
    let _ = writeln!(
        s,
        "\n## Against raw ranges\n\nEach variant's median cone error over raw ranges' (same loss and calibration) on the same drives; the interval resamples drives, both methods' replays of each drawn drive together (1000 resamples).\n\n| family | variant | over | drives | ratio (95 % CI) |\n|---|---|---|---|---|"
    );
    for v in versus {
        // One drive has no interval to resample.
        let ci = if v.ratio_ci.iter().all(|c| c.is_finite()) {
            format!(" ({:.2}-{:.2})", v.ratio_ci[0], v.ratio_ci[1])
        } else {
            String::new()
        };
        let _ = writeln!(s, "| {} | {} | {} | {} | {:.2}{ci} |", v.family, v.variant, v.raw, v.drives, v.ratio);
    }
    s.push_str(&side_gate(runs));
    s.push_str(&zone_table(runs));
    s
}

/// What one replay of a drive runs.
#[derive(Debug, Clone)]
struct Variant {
    method: String,
    loss: mapper::Loss,
    ranges: Ranges,
    /// Tag height error the mapper is given (`None`: the true heights; NaN: planar).
    height_error_m: Option<f64>,
    /// Apply the drive's calibration.
    calibrated: bool,
    /// Lever arm error (forward) the mapper is given, metres.
    lever_arm_error_m: Option<f64>,
}

/// Run the evaluation; writes `OUT/runs.json`, `OUT/report.json` and `OUT/report.md`.
pub fn run(args: &EvalDrivesArgs) -> anyhow::Result<Vec<Row>> {
    let dir = std::path::absolute(&args.out)?;
    let drives_dir = dir.join("drives");
    let mut drives = simulated(args, &drives_dir)?;
    drives.extend(recorded(args, &drives_dir)?);
    if drives.is_empty() {
        bail!("nothing to evaluate: give --sites N or --log FILE --truth FILE");
    }
    let mut variants: Vec<Variant> = Vec::new();
    for method in &args.methods {
        for &loss in &args.losses {
            // Raw ranges are the denoised ones of `raw` (best-fit would
            // repeat the run): raw gets that one row whatever --ranges says.
            let ranges: &[Ranges] = if method == "raw" { &[Ranges::Denoised] } else { &args.ranges };
            for &ranges in ranges {
                variants.push(Variant {
                    method: method.clone(),
                    loss,
                    ranges,
                    height_error_m: None,
                    calibrated: false,
                    lever_arm_error_m: None,
                });
            }
        }
    }
    // The geometry a user really has, for each method's headline variant
    // (its first loss, best-fit ranges for a learned method).
    let headline: Vec<Variant> = args
        .methods
        .iter()
        .map(|m| Variant {
            method: m.clone(),
            loss: args.losses[0],
            ranges: match args.ranges.iter().find(|r| r.best_fit()) {
                Some(r) if m != "raw" => *r,
                _ => Ranges::Denoised,
            },
            height_error_m: None,
            calibrated: false,
            lever_arm_error_m: None,
        })
        .collect();
    for first in &headline {
        variants.extend(args.height_error_m.iter().map(|h| Variant { height_error_m: Some(*h), ..first.clone() }));
        if args.planar {
            variants.push(Variant { height_error_m: Some(f64::NAN), ..first.clone() });
        }
        variants
            .extend(args.lever_arm_error_m.iter().map(|e| Variant { lever_arm_error_m: Some(*e), ..first.clone() }));
    }
    if !args.calibration.is_empty() || args.calibrated_sites {
        let calibrated: Vec<Variant> = variants
            .iter()
            .filter(|v| v.height_error_m.is_none() && v.lever_arm_error_m.is_none())
            .map(|v| Variant { calibrated: true, ..v.clone() })
            .collect();
        variants.extend(calibrated);
    }
    let bar = indicatif::ProgressBar::new((drives.len() * variants.len()) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let tasks: Vec<(&Drive, &Variant)> = drives
        .iter()
        .flat_map(|d| variants.iter().filter(move |v| !v.calibrated || d.calibration.is_some()).map(move |v| (d, v)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<anyhow::Result<Run>>>> =
        tasks.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.max(1) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some((drive, v)) = tasks.get(k) else { break };
                    bar.set_message(format!("{} {} {} {}", drive.name, v.method, v.loss, v.ranges));
                    let run = replay(args, drive, v, &drives_dir);
                    let failed = run.is_err();
                    if let Ok(mut slot) = results[k].lock() {
                        *slot = Some(run);
                    }
                    bar.inc(1);
                    if failed {
                        // Stop handing out work; the first failure is reported below.
                        next.store(tasks.len(), std::sync::atomic::Ordering::Relaxed);
                    }
                }
            });
        }
    });
    bar.finish();
    let mut runs = Vec::with_capacity(tasks.len());
    for slot in results {
        match slot.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner) {
            Some(run) => runs.push(run?),
            None => bail!("a replay was not run because an earlier one failed"),
        }
    }
    let rows = rows(&runs);
    formats::staged::write_atomically(&dir.join("runs.json"), serde_json::to_string_pretty(&runs)?.as_bytes())?;
    formats::staged::write_atomically(&dir.join("report.json"), serde_json::to_string_pretty(&rows)?.as_bytes())?;
    let versus = versus_raw(&runs);
    formats::staged::write_atomically(&dir.join("versus-raw.json"), serde_json::to_string_pretty(&versus)?.as_bytes())?;
    let md = render(args, &rows, &versus, &runs);
    formats::staged::write_atomically(&dir.join("report.md"), md.as_bytes())?;
    println!("{md}");
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::{Event, cut, instance_name, side_offset_m};

    #[test]
    fn a_cut_drive_keeps_its_header_and_what_came_in_its_first_seconds() {
        let events = vec![
            Event::Origin { lat_deg: 1.0, lon_deg: 2.0 },
            Event::Anchor { anchor_id: 3, lat_deg: 1.0, lon_deg: 2.0 },
            Event::Range { t_nanos: 5_000_000_000, anchor_id: 3, range_m: 4.0, labels: None },
            Event::Range { t_nanos: 6_500_000_000, anchor_id: 3, range_m: 4.0, labels: None },
            Event::Range { t_nanos: 6_000_000_001, anchor_id: 3, range_m: 4.0, labels: None },
        ];
        let kept = cut(&events, 1.0).unwrap();
        assert_eq!(kept, events[..3].to_vec());
        assert_eq!(cut(&events, 10.0).unwrap(), events);
        assert!(cut(&events, 0.0).unwrap_err().to_string().contains("--cut-s 0"));
    }

    #[test]
    fn a_side_is_the_sign_of_the_offset_from_the_path_s_line() {
        let path: Vec<[f64; 2]> = (0..20).map(|k| [k as f64, 0.5 * k as f64]).collect();
        let left = side_offset_m(&path, [0.0, 5.0]).unwrap();
        let right = side_offset_m(&path, [5.0, 0.0]).unwrap();
        assert!(left * right < 0.0, "{left} {right}");
        // Its mirror across the line y = x / 2 through the path.
        let [x, y] = [0.0, 5.0];
        let mirror = [0.6 * x + 0.8 * y, 0.8 * x - 0.6 * y];
        assert!((side_offset_m(&path, mirror).unwrap() + left).abs() < 1e-9);
        assert_eq!(side_offset_m(&[[1.0, 1.0]; 3], [0.0, 0.0]), None);
    }

    #[test]
    fn instance_names_fit_iceoryx2_and_tell_variants_apart() {
        assert_eq!(instance_name(7, "site-2000001", "raw-huber"), "evd-7-site-2000001-raw-huber");
        let label = |m: &str| format!("proposed_{m}-huber-best-fit-calibrated-lever+0.1");
        let a = instance_name(4_194_304, "site-1000000", &label("proposed-sites-step-h64"));
        let b = instance_name(4_194_304, "site-1000000", &label("proposed-sites-h64"));
        assert!(a.len() <= 64 && b.len() <= 64, "{a} {b}");
        assert!(a.starts_with("evd-4194304-site-1000000-"), "{a}");
        assert_ne!(a, b);
    }
}
