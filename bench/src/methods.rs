//! The methods the evaluation knows, by name, and how each is prepared
//! (tuned or trained on the train and validation splits, never on test).

use std::path::Path;

use denoisers::proposed::{ModelError, ProposedDenoiser};
use denoisers::{MethodFile, MethodName, MlpConfig, MlpDenoiser, MlpError};
use formats::dataset::Dataset;
use indicatif::ProgressBar;
use range_filters::kalman::{self, Labelled};
use range_filters::{Denoiser, Raw, posekalman};
use serde::Serialize;
use serde_json::{Value, json};
use training::mlp::train_mlp;

use range_filters::split::labelled;

/// A method could not be prepared.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MethodError {
    /// The name is not a method, or a method file could not be written.
    #[error(transparent)]
    Registry(#[from] denoisers::MethodError),
    /// A learned model could not be trained, saved or loaded.
    #[error("method `{name}`")]
    Learned {
        /// The method.
        name: String,
        /// What went wrong.
        source: Box<MlpError>,
    },
    /// The paper's model could not be loaded.
    #[error(
        "method `proposed`: no usable model in {dir} (train one with `cargo run --release -p training --bin train -- --data DIR --out {dir}`)"
    )]
    Proposed {
        /// The model directory.
        dir: String,
        /// What went wrong.
        source: Box<ModelError>,
    },
}

/// Where the learned baselines come from and go to.
#[derive(Debug, Clone, Copy)]
pub struct Sources<'a> {
    /// The train split (for methods that learn).
    pub train: &'a Dataset,
    /// The validation split (tuning and checkpoint selection).
    pub val: &'a Dataset,
    /// Give the oracle NLOS labels to methods that use them.
    pub oracle: bool,
    /// `DIR/<method>/` holds a trained model: loaded if there, trained and saved if not.
    pub models: &'a Path,
    /// The paper's model directory (method `proposed`).
    pub proposed: &'a Path,
}

/// Check a comma-separated method list before any work starts.
pub fn parse_list(list: &str) -> Result<Vec<String>, MethodError> {
    Ok(MethodName::parse_list(list)?.into_iter().map(|m| m.as_str().to_string()).collect())
}

/// A prepared method and a record of how it was prepared.
pub struct Prepared {
    /// The denoiser.
    pub denoiser: Box<dyn Denoiser>,
    /// Tuning or training record for the report.
    pub preparation: Value,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared").field("denoiser", &self.denoiser.name()).finish()
    }
}

/// A learned baseline: loaded from `models/<name>` or trained there.
fn learned(name: &str, cfg: MlpConfig, src: &Sources, bar: &ProgressBar) -> Result<Prepared, MethodError> {
    let err = |source| MethodError::Learned { name: name.into(), source: Box::new(source) };
    let dir = src.models.join(name);
    let (model, origin) = if dir.join("config.json").exists() {
        (MlpDenoiser::load(&dir).map_err(err)?, format!("loaded from {}", dir.display()))
    } else {
        let (model, _) = train_mlp(src.train, src.val, &cfg, bar).map_err(err)?;
        model.save(&dir).map_err(err)?;
        (model, format!("trained on the train split, best validation epoch kept, saved to {}", dir.display()))
    };
    let preparation = serde_json::json!({ "origin": origin, "config": model.config(), "history": model.history() });
    Ok(Prepared { denoiser: Box::new(model), preparation })
}

/// Save a tuned filter's parameters as `MODELS/<method>/method.json`, which
/// the live service loads (`conemap run --method M --model MODELS/M`); the
/// file's path, for the report.
fn saved(file: MethodFile, src: &Sources) -> Result<String, MethodError> {
    let dir = src.models.join(file.name().as_str());
    file.save(&dir)?;
    Ok(dir.join(denoisers::method::METHOD_FILE).display().to_string())
}

/// A filter tuned on the validation split: the `chosen` one, with its
/// validation MSE, what the search tried, its method file and the search.
fn tuned<F: Denoiser + Serialize + 'static>(
    chosen: F,
    val_mse_m2: f64,
    tried: impl Serialize,
    method_file: String,
    search: &str,
) -> Prepared {
    let preparation = json!({
        "method_file": method_file,
        "search": search,
        "chosen": &chosen,
        "val_mse_m2": val_mse_m2,
        "tried": tried,
    });
    Prepared { denoiser: Box::new(chosen), preparation }
}

/// Prepare `name`: tune on the validation split, or train on the train split
/// with the validation split choosing the checkpoint.
pub fn prepare(name: &str, src: &Sources, bar: &ProgressBar) -> Result<Prepared, MethodError> {
    let val_episodes: Vec<Labelled> = labelled(src.val, src.oracle);
    let prepared = match name {
        "raw" => Prepared { denoiser: Box::new(Raw), preparation: Value::Null },
        "kalman" => {
            let t = kalman::tune(&val_episodes);
            let file = saved(MethodFile::Kalman { params: t.chosen }, src)?;
            let search =
                "q = Q/R on a log grid 1e-6..1e2 (step 10^0.5), then 10^0.125 steps around the best; R = 1 m^2";
            tuned(t.chosen, t.val_mse_m2, t.tried, file, search)
        }
        "posekalman" => {
            let t = posekalman::tune(&val_episodes);
            let file = saved(MethodFile::PoseKalman { params: t.chosen }, src)?;
            let search = "grid r x q_motion x q_base x nlos_inflation (oracle labels only in simulation)";
            tuned(t.chosen, t.val_mse_m2, t.tried, file, search)
        }
        "mlp" => learned(name, MlpConfig::default(), src, bar)?,
        "posemlp" => learned(name, MlpConfig::pose(), src, bar)?,
        "proposed" => {
            let dir = src.proposed;
            let model = ProposedDenoiser::load(dir)
                .map_err(|e| MethodError::Proposed { dir: dir.display().to_string(), source: Box::new(e) })?;
            let preparation = serde_json::json!({ "origin": format!("loaded from {}", dir.display()), "model": model.file(), "history": model.history() });
            Prepared { denoiser: Box::new(model), preparation }
        }
        other => return Err(denoisers::MethodError::Unknown { name: other.into() }.into()),
    };
    Ok(prepared)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_methods_are_named() {
        let err = parse_list("raw,kalmn").expect_err("typo").to_string();
        assert!(err.contains("`kalmn`") && err.contains("posekalman"), "{err}");
        assert_eq!(parse_list("raw, kalman").expect("ok"), vec!["raw", "kalman"]);
    }
}
