//! A real headless browser for checking the page: Chromium from the system
//! packages (`scripts/setup.sh` installs it), run once per check with
//! `--dump-dom`, which prints the document after its scripts have run.

use std::path::{Path, PathBuf};

use crate::error::BrowserError;

/// A browser on this machine: `CONEMAP_CHROMIUM`, else the first of the
/// usual names on `PATH`.
pub fn chromium() -> Result<PathBuf, BrowserError> {
    if let Some(p) = std::env::var_os("CONEMAP_CHROMIUM") {
        return Ok(p.into());
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in ["chromium", "chromium-browser", "google-chrome", "google-chrome-stable"] {
        if let Some(found) = std::env::split_paths(&path).map(|d| d.join(name)).find(|p| p.is_file()) {
            return Ok(found);
        }
    }
    Err(BrowserError::NotFound)
}

/// Load `url` in headless `browser` (its profile in `profile`, made fresh
/// if missing) and return the document as its scripts left it.
pub fn dump_dom(browser: &Path, url: &str, profile: &Path) -> Result<String, BrowserError> {
    let out = std::process::Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-dev-shm-usage"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(["--virtual-time-budget=3000", "--dump-dom"])
        .arg(url)
        .output()
        .map_err(|source| BrowserError::Start { browser: browser.into(), source })?;
    if !out.status.success() {
        return Err(BrowserError::Failed {
            browser: browser.into(),
            url: url.into(),
            stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}
