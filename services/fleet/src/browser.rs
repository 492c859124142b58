//! A real headless browser for checking the page: Chromium from the system
//! packages (`scripts/setup.sh` installs it), run once per check with
//! `--dump-dom`, which prints the document after its scripts have run.

use std::path::{Path, PathBuf};

use anyhow::Context;

/// A browser on this machine: `CONEMAP_CHROMIUM`, else the first of the
/// usual names on `PATH`.
pub fn chromium() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("CONEMAP_CHROMIUM") {
        return Ok(p.into());
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in ["chromium", "chromium-browser", "google-chrome", "google-chrome-stable"] {
        if let Some(found) = std::env::split_paths(&path).map(|d| d.join(name)).find(|p| p.is_file()) {
            return Ok(found);
        }
    }
    anyhow::bail!("no Chromium on PATH (scripts/setup.sh installs the system package; or set CONEMAP_CHROMIUM)")
}

/// Load `url` in headless `browser` (its profile in `profile`, made fresh
/// if missing) and return the document as its scripts left it.
pub fn dump_dom(browser: &Path, url: &str, profile: &Path) -> anyhow::Result<String> {
    let out = std::process::Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-dev-shm-usage"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(["--virtual-time-budget=3000", "--dump-dom"])
        .arg(url)
        .output()
        .with_context(|| format!("running {}", browser.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "{} failed on {url}: {}",
        browser.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}
