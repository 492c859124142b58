//! `denoiser-service`: aligned bins to denoised bins (see the library).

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
    #[command(flatten)]
    #[serde(flatten)]
    denoiser: denoiser_service::DenoiserArgs,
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
    assert_eq!((config.method, config.model), (denoisers::MethodName::Raw, Some(std::path::PathBuf::from("m"))));
    assert_eq!(config.common.instance, "i");
}
