//! Starting the services as processes, watching them, stopping them.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::ValueEnum;
use ingest_service::service::SourceConfig;
use ipc_types::Stage;
use runtime::rotate::{RotatingFile, Rotation};

use crate::Error;
use crate::failure::Failure;
use crate::pipeline::PipelineConfig;
pub use crate::pipeline::{Files, ServiceName};
use crate::summary::Summary;

/// What one run does.
#[derive(Debug, Clone)]
pub struct RunPlan {
    /// Output directory.
    pub out: PathBuf,
    /// iceoryx2 instance.
    pub instance: String,
    /// Every service's settings (paths into `out` are filled in by [`run`]).
    pub pipeline: PipelineConfig,
    /// Start the visualiser.
    pub visualiser: bool,
    /// Record the raw events to `out/events.log`.
    pub event_log: bool,
    /// Hold the 0 us CPU latency limit while the services run.
    pub limit_cpu_latency: bool,
    /// Record every range the mapper is given to `out/ranges.csv`.
    pub record_ranges: bool,
    /// Start the fleet bridge (the map to the fleet over Zenoh).
    pub fleet_bridge: bool,
}

/// How a run ended.
#[derive(Debug)]
pub struct Outcome {
    /// What it produced; what went wrong is its `failures`.
    pub summary: Summary,
}

impl Outcome {
    /// No problem at all.
    pub fn all_ok(&self) -> bool {
        self.summary.failures.is_empty()
    }

    /// What went wrong, by kind.
    pub fn problems(&self) -> &[Failure] {
        &self.summary.failures
    }

    /// The problems, said in one line.
    pub fn problems_text(&self) -> String {
        self.problems().iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")
    }
}

/// Whether `a` and `b` name one file (both exist and are the same inode, or the same absolute path).
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => std::path::absolute(a).ok() == std::path::absolute(b).ok(),
    }
}

fn abs(p: PathBuf) -> crate::Result<PathBuf> {
    Ok(std::path::absolute(&p).map_err(formats::IoError::at("resolving", &p))?)
}

/// Fill in instance, output paths and subscriber counts.
fn wire(plan: &RunPlan, files: &Files) -> crate::Result<PipelineConfig> {
    let mut p = plan.pipeline.clone();
    let vis = usize::from(plan.visualiser);
    let bridge = usize::from(plan.fleet_bridge);
    p.ingest.instance = plan.instance.clone();
    p.ingest.record = if plan.event_log { Some(abs(files.events())?) } else { p.ingest.record };
    p.ingest.report = Some(abs(files.report(ServiceName::Ingest))?);
    p.ingest.wait_for = ingest_service::service::WaitFor { ranges: 1 + vis, poses: 1 + vis + bridge, truth: vis };
    p.binner.common.instance = plan.instance.clone();
    p.binner.common.report = Some(abs(files.report(ServiceName::Binner))?);
    p.binner.common.wait_for_subscribers = 1 + vis;
    p.denoiser.common.instance = plan.instance.clone();
    p.denoiser.common.report = Some(abs(files.report(ServiceName::Denoiser))?);
    p.denoiser.common.wait_for_subscribers = 1 + vis;
    p.mapper.common.instance = plan.instance.clone();
    p.mapper.common.report = Some(abs(files.report(ServiceName::Mapper))?);
    p.mapper.wzdx = Some(abs(files.wzdx())?);
    p.mapper.map_out = Some(abs(files.map())?);
    p.mapper.journal = Some(abs(files.mapper_journal())?);
    p.mapper.latency_out = Some(abs(files.latency())?);
    p.mapper.ranges_out = if plan.record_ranges { Some(abs(files.ranges())?) } else { p.mapper.ranges_out };
    p.mapper.common.wait_for_subscribers = vis + bridge;
    p.visualiser.instance = plan.instance.clone();
    // Where `run --save` put it, else OUT/run.rrd.
    p.visualiser.out = Some(abs(p.visualiser.out.clone().unwrap_or_else(|| files.rrd()))?);
    p.visualiser.report = Some(abs(files.report(ServiceName::Visualiser))?);
    p.fleet_bridge.instance = plan.instance.clone();
    p.fleet_bridge.report = Some(abs(files.report(ServiceName::FleetBridge))?);
    p.fleet_bridge.state = abs(p.fleet_bridge.state)?;
    Ok(p)
}

fn write_config<T: serde::Serialize>(path: &Path, value: &T) -> crate::Result<()> {
    let text = toml::to_string_pretty(value).map_err(|source| Error::TomlWrite { path: path.into(), source })?;
    Ok(std::fs::write(path, text).map_err(formats::IoError::at("writing", path))?)
}

/// Restarts of one service per run before the launcher gives up on it.
const MAX_RESTARTS: u32 = 3;

/// How long a service has between SIGTERM and SIGKILL: its end of stream,
/// last map and report take well under a second.
const STOP_GRACE: Duration = Duration::from_secs(10);

// The visualiser's last flush ends (or fails, counted) before its grace does.
const _: () = assert!(visualiser::record::FLUSH_TIMEOUT.as_millis() < STOP_GRACE.as_millis());

struct Running {
    name: ServiceName,
    child: Child,
    status: Option<std::process::ExitStatus>,
}

/// A service's log (`OUT/logs/<service>.log`), one for the whole run: a
/// restarted service appends to its predecessor's (whose last words say why
/// it died), and it rotates at [`Rotation::SMALL`].
#[derive(Clone)]
struct ServiceLog {
    file: Arc<Mutex<RotatingFile>>,
    /// Lines that could not be written (a full disk).
    failed: Arc<AtomicU64>,
}

impl ServiceLog {
    fn open(path: &Path) -> crate::Result<Self> {
        let file = RotatingFile::open(path, Rotation::SMALL, b"").map_err(formats::IoError::at("opening", path))?;
        Ok(Self { file: Arc::new(Mutex::new(file)), failed: Arc::default() })
    }

    /// Copy `pipe` (a service's stdout or stderr) into the log a line at a
    /// time (a line over 64 KiB is cut there) until the service closes it.
    fn copy_from(&self, pipe: impl Read + Send + 'static) {
        let log = self.clone();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(pipe);
            let mut line = Vec::new();
            loop {
                line.clear();
                match (&mut reader).take(64 << 10).read_until(b'\n', &mut line) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {
                        if line.last() != Some(&b'\n') {
                            line.push(b'\n');
                        }
                        let written =
                            log.file.lock().map_err(|_| ()).and_then(|mut f| f.write_record(&line).map_err(drop));
                        if written.is_err() {
                            log.failed.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
        });
    }
}

/// glibc malloc's tuning for a service, unless the environment sets its
/// own: a fixed threshold above which allocations are mapped on their own
/// (and handed back when freed) and a trim threshold. By default glibc
/// raises the mapping threshold each time a large block is freed, so that
/// the Rerun recorder's chunk buffers came from the heap and left it
/// fragmented: the visualiser grew from 80 to 107 MiB over a four-hour
/// route at a live heap of 34 MiB; with these, 64 to 67 MiB.
pub const MALLOC_TUNING: [(&str, &str); 2] =
    [("MALLOC_MMAP_THRESHOLD_", "65536"), ("MALLOC_TRIM_THRESHOLD_", "131072")];

/// How long a stage waits for a full subscriber in a run that is not real
/// time ([`runtime::MAX_BLOCK_ENV`]), ms.
pub const OFFLINE_MAX_BLOCK_MS: u64 = 30_000;

fn spawn(
    exe: &Path,
    name: ServiceName,
    files: &Files,
    log: &ServiceLog,
    env: &[(&str, String)],
) -> crate::Result<Running> {
    let mut command = Command::new(exe);
    for (var, value) in env {
        if std::env::var_os(var).is_none() {
            command.env(var, value);
        }
    }
    let mut child = command
        .args(["service", name.as_str(), "--config"])
        .env(runtime::parent::LAUNCHER_PID_ENV, std::process::id().to_string())
        .arg(files.config(name))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| Error::Spawn { service: name.as_str(), source })?;
    if let Some(out) = child.stdout.take() {
        log.copy_from(out);
    }
    if let Some(err) = child.stderr.take() {
        log.copy_from(err);
    }
    tracing::info!(service = name.as_str(), pid = child.id(), "started");
    Ok(Running { name, child, status: None })
}

/// `OUT/pids.json`: each running service's process id (for operators and tests).
fn write_pids(files: &Files, running: &[Running]) -> crate::Result<()> {
    let pids: BTreeMap<&str, u32> = running.iter().map(|r| (r.name.as_str(), r.child.id())).collect();
    let path = files.out.join("pids.json");
    let bytes = serde_json::to_vec_pretty(&pids).map_err(|source| Error::Json { what: "the pids".into(), source })?;
    Ok(std::fs::write(&path, bytes).map_err(formats::IoError::at("writing", &path))?)
}

fn terminate(running: &[Running]) {
    for r in running.iter().filter(|r| r.status.is_none()) {
        // SIGTERM: the service sends its end of stream and writes its report.
        runtime::parent::send_terminate(r.child.id());
    }
}

/// The CPU latency limit, if asked for and granted, and what the summary says of it.
pub fn hold_cpu_latency(wanted: bool) -> (Option<runtime::CpuLatencyLimit>, String) {
    if !wanted {
        return (None, "off".into());
    }
    match runtime::CpuLatencyLimit::hold(0) {
        Ok(limit) => {
            tracing::info!(
                device = runtime::cpu_latency::DEVICE,
                "holding a 0 us CPU latency limit while the pipeline runs"
            );
            (Some(limit), format!("0 us, held ({})", runtime::cpu_latency::DEVICE))
        }
        Err(e) => {
            // Not fatal: the pipeline works without it, its stages only wake more slowly from idle.
            tracing::warn!(error = %e, "could not hold the CPU latency limit: idle CPUs halt and wake-ups are slower");
            (None, format!("not held: {e}"))
        }
    }
}

/// Start every service, wait for the pipeline to finish, summarise.
pub fn run(plan: &RunPlan) -> crate::Result<Outcome> {
    let files = Files { out: plan.out.clone() };
    if let SourceConfig::Log { path } = &plan.pipeline.ingest.source
        && same_file(path, &files.events())
    {
        return Err(Error::Usage(format!(
            "--replay {} is this run's own event log: --out {} would overwrite the recording it replays; give another --out",
            path.display(),
            plan.out.display()
        )));
    }
    for dir in ["config", "reports", "logs"] {
        std::fs::create_dir_all(plan.out.join(dir)).map_err(formats::IoError::at("creating", &plan.out))?;
    }
    // What an earlier run left would be mistaken for this run's: the files a
    // run writes are removed, nothing else in OUT.
    let pids = files.out.join("pids.json");
    let mut stale = vec![files.wzdx(), files.latency(), files.map(), files.summary(), pids, files.ranges()];
    stale.push(files.mapper_journal());
    stale.push(mapper_service::snapshot::path_for(&files.mapper_journal()));
    if plan.event_log {
        runtime::rotate::remove_segments(&files.events());
    }
    for name in ServiceName::value_variants() {
        stale.extend([files.config(*name), files.report(*name)]);
        runtime::rotate::remove_segments(&files.log(*name));
    }
    // And the closed segments of the recording and the logs.
    runtime::rotate::remove_segments(&files.rrd());
    for path in stale {
        let _ = std::fs::remove_file(path);
    }
    let p = wire(plan, &files)?;
    write_config(&files.config(ServiceName::Ingest), &p.ingest)?;
    write_config(&files.config(ServiceName::Binner), &p.binner)?;
    write_config(&files.config(ServiceName::Denoiser), &p.denoiser)?;
    write_config(&files.config(ServiceName::Mapper), &p.mapper)?;
    if plan.visualiser {
        write_config(&files.config(ServiceName::Visualiser), &p.visualiser)?;
    }
    if plan.fleet_bridge {
        write_config(&files.config(ServiceName::FleetBridge), &p.fleet_bridge)?;
    }

    // The launcher's own node: it catches SIGINT/SIGTERM, which are passed on.
    let rt = runtime::Runtime::new_named(&plan.instance, "launcher", Stage::Ingest)?;
    let (_cpu_latency, cpu_latency_note) = hold_cpu_latency(plan.limit_cpu_latency);
    // A finite source's time budget, before anything starts: a budget that
    // is no duration (a speed of 1e-300) must not panic with services running.
    let paced = |drive_s: f64| {
        Duration::try_from_secs_f64(drive_s / p.ingest.speed * 1.5 + 300.0).map_err(|e| {
            Error::Usage(format!("a drive of {drive_s} s at --speed {} has no time budget: {e}", p.ingest.speed))
        })
    };
    let simulated_s = crate::sources::drive_s(&p.ingest.source)?;
    let budget = match (&p.ingest.source, simulated_s) {
        (_, Some(drive_s)) if p.ingest.speed > 0.0 => Some(paced(drive_s)?),
        (SourceConfig::Serial(_), _) => None,
        _ => Some(Duration::from_secs(3600)),
    };
    let exe =
        std::env::current_exe().map_err(|source| Error::Os { what: "locating the conemap executable", source })?;
    let start = Instant::now();
    let mut order = vec![ServiceName::Mapper, ServiceName::Denoiser, ServiceName::Binner, ServiceName::Ingest];
    if plan.visualiser {
        order.insert(0, ServiceName::Visualiser);
    }
    if plan.fleet_bridge {
        order.insert(0, ServiceName::FleetBridge);
    }
    let mut logs = BTreeMap::new();
    for name in &order {
        logs.insert(*name, ServiceLog::open(&files.log(*name))?);
    }
    let mut env: Vec<(&str, String)> = MALLOC_TUNING.iter().map(|(var, value)| (*var, value.to_string())).collect();
    // Not real time: nothing is lost to a stage that is slow for a while
    // (a model loading, a file rotating), with or without the recording.
    if !p.ingest.real_time() {
        env.push((runtime::MAX_BLOCK_ENV, OFFLINE_MAX_BLOCK_MS.to_string()));
        // Nothing is late either: no polling for the next sample, the CPU goes to the backlog.
        env.push((runtime::pace::SPIN_SHARE_ENV, "0".to_string()));
    }
    let mut running = Vec::new();
    for name in order {
        running.push(spawn(&exe, name, &files, &logs[&name], &env)?);
    }
    write_pids(&files, &running)?;
    let mut problems = Vec::new();
    let mut restarts: BTreeMap<String, u32> = BTreeMap::new();
    let mut stopping_since: Option<Instant> = None;
    while running.iter().any(|r| r.status.is_none()) {
        let mut respawned = false;
        for r in running.iter_mut().filter(|r| r.status.is_none()) {
            if let Ok(Some(status)) = r.child.try_wait() {
                // Killed outright (SIGKILL, the OOM killer): start it again; it rejoins the running pipeline.
                let n = restarts.entry(r.name.as_str().to_string()).or_default();
                if stopping_since.is_none() && status.signal() == Some(9) && *n < MAX_RESTARTS {
                    *n += 1;
                    tracing::warn!(service = r.name.as_str(), "killed: restarting it");
                    *r = spawn(&exe, r.name, &files, &logs[&r.name], &env)?;
                    respawned = true;
                    continue;
                }
                r.status = Some(status);
                problems.extend(Failure::of_exit(r.name.as_str(), status, files.log(r.name)));
            }
        }
        if respawned {
            write_pids(&files, &running)?;
        }
        let failed = running.iter().any(|r| r.status.is_some_and(|s| !s.success()));
        let timed_out = budget.is_some_and(|b| start.elapsed() > b);
        if stopping_since.is_none() && (failed || timed_out || rt.shutdown_requested()) {
            if timed_out {
                problems.push(Failure::OverBudget { budget_s: budget.unwrap_or_default().as_secs_f64() });
            }
            stopping_since = Some(Instant::now());
            terminate(&running);
        }
        // A service that does not stop on SIGTERM is killed: the launcher never waits forever.
        if stopping_since.is_some_and(|t| t.elapsed() > STOP_GRACE) {
            for r in running.iter_mut().filter(|r| r.status.is_none()) {
                if r.child.try_wait().ok().flatten().is_none() {
                    problems.push(Failure::Unresponsive {
                        service: r.name.as_str().to_string(),
                        grace_s: STOP_GRACE.as_secs_f64(),
                    });
                    let _ = r.child.kill();
                }
                r.status = r.child.wait().ok();
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let wall_s = start.elapsed().as_secs_f64();
    restarts.retain(|_, n| *n > 0);
    for (name, log) in &logs {
        let failed = log.failed.load(Ordering::Relaxed);
        if failed > 0 {
            problems.push(Failure::LogLost {
                service: name.as_str().to_string(),
                lines: failed,
                log: files.log(*name),
            });
        }
    }
    if rt.shutdown_requested() && !matches!(p.ingest.source, SourceConfig::Serial(_)) {
        problems.push(Failure::Interrupted);
    }
    let mut summary = Summary::gather(&files, &p, wall_s, restarts, cpu_latency_note)?;
    problems.extend(summary.problems());
    // A run that failed, ran past its budget or was cut short is not complete,
    // whatever its services counted.
    if !problems.is_empty() {
        summary.status = "incomplete".to_string();
        summary.incomplete.extend(problems.iter().map(ToString::to_string));
        summary.failures = problems;
    }
    summary.write(&files.summary())?;
    Ok(Outcome { summary })
}
