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
    #[error("cannot write {path}")]
    Write {
        /// The file.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The field log could not be binned.
    #[error(transparent)]
    Field(#[from] FieldError),
    /// The field log did not read back (a bug, reported rather than hidden).
    #[error(transparent)]
    Log(#[from] ParseError),
    /// `--episodes 0`.
    #[error("--episodes must be at least 1")]
    NoEpisodes,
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
    pub arrays: [(&'static str, &'static str, &'static str); 11],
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

const ARRAYS: [(&str, &str, &str); 11] = [
    ("pose", "f32", "[E,T,2] tag east/north, m"),
    ("d_obs", "f32", "[E,T,N] observed range, m; 0 where mask is 0"),
    ("mask", "u8", "[E,T,N] 1 where observed"),
    ("d_gt", "f32", "[E,T,N] |pose - anchor| on valid slots, m"),
    ("nlos", "u8", "[E,T,N] NLOS indicator"),
    ("burst", "u8", "[E,T,N] burst-segment indicator"),
    ("anchors", "f32", "[E,N,2] anchor east/north, m"),
    ("slot_valid", "u8", "[E,N] slot holds a real anchor"),
    ("n_anchors", "u8", "[E] real anchors"),
    ("layout", "u32", "[E] anchor layout id"),
    ("episode", "u32", "[E] episode id"),
];

/// What was written.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The test split, for a summary.
    pub test: Dataset,
    /// Episodes per split.
    pub sizes: [usize; 3],
}

/// Generate a dataset into `out`.
pub fn generate(request: &Request, out: &Path, bar: &ProgressBar) -> Result<Generated, GenerateError> {
    if request.episodes == Some(0) {
        return Err(GenerateError::NoEpisodes);
    }
    let mut staged = Staged::new(out, "meta.json")?;
    let (all, rate_hz, field_summary, regime) = match request.preset {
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
            std::fs::write(&log_path, &text)
                .map_err(|source| GenerateError::Write { path: log_path.display().to_string(), source })?;
            bar.set_message("binning");
            // Bin what was written, not what was meant to be.
            let bins = field::bin_events(p, &eventlog::parse_text(&text)?)?;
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
    let mut test = None;
    for (name, indices) in parts {
        let part = all.select(indices);
        part.write_npz(&staged.file(name))?;
        shapes.push(part.shape());
        if name == "test.npz" {
            test = Some(part);
        }
    }
    let meta = Meta {
        format: "conemap-dataset",
        format_version: 1,
        tool: crate::TOOL_VERSION,
        regime: regime.name(),
        seed: request.seed,
        rate_hz,
        splits: SplitShapes { train: shapes[0], val: shapes[1], test: shapes[2] },
        split_episodes: &split,
        preset_source: &request.preset_source,
        preset: request.preset,
        field: field_summary,
        arrays: ARRAYS,
    };
    let meta_path = staged.file("meta.json");
    let json = serde_json::to_string_pretty(&meta).map_err(|e| GenerateError::Write {
        path: meta_path.display().to_string(),
        source: std::io::Error::other(e),
    })?;
    std::fs::write(&meta_path, json + "\n")
        .map_err(|source| GenerateError::Write { path: meta_path.display().to_string(), source })?;
    staged.commit()?;
    bar.finish_and_clear();
    Ok(Generated {
        test: test.unwrap_or_else(|| Dataset::zeros(0, 0, 0)),
        sizes: [split.train.len(), split.val.len(), split.test.len()],
    })
}
