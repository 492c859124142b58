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
    /// How the cones are solved: put over the config's keys.
    #[command(flatten)]
    #[serde(skip)]
    solve: mapper_service::MapperArgs,
}

/// The config the flags ask for: the file's, the path flags over it, then the solver's.
fn config(args: &Args) -> Result<mapper_service::MapperServiceConfig, runtime::config::ConfigError> {
    let mut config = runtime::config::from_flags(args)?;
    args.solve.apply(&mut config);
    Ok(config)
}

fn main() -> anyhow::Result<()> {
    let config = config(&Args::parse())?;
    runtime::config::init_tracing("mapper");
    mapper_service::run(&config)?;
    Ok(())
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

#[cfg(test)]
#[test]
fn the_solver_flags_are_the_ones_conemap_run_takes_and_go_over_the_config() {
    let args = Args::parse_from(["mapper", "--loss", "squared", "--side-min-chi2", "3", "--tag-height-m", "1.5"]);
    let config = config(&args).unwrap_or_default();
    assert_eq!(config.solver.loss(), mapper::Loss::Squared);
    assert_eq!((config.side_min_chi2, config.heights.tag_m), (3.0, 1.5));
    // Untouched: the defaults.
    let default = mapper_service::MapperServiceConfig::default();
    assert_eq!((config.best_fit_margin, config.ranges), (default.best_fit_margin, default.ranges));
}
