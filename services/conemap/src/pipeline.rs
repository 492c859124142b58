//! The whole pipeline's settings: one section per service, as a deployment
//! writes them in one TOML file (`conemap run --config FILE`).

use denoiser_service::DenoiserServiceConfig;
use ingest_service::service::IngestConfig;
use mapper_service::MapperServiceConfig;
use serde::{Deserialize, Serialize};
use visualiser::VisualiserConfig;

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
    /// Hold a 0 us PM QoS CPU latency limit while the pipeline runs
    /// (default true; see [`runtime::CpuLatencyLimit`]): idle CPUs poll
    /// instead of halting, so a stage woken by a bin starts at once.
    pub limit_cpu_latency: Option<bool>,
}
