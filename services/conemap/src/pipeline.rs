//! The whole pipeline's settings: one section per service, as a deployment
//! writes them in one TOML file (`conemap run --config FILE`); the services
//! by name, and the files a run leaves.

use std::path::PathBuf;

use clap::ValueEnum;
use denoiser_service::DenoiserServiceConfig;
use ingest_service::service::IngestConfig;
use mapper_service::MapperServiceConfig;
use serde::{Deserialize, Serialize};
use visualiser::VisualiserConfig;

use crate::Error;

/// Every service's settings.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// Pipeline instance (overrides each section's).
    pub instance: Option<String>,
    /// Devices, log or simulator.
    pub ingest: IngestConfig,
    /// Binning.
    pub binner: binner_service::BinnerServiceConfig,
    /// Denoising method.
    pub denoiser: DenoiserServiceConfig,
    /// Map and WZDx feed.
    pub mapper: MapperServiceConfig,
    /// Recording.
    pub visualiser: VisualiserConfig,
    /// Run the visualiser (default true).
    pub record: Option<bool>,
    /// The map to the fleet.
    pub fleet_bridge: fleet_bridge::service::BridgeConfig,
    /// Run the fleet bridge (default false; `conemap run --fleet` sets it).
    pub fleet: Option<bool>,
    /// The range calibration applied to every range (`conemap calibrate`'s file).
    pub calibration: Option<CalibrationSection>,
    /// Hold a 0 us PM QoS CPU latency limit while the pipeline runs
    /// (default true; see [`runtime::CpuLatencyLimit`]): idle CPUs poll
    /// instead of halting, so a stage woken by a bin starts at once.
    pub limit_cpu_latency: Option<bool>,
}

/// `[calibration]`: which calibration file the run applies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSection {
    /// The calibration TOML (`conemap calibrate --out FILE`).
    pub file: PathBuf,
}

impl PipelineConfig {
    /// Parse a pipeline TOML and check every setting that can be checked
    /// before a service starts ([`Self::check`]).
    pub fn from_toml(text: &str) -> crate::Result<Self> {
        let p: Self = toml::from_str(text)?;
        p.check()?;
        Ok(p)
    }

    /// What is wrong with these settings, named: the instance name, the
    /// replay speed, the simulator's length, the binner's times, the
    /// best-fit margin and the heights.
    pub fn check(&self) -> crate::Result<()> {
        if let Some(instance) = &self.instance {
            ipc_types::topics::check_instance(instance).map_err(Error::Usage)?;
        }
        let speed = self.ingest.speed;
        if !(speed == 0.0 || (speed.is_finite() && (0.001..=1e6).contains(&speed))) {
            return Err(Error::Usage(format!(
                "--speed {speed}: give 0 (as fast as the pipeline takes it) or a factor from 0.001 to 1e6"
            )));
        }
        if let Some(c) = &self.calibration {
            calibration::Calibration::load(&c.file)?;
        }
        ingest_service::service::check(&self.ingest)?;
        self.visualiser.rotation.check().map_err(|e| Error::Usage(format!("[visualiser] rotation: {e}")))?;
        binner_service::check(&self.binner)?;
        mapper_service::check_best_fit_margin(self.mapper.best_fit_margin)?;
        mapper_service::check_side_min_chi2(self.mapper.side_min_chi2)?;
        mapper_service::check_prior_trust_m(self.mapper.prior_trust_m)?;
        self.mapper.heights.check().map_err(|e| Error::Usage(format!("[mapper] heights: {e}")))?;
        if self.fleet == Some(true) {
            self.fleet_bridge.check()?;
        }
        Ok(())
    }
}

/// The services.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum ServiceName {
    /// Devices, logs or simulator in.
    Ingest,
    /// Events to bins.
    Binner,
    /// Bins denoised.
    Denoiser,
    /// Cones and polygon.
    Mapper,
    /// `.rrd` recording.
    Visualiser,
    /// The map to the fleet over Zenoh.
    FleetBridge,
}

impl ServiceName {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            ServiceName::Ingest => "ingest",
            ServiceName::Binner => "binner",
            ServiceName::Denoiser => "denoiser",
            ServiceName::Mapper => "mapper",
            ServiceName::Visualiser => "visualiser",
            ServiceName::FleetBridge => "fleet-bridge",
        }
    }
}

/// The files a run leaves in its output directory.
#[derive(Debug, Clone)]
pub struct Files {
    /// Output directory.
    pub out: PathBuf,
}

impl Files {
    /// The recording.
    pub fn rrd(&self) -> PathBuf {
        self.out.join("run.rrd")
    }

    /// `OUT/state/mapper.journal`: the bins the mapper took in, for a mapper started again.
    pub fn mapper_journal(&self) -> PathBuf {
        self.out.join("state/mapper.journal")
    }

    /// The WZDx device feed.
    pub fn wzdx(&self) -> PathBuf {
        self.out.join("wzdx.geojson")
    }
    /// The pipeline latency.
    pub fn latency(&self) -> PathBuf {
        self.out.join("latency.json")
    }
    /// The final map.
    pub fn map(&self) -> PathBuf {
        self.out.join("map.json")
    }
    /// The ranges the mapper was given (`--record-ranges`).
    pub fn ranges(&self) -> PathBuf {
        self.out.join("ranges.csv")
    }
    /// The raw events read.
    pub fn events(&self) -> PathBuf {
        self.out.join("events.log")
    }
    /// The run summary.
    pub fn summary(&self) -> PathBuf {
        self.out.join("summary.json")
    }
    /// A service's report.
    pub fn report(&self, service: ServiceName) -> PathBuf {
        self.out.join("reports").join(format!("{}.json", service.as_str()))
    }
    /// A service's config as the launcher wrote it.
    pub fn config(&self, service: ServiceName) -> PathBuf {
        self.out.join("config").join(format!("{}.toml", service.as_str()))
    }
    /// A service's log.
    pub fn log(&self, service: ServiceName) -> PathBuf {
        self.out.join("logs").join(format!("{}.log", service.as_str()))
    }
}
