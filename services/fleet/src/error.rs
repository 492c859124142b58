//! What can stop the fleet service, its feed or its Zenoh link.

use std::net::SocketAddr;
use std::path::PathBuf;

/// A Zenoh operation that failed, with Zenoh's own error as its source.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ZenohError {
    /// A setting Zenoh refused.
    #[error("zenoh setting {key} = {value}")]
    Setting {
        /// The configuration key.
        key: String,
        /// The value given.
        value: String,
        /// Zenoh's error.
        #[source]
        source: zenoh::Error,
    },
    /// The session did not open.
    #[error("opening zenoh")]
    Open(#[source] zenoh::Error),
    /// A subscriber could not be declared.
    #[error("subscribing to {key}")]
    Subscribe {
        /// The key expression.
        key: String,
        /// Zenoh's error.
        #[source]
        source: zenoh::Error,
    },
    /// The session did not close cleanly.
    #[error("closing zenoh")]
    Close(#[source] zenoh::Error),
}

/// A feed that could not be made or failed its schema.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FeedBuildError {
    /// The bundled WZDx schemas do not load.
    #[error(transparent)]
    Schemas(#[from] wzdx::SchemaError),
    /// The feed cannot be published as it is.
    #[error(transparent)]
    Wzdx(#[from] wzdx::WzdxError),
    /// The feed's bytes do not read back as JSON.
    #[error("the fleet's {what} does not read back as JSON")]
    Json {
        /// Which feed.
        what: &'static str,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The feed fails its official schema.
    #[error("the fleet's {what} fails its WZDx schema: {}", .errors.join("; "))]
    Schema {
        /// Which feed.
        what: &'static str,
        /// The schema's complaints.
        errors: Vec<String>,
    },
}

/// What stops the fleet service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FleetError {
    /// The config file could not be read.
    #[error(transparent)]
    Io(#[from] formats::IoError),
    /// The config file is not a fleet config (what and where).
    #[error("{path} is not a fleet config")]
    Config {
        /// The file.
        path: PathBuf,
        /// What and where.
        #[source]
        source: toml::de::Error,
    },
    /// The store could not be opened, or its snapshot written.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// The feed could not be made.
    #[error(transparent)]
    Feed(#[from] FeedBuildError),
    /// Zenoh failed.
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    /// The HTTP address could not be bound.
    #[error("binding the HTTP address {addr}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// Serving HTTP failed.
    #[error("serving HTTP")]
    Serve(#[source] std::io::Error),
    /// The HTTP server's task panicked or was cancelled.
    #[error("the HTTP server's task")]
    ServerTask(#[source] tokio::task::JoinError),
    /// A latency histogram could not be made.
    #[error("a latency histogram")]
    Histogram(#[source] hdrhistogram::CreationError),
}

/// The headless browser could not be found or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BrowserError {
    /// No browser on this machine.
    #[error("no Chromium on PATH (scripts/setup.sh installs the system package; or set CONEMAP_CHROMIUM)")]
    NotFound,
    /// The browser could not be started.
    #[error("running {browser}")]
    Start {
        /// The browser.
        browser: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The browser ran and failed.
    #[error("{browser} failed on {url}: {stderr}")]
    Failed {
        /// The browser.
        browser: PathBuf,
        /// The page.
        url: String,
        /// What it printed.
        stderr: String,
    },
}
