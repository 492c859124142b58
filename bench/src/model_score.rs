//! Each shipped model's own score: its range error, against the raw ranges',
//! on data of today's simulator that it never saw. `score-models` writes it
//! beside the model (`models/<name>/score.json`); a test scores every model
//! again and holds it to the figure written, so that a model that no longer
//! matches the simulator or the code it runs in is caught, and the figure a
//! model's README quotes is one a command wrote.

use std::path::Path;

use formats::dataset::Dataset;
use formats::stats::SquaredError;
use range_filters::Denoiser;
use range_filters::split::denoise_split;
use serde::{Deserialize, Serialize};
use sim_feeder::preset::Regime;

use crate::error::BenchError;

/// The file beside each model.
pub const SCORE_FILE: &str = "score.json";

/// The data a model is scored on: always unseen by it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ScoreData {
    /// `episodes` episodes of the challenging or clean regime's built-in
    /// preset under `seed` (a seed no model was trained on).
    Regime {
        /// The regime.
        regime: Regime,
        /// The generator's seed.
        seed: u64,
        /// Episodes.
        episodes: usize,
    },
    /// `episodes` episodes of the built-in field drive (the paper's
    /// trapezoid site) under `seed`, binned as the field regime bins them.
    Field {
        /// The drive's seed.
        seed: u64,
        /// Episodes.
        episodes: usize,
    },
    /// The drives past the randomised work zones `from..from + count`
    /// (final test layouts: never trained or chosen on), each simulated
    /// under `seed`, the radios uncalibrated and the model told nothing.
    Sites {
        /// The first layout.
        from: u64,
        /// Layouts.
        count: u64,
        /// The drives' seed.
        seed: u64,
    },
}

/// A model's score on its [`ScoreData`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelScore {
    /// The model's directory name under `models/`.
    pub model: String,
    /// What it was scored on.
    pub data: ScoreData,
    /// Ranges scored (the observed ones).
    pub ranges: u64,
    /// The raw ranges' MSE against the truth, m^2.
    pub raw_mse_m2: f64,
    /// The model's MSE, m^2.
    pub mse_m2: f64,
    /// `mse_m2 / raw_mse_m2`.
    pub ratio: f64,
    /// The command that wrote this.
    pub command: String,
}

/// Score the model in `dir` (its name `model`) on `data`.
pub fn score(dir: &Path, model: &str, data: &ScoreData) -> Result<ModelScore, BenchError> {
    let loaded = denoisers::proposed::ProposedDenoiser::load(dir)
        .map_err(|source| BenchError::Model { path: dir.into(), source })?;
    // The raw and the denoised ranges' squared errors over the observed ranges.
    let (mut raw, mut ours) = (SquaredError::default(), SquaredError::default());
    let mut add = |data: &Dataset| {
        let d_hat = denoise_split(&loaded, data, false);
        raw.add_masked(&data.d_obs, &data.d_gt, &data.mask);
        ours.add_masked(&d_hat, &data.d_gt, &data.mask);
    };
    match data {
        ScoreData::Regime { regime, seed, episodes } => {
            add(&sim_feeder::regime::builtin_sample(*regime, *seed, *episodes)?);
        }
        ScoreData::Field { seed, episodes } => {
            let preset = sim_feeder::preset::FieldPreset::builtin()?;
            let bins = &preset.binning;
            let duration_s = *episodes as f64 * bins.episode_bins as f64 * bins.bin_s + 1.0;
            let events = sim_feeder::field::simulate(&preset, *seed, duration_s);
            add(&sim_feeder::field::bin_events(&preset, loaded.target(), &events)?.dataset);
        }
        ScoreData::Sites { from, count, seed } => {
            let base = sim_feeder::preset::FieldPreset::builtin()?;
            for layout in *from..from + count {
                let mut drive = sim_feeder::sites::draw(layout, &base);
                drive.calibrated = false;
                let (episodes, _) = sim_feeder::generate::site_episodes(&drive, &base, *seed, loaded.target())?;
                add(&episodes);
            }
        }
    }
    let (Some(raw_mse_m2), Some(mse_m2)) = (raw.mean(), ours.mean()) else {
        return Err(BenchError::Shape(format!("{model}: its score data holds no observed range")));
    };
    Ok(ModelScore {
        model: model.into(),
        data: data.clone(),
        ranges: raw.count,
        raw_mse_m2,
        mse_m2,
        ratio: mse_m2 / raw_mse_m2,
        command: "cargo run --release -p bench --bin score-models".into(),
    })
}

/// The score written beside the model in `dir`.
pub fn read(dir: &Path) -> Result<ModelScore, BenchError> {
    let path = dir.join(SCORE_FILE);
    let text = std::fs::read_to_string(&path).map_err(formats::IoError::at("reading", &path))?;
    serde_json::from_str(&text).map_err(BenchError::json("parsing", &path))
}

/// Write `score` beside the model in `dir` (whole or not at all).
pub fn write(dir: &Path, score: &ModelScore) -> Result<(), BenchError> {
    let path = dir.join(SCORE_FILE);
    let text = serde_json::to_string_pretty(score).map_err(BenchError::json("encoding", &path))?;
    Ok(formats::staged::write_atomically(&path, format!("{text}\n").as_bytes())?)
}
