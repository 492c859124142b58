//! The allocator setting that training needs.
//!
//! The training binaries allocate with mimalloc. By default it hands freed
//! memory back to the OS after a short delay, and burn frees and allocates
//! the same large tensors again on every step. Each one then comes back as
//! fresh pages that the kernel must fault in and zero: a fifth of an H = 256
//! step went there. With `MIMALLOC_PURGE_DELAY=-1` (never purge), an H = 256
//! step took 1.48-1.56 s instead of 2.21 s (`bench-train`). The cost is
//! resident memory that stays at its peak until the process ends.
//!
//! mimalloc reads its options from the environment at start-up, before
//! `main` runs. So [`keep_freed_memory`] re-executes the binary once with the
//! variable set. An explicit `MIMALLOC_PURGE_DELAY` is left as it is.

use std::os::unix::process::CommandExt;
use std::process::Command;

/// mimalloc's variable for the delay before freed memory is purged.
pub const PURGE_DELAY_VAR: &str = "MIMALLOC_PURGE_DELAY";

/// Re-execute this binary with `MIMALLOC_PURGE_DELAY=-1`, unless the variable
/// is already set (then it returns `Ok` at once). It returns only if it
/// cannot re-execute, with the reason. Call it first thing in `main`.
pub fn keep_freed_memory() -> Result<(), ReexecError> {
    if std::env::var_os(PURGE_DELAY_VAR).is_some() {
        return Ok(());
    }
    let exe = std::env::current_exe().map_err(ReexecError)?;
    Err(ReexecError(Command::new(exe).args(std::env::args_os().skip(1)).env(PURGE_DELAY_VAR, "-1").exec()))
}

/// The binary could not re-execute itself with [`PURGE_DELAY_VAR`] set.
#[derive(Debug, thiserror::Error)]
#[error("re-executing with {PURGE_DELAY_VAR}=-1")]
pub struct ReexecError(#[source] pub std::io::Error);
