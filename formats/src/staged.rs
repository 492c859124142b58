//! All-or-nothing output: files are written under temporary names and only
//! renamed into place once every one of them is complete, with the dataset's
//! completion marker (`meta.json`) renamed last. A failed run leaves no file
//! that looks finished.

use std::path::{Path, PathBuf};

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

/// Write one file all-or-nothing: `bytes` go to a temporary file beside
/// `path`, which is then renamed over it, so a reader sees the old file or
/// the new one, never a part.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let name = path.file_name().map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.partial"));
    std::fs::write(&tmp, bytes).map_err(|source| OutputError { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, path).map_err(|source| OutputError { path: path.into(), source })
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
