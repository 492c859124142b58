//! Starting a Rerun viewer for a run to stream to (`conemap run --spawn`,
//! `--serve-web`): the `rerun` executable with the arguments the SDK's own
//! `rerun::spawn` gives it, waited for until its gRPC server listens. Not
//! `rerun::spawn` itself: its viewer inherits the caller's stdout and
//! stderr, so a viewer that outlives the run held a pipe that a caller
//! reading the run's output (a test, a script) waited on for ever. Here its
//! output goes to a log file. The viewer is a process of its own, in its own
//! process group: it stays up after the run so that the run can be looked
//! at, until it is closed (or, for the web viewer, its process stopped).
//!
//! Which `rerun`: [`RERUN_ENV`] if set, else the one on `PATH`, else the
//! project's `.venv` (what `scripts/setup.sh` installs): the viewer binary
//! inside its `rerun-sdk` package, not `.venv/bin/rerun`, which is a
//! Python wrapper that runs the binary as a child of its own (stopping the
//! process named would leave the viewer running).

use std::path::{Path, PathBuf};

/// The environment variable naming the `rerun` executable to start.
pub const RERUN_ENV: &str = "CONEMAP_RERUN";

/// The viewer to start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewerKind {
    /// The native viewer, in a window of its own.
    Native,
    /// The web viewer, served over HTTP at `port` (open it in a browser);
    /// no window is opened.
    Web {
        /// The web viewer's HTTP port.
        port: u16,
    },
}

/// A viewer started and listening.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StartedViewer {
    /// Where the recording is streamed to (`--connect`'s URL).
    pub grpc_url: String,
    /// The page to open, for the web viewer (it connects to `grpc_url` itself).
    pub web_url: Option<String>,
    /// Its process.
    pub pid: u32,
    /// The executable started.
    pub executable: String,
}

/// A viewer that could not be started.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// No free port for its gRPC server.
    #[error("no free local port for the viewer's gRPC server: {0}")]
    Port(#[source] std::io::Error),
    /// Its log file could not be created.
    #[error("creating the viewer's log {}: {source}", path.display())]
    Log {
        /// The log file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// It could not be started (not installed, say).
    #[error("starting the Rerun viewer {executable} (install it: scripts/setup.sh, or set {RERUN_ENV}): {source}")]
    Spawn {
        /// The executable tried.
        executable: String,
        /// Why it failed.
        #[source]
        source: std::io::Error,
    },
    /// It started but did not listen in time (or ended first).
    #[error("the Rerun viewer {executable} did not listen on port {port} within {LISTEN_WAIT:?}; its log: {}", log.display())]
    NotListening {
        /// The executable started.
        executable: String,
        /// The gRPC port it was given.
        port: u16,
        /// Its output.
        log: PathBuf,
    },
}

/// How long a viewer has to start listening.
pub const LISTEN_WAIT: std::time::Duration = std::time::Duration::from_secs(20);

/// The `rerun` executable to start (see the module docs); `None`: `rerun`,
/// found on `PATH`.
pub fn executable(venv_root: &Path) -> Option<PathBuf> {
    if let Some(path) = std::env::var_os(RERUN_ENV) {
        return Some(PathBuf::from(path));
    }
    let on_path = std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|dir| dir.join("rerun").is_file()));
    if on_path {
        return None;
    }
    venv_binary(venv_root).or_else(|| Some(venv_root.join(".venv/bin/rerun")).filter(|p| p.is_file()))
}

/// The viewer binary of the `rerun-sdk` package in `root/.venv`, if there is one.
pub fn venv_binary(root: &Path) -> Option<PathBuf> {
    std::fs::read_dir(root.join(".venv/lib"))
        .ok()?
        .filter_map(Result::ok)
        .map(|python| python.path().join("site-packages/rerun_sdk/rerun_cli/rerun"))
        .find(|binary| binary.is_file())
}

fn free_port() -> Result<u16, ViewerError> {
    let listener = std::net::TcpListener::bind(("127.0.0.1", 0)).map_err(ViewerError::Port)?;
    Ok(listener.local_addr().map_err(ViewerError::Port)?.port())
}

/// Start a viewer of `kind`, its gRPC server on a free local port, its
/// output to `log`, and wait until it listens. `executable`: see
/// [`executable`] (`None`: `rerun` on PATH).
pub fn start(kind: ViewerKind, executable: Option<&Path>, log: &Path) -> Result<StartedViewer, ViewerError> {
    use std::os::unix::process::CommandExt as _;
    let port = free_port()?;
    let name = executable.map_or_else(|| "rerun".to_string(), |p| p.display().to_string());
    let out = std::fs::File::create(log).map_err(|source| ViewerError::Log { path: log.to_path_buf(), source })?;
    let err = out.try_clone().map_err(|source| ViewerError::Log { path: log.to_path_buf(), source })?;
    let mut command = std::process::Command::new(&name);
    command
        .arg(format!("--port={port}"))
        .args(["--memory-limit=75%", "--server-memory-limit=1GiB", "--expect-data-soon", "--hide-welcome-screen"])
        .stdin(std::process::Stdio::null())
        .stdout(out)
        .stderr(err)
        // Its own group: a Ctrl-C that stops the run leaves the viewer up.
        .process_group(0);
    if let ViewerKind::Web { port: web } = kind {
        command.args(["--serve-web".to_string(), format!("--web-viewer-port={web}")]);
    }
    let mut child = command.spawn().map_err(|source| ViewerError::Spawn { executable: name.clone(), source })?;
    let started = std::time::Instant::now();
    let address = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    loop {
        if std::net::TcpStream::connect_timeout(&address, std::time::Duration::from_millis(200)).is_ok() {
            break;
        }
        let ended = matches!(child.try_wait(), Ok(Some(_)));
        if ended || started.elapsed() > LISTEN_WAIT {
            let _ = child.kill();
            return Err(ViewerError::NotListening { executable: name, port, log: log.to_path_buf() });
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let grpc_url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let web_url = match kind {
        ViewerKind::Native => None,
        ViewerKind::Web { port: web } => Some(format!(
            "http://127.0.0.1:{web}/?url={}",
            grpc_url.replace(':', "%3A").replace('/', "%2F").replace('+', "%2B")
        )),
    };
    Ok(StartedViewer { grpc_url, web_url, pid: child.id(), executable: name })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn a_viewer_that_is_not_there_is_an_error_naming_it() {
        let log = std::env::temp_dir().join(format!("conemap-viewer-missing-{}.log", std::process::id()));
        let missing = Path::new("/nonexistent/rerun");
        let err = start(ViewerKind::Native, Some(missing), &log).unwrap_err();
        assert!(matches!(err, ViewerError::Spawn { .. }) && err.to_string().contains("/nonexistent/rerun"), "{err}");
        // One that starts and ends at once never listens: named, with its log.
        let err = start(ViewerKind::Native, Some(Path::new("/bin/true")), &log).unwrap_err();
        assert!(matches!(err, ViewerError::NotListening { .. }) && err.to_string().contains(".log"), "{err}");
        let _ = std::fs::remove_file(log);
    }
}
