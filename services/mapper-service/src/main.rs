//! `mapper-service`: denoised bins to the map and its WZDx feed (see the library).

use std::path::PathBuf;

use clap::Parser;
use serde::Serialize;

/// Localise the cones and publish the work zone.
#[derive(Debug, Parser, Serialize)]
struct Args {
    #[command(flatten)]
    #[serde(flatten)]
    stage: runtime::config::StageArgs,
    /// WZDx device feed file, rewritten on every update.
    #[arg(long)]
    wzdx: Option<PathBuf>,
    /// Final map (JSON).
    #[arg(long)]
    map_out: Option<PathBuf>,
    /// Latency summary (JSON).
    #[arg(long)]
    latency_out: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    Ok(runtime::config::run_service::<Args, _, _>("mapper", mapper_service::run)?)
}

#[cfg(test)]
#[test]
fn the_flags_set_the_output_paths() {
    let flags =
        ["--wzdx", "f.geojson", "--map-out", "m.json", "--latency-out", "l.json", "--wait-for-subscribers", "1"];
    let config: mapper_service::MapperServiceConfig = runtime::config::from_args::<Args, _>(flags).unwrap_or_default();
    let paths = [config.wzdx, config.map_out, config.latency_out].map(Option::unwrap_or_default);
    assert_eq!(paths, ["f.geojson", "m.json", "l.json"].map(PathBuf::from));
    assert_eq!(config.common.wait_for_subscribers, 1);
}
