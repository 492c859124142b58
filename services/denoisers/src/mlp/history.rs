//! What an MLP training did, saved beside the weights as `history.json`.

use serde::{Deserialize, Serialize};

/// One epoch of training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpochStats {
    /// 1-based.
    pub epoch: usize,
    /// Mean of the batch losses (masked MSE, square metres) over the epoch.
    pub train_mse_m2: f64,
    /// Masked MSE on the val split after the epoch, square metres.
    pub val_mse_m2: f64,
    /// Wall time of the training pass, seconds.
    pub train_secs: f64,
    /// Wall time of the validation pass, seconds.
    pub val_secs: f64,
}

/// What training did; saved as `history.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainHistory {
    /// Masked MSE of the raw input on the val split, square metres.
    pub raw_val_mse_m2: f64,
    /// Training rows (episodes x steps).
    pub train_rows: usize,
    /// Every epoch, in order.
    pub epochs: Vec<EpochStats>,
    /// The kept epoch (1-based): the one with the lowest validation MSE.
    pub best_epoch: usize,
    /// Its validation MSE, square metres.
    pub best_val_mse_m2: f64,
}
