//! How a run failed, by kind: what the launcher saw of each service's end
//! and of the run as a whole, typed and written into `summary.json`
//! (`failures`), so that a tool classifies a run by what happened (the lab's
//! `faults` does), not by searching its logs for words.

use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::ExitStatus;

use serde::{Deserialize, Serialize};

/// The exit code of a Rust process whose main thread panicked.
pub const PANIC_EXIT_CODE: i32 = 101;

/// SIGABRT: a panic under `panic = "abort"`, or an abort.
const SIGABRT: i32 = 6;

/// One thing that went wrong in a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Failure {
    /// A service panicked (its exit code was Rust's for a panic, or it aborted).
    Panicked {
        /// The service.
        service: String,
        /// Its log.
        log: PathBuf,
    },
    /// A service ended with an error: an exit code other than 0 and a panic's.
    Failed {
        /// The service.
        service: String,
        /// Its exit code.
        code: i32,
        /// Its log.
        log: PathBuf,
    },
    /// A service was ended by a signal and not started again.
    Killed {
        /// The service.
        service: String,
        /// The signal.
        signal: i32,
        /// Its log.
        log: PathBuf,
    },
    /// A service did not stop within the grace after SIGTERM, and was killed.
    Unresponsive {
        /// The service.
        service: String,
        /// The grace, seconds.
        grace_s: f64,
    },
    /// The run went past its time budget.
    OverBudget {
        /// The budget, seconds.
        budget_s: f64,
    },
    /// The launcher was stopped by a signal before the source ended.
    Interrupted,
    /// Log lines of a service that could not be written.
    LogLost {
        /// The service.
        service: String,
        /// Lines lost.
        lines: u64,
        /// The log.
        log: PathBuf,
    },
    /// A service wrote no report: it did not stop cleanly.
    NoReport {
        /// The service.
        service: String,
    },
    /// An output a service failed to write (`service: counter = n`).
    OutputNotWritten {
        /// What, as the service counted it.
        what: String,
    },
}

impl Failure {
    /// What a service's exit `status` says went wrong, if anything.
    pub fn of_exit(service: &str, status: ExitStatus, log: PathBuf) -> Option<Self> {
        let service = service.to_string();
        match (status.code(), status.signal()) {
            (Some(0), _) => None,
            (Some(PANIC_EXIT_CODE), _) | (None, Some(SIGABRT)) => Some(Self::Panicked { service, log }),
            (Some(code), _) => Some(Self::Failed { service, code, log }),
            (None, Some(signal)) => Some(Self::Killed { service, signal, log }),
            (None, None) => Some(Self::Failed { service, code: -1, log }),
        }
    }

    /// A panic: a bug, never an answer to what the run was given.
    pub fn is_panic(&self) -> bool {
        matches!(self, Self::Panicked { .. })
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Panicked { service, log } => write!(f, "{service} panicked (see {})", log.display()),
            Self::Failed { service, code, log } => {
                write!(f, "{service} exited with exit status: {code} (see {})", log.display())
            }
            Self::Killed { service, signal, log } => {
                write!(f, "{service} exited with signal: {signal} (see {})", log.display())
            }
            Self::Unresponsive { service, grace_s } => {
                write!(f, "{service} did not stop within {grace_s} s of SIGTERM: killed")
            }
            Self::OverBudget { budget_s } => write!(f, "the run exceeded its time budget of {budget_s} s"),
            Self::Interrupted => f.write_str("stopped by a signal before its source ended"),
            Self::LogLost { service, lines, log } => {
                write!(f, "{service}: {lines} log lines not written to {}", log.display())
            }
            Self::NoReport { service } => write!(f, "{service} wrote no report (it did not stop cleanly)"),
            Self::OutputNotWritten { what } => write!(f, "output not written: {what}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(raw: i32) -> ExitStatus {
        ExitStatus::from_raw(raw)
    }

    #[test]
    fn an_exit_status_is_classified_by_kind() {
        let log = PathBuf::from("logs/mapper.log");
        let of = |raw| Failure::of_exit("mapper", status(raw), log.clone());
        // Wait statuses as the kernel gives them: an exit code in the second byte, a signal in the first.
        assert_eq!(of(0), None);
        assert!(of(101 << 8).is_some_and(|f| f.is_panic()), "exit code 101: Rust's panic");
        assert!(of(6).is_some_and(|f| f.is_panic()), "SIGABRT: a panic that aborts");
        assert_eq!(of(1 << 8), Some(Failure::Failed { service: "mapper".into(), code: 1, log: log.clone() }));
        assert_eq!(of(9), Some(Failure::Killed { service: "mapper".into(), signal: 9, log: log.clone() }));
        assert_eq!(of(15), Some(Failure::Killed { service: "mapper".into(), signal: 15, log: log.clone() }));
    }

    #[test]
    fn failures_read_back_by_kind_and_say_what_happened() {
        let all = [
            Failure::Panicked { service: "binner".into(), log: "logs/binner.log".into() },
            Failure::Failed { service: "ingest".into(), code: 1, log: "logs/ingest.log".into() },
            Failure::Killed { service: "mapper".into(), signal: 9, log: "logs/mapper.log".into() },
            Failure::Unresponsive { service: "visualiser".into(), grace_s: 5.0 },
            Failure::OverBudget { budget_s: 60.0 },
            Failure::Interrupted,
            Failure::LogLost { service: "denoiser".into(), lines: 3, log: "logs/denoiser.log".into() },
            Failure::NoReport { service: "mapper".into() },
            Failure::OutputNotWritten { what: "mapper: feed_write_failures = 2".into() },
        ];
        let json = serde_json::to_string(&all).unwrap_or_default();
        assert!(json.contains(r#""kind":"panicked""#) && json.contains(r#""kind":"over_budget""#), "{json}");
        let back: Vec<Failure> = serde_json::from_str(&json).unwrap_or_default();
        assert_eq!(back, all);
        assert_eq!(all[2].to_string(), "mapper exited with signal: 9 (see logs/mapper.log)");
        assert_eq!(all[7].to_string(), "mapper wrote no report (it did not stop cleanly)");
    }
}
