//! Checkpoint files: the network and optimiser after every epoch, the best
//! networks, and `progress.json`, written so that a run killed at any
//! point resumes from its last finished epoch.

use burn::module::Module;
use denoisers::proposed::{EpochRecord, TrainConfig};
use serde::{Deserialize, Serialize};

use super::TrainError;
use crate::nets::ProposedNet;

/// Where training keeps its checkpoints: after every epoch the network,
/// the optimiser state and `progress.json` are written under `dir`, so a
/// run stopped at any point goes on with `resume` from the last finished
/// epoch and ends with the same weights as an uninterrupted run.
#[derive(Debug, Clone, Copy)]
pub struct Checkpoints<'a> {
    /// The directory (created).
    pub dir: &'a std::path::Path,
    /// Go on from the checkpoint in `dir` if there is one.
    pub resume: bool,
    /// Stop (with [`TrainError::Paused`]) once this many epochs are done in
    /// all, to spread a long run over several sittings.
    pub stop_after_epochs: Option<usize>,
}

pub(super) const NET_FILE: &str = "net";
pub(super) const OPTIM_FILE: &str = "optimizer";
pub(super) const BEST_RANGE_FILE: &str = "best-range";
pub(super) const BEST_IOU_FILE: &str = "best-iou";

/// A checkpoint file's name: its kind and the epoch (history length or
/// index) it belongs to. `progress.json` is written after the files it names
/// and older files are deleted after it, so a run killed at any point leaves
/// a consistent checkpoint.
pub(super) fn checkpoint_file(kind: &str, epoch: usize) -> String {
    format!("{kind}-{epoch}.bpk")
}
pub(super) const PROGRESS_FILE: &str = "progress.json";

/// `progress.json`: how far training got.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Progress {
    pub(super) config: TrainConfig,
    pub(super) history: Vec<EpochRecord>,
    /// (index into history, val MSE) of the best-range epoch.
    pub(super) best_range: Option<(usize, f64)>,
    /// (index into history, val IoU) of the best-IoU epoch.
    pub(super) best_iou: Option<(usize, f64)>,
}

pub(super) fn checkpoint_error(path: &std::path::Path, problem: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint { path: path.into(), problem: problem.to_string() }
}

/// The first setting in which `a` and `b` differ, as (key, a, b).
pub(super) fn first_difference(a: &TrainConfig, b: &TrainConfig) -> Option<(String, String, String)> {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return None;
    };
    a.iter()
        .find(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| (k.clone(), v.to_string(), b.get(k).map(ToString::to_string).unwrap_or_default()))
}

/// Delete the `.bpk` files of `dir` that `keep` does not name (older epochs).
/// Failing to delete one only costs disk space, so it is not an error.
pub(super) fn remove_stale(dir: &std::path::Path, keep: &[String]) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.ends_with(".bpk") && !keep.contains(&name) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Write a network to `path` through a temporary file, so that a run killed
/// mid-write leaves the previous checkpoint whole.
pub(super) fn save_net(net: &ProposedNet, path: &std::path::Path) -> Result<(), TrainError> {
    formats::staged::write_atomically_with(path, |tmp| net.clone().save_file(tmp).map_err(|e| e.to_string()))
        .map_err(|e| checkpoint_error(path, e))
}

pub(super) fn write_atomically(path: &std::path::Path, text: &str) -> Result<(), TrainError> {
    formats::staged::write_atomically(path, text.as_bytes()).map_err(|e| checkpoint_error(path, e))
}
