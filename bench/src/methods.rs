//! The methods the evaluation knows, by name, and how each is prepared
//! (tuned or trained on the train and validation splits, never on test).

use denoise::kalman::{self, Labelled};
use denoise::{Denoiser, Raw, posekalman};
use serde_json::Value;
use sim_feeder::dataset::Dataset;

use crate::data::labelled;

/// Every method name `--methods` accepts, in report order.
pub const KNOWN: [&str; 3] = ["raw", "kalman", "posekalman"];

/// A method could not be prepared.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MethodError {
    /// The name is not one the evaluation knows.
    #[error("unknown method `{name}`; known methods: {}", KNOWN.join(", "))]
    Unknown {
        /// The name given.
        name: String,
    },
}

/// Check a comma-separated method list before any work starts.
pub fn parse_list(list: &str) -> Result<Vec<String>, MethodError> {
    list.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(
            |name| {
                if KNOWN.contains(&name) {
                    Ok(name.to_string())
                } else {
                    Err(MethodError::Unknown { name: name.into() })
                }
            },
        )
        .collect()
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

/// Prepare `name`, tuning on `val` (with the oracle NLOS labels if `oracle`).
pub fn prepare(name: &str, val: &Dataset, oracle: bool) -> Result<Prepared, MethodError> {
    let val_episodes: Vec<Labelled> = labelled(val, oracle);
    let prepared = match name {
        "raw" => Prepared { denoiser: Box::new(Raw), preparation: Value::Null },
        "kalman" => {
            let tuning = kalman::tune(&val_episodes);
            Prepared {
                denoiser: Box::new(tuning.chosen),
                preparation: serde_json::json!({
                    "search": "q = Q/R on a log grid 1e-6..1e2 (step 10^0.5), then 10^0.125 steps around the best; R = 1 m^2",
                    "chosen": tuning.chosen,
                    "val_mse_m2": tuning.val_mse_m2,
                    "tried": tuning.tried,
                }),
            }
        }
        "posekalman" => {
            let tuning = posekalman::tune(&val_episodes);
            Prepared {
                denoiser: Box::new(tuning.chosen),
                preparation: serde_json::json!({
                    "search": "grid r x q_motion x q_base x nlos_inflation (oracle labels only in simulation)",
                    "chosen": tuning.chosen,
                    "val_mse_m2": tuning.val_mse_m2,
                    "tried": tuning.tried,
                }),
            }
        }
        other => return Err(MethodError::Unknown { name: other.into() }),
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
