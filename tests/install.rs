//! An installed conemap finds its model at run time: the built binary and
//! the shipped model copied to a prefix outside the checkout (`bin/conemap`,
//! `share/conemap/models/<SHIPPED_MODEL>`), run from there on a 10 s
//! simulated drive, uses the model under the prefix.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::*;

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let dest = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &dest);
        } else {
            std::fs::copy(entry.path(), dest).unwrap();
        }
    }
}

/// The built binary and the shipped model installed under a fresh `prefix`
/// (`bin/conemap`, `share/conemap/models/<SHIPPED_MODEL>`); the binary.
fn install(prefix: &Path) -> std::path::PathBuf {
    let _ = std::fs::remove_dir_all(prefix);
    std::fs::create_dir_all(prefix.join("bin")).unwrap();
    let exe = prefix.join("bin/conemap");
    std::fs::copy(env!("CARGO_BIN_EXE_conemap"), &exe).unwrap();
    let shipped = denoiser_service::SHIPPED_MODEL;
    copy_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("models").join(shipped),
        &prefix.join("share/conemap/models").join(shipped),
    );
    exe
}

#[test]
fn an_installed_binary_finds_the_model_installed_beside_it() {
    let prefix = std::env::temp_dir().join(format!("conemap-install-{}", std::process::id()));
    let exe = install(&prefix);
    let model = prefix.join("share/conemap/models").join(denoiser_service::SHIPPED_MODEL);

    let out_dir = prefix.join("out");
    let mut cmd = Command::new(&exe);
    cmd.current_dir(&prefix)
        .env_remove("CONEMAP_MODEL")
        .args([
            "run",
            "--sim",
            "field",
            "--method",
            "proposed",
            "--duration-s",
            "10",
            "--speed",
            "0",
            "--no-visualiser",
        ])
        .args(["--instance", &instance("install"), "--out"])
        .arg(&out_dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert_ok(&out, &out_dir);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let expected = format!("denoiser: proposed, model {}", std::fs::canonicalize(&model).unwrap().display());
    assert!(stdout.contains(&expected), "expected `{expected}` in:\n{stdout}");
    let summary = json(&out_dir.join("summary.json"));
    let bins = summary["bins"].as_u64().unwrap();
    assert!((90..=101).contains(&bins), "10 s of 0.1 s bins: {bins}");
    assert!(out_dir.join("wzdx.geojson").is_file());

    // A model named in the environment that is not there fails, naming it.
    let mut cmd = Command::new(&exe);
    cmd.current_dir(&prefix)
        .env("CONEMAP_MODEL", prefix.join("no-such-model"))
        .args(["run", "--sim", "field", "--method", "proposed", "--duration-s", "1", "--speed", "0", "--no-visualiser"])
        .args(["--instance", &instance("install-bad"), "--out"])
        .arg(prefix.join("out-bad"));
    let bad = run_with_watchdog(cmd, Duration::from_secs(120));
    assert!(!bad.status.success());
    std::fs::remove_dir_all(&prefix).unwrap();
}

/// The installed binary run as a normal user (`nobody`, through
/// `setpriv`), after root has run pipelines on this host (this suite, as
/// root): it runs to a complete map, only the CPU latency limit not held.
/// (iceoryx2's default root directory, made 0750 by whoever came first,
/// once locked every other user out.) Needs root to switch users: skipped,
/// and says so, otherwise.
#[test]
fn an_installed_binary_runs_as_a_normal_user() {
    if !rustix::process::getuid().is_root() {
        eprintln!("not root: cannot switch to a normal user; skipped");
        return;
    }
    let prefix = std::env::temp_dir().join(format!("conemap-user-{}", std::process::id()));
    let exe = install(&prefix);
    assert!(Command::new("chmod").args(["-R", "a+rwX"]).arg(&prefix).status().unwrap().success());
    // A root run first, so that root's iceoryx2 files exist.
    let mut cmd = Command::new(&exe);
    cmd.args(["run", "--sim", "field", "--duration-s", "2", "--speed", "0", "--no-visualiser"])
        .args(["--instance", &instance("root-first"), "--out"])
        .arg(prefix.join("out-root"));
    assert_ok(&run_with_watchdog(cmd, Duration::from_secs(120)), &prefix.join("out-root"));

    let out_dir = prefix.join("out");
    let mut cmd = Command::new("setpriv");
    cmd.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(&exe)
        .current_dir(&prefix)
        .env("HOME", &prefix)
        .env_remove("CONEMAP_MODEL")
        .args(["run", "--sim", "field", "--duration-s", "10", "--speed", "10"])
        .args(["--instance", &instance("user"), "--out"])
        .arg(&out_dir);
    let out = run_with_watchdog(cmd, Duration::from_secs(300));
    assert_ok(&out, &out_dir);
    let summary = json(&out_dir.join("summary.json"));
    assert_eq!(summary["status"], "complete", "{summary}");
    assert!(summary["cpu_latency_limit"].as_str().unwrap().contains("not held"), "{summary}");
    // Everything it wrote is the user's.
    use std::os::unix::fs::MetadataExt;
    assert_eq!(std::fs::metadata(out_dir.join("map.json")).unwrap().uid(), 65534);
    std::fs::remove_dir_all(&prefix).unwrap();
}
