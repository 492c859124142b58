//! The binaries' shared set-up: a TOML config file read into a strict
//! struct (with the settings every stage has, [`CommonConfig`]), flags put
//! over it, and tracing to stderr.

use std::path::{Path, PathBuf};

use ipc_types::Stage;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{RuntimeError, Service, ServiceReport};

/// A config file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config {path}: {source}")]
    Read {
        /// File.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid for this service (unknown keys included).
    #[error("config {path}: {source}")]
    Parse {
        /// File.
        path: String,
        /// What and where.
        source: toml::de::Error,
    },
    /// The config and the flags could not be put into one table.
    #[error("putting the flags over the config: {source}")]
    Merge {
        /// Why.
        source: toml::ser::Error,
    },
    /// A flag names no key of the config, or its value does not fit.
    #[error("flags: {source}")]
    Flags {
        /// What.
        source: toml::de::Error,
    },
    /// The command line does not parse.
    #[error(transparent)]
    CommandLine(#[from] clap::Error),
}

/// Read `path` as TOML into `T`, or `T::default()` when no path is given.
pub fn load<T: DeserializeOwned + Default>(path: Option<&Path>) -> Result<T, ConfigError> {
    let Some(path) = path else { return Ok(T::default()) };
    let text = std::fs::read_to_string(path)
        .map_err(|source| ConfigError::Read { path: path.display().to_string(), source })?;
    toml::from_str(&text).map_err(|source| ConfigError::Parse { path: path.display().to_string(), source })
}

/// The settings every single-output pipeline stage has (binner, denoiser,
/// mapper), embedded in its config with `#[serde(flatten)]`: the keys
/// `instance`, `wait_for_subscribers` and `report` stand at the top of the
/// stage's TOML beside its own.
///
/// The embedding config keeps `#[serde(deny_unknown_fields)]`: serde hands
/// a flattened struct its own keys and refuses whatever is left over, so an
/// unknown key is still an error that names it (tested below). What serde
/// cannot do is refuse unknown keys inside a flattened struct, which is why
/// this one does not ask to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CommonConfig {
    /// Pipeline instance (iceoryx2 service names are `<instance>/<topic>`).
    pub instance: String,
    /// Subscribers to wait for on the output topic before the first send.
    pub wait_for_subscribers: usize,
    /// Write the service report (JSON) here when stopping.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<PathBuf>,
    /// End (exit `upstream_gone`, end of stream sent on) once no input has
    /// had a publisher for this many seconds; 0: wait for ever.
    pub upstream_timeout_s: f64,
}

impl Default for CommonConfig {
    fn default() -> Self {
        Self {
            instance: ipc_types::topics::default_instance(),
            wait_for_subscribers: 0,
            report: None,
            upstream_timeout_s: crate::service::DEFAULT_UPSTREAM_TIMEOUT.as_secs_f64(),
        }
    }
}

impl CommonConfig {
    /// The skeleton of `stage` in this instance, reporting where configured.
    pub fn service(&self, stage: Stage) -> Result<Service, RuntimeError> {
        let mut service = Service::new(stage.name(), stage, &self.instance, self.report.as_deref())?;
        service.set_upstream_timeout(upstream_timeout(self.upstream_timeout_s)?);
        Ok(service)
    }
}

/// `upstream_timeout_s` as a timeout (0: none), or what is wrong with it.
pub fn upstream_timeout(seconds: f64) -> Result<Option<std::time::Duration>, RuntimeError> {
    if seconds == 0.0 {
        return Ok(None);
    }
    if !(seconds.is_finite() && (0.1..=86_400.0).contains(&seconds)) {
        return Err(RuntimeError::Config(format!(
            "upstream_timeout_s = {seconds}: give seconds from 0.1 to 86400, or 0 to wait for ever"
        )));
    }
    Ok(Some(std::time::Duration::from_secs_f64(seconds)))
}

/// The flags every service binary takes: its config file, and the two
/// settings a launcher or an operator overrides most. A binary's `Args`
/// flattens them in, for clap and for serde (see [`from_flags`]).
#[derive(Debug, Clone, Default, clap::Args, Serialize)]
pub struct CommonArgs {
    /// Service config (TOML); the other flags override it.
    #[arg(long, value_name = "FILE.toml")]
    #[serde(rename = "config", skip_serializing_if = "Option::is_none")]
    pub config: Option<PathBuf>,
    /// Pipeline instance (iceoryx2 service names are `<instance>/<topic>`).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub instance: Option<String>,
    /// Write the service report (JSON) here when stopping.
    #[arg(long, value_name = "FILE.json")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<PathBuf>,
}

/// The flags of a stage whose config embeds [`CommonConfig`]: the
/// [`CommonArgs`] and `--wait-for-subscribers`.
#[derive(Debug, Clone, Default, clap::Args, Serialize)]
pub struct StageArgs {
    /// The flags every service takes.
    #[command(flatten)]
    #[serde(flatten)]
    pub common: CommonArgs,
    /// Subscribers to wait for on the output topic before the first send.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wait_for_subscribers: Option<usize>,
}

/// The config a binary's flags ask for: the file of `--config` (the
/// defaults without one), with every other flag given put over the key of
/// its name. `flags` is the binary's whole `Args`: it derives `Serialize`
/// and flattens [`CommonArgs`] in. A flag not given (`None`) is left out,
/// one that is no key of the config is refused, and flags that are no keys
/// (a source's parts, say) are skipped with `#[serde(skip)]` or serialise as
/// the key they make up.
pub fn from_flags<T: Serialize + DeserializeOwned + Default>(flags: &impl Serialize) -> Result<T, ConfigError> {
    let mut flags = toml::Table::try_from(flags).map_err(|source| ConfigError::Merge { source })?;
    let path = flags.remove("config").and_then(|v| v.as_str().map(PathBuf::from));
    // The file alone first, so that its errors carry their line.
    let config: T = load(path.as_deref())?;
    if flags.is_empty() {
        return Ok(config);
    }
    let mut table = toml::Table::try_from(&config).map_err(|source| ConfigError::Merge { source })?;
    table.extend(flags);
    table.try_into().map_err(|source| ConfigError::Flags { source })
}

/// [`from_flags`] of the flags `A` parses from `args` (without the
/// program's name): what a binary's test of its flags calls.
pub fn from_args<'a, A: clap::Parser + Serialize, T: Serialize + DeserializeOwned + Default>(
    args: impl IntoIterator<Item = &'a str>,
) -> Result<T, ConfigError> {
    let flags = A::try_parse_from(std::iter::once("service").chain(args))?;
    from_flags(&flags)
}

/// What ends a service binary: its config, or the service's own error.
#[derive(Debug, thiserror::Error)]
pub enum MainError<E: std::error::Error + 'static> {
    /// The flags or the config file.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The service ran and failed.
    #[error(transparent)]
    Service(E),
}

/// A service binary's `main`: parse the flags `A`, load the config
/// ([`from_flags`]), start tracing, run the service.
pub fn run_service<A, C, E>(service: &str, run: impl FnOnce(&C) -> Result<ServiceReport, E>) -> Result<(), MainError<E>>
where
    A: clap::Parser + Serialize,
    C: Serialize + DeserializeOwned + Default,
    E: std::error::Error + 'static,
{
    let config = from_flags(&A::parse())?;
    init_tracing(service);
    run(&config).map_err(MainError::Service)?;
    Ok(())
}

/// The filter without `RUST_LOG`: `info`, less Rerun's warning at every
/// `.rrd` segment that it has no chunk manifest (the visualiser writes none
/// on purpose, and says so once).
pub const DEFAULT_LOG_FILTER: &str = "info,re_log_encoding::rrd::file_sink=error";

/// Log to stderr, filtered by `RUST_LOG` (default [`DEFAULT_LOG_FILTER`]), each line tagged with the service.
pub fn init_tracing(service: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG_FILTER));
    let _ =
        tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).try_init();
    tracing::debug!(service, "tracing started");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `text` in the file `name` of this test process's scratch folder.
    fn scratch(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("conemap-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_default();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap_or_default();
        path
    }

    /// A stage's config as the services write theirs.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    struct Stage {
        #[serde(flatten)]
        common: CommonConfig,
        bin_s: f64,
        origin: Option<[f64; 2]>,
    }

    impl Default for Stage {
        fn default() -> Self {
            Self { common: CommonConfig::default(), bin_s: 0.1, origin: None }
        }
    }

    #[test]
    fn a_flattened_common_section_keeps_unknown_keys_refused() {
        let stage: Stage =
            toml::from_str("instance = \"a\"\nwait_for_subscribers = 2\nreport = \"r.json\"\nbin_s = 0.2\n")
                .unwrap_or_default();
        assert_eq!(stage.common.instance, "a");
        assert_eq!(stage.common.wait_for_subscribers, 2);
        assert_eq!(stage.common.report.as_deref(), Some(Path::new("r.json")));
        assert_eq!(stage.bin_s, 0.2);
        let unknown = [
            ("bin_width = 0.1\n", "bin_width"),
            ("instance = \"a\"\nreprot = \"r.json\"\n", "reprot"),
            ("[common]\ninstance = \"a\"\n", "common"),
        ];
        for (text, key) in unknown {
            let err = toml::from_str::<Stage>(text).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(err.contains(&format!("unknown field `{key}`")), "{text:?}: {err}");
        }
        // The defaults of every key, and what the launcher writes reads back the same.
        assert_eq!(toml::from_str::<Stage>("").ok(), Some(Stage::default()));
        assert_eq!(Stage::default().common.instance, ipc_types::topics::default_instance());
        let written = toml::to_string_pretty(&stage).unwrap_or_default();
        assert_eq!(toml::from_str::<Stage>(&written).ok(), Some(stage), "{written}");
    }

    #[derive(Debug, clap::Parser, Serialize)]
    struct Flags {
        #[command(flatten)]
        #[serde(flatten)]
        stage: StageArgs,
        #[arg(long)]
        bin_s: Option<f64>,
    }

    fn load_flags<T: Serialize + DeserializeOwned + Default>(args: &[&str]) -> Result<T, String> {
        from_args::<Flags, T>(args.iter().copied()).map_err(|e| format!("{e:#}"))
    }

    #[test]
    fn flags_override_the_keys_of_their_names() {
        let path = scratch("stage.toml", "instance = \"file\"\nbin_s = 0.5\norigin = [1.0, 2.0]\n");
        let file = path.display().to_string();
        let flags = ["--config", &file, "--instance", "flag", "--wait-for-subscribers", "3", "--report", "r.json"];
        let stage: Stage = load_flags(&flags).unwrap_or_default();
        assert_eq!(stage.common.instance, "flag");
        assert_eq!(stage.common.wait_for_subscribers, 3);
        assert_eq!(stage.common.report.as_deref(), Some(Path::new("r.json")));
        assert_eq!((stage.bin_s, stage.origin), (0.5, Some([1.0, 2.0])), "the file's other keys stay");
        // No flags: the file as it is; no file: the defaults under the flags.
        assert_eq!(load_flags::<Stage>(&["--config", &file]).map(|s| s.common.instance), Ok("file".into()));
        assert_eq!(load_flags::<Stage>(&["--bin-s", "0.25"]).map(|s| s.bin_s), Ok(0.25));
        // The file's errors name the file.
        std::fs::write(&path, "bin_width = 1\n").unwrap_or_default();
        let err = load_flags::<Stage>(&["--config", &file, "--bin-s", "0.25"]).err().unwrap_or_default();
        assert!(err.contains("stage.toml") && err.contains("bin_width"), "{err}");
    }

    #[test]
    fn a_flag_that_is_no_key_is_refused() {
        #[derive(Debug, Default, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        struct NoWait {
            instance: Option<String>,
        }
        let err = load_flags::<NoWait>(&["--wait-for-subscribers", "1"]).err().unwrap_or_default();
        assert!(err.contains("wait_for_subscribers"), "{err}");
    }

    #[derive(Debug, Default, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Demo {
        #[serde(default)]
        speed: f64,
    }

    #[test]
    fn unknown_keys_are_refused_with_the_file_named() {
        let path = scratch("bad.toml", "sped = 2\n");
        let err = load::<Demo>(Some(&path)).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("bad.toml") && err.contains("sped"), "{err}");
        std::fs::write(&path, "speed = 2\n").unwrap_or_default();
        assert_eq!(load::<Demo>(Some(&path)).ok(), Some(Demo { speed: 2.0 }));
        assert_eq!(load::<Demo>(None).ok(), Some(Demo::default()));
    }
}
