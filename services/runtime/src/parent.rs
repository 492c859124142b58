//! A service started by the launcher ends when the launcher does: a
//! launcher that panics or is killed must not leave its services running as
//! orphans that hold their iceoryx2 resources and devices forever.

/// The environment variable the launcher sets to its process id in every
/// service it starts.
pub const LAUNCHER_PID_ENV: &str = "CONEMAP_LAUNCHER_PID";

/// If this process was started by a launcher ([`LAUNCHER_PID_ENV`]), have
/// the kernel send it SIGTERM when the launcher dies (PR_SET_PDEATHSIG; the
/// service then stops as on any SIGTERM), and fail if the launcher has
/// already gone. A process started by hand is left as it is.
pub fn stop_with_launcher() -> Result<(), LauncherError> {
    let Ok(text) = std::env::var(LAUNCHER_PID_ENV) else { return Ok(()) };
    let launcher: i32 = text.parse().map_err(|_| LauncherError::NotAPid(text.clone()))?;
    rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))
        .map_err(|e| LauncherError::DeathSignal(e.into()))?;
    // The launcher may have died before the request: then the parent is another process.
    let parent = rustix::process::getppid().map(rustix::process::Pid::as_raw_nonzero);
    if parent.map(std::num::NonZero::get) != Some(launcher) {
        return Err(LauncherError::Gone(launcher));
    }
    Ok(())
}

/// A launched service that cannot tie its life to its launcher's.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LauncherError {
    /// [`LAUNCHER_PID_ENV`] holds no process id.
    #[error("{LAUNCHER_PID_ENV}={0:?} is not a process id")]
    NotAPid(String),
    /// The kernel refused PR_SET_PDEATHSIG.
    #[error("asking for SIGTERM when the launcher dies")]
    DeathSignal(#[source] std::io::Error),
    /// The launcher died before this service asked.
    #[error("the launcher (pid {0}) that started this service is gone")]
    Gone(i32),
}

/// Send SIGTERM to the process `pid` (a service the launcher started): by
/// the system call, never a `kill` program found through `PATH`. An
/// unusable pid, or a process already gone, is not an error here (the
/// caller reaps it).
pub fn send_terminate(pid: u32) {
    let Some(pid) = i32::try_from(pid).ok().and_then(rustix::process::Pid::from_raw) else { return };
    let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
}
