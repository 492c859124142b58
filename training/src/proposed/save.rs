//! A finished training written out: the kept checkpoint as the model
//! directory, the other one beside it, each with its history plot.

use std::path::Path;

use denoisers::proposed::{Criterion, Kept, ModelError, ProposedDenoiser, TrainConfig};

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
}

/// Write a finished training to `dir`: the `keep` checkpoint as the model
/// directory itself, the other one under `dir/best-range/` or
/// `dir/best-iou/`, each with `history.png`. Returns the kept record.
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
        let mut model = ProposedDenoiser::new(net, cfg.model, Some(*cfg), trained.history.clone());
        if let Some(k) = Kept::select(&trained.history, criterion) {
            model = model.with_kept(k);
        }
        model.save(&path)?;
        crate::plot::plot_history(&trained.history, &path.join("history.png"))?;
    }
    Ok(Kept::select(&trained.history, keep))
}
