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

#[test]
fn an_installed_binary_finds_the_model_installed_beside_it() {
    let prefix = std::env::temp_dir().join(format!("conemap-install-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&prefix);
    std::fs::create_dir_all(prefix.join("bin")).unwrap();
    let exe = prefix.join("bin/conemap");
    std::fs::copy(env!("CARGO_BIN_EXE_conemap"), &exe).unwrap();
    let shipped = denoiser_service::SHIPPED_MODEL;
    let model = prefix.join("share/conemap/models").join(shipped);
    copy_dir(&Path::new(env!("CARGO_MANIFEST_DIR")).join("models").join(shipped), &model);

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
