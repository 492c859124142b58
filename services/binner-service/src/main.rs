//! `binner-service`: raw events to aligned bins (see the library).

use clap::Parser;
use serde::Serialize;

/// Bin the pipeline's raw range and pose events into aligned 0.1 s bins.
#[derive(Debug, Parser, Serialize)]
struct Args {
    #[command(flatten)]
    #[serde(flatten)]
    stage: runtime::config::StageArgs,
}

fn main() -> anyhow::Result<()> {
    Ok(runtime::config::run_service::<Args, _, _>("binner", binner_service::run)?)
}

#[cfg(test)]
#[test]
fn the_flags_set_the_common_keys() {
    let flags = ["--instance", "i", "--report", "r.json", "--wait-for-subscribers", "2"];
    let config: binner_service::BinnerServiceConfig = runtime::config::from_args::<Args, _>(flags).unwrap_or_default();
    let common = runtime::config::CommonConfig {
        instance: "i".into(),
        wait_for_subscribers: 2,
        report: Some("r.json".into()),
        ..runtime::config::CommonConfig::default()
    };
    assert_eq!(config.common, common);
}
