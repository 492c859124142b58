//! What the end-to-end tests share: running `conemap`, reading its files,
//! the rerun CLI, a watchdog. The product's tests (`tests/`) and the lab's
//! (`lab/tests/`, which include this file) share it: the binary under test
//! is `conemap` for the first and `conemap-lab`, which runs every product
//! command too, for the second.

#![allow(dead_code, clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// The binary under test: the product's, or the lab's in the lab's tests.
const BIN: &str = match (option_env!("CARGO_BIN_EXE_conemap"), option_env!("CARGO_BIN_EXE_conemap-lab")) {
    (Some(product), _) => product,
    (None, Some(lab)) => lab,
    (None, None) => panic!("common/mod.rs is for the tests of the conemap and conemap-lab packages"),
};

/// The repository's root: the product's package, or the lab's parent.
pub fn root() -> &'static Path {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    if option_env!("CARGO_BIN_EXE_conemap").is_some() { manifest } else { manifest.parent().unwrap_or(manifest) }
}

/// The conemap binary under test.
pub fn conemap() -> Command {
    Command::new(BIN)
}

/// A fresh output directory under the target directory.
pub fn out_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A unique iceoryx2 instance, so tests run in parallel.
pub fn instance(name: &str) -> String {
    format!("e2e-{name}-{}", std::process::id())
}

/// Spawn `cmd`, waiting out a freshly copied executable that is still busy.
///
/// On Linux a binary just written by this process (the install tests copy
/// one) can fail to exec with ETXTBSY while another test thread's fork still
/// holds the copy's write descriptor until that child's own exec
/// (rust-lang/rust#114554). The window is transient, so the spawn is retried
/// for up to a second; any other error, or a binary busy for longer, fails.
fn spawn(cmd: &mut Command) -> std::process::Child {
    let mut tries = 0;
    loop {
        match cmd.spawn() {
            Err(e) if e.kind() == std::io::ErrorKind::ExecutableFileBusy && tries < 50 => {
                tries += 1;
                std::thread::sleep(Duration::from_millis(20));
            }
            other => return other.unwrap(),
        }
    }
}

/// Run to completion, killing it after `limit` (a hung pipeline fails the test, it does not hang CI).
pub fn run_with_watchdog(mut cmd: Command, limit: Duration) -> Output {
    let mut child = spawn(cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()));
    let start = Instant::now();
    loop {
        if let Some(_status) = child.try_wait().unwrap() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "watchdog: still running after {limit:?}\nstdout:\n{}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The exit code of a run that reached its end incomplete.
pub const EXIT_INCOMPLETE: i32 = 3;

/// Assert the run reached its end incomplete (exit 3) and that its
/// summary names `what` among what it lost, refused or did not record.
pub fn assert_incomplete(out: &Output, dir: &Path, what: &str) -> serde_json::Value {
    let summary = json(&dir.join("summary.json"));
    assert_eq!(
        out.status.code(),
        Some(EXIT_INCOMPLETE),
        "expected an incomplete run naming `{what}`:\n{}\n{summary}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(summary["status"], "incomplete", "{summary}");
    let lines: Vec<&str> = summary["incomplete"].as_array().unwrap().iter().filter_map(|v| v.as_str()).collect();
    assert!(lines.iter().any(|l| l.contains(what)), "`{what}` not in {lines:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("incomplete"), "the run says so");
    summary
}

/// Assert success, showing the output and the service logs otherwise.
pub fn assert_ok(out: &Output, dir: &Path) {
    if !out.status.success() {
        let mut logs = String::new();
        if let Ok(entries) = std::fs::read_dir(dir.join("logs")) {
            for e in entries.flatten() {
                let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(30).collect();
                logs.push_str(&format!("--- {}\n", e.path().display()));
                for l in tail.into_iter().rev() {
                    logs.push_str(l);
                    logs.push('\n');
                }
            }
        }
        panic!(
            "conemap failed: {}\nstdout:\n{}\nstderr:\n{}\nlogs:\n{logs}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// Parse a JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_slice(&bytes).unwrap()
}

/// The rerun CLI of the local venv (installed by scripts/setup.sh), or `$CONEMAP_RERUN`.
pub fn rerun_cli() -> PathBuf {
    if let Ok(p) = std::env::var("CONEMAP_RERUN") {
        return PathBuf::from(p);
    }
    let p = root().join(".venv/bin/rerun");
    assert!(p.exists(), "{} is missing: run scripts/setup.sh (it installs rerun-sdk into .venv)", p.display());
    p
}

/// `rerun rrd verify` accepts the recording `rrd` (written without Rerun's
/// chunk manifest, as the visualiser does by default).
pub fn assert_rrd_valid(rrd: &Path) {
    let verify =
        Command::new(rerun_cli()).args(["rrd", "verify", "--check-footers", "false"]).arg(rrd).output().unwrap();
    assert!(verify.status.success(), "rerun rrd verify {}: {}", rrd.display(), String::from_utf8_lossy(&verify.stderr));
}

/// The viewer binary itself (not `.venv/bin/rerun`, a Python wrapper that
/// runs it as a child): what a test that starts a viewer must stop.
pub fn rerun_binary() -> PathBuf {
    visualiser::viewer::venv_binary(root()).unwrap_or_else(|| panic!("no rerun binary in .venv: run scripts/setup.sh"))
}

/// Start `conemap run ARGS --instance NAME --out DIR` in the background and
/// wait until bins flow (the mapper's feed exists).
pub fn start_run(args: &[&str], name: &str, dir: &Path) -> std::process::Child {
    let mut cmd = conemap();
    cmd.arg("run")
        .args(args)
        .args(["--instance", &instance(name), "--out"])
        .arg(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let child = cmd.spawn().unwrap();
    let start = Instant::now();
    while !dir.join("wzdx.geojson").exists() {
        assert!(start.elapsed() < Duration::from_secs(120), "watchdog: the pipeline never produced a map");
        std::thread::sleep(Duration::from_millis(50));
    }
    child
}

/// Wait for a run started by [`start_run`] to end (failing after `limit`).
pub fn wait_run(mut child: std::process::Child, limit: Duration) -> Output {
    let deadline = Instant::now() + limit;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("watchdog: the run did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.wait_with_output().unwrap()
}

/// Send the signal `name` (`KILL`, `STOP`, ...) to `pid`.
pub fn signal(pid: u64, name: &str) {
    assert!(Command::new("kill").args([&format!("-{name}"), &pid.to_string()]).status().unwrap().success());
}

/// A TCP port free on this machine now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The body of `GET url`; any failure fails the test.
pub fn http_get(url: &str) -> String {
    ureq::get(url).call().unwrap_or_else(|e| panic!("GET {url}: {e}")).into_body().read_to_string().unwrap()
}

/// Start `cmd` (a `conemap run ... --serve ADDR`) and wait until its map is
/// served: it prints that it serves until Ctrl-C, after the summary. Gives
/// the process and what it printed until then.
pub fn start_serving(mut cmd: Command, limit: Duration) -> (std::process::Child, String) {
    use std::io::BufRead;
    let mut run = cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let mut lines = std::io::BufReader::new(run.stdout.take().unwrap()).lines();
    let started = Instant::now();
    let mut printed = String::new();
    let problem = loop {
        let Some(Ok(line)) = lines.next() else { break "the run ended before serving its map after it" };
        printed.push_str(&line);
        printed.push('\n');
        if line.contains("until Ctrl-C") {
            return (run, printed);
        }
        if started.elapsed() > limit {
            break "watchdog: the run never finished";
        }
    };
    let _ = run.kill();
    let _ = run.wait();
    panic!("{problem}: {printed}");
}
