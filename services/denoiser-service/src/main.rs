//! `denoiser-service`: aligned bins to denoised bins (see the library).

use std::path::PathBuf;

use clap::Parser;
use serde::Serialize;

// The model's load allocates; a step allocates nothing.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Denoise the pipeline's aligned bins one at a time.
#[derive(Debug, Parser, Serialize)]
struct Args {
    #[command(flatten)]
    #[serde(flatten)]
    stage: runtime::config::StageArgs,
    /// Method (proposed, raw, kalman, posekalman, mlp, posemlp).
    #[arg(long)]
    method: Option<denoisers::MethodName>,
    /// Model directory of a learned method.
    #[arg(long)]
    model: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    Ok(runtime::config::run_service::<Args, _, _>("denoiser", denoiser_service::run)?)
}

#[cfg(test)]
#[test]
fn the_flags_set_the_method_and_its_model() {
    let config: denoiser_service::DenoiserServiceConfig =
        runtime::config::from_args::<Args, _>(["--method", "raw", "--model", "m", "--instance", "i"])
            .unwrap_or_default();
    assert_eq!((config.method, config.model), (denoisers::MethodName::Raw, Some(PathBuf::from("m"))));
    assert_eq!(config.common.instance, "i");
}
