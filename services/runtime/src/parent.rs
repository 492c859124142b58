//! A service started by the launcher ends when the launcher does: a
//! launcher that panics or is killed must not leave its services running as
//! orphans that hold their iceoryx2 resources and devices forever.

use anyhow::Context;

/// The environment variable the launcher sets to its process id in every
/// service it starts.
pub const LAUNCHER_PID_ENV: &str = "CONEMAP_LAUNCHER_PID";

/// If this process was started by a launcher ([`LAUNCHER_PID_ENV`]), have
/// the kernel send it SIGTERM when the launcher dies (PR_SET_PDEATHSIG; the
/// service then stops as on any SIGTERM), and fail if the launcher has
/// already gone. A process started by hand is left as it is.
pub fn stop_with_launcher() -> anyhow::Result<()> {
    let Ok(text) = std::env::var(LAUNCHER_PID_ENV) else { return Ok(()) };
    let launcher: i32 = text.parse().with_context(|| format!("{LAUNCHER_PID_ENV}={text:?} is not a process id"))?;
    rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))
        .context("asking for SIGTERM when the launcher dies")?;
    // The launcher may have died before the request: then the parent is another process.
    let parent = rustix::process::getppid().map(rustix::process::Pid::as_raw_nonzero);
    anyhow::ensure!(
        parent.map(std::num::NonZero::get) == Some(launcher),
        "the launcher (pid {launcher}) that started this service is gone"
    );
    Ok(())
}

/// Send SIGTERM to the process `pid` (a service the launcher started): by
/// the system call, never a `kill` program found through `PATH`. An
/// unusable pid, or a process already gone, is not an error here (the
/// caller reaps it).
pub fn send_terminate(pid: u32) {
    let Some(pid) = i32::try_from(pid).ok().and_then(rustix::process::Pid::from_raw) else { return };
    let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
}
