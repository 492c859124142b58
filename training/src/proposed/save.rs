//! A finished training written out: the kept checkpoint as the model
//! directory, the other one beside it, each with its history plot; its
//! resumable checkpoint is then removed (a finished run keeps its model and
//! reports, not the state it would need to go on).

use std::path::Path;

use denoisers::proposed::{Criterion, EpochRecord, Kept, ModelError, ProposedDenoiser, TrainConfig};

use super::Trained;
use crate::plot::PlotError;

/// A trained model could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SaveError {
    /// The model directory.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The history plot.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The finished training's checkpoint could not be removed.
    #[error(transparent)]
    Checkpoint(#[from] formats::IoError),
}

/// The folder of a model directory that holds its training's resumable
/// checkpoint ([`crate::proposed::Checkpoints`]) while it is unfinished.
pub const CHECKPOINT_DIR: &str = "checkpoint";

/// Write a finished training to `dir`: the `keep` checkpoint as the model
/// directory itself, the other one under `dir/best-range/` or
/// `dir/best-iou/`, each with `history.png`; then `dir/checkpoint/` (where
/// the training kept what it needed to go on) is removed. Returns the kept
/// record.
pub fn save_trained(
    trained: Trained,
    cfg: &TrainConfig,
    keep: Criterion,
    dir: &Path,
) -> Result<Option<Kept>, SaveError> {
    let (first, second, other, sub) = match keep {
        Criterion::Iou => (trained.best_iou, trained.best_range, Criterion::Range, "best-range"),
        Criterion::Range => (trained.best_range, trained.best_iou, Criterion::Iou, "best-iou"),
    };
    for (net, criterion, path) in [(first, keep, dir.to_path_buf()), (second, other, dir.join(sub))] {
        let mut model = ProposedDenoiser::new(net.export(), cfg.model, Some(*cfg), trained.history.clone());
        if let Some(k) = Kept::select(&trained.history, criterion) {
            model = model.with_kept(k);
        }
        model.save(&path)?;
        crate::plot::plot_history(&trained.history, &path.join("history.png"))?;
    }
    let checkpoint = dir.join(CHECKPOINT_DIR);
    match std::fs::remove_dir_all(&checkpoint) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(formats::IoError::at("removing the finished training's checkpoint", &checkpoint)(e).into());
        }
        _ => {}
    }
    Ok(Kept::select(&trained.history, keep))
}

/// The history of the training that [`save_trained`] wrote to `dir` with
/// the settings `cfg`, or `None` where `dir` holds no finished model, or
/// one trained otherwise (its settings are compared key by key, as a resumed
/// checkpoint's are). A run that goes on (`--resume`) takes such a training
/// as done instead of training it again, with no checkpoint needed.
pub fn finished(dir: &Path, cfg: &TrainConfig) -> Result<Option<Vec<EpochRecord>>, ModelError> {
    if !dir.join(denoisers::proposed::CONFIG_FILE).exists() {
        return Ok(None);
    }
    let model = ProposedDenoiser::load(dir)?;
    let same = model.file().training.is_some_and(|saved| super::checkpoint::first_difference(&saved, cfg).is_none());
    Ok(same.then(|| model.history().to_vec()))
}
