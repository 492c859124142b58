//! `generate`: a regime's dataset written to a directory, all or nothing.
//!
//! `challenging` and `clean` write `train.npz`, `val.npz`, `test.npz` and
//! `meta.json`; `field` also writes `events.log`, the raw event stream the
//! episodes were binned from.

use std::path::Path;

use indicatif::ProgressBar;
use serde::Serialize;

use crate::field::{self, FieldError, FieldSummary};
use crate::preset::{Preset, Regime};
use crate::regime;
use formats::dataset::{Dataset, DatasetError, Shape, Split, split_episodes};
use formats::eventlog::{self, ParseError};
use formats::staged::{OutputError, Staged};

/// Generation failed; nothing that looks complete was left behind.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GenerateError {
    /// The output could not be prepared or placed.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A split could not be written.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// `meta.json` or `events.log` could not be written.
    #[error(transparent)]
    Write(#[from] formats::IoError),
    /// `meta.json` does not encode.
    #[error("encoding meta.json")]
    Meta(#[source] serde_json::Error),
    /// The field log could not be binned.
    #[error(transparent)]
    Field(#[from] FieldError),
    /// The field log did not read back (a bug, reported rather than hidden).
    #[error(transparent)]
    Log(#[from] ParseError),
    /// `--episodes 0`, or a sites split of no layouts.
    #[error("--episodes (or each split's layouts) must be at least 1")]
    NoEpisodes,
    /// More layouts in a split than its id range holds.
    #[error(
        "{asked} train or validation layouts reach past their id range (training below {}, validation below {})",
        crate::sites::TEST_LAYOUTS_FROM,
        crate::sites::FINAL_TEST_LAYOUTS_FROM
    )]
    TooManyLayouts {
        /// Layouts asked for.
        asked: u64,
    },
    /// A range target other than the close for an episode regime, whose
    /// ranges are drawn on the step grid.
    #[error("--range-target {target} needs the field regime: the {regime} regime's ranges are taken at each step")]
    TargetNeedsField {
        /// The target asked for.
        target: formats::RangeTarget,
        /// The regime.
        regime: &'static str,
    },
    /// Drives binned into episodes of different shapes (a bug, reported rather than hidden).
    #[error("the drives' episodes differ in steps or slots")]
    Mismatched,
}

/// What a generation run asks for.
#[derive(Debug, Clone)]
pub struct Request<'a> {
    /// The checked preset.
    pub preset: &'a Preset,
    /// Where the preset came from, for `meta.json`.
    pub preset_source: String,
    /// Seed of every random draw.
    pub seed: u64,
    /// Episodes instead of the preset's count (field: drive long enough for this many).
    pub episodes: Option<u64>,
    /// Where `d_gt` is taken ([`field::bin_drive`]; field only).
    pub target: formats::RangeTarget,
}

/// `meta.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Meta<'a> {
    /// Always `conemap-dataset`.
    pub format: &'static str,
    /// Format version.
    pub format_version: u32,
    /// The generating tool and its version.
    pub tool: &'static str,
    /// Regime name.
    pub regime: &'static str,
    /// Seed.
    pub seed: u64,
    /// Where `d_gt` is taken for a slot with a range.
    pub range_target: formats::RangeTarget,
    /// Rate of the episode steps, hertz.
    pub rate_hz: f64,
    /// Shape of each split.
    pub splits: SplitShapes,
    /// Episode ids in each split.
    pub split_episodes: &'a Split,
    /// Where the parameters came from.
    pub preset_source: &'a str,
    /// Every parameter.
    pub preset: &'a Preset,
    /// Field only: binning counters and true anchors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<FieldSummary>,
    /// Array names, dtypes and axes.
    pub arrays: Vec<(&'static str, &'static str, &'static str)>,
}

/// Shapes of the three splits.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SplitShapes {
    /// Train split.
    pub train: Shape,
    /// Validation split.
    pub val: Shape,
    /// Test split.
    pub test: Shape,
}

const ARRAYS: [(&str, &str, &str); 13] = [
    ("pose", "f32", "[E,T,2] tag east/north, m"),
    ("d_obs", "f32", "[E,T,N] observed range, m; 0 where mask is 0"),
    ("mask", "u8", "[E,T,N] 1 where observed"),
    (
        "d_gt",
        "f32",
        "[E,T,N] slant range sqrt(|pose - anchor|^2 + height^2) on valid slots (sites: at meta.json's range_target), m",
    ),
    ("nlos", "u8", "[E,T,N] NLOS indicator"),
    ("burst", "u8", "[E,T,N] burst-segment indicator"),
    ("anchors", "f32", "[E,N,2] anchor east/north, m"),
    ("slot_valid", "u8", "[E,N] slot holds a real anchor"),
    ("n_anchors", "u8", "[E] real anchors"),
    ("layout", "u32", "[E] anchor layout id"),
    ("episode", "u32", "[E] episode id"),
    ("height", "f32", "[E,N] tag antenna above the slot's anchor antenna, m (0: planar)"),
    ("calibrated", "u8", "[E,N] 1 where the slot's ranges were corrected by a range calibration"),
];

/// The array a sites dataset at the measured target adds.
const RANGE_POSE: (&str, &str, &str) =
    ("range_pose", "f32", "[E,T,N,2] tag east/north where each slot's range was measured (and d_gt taken), m");

/// The arrays of a dataset at `target`, for `meta.json`.
fn arrays(target: formats::RangeTarget) -> Vec<(&'static str, &'static str, &'static str)> {
    ARRAYS.into_iter().chain((target == formats::RangeTarget::Measured).then_some(RANGE_POSE)).collect()
}

/// What was written.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The validation split, for calibration.
    pub val: Dataset,
    /// The test split, for a summary.
    pub test: Dataset,
    /// Episodes per split.
    pub sizes: [usize; 3],
}

/// Write `meta` as `meta.json` into the staged output.
fn write_meta(staged: &mut Staged, meta: &impl Serialize) -> Result<(), GenerateError> {
    let meta_path = staged.file("meta.json");
    let json = serde_json::to_string_pretty(meta).map_err(GenerateError::Meta)?;
    Ok(std::fs::write(&meta_path, json + "\n").map_err(formats::IoError::at("writing", &meta_path))?)
}

/// Generate a dataset into `out`.
pub fn generate(request: &Request, out: &Path, bar: &ProgressBar) -> Result<Generated, GenerateError> {
    if request.episodes == Some(0) {
        return Err(GenerateError::NoEpisodes);
    }
    let mut staged = Staged::new(out, "meta.json")?;
    let (all, rate_hz, field_summary, regime) = match request.preset {
        Preset::Episodes(p) if request.target != formats::RangeTarget::Close => {
            return Err(GenerateError::TargetNeedsField { target: request.target, regime: p.regime.name() });
        }
        Preset::Episodes(p) => {
            let episodes = request.episodes.unwrap_or(p.dataset.episodes) as usize;
            bar.set_length(episodes as u64);
            bar.set_message("episodes");
            let data = regime::generate(p, request.seed, episodes, || bar.inc(1));
            (data, p.dataset.rate_hz, None, p.regime)
        }
        Preset::Field(p) => {
            let duration_s = match request.episodes {
                Some(n) => n as f64 * p.binning.episode_bins as f64 * p.binning.bin_s + 1.0,
                None => p.drive.duration_s,
            };
            bar.set_length(3);
            bar.set_message("driving");
            let text = eventlog::to_text(&field::simulate(p, request.seed, duration_s));
            bar.inc(1);
            let log_path = staged.file("events.log");
            std::fs::write(&log_path, &text).map_err(formats::IoError::at("writing", &log_path))?;
            bar.set_message("binning");
            // Bin what was written, not what was meant to be.
            let bins = field::bin_events(p, request.target, &eventlog::parse_text(&text)?)?;
            bar.inc(1);
            let summary = FieldSummary {
                counters: bins.counters,
                windows_without_pose: bins.windows_without_pose,
                anchors_local_m: field::anchor_positions(p),
            };
            (bins.dataset, 1.0 / p.binning.bin_s, Some(summary), Regime::Field)
        }
    };
    bar.set_message("writing");
    let split = split_episodes(all.shape().episodes, request.seed);
    let parts = [("train.npz", &split.train), ("val.npz", &split.val), ("test.npz", &split.test)];
    let mut shapes = Vec::new();
    let (mut val, mut test) = (None, None);
    for (name, indices) in parts {
        let part = all.select(indices);
        part.write_npz(&staged.file(name))?;
        shapes.push(part.shape());
        match name {
            "val.npz" => val = Some(part),
            "test.npz" => test = Some(part),
            _ => {}
        }
    }
    let meta = Meta {
        format: "conemap-dataset",
        format_version: 2,
        tool: crate::TOOL_VERSION,
        regime: regime.name(),
        seed: request.seed,
        range_target: request.target,
        rate_hz,
        splits: SplitShapes { train: shapes[0], val: shapes[1], test: shapes[2] },
        split_episodes: &split,
        preset_source: &request.preset_source,
        preset: request.preset,
        field: field_summary,
        arrays: arrays(request.target),
    };
    write_meta(&mut staged, &meta)?;
    staged.commit()?;
    bar.finish_and_clear();
    Ok(Generated {
        val: val.unwrap_or_else(|| Dataset::zeros(0, 0, 0)),
        test: test.unwrap_or_else(|| Dataset::zeros(0, 0, 0)),
        sizes: [split.train.len(), split.val.len(), split.test.len()],
    })
}

/// What a randomised-sites generation asks for: how many layouts go in each
/// split, each from its own id range: train layouts are ids `0..train` (the
/// training range, below [`sites::TEST_LAYOUTS_FROM`]), validation ones
/// `TEST_LAYOUTS_FROM..TEST_LAYOUTS_FROM + val` (the validation range, where
/// checkpoints are chosen), test ones from
/// [`sites::FINAL_TEST_LAYOUTS_FROM`] (the test range): no layout is in two
/// splits, and none is the paper's trapezoid.
#[derive(Debug, Clone, Copy)]
pub struct SitesRequest {
    /// Training layouts.
    pub train: u64,
    /// Validation layouts.
    pub val: u64,
    /// Held-out test layouts.
    pub test: u64,
    /// Seed of the drives' noise and radio timing (the layouts come from their ids).
    pub seed: u64,
    /// Where `d_gt` is taken ([`field::bin_drive`]).
    pub target: formats::RangeTarget,
}

/// `meta.json` of a sites dataset.
#[derive(Debug, Clone, Serialize)]
struct SitesMeta<'a> {
    format: &'static str,
    format_version: u32,
    tool: &'static str,
    regime: &'static str,
    seed: u64,
    /// Where `d_gt` is taken for a slot with a range.
    range_target: formats::RangeTarget,
    rate_hz: f64,
    splits: SplitShapes,
    /// Layout ids of each split, first and one past the last.
    split_layouts: [[u64; 2]; 3],
    /// Drives per family in each split.
    families: [std::collections::BTreeMap<&'static str, usize>; 3],
    /// Drives in each split whose ranges were calibrated before binning
    /// (the rest as measured, each radio with its systematic error).
    calibrated_drives: [usize; 3],
    /// Episodes left out because no anchor was ranged in them.
    empty_episodes_dropped: usize,
    preset_source: &'a str,
    preset: &'a crate::preset::FieldPreset,
    arrays: Vec<(&'static str, &'static str, &'static str)>,
}

/// One site drive's episodes as a dataset sees them under `seed`: its
/// ranges as the denoiser gets them ([`crate::sites::SiteDrive::simulate_as_seen`]),
/// binned with its own lever arm and heights, every slot of a calibrated
/// drive marked `calibrated` (by its radio's own fit or the calibration's
/// prior), and the episodes in which nothing was ranged left out (how many
/// is the second value).
pub fn site_episodes(
    drive: &crate::sites::SiteDrive,
    base: &crate::preset::FieldPreset,
    seed: u64,
    target: formats::RangeTarget,
) -> Result<(Dataset, usize), GenerateError> {
    let heights: std::collections::BTreeMap<u32, f64> = drive.height_differences_m().into_iter().collect();
    let events = drive.simulate_as_seen(seed);
    let data = field::bin_drive(
        &base.binning,
        drive.lever_arm,
        &|id| heights.get(&id).copied().unwrap_or(0.0),
        target,
        &events,
    )?
    .dataset;
    let kept: Vec<usize> = (0..data.shape().episodes)
        .filter(|&e| data.mask.index_axis(ndarray::Axis(0), e).iter().any(|&m| m != 0))
        .collect();
    let mut part = data.select(&kept);
    if drive.calibrated {
        part.calibrated.assign(&part.slot_valid);
    }
    Ok((part, data.shape().episodes - kept.len()))
}

/// Generate a randomised-sites dataset into `out`: `train.npz`, `val.npz`,
/// `test.npz` (each episode's `layout` is its layout id) and `meta.json`.
pub fn generate_sites(
    base: &crate::preset::FieldPreset,
    preset_source: &str,
    request: SitesRequest,
    out: &Path,
    bar: &ProgressBar,
) -> Result<Generated, GenerateError> {
    use crate::sites::{self, FINAL_TEST_LAYOUTS_FROM, TEST_LAYOUTS_FROM};
    if request.train == 0 || request.val == 0 || request.test == 0 {
        return Err(GenerateError::NoEpisodes);
    }
    if request.train > TEST_LAYOUTS_FROM || request.val > FINAL_TEST_LAYOUTS_FROM - TEST_LAYOUTS_FROM {
        return Err(GenerateError::TooManyLayouts { asked: request.train.max(request.val) });
    }
    let mut staged = Staged::new(out, "meta.json")?;
    let ranges = [
        [0, request.train],
        [TEST_LAYOUTS_FROM, TEST_LAYOUTS_FROM + request.val],
        [FINAL_TEST_LAYOUTS_FROM, FINAL_TEST_LAYOUTS_FROM + request.test],
    ];
    bar.set_length(request.train + request.val + request.test);
    bar.set_message("drives");
    let mut families: [std::collections::BTreeMap<&'static str, usize>; 3] = Default::default();
    let mut calibrated_drives = [0usize; 3];
    let mut dropped = 0;
    let mut splits = Vec::with_capacity(3);
    let mut next_episode = 0u32;
    for (k, [from, to]) in ranges.iter().copied().enumerate() {
        let mut parts = Vec::new();
        for layout_id in from..to {
            let drive = sites::draw(layout_id, base);
            *families[k].entry(drive.family.name()).or_default() += 1;
            let (mut part, empty) = site_episodes(&drive, base, request.seed, request.target)?;
            dropped += empty;
            part.layout.fill(u32::try_from(layout_id).unwrap_or(u32::MAX));
            calibrated_drives[k] += usize::from(drive.calibrated);
            for id in part.episode.iter_mut() {
                *id = next_episode;
                next_episode += 1;
            }
            parts.push(part);
            bar.inc(1);
        }
        splits.push(Dataset::concat(&parts).ok_or(GenerateError::Mismatched)?);
    }
    bar.set_message("writing");
    for (name, part) in ["train.npz", "val.npz", "test.npz"].iter().zip(&splits) {
        part.write_npz(&staged.file(name))?;
    }
    let meta = SitesMeta {
        format: "conemap-dataset",
        format_version: 2,
        tool: crate::TOOL_VERSION,
        regime: "sites",
        seed: request.seed,
        range_target: request.target,
        rate_hz: 1.0 / base.binning.bin_s,
        splits: SplitShapes { train: splits[0].shape(), val: splits[1].shape(), test: splits[2].shape() },
        split_layouts: ranges,
        families,
        calibrated_drives,
        empty_episodes_dropped: dropped,
        preset_source,
        preset: base,
        arrays: arrays(request.target),
    };
    write_meta(&mut staged, &meta)?;
    staged.commit()?;
    bar.finish_and_clear();
    let sizes = [splits[0].shape().episodes, splits[1].shape().episodes, splits[2].shape().episodes];
    let test = splits.pop().unwrap_or_else(|| Dataset::zeros(0, 0, 0));
    let val = splits.pop().unwrap_or_else(|| Dataset::zeros(0, 0, 0));
    Ok(Generated { val, test, sizes })
}
