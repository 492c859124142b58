//! What every crate's errors share: a failed file operation named by what
//! was done and where ([`IoError`]), and an error shown with its causes on
//! one line ([`Chain`]), for logs and messages.

use std::error::Error;
use std::fmt;
use std::path::{Path, PathBuf};

/// A file operation that failed: what was being done, to which file or
/// folder, and what the OS said. Every crate's error enum holds this one
/// (`#[from]`), so that an I/O failure reads the same wherever it happens.
#[derive(Debug, thiserror::Error)]
#[error("{operation} {path}")]
pub struct IoError {
    /// What was being done: "reading", "creating", "renaming" ...
    pub operation: &'static str,
    /// The file or folder.
    pub path: PathBuf,
    /// What the OS said.
    #[source]
    pub source: std::io::Error,
}

impl IoError {
    /// The failure of `operation` on `path`, for `map_err`.
    pub fn at<'a>(operation: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> Self + 'a {
        move |source| Self { operation, path: path.to_path_buf(), source }
    }
}

/// Shows `error: cause: cause ...`, each source in turn.
#[derive(Debug, Clone, Copy)]
pub struct Chain<'a>(pub &'a (dyn Error + 'static));

impl fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(cause) = source {
            write!(f, ": {cause}")?;
            source = cause.source();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("opening the record")]
    struct Outer(#[source] std::io::Error);

    #[test]
    fn an_io_error_names_what_and_where_and_keeps_the_os_error() {
        let e = IoError::at("reading", Path::new("/x/y"))(std::io::Error::other("gone"));
        assert_eq!(e.to_string(), "reading /x/y");
        assert_eq!(Chain(&e).to_string(), "reading /x/y: gone");
    }

    #[test]
    fn every_cause_is_shown_in_turn() {
        let e = Outer(std::io::Error::other("disk full"));
        assert_eq!(Chain(&e).to_string(), "opening the record: disk full");
        assert_eq!(Chain(&std::io::Error::other("alone")).to_string(), "alone");
    }
}
