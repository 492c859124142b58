//! `ingest-service`: events from a simulator, a log or serial devices onto
//! the pipeline (see the library).

use std::path::PathBuf;

use clap::Parser;
use ingest_service::serial::{PortConfig, SerialConfig, UwbFormat};
use ingest_service::service::SourceConfig;
use serde::Serialize;

/// Read UWB ranges and RTK/INS poses and publish them to the pipeline.
#[derive(Debug, Parser, Serialize)]
struct Args {
    #[command(flatten)]
    #[serde(flatten)]
    common: runtime::config::CommonArgs,
    #[command(flatten)]
    #[serde(skip_serializing_if = "SourceArgs::is_unset")]
    source: SourceArgs,
    /// Replay speed against sensor time (0: as fast as possible).
    #[arg(long)]
    speed: Option<f64>,
    /// Record every event read to this log.
    #[arg(long)]
    record: Option<PathBuf>,
}

/// The source flags: they make up the config's `source` when one is given.
#[derive(Debug, clap::Args)]
struct SourceArgs {
    /// Simulate the field drive for this many seconds.
    #[arg(long, conflicts_with_all = ["replay", "uwb_port"])]
    sim_duration_s: Option<f64>,
    /// Simulator seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Replay a recorded raw event log.
    #[arg(long, conflicts_with = "uwb_port")]
    replay: Option<PathBuf>,
    /// The UWB module's serial port.
    #[arg(long)]
    uwb_port: Option<PathBuf>,
    /// The UWB module's format.
    #[arg(long, value_enum, default_value = "lec")]
    uwb_format: UwbFormat,
    /// The RTK/INS unit's NMEA port.
    #[arg(long)]
    nmea_port: Option<PathBuf>,
    /// Baud rate of both ports.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// End a serial stream after this many idle seconds.
    #[arg(long)]
    idle_timeout_s: Option<f64>,
}

impl SourceArgs {
    /// The source the flags name, if they name one.
    fn config(&self) -> Option<SourceConfig> {
        if let Some(duration_s) = self.sim_duration_s {
            return Some(SourceConfig::Sim { seed: self.seed, duration_s });
        }
        if let Some(path) = &self.replay {
            return Some(SourceConfig::Log { path: path.clone() });
        }
        let path = self.uwb_port.clone()?;
        Some(SourceConfig::Serial(SerialConfig {
            uwb: PortConfig { path, baud: self.baud },
            uwb_format: self.uwb_format,
            nmea: self.nmea_port.clone().map(|path| PortConfig { path, baud: self.baud }),
            idle_timeout_s: self.idle_timeout_s,
            gnss: ingest_service::serial::GnssGates::default(),
        }))
    }

    fn is_unset(&self) -> bool {
        self.config().is_none()
    }
}

impl Serialize for SourceArgs {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.config().serialize(serializer)
    }
}

fn main() -> anyhow::Result<()> {
    Ok(runtime::config::run_service::<Args, _, _>("ingest", ingest_service::service::run)?)
}

#[cfg(test)]
mod tests {
    use ingest_service::service::IngestConfig;

    use super::*;

    fn load(flags: &[&str]) -> IngestConfig {
        runtime::config::from_args::<Args, _>(flags.iter().copied()).unwrap_or_else(|e| panic!("{e:#}"))
    }

    #[test]
    fn the_flags_set_their_keys_and_make_up_the_source() {
        let config = load(&["--instance", "i", "--report", "r.json", "--speed", "0", "--record", "e.log"]);
        assert_eq!((config.instance.as_str(), config.speed), ("i", 0.0));
        assert_eq!(
            [config.report, config.record].map(Option::unwrap_or_default),
            ["r.json", "e.log"].map(PathBuf::from)
        );
        assert_eq!(load(&[]).source, SourceConfig::default());
        assert_eq!(
            load(&["--sim-duration-s", "5", "--seed", "3"]).source,
            SourceConfig::Sim { seed: 3, duration_s: 5.0 }
        );
        assert_eq!(load(&["--replay", "e.log"]).source, SourceConfig::Log { path: "e.log".into() });
        let serial =
            load(&["--uwb-port", "/dev/a", "--nmea-port", "/dev/b", "--baud", "9600", "--idle-timeout-s", "2"]);
        let SourceConfig::Serial(s) = serial.source else { panic!("{:?}", serial.source) };
        assert_eq!((s.uwb.path, s.uwb.baud, s.nmea.map(|n| n.path)), ("/dev/a".into(), 9600, Some("/dev/b".into())));
        assert_eq!((s.uwb_format, s.idle_timeout_s), (UwbFormat::Lec, Some(2.0)));
    }
}
