//! `visualiser`: record every topic of a conemap pipeline to a Rerun `.rrd`
//! file (`--out`) and/or a running viewer (`--connect`). Start it before the
//! pipeline's services; it stops when the map topic ends, or on SIGINT/SIGTERM.

use std::path::PathBuf;

use clap::Parser;
use serde::Serialize;
use visualiser::DEFAULT_VIEWER_URL;

#[derive(Debug, Parser, Serialize)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    #[serde(flatten)]
    common: runtime::config::CommonArgs,
    /// Write the recording to this .rrd file.
    #[arg(long, value_name = "FILE.rrd")]
    out: Option<PathBuf>,
    /// Stream to a Rerun viewer (rerun+http://HOST:PORT/proxy; without a URL, the local default).
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = DEFAULT_VIEWER_URL)]
    connect: Option<String>,
    /// Drain every topic this often, in milliseconds (default 50; 1 to 250).
    #[arg(long, value_name = "MS")]
    poll_ms: Option<u64>,
}

fn main() -> anyhow::Result<()> {
    Ok(runtime::config::run_service::<Args, _, _>("visualiser", visualiser::run)?)
}

#[cfg(test)]
#[test]
fn the_flags_set_the_sinks_and_the_poll() {
    let flags = ["--out", "r.rrd", "--connect", "--poll-ms", "20", "--report", "v.json"];
    let config: visualiser::VisualiserConfig = runtime::config::from_args::<Args, _>(flags).unwrap_or_default();
    assert_eq!((config.out, config.connect), (Some("r.rrd".into()), Some(DEFAULT_VIEWER_URL.to_string())));
    assert_eq!((config.poll_ms, config.report), (20, Some("v.json".into())));
}
