//! What can stop a product command: its own failures (flags that do not
//! go together, a file that cannot be written) and each service's and
//! library's typed error, kept as the source.

use std::path::PathBuf;

/// A product command's failure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Flags or settings that cannot be used as given (named, with what
    /// they may be).
    #[error("{0}")]
    Usage(String),
    /// A recorded event log that cannot be replayed as recorded.
    #[error("event log {path}: {problem}")]
    EventLog {
        /// The log.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The pipeline ran, and did not end cleanly (the failures, by service).
    #[error("the pipeline did not end cleanly: {0}")]
    NotClean(String),
    /// The viewer could not be started.
    #[error(transparent)]
    Viewer(#[from] visualiser::viewer::ViewerError),
    /// A file or directory could not be created, read or written.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// Something the OS refused, without a path to name (a port, a runtime).
    #[error("{what}")]
    Os {
        /// What was being done.
        what: &'static str,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// A service's process could not be started.
    #[error("starting the {service} service")]
    Spawn {
        /// The service.
        service: &'static str,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// A JSON output does not encode.
    #[error("encoding {what}")]
    Json {
        /// What.
        what: String,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// A service's config does not serialise.
    #[error("serialising {path}")]
    TomlWrite {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: toml::ser::Error,
    },
    /// A pipeline config is not valid TOML for its sections.
    #[error("the pipeline config")]
    Toml(#[from] toml::de::Error),
    /// A file written whole could not be.
    #[error(transparent)]
    Write(#[from] formats::staged::AtomicWriteError),
    /// A config file or the flags over it.
    #[error(transparent)]
    Config(#[from] runtime::config::ConfigError),
    /// The runtime (the launcher's node, a service's topics).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
    /// A service could not tie itself to its launcher.
    #[error(transparent)]
    Launcher(#[from] runtime::parent::LauncherError),
    /// The ingest service.
    #[error(transparent)]
    Ingest(#[from] ingest_service::IngestError),
    /// The binner service.
    #[error(transparent)]
    Binner(#[from] binner_service::BinnerServiceError),
    /// The denoiser service.
    #[error(transparent)]
    Denoiser(#[from] denoiser_service::DenoiserServiceError),
    /// No model directory.
    #[error(transparent)]
    NoModel(#[from] denoiser_service::NoModel),
    /// A method name or directory.
    #[error(transparent)]
    Method(#[from] denoisers::method::MethodError),
    /// The mapper service.
    #[error(transparent)]
    Mapper(#[from] mapper_service::MapperServiceError),
    /// A mapper setting.
    #[error(transparent)]
    MapperSetting(#[from] mapper_service::SettingError),
    /// The visualiser.
    #[error(transparent)]
    Visualiser(#[from] visualiser::VisualiserError),
    /// The fleet bridge.
    #[error(transparent)]
    Bridge(#[from] fleet_bridge::service::BridgeError),
    /// The fleet service.
    #[error(transparent)]
    Fleet(#[from] fleet::error::FleetError),
    /// A range calibration.
    #[error(transparent)]
    Calibration(#[from] calibration::CalibrationError),
    /// A drive and its survey, read for calibration.
    #[error(transparent)]
    Reference(#[from] calibration::reference::LoadError),
    /// A recording imported.
    #[error(transparent)]
    Import(#[from] recordings::ImportError),
    /// The simulator's preset.
    #[cfg(feature = "sim")]
    #[error(transparent)]
    Preset(#[from] sim_feeder::preset::PresetError),
    /// A route the simulator cannot draw.
    #[cfg(feature = "sim")]
    #[error(transparent)]
    Route(#[from] sim_feeder::route::RouteError),
    /// A simulated source, and this build has no simulator.
    #[error(
        "the source is the built-in simulator, and this conemap is built without it (the `sim` feature): build with `--features sim`, or give --replay or a --config with a serial source"
    )]
    NoSimulator,
    /// The in-process fleet's task ended abnormally.
    #[error("the fleet service's task")]
    FleetTask(#[source] tokio::task::JoinError),
}

/// The product's results.
pub type Result<T, E = Error> = std::result::Result<T, E>;
