//! All-or-nothing output: files are written under temporary names and only
//! renamed into place once every one of them is complete, with the dataset's
//! completion marker (`meta.json`) renamed last. A failed run leaves no file
//! that looks finished.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The output directory could not be prepared or a file not placed.
#[derive(Debug, thiserror::Error)]
#[error("cannot write output {path}")]
pub struct OutputError {
    /// The directory or file.
    pub path: PathBuf,
    /// What the OS said.
    pub source: std::io::Error,
}

/// Files being written into one directory.
#[derive(Debug)]
pub struct Staged {
    dir: PathBuf,
    /// `(temporary, final)` paths, in commit order.
    files: Vec<(PathBuf, PathBuf)>,
    committed: bool,
}

impl Staged {
    /// Prepare `dir` (created if missing). An existing `marker` file there is
    /// removed first, so an older complete output cannot be mistaken for this one.
    pub fn new(dir: &Path, marker: &str) -> Result<Self, OutputError> {
        std::fs::create_dir_all(dir).map_err(|source| OutputError { path: dir.into(), source })?;
        let old = dir.join(marker);
        match std::fs::remove_file(&old) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(OutputError { path: old, source }),
        }
        // Probe writability now, with a clear error, rather than after minutes of work.
        let probe = dir.join(".conemap-write-probe.partial");
        std::fs::write(&probe, b"").map_err(|source| OutputError { path: dir.into(), source })?;
        let _ = std::fs::remove_file(&probe);
        Ok(Self { dir: dir.into(), files: Vec::new(), committed: false })
    }

    /// The temporary path to write `name` to; it becomes `dir/name` on commit.
    pub fn file(&mut self, name: &str) -> PathBuf {
        let tmp = self.dir.join(format!(".{name}.partial"));
        self.files.push((tmp.clone(), self.dir.join(name)));
        tmp
    }

    /// Rename every file into place, in the order they were asked for.
    pub fn commit(mut self) -> Result<(), OutputError> {
        for (tmp, dest) in &self.files {
            std::fs::rename(tmp, dest).map_err(|source| OutputError { path: dest.clone(), source })?;
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            for (tmp, _) in &self.files {
                let _ = std::fs::remove_file(tmp);
            }
        }
    }
}

/// One file could not be written all-or-nothing.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AtomicWriteError {
    /// The path names no file (it ends in `..` or is a root).
    #[error("{path} names no file")]
    NoFileName {
        /// The path.
        path: PathBuf,
    },
    /// A step of the write failed: creating, writing, syncing or renaming.
    #[error(transparent)]
    Io(#[from] crate::IoError),
}

/// Write one file all-or-nothing, the one way conemap does: `bytes` go to
/// a hidden temporary file beside `path` (`temporary_beside`) and are
/// placed over it by `place_durably`. A reader sees the old file or the
/// new one whole, and after a crash of the process or the machine the name
/// holds one of them whole; on failure the temporary file is removed and
/// `path` is untouched.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), AtomicWriteError> {
    write_atomically_with(path, |temp| {
        let mut file = File::create(temp)?;
        file.write_all(bytes)
    })
}

/// [`write_atomically`] for a writer that makes the file itself (a library
/// that saves to a path): `write` is given the temporary path to create.
pub fn write_atomically_with<E: Into<Box<dyn std::error::Error + Send + Sync>>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), AtomicWriteError> {
    let temp_path = temporary_beside(path)?;
    let result = write(&temp_path)
        .map_err(|e| AtomicWriteError::from(crate::IoError::at("writing", &temp_path)(std::io::Error::other(e))))
        .and_then(|()| place_durably(&temp_path, path));
    if result.is_err() {
        // Best effort: the temporary file may not exist, and the first error is the one to report.
        let _ = std::fs::remove_file(&temp_path);
    }
    result
}

/// A hidden temporary name beside `path` (a rename is atomic only within
/// one file system), unique per process and call so that concurrent
/// writers never share one.
fn temporary_beside(path: &Path) -> Result<PathBuf, AtomicWriteError> {
    static SEQUENCE: AtomicU64 = AtomicU64::new(0);
    let Some(file_name) = path.file_name() else {
        return Err(AtomicWriteError::NoFileName { path: path.to_owned() });
    };
    let mut temp_name = std::ffi::OsString::from(".");
    temp_name.push(file_name);
    temp_name.push(format!(".{}.{}.tmp", std::process::id(), SEQUENCE.fetch_add(1, Ordering::Relaxed)));
    Ok(path.with_file_name(temp_name))
}

/// The crash tests' fault: with this variable naming a file (its name, as
/// `journal.snapshot`), a process about to place a file of that name over
/// the old one aborts instead, after the new bytes are written and synced
/// beside it. That is where a power cut or a kill leaves a store between its
/// write and its rename; each store's crash test sets it in a child process
/// and checks what a restart then finds. Read at every durable write (a few
/// per minute at most), so a test may set it for one process only.
pub const CRASH_BEFORE_RENAME_ENV: &str = "CONEMAP_CRASH_BEFORE_RENAME";

/// Abort here if [`CRASH_BEFORE_RENAME_ENV`] names `path`'s file.
fn crash_if_asked(path: &Path) {
    if let Some(name) = std::env::var_os(CRASH_BEFORE_RENAME_ENV)
        && path.file_name() == Some(name.as_os_str())
    {
        std::process::abort();
    }
}

/// For a store's crash test: run this test executable's own test `test`
/// (an ignored one that writes to the store) as a child process, with
/// `vars` set and [`CRASH_BEFORE_RENAME_ENV`] naming `file`. `Ok` when the
/// child aborted there (killed by SIGABRT); an error, naming the test and
/// the file, when it ended otherwise: the write it was to crash in never came.
pub fn crash_child(test: &str, file: &str, vars: &[(&str, &std::ffi::OsStr)]) -> std::io::Result<()> {
    use std::os::unix::process::ExitStatusExt;
    let mut child = std::process::Command::new(std::env::current_exe()?);
    child.args(["--ignored", "--exact", test, "--nocapture", "--test-threads", "1"]);
    child.env(CRASH_BEFORE_RENAME_ENV, file).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null());
    for (key, value) in vars {
        child.env(key, value);
    }
    let status = child.status()?;
    if status.signal() == Some(6) {
        Ok(())
    } else {
        Err(std::io::Error::other(format!("{test} ended ({status}) without dying at the rename of {file}")))
    }
}

/// Place the complete file `temp` (beside `path`) over `path` durably: the
/// file's data synced, renamed over `path`, then the directory synced so
/// that the rename itself survives a crash. Without the first sync a crash
/// just after the rename can leave an empty file under the name; without
/// the second, the old file.
fn place_durably(temp: &Path, path: &Path) -> Result<(), AtomicWriteError> {
    use crate::IoError;
    File::open(temp).and_then(|f| f.sync_all()).map_err(IoError::at("syncing", temp))?;
    crash_if_asked(path);
    std::fs::rename(temp, path).map_err(IoError::at("renaming the new file over", path))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    Ok(File::open(dir).and_then(|d| d.sync_all()).map_err(IoError::at("syncing the directory", dir))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_is_placed_without_commit() {
        let dir = std::env::temp_dir().join(format!("conemap-staged-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        std::fs::write(dir.join("meta.json"), "{}").expect("old marker");
        {
            let mut staged = Staged::new(&dir, "meta.json").expect("staged");
            std::fs::write(staged.file("a.npz"), "x").expect("write");
        }
        assert!(!dir.join("a.npz").exists() && !dir.join(".a.npz.partial").exists());
        assert!(!dir.join("meta.json").exists(), "old marker removed");
        let mut staged = Staged::new(&dir, "meta.json").expect("staged");
        std::fs::write(staged.file("a.npz"), "x").expect("write");
        std::fs::write(staged.file("meta.json"), "{}").expect("write");
        staged.commit().expect("commit");
        assert!(dir.join("a.npz").exists() && dir.join("meta.json").exists());
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn a_directory_under_a_file_is_refused_with_its_path() {
        let file = std::env::temp_dir().join(format!("conemap-not-a-dir-{}", std::process::id()));
        std::fs::write(&file, "").expect("file");
        let err = Staged::new(&file.join("out"), "meta.json").expect_err("under a file");
        assert!(err.to_string().contains("conemap-not-a-dir"), "{err}");
        std::fs::remove_file(&file).expect("cleanup");
    }
}
