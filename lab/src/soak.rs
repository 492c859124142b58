//! `conemap-lab soak`: the pipeline run for hours of wall time on the built-in
//! simulator (made as it plays, so a drive of days costs no memory), with
//! every service's resident memory, open files and CPU time, and the size
//! of every output, sampled from outside the processes as it goes.
//!
//! The samples are appended to `WORK/samples.jsonl` as they are taken, one
//! JSON object per line, so a soak cut short still leaves what it measured
//! (`--report-only` writes the report from them). The report
//! (`reports/soak.md`, the JSON and a PNG beside it) says, per service, how
//! much its memory grew over the last part of the run (the bar:
//! under 5 % over the last three of four hours), how many files it held
//! open, and how each output grew; the command fails when memory grew past
//! the bar or the run did not end complete.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

/// The arguments of `conemap-lab soak`.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    /// Hours of wall time.
    #[arg(long, default_value_t = 4.0)]
    pub hours: f64,
    /// Replay speed: the drive is `hours x speed` hours long.
    #[arg(long, default_value_t = 10.0)]
    pub speed: f64,
    /// Seed of the simulated drive.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seconds between samples.
    #[arg(long, default_value_t = 30.0)]
    pub every_s: f64,
    /// The closing share of the run over which memory must stay flat (the
    /// last three hours of four: 0.75).
    #[arg(long, default_value_t = 0.75)]
    pub flat_share: f64,
    /// Most growth of a service's resident memory over that share, percent.
    #[arg(long, default_value_t = 5.0)]
    pub max_growth_pct: f64,
    /// Where the run and its samples go.
    #[arg(long, default_value = "out/soak")]
    pub work: PathBuf,
    /// The report (Markdown; the JSON and the PNG beside it).
    #[arg(long, default_value = "reports/soak.md")]
    pub report: PathBuf,
    /// Write the report from the samples already in `--work` (a soak that
    /// was cut short), without running.
    #[arg(long)]
    pub report_only: bool,
}

/// One process at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProcessSample {
    /// Its process id (a restarted service has a new one).
    pub pid: i32,
    /// Resident memory, KiB.
    pub rss_kib: u64,
    /// Open file descriptors.
    pub fds: u64,
    /// User and system CPU time so far, seconds.
    pub cpu_s: f64,
}

/// Everything measured at one moment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Seconds since the run started.
    pub t_s: f64,
    /// The launcher and each service, by name.
    pub processes: BTreeMap<String, ProcessSample>,
    /// Bytes on disk of each kind of output (see [`output_kind`]), and `total`.
    pub outputs: BTreeMap<String, u64>,
}

/// One process's row of the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessRow {
    /// Service name, or `launcher`.
    pub process: String,
    /// Samples that saw it.
    pub samples: usize,
    /// Resident memory at its first sample, KiB.
    pub rss_first_kib: u64,
    /// Median resident memory over the first tenth of the flat window, KiB.
    pub rss_window_start_kib: u64,
    /// Median resident memory over the last tenth of the run, KiB.
    pub rss_end_kib: u64,
    /// Growth from the window's start to the end, percent.
    pub growth_pct: f64,
    /// Most resident memory seen in the window, KiB.
    pub rss_window_max_kib: u64,
    /// Fewest and most open descriptors seen.
    pub fds: [u64; 2],
    /// CPU time at the last sample, seconds.
    pub cpu_s: f64,
    /// Different process ids seen (1 unless it was restarted).
    pub pids: usize,
    /// Growth within the bar.
    pub flat: bool,
}

/// One kind of output's row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputRow {
    /// Kind (see [`output_kind`]).
    pub kind: String,
    /// Bytes at the last sample.
    pub bytes_end: u64,
    /// Most bytes seen.
    pub bytes_max: u64,
    /// Growth over the flat window, bytes per hour of wall time.
    pub window_bytes_per_hour: f64,
}

/// What the soak measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoakReport {
    /// The command that produced it.
    pub command: String,
    /// Wall hours asked for, and the speed.
    pub hours: f64,
    /// Replay speed.
    pub speed: f64,
    /// Wall seconds from the first sample to the last.
    pub sampled_s: f64,
    /// Samples taken.
    pub samples: usize,
    /// Seconds at which the flat window starts.
    pub window_start_s: f64,
    /// The bar, percent.
    pub max_growth_pct: f64,
    /// The run's exit code (`None`: killed at its deadline, or not ended
    /// when the samples were read).
    pub exit_code: Option<i32>,
    /// `summary.json`'s status, bins and what it lists as incomplete.
    pub status: Option<String>,
    /// Bins the mapper took.
    pub bins: Option<u64>,
    /// What the summary lists as lost, refused or not recorded.
    pub incomplete: Vec<String>,
    /// Per process.
    pub processes: Vec<ProcessRow>,
    /// Per kind of output.
    pub outputs: Vec<OutputRow>,
}

impl SoakReport {
    /// Whether the soak held: the run ended complete and no process grew past the bar.
    pub fn held(&self) -> bool {
        self.exit_code == Some(0) && self.processes.iter().all(|p| p.flat)
    }
}

/// The kind of output a file in the run's directory is, by its name: the
/// recorded events (every segment), the recording, the service logs, the
/// mapper's journal, or `other`.
pub fn output_kind(relative: &Path) -> &'static str {
    let name = relative.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let first = relative.components().next().and_then(|c| c.as_os_str().to_str()).unwrap_or("");
    if first == "logs" {
        "logs"
    } else if first == "state" {
        "mapper journal"
    } else if name.starts_with("events") && name.ends_with(".log") {
        "events.log"
    } else if name.starts_with("run") && name.ends_with(".rrd") {
        "run.rrd"
    } else {
        "other"
    }
}

/// Bytes under `dir` by kind, and `total`.
fn output_sizes(dir: &Path) -> BTreeMap<String, u64> {
    let mut sizes = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            let Ok(meta) = entry.metadata() else { continue };
            if meta.is_dir() {
                stack.push(path);
            } else if let Ok(relative) = path.strip_prefix(dir) {
                *sizes.entry(output_kind(relative).to_string()).or_insert(0) += meta.len();
                *sizes.entry("total".to_string()).or_insert(0) += meta.len();
            }
        }
    }
    sizes
}

/// Resident memory, open descriptors and CPU time of `pid` (`None` once it is gone).
fn sample_process(pid: i32) -> Option<ProcessSample> {
    let proc_dir = PathBuf::from(format!("/proc/{pid}"));
    let status = std::fs::read_to_string(proc_dir.join("status")).ok()?;
    let rss_kib = runtime::vm_rss_kib(&status);
    let fds = std::fs::read_dir(proc_dir.join("fd")).map(|d| d.count() as u64).unwrap_or(0);
    let stat = std::fs::read_to_string(proc_dir.join("stat")).ok()?;
    // Fields after the command's closing parenthesis: utime and stime are the 12th and 13th.
    let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
    // In USER_HZ, which Linux fixes at 100 for what it reports to user space.
    let cpu_s = (ticks(11) + ticks(12)) as f64 / 100.0;
    Some(ProcessSample { pid, rss_kib, fds, cpu_s })
}

/// The services' process ids as the launcher last wrote them.
fn service_pids(run_dir: &Path) -> BTreeMap<String, i32> {
    std::fs::read(run_dir.join("pids.json"))
        .ok()
        .and_then(|bytes| serde_json::from_slice(&bytes).ok())
        .unwrap_or_default()
}

fn samples_path(args: &SoakArgs) -> PathBuf {
    args.work.join("samples.jsonl")
}

fn run_dir(args: &SoakArgs) -> PathBuf {
    args.work.join("run")
}

fn check(args: &SoakArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.hours.is_finite() && (0.001..=48.0).contains(&args.hours),
        "--hours {}: give wall hours from 0.001 to 48",
        args.hours
    );
    anyhow::ensure!(
        args.speed.is_finite() && (0.1..=1000.0).contains(&args.speed),
        "--speed {}: give a replay speed from 0.1 to 1000",
        args.speed
    );
    anyhow::ensure!(
        args.every_s.is_finite() && (0.1..=3600.0).contains(&args.every_s),
        "--every-s {}: give seconds from 0.1 to 3600",
        args.every_s
    );
    anyhow::ensure!(
        args.flat_share.is_finite() && args.flat_share > 0.0 && args.flat_share <= 1.0,
        "--flat-share {}: give a share of the run above 0, at most 1",
        args.flat_share
    );
    anyhow::ensure!(
        args.max_growth_pct.is_finite() && args.max_growth_pct >= 0.0,
        "--max-growth-pct {}: give a percentage",
        args.max_growth_pct
    );
    Ok(())
}

/// Run the soak (or, with `--report-only`, read one), write the report and
/// return it; fails, after writing it, when the soak did not hold.
pub fn run(args: &SoakArgs) -> anyhow::Result<SoakReport> {
    check(args)?;
    let exit_code = if args.report_only { read_exit_code(args) } else { soak(args)? };
    let samples = read_samples(&samples_path(args))?;
    let report = analyse(args, &samples, exit_code);
    write_report(args, &report, &samples)?;
    if !report.held() {
        let grown: Vec<String> = report
            .processes
            .iter()
            .filter(|p| !p.flat)
            .map(|p| format!("{} +{:.1} %", p.process, p.growth_pct))
            .collect();
        bail!(
            "the soak did not hold: run exit {:?} ({}), memory grown past {} %: [{}] (report {})",
            report.exit_code,
            report.status.as_deref().unwrap_or("no summary"),
            args.max_growth_pct,
            grown.join(", "),
            args.report.display()
        );
    }
    Ok(report)
}

fn read_exit_code(args: &SoakArgs) -> Option<i32> {
    std::fs::read_to_string(args.work.join("exit_code")).ok().and_then(|s| s.trim().parse().ok())
}

/// Start the run, sample it until it ends (or its deadline passes), and
/// return its exit code.
fn soak(args: &SoakArgs) -> anyhow::Result<Option<i32>> {
    let run_dir = run_dir(args);
    let _ = std::fs::remove_dir_all(&args.work);
    std::fs::create_dir_all(&args.work).with_context(|| format!("creating {}", args.work.display()))?;
    let wall_s = args.hours * 3600.0;
    let duration_s = wall_s * args.speed;
    let log = std::fs::File::create(args.work.join("launcher.log"))?;
    let instance = format!("soak-{}", std::process::id());
    let exe = std::env::current_exe().context("locating the conemap executable")?;
    let mut child = Command::new(exe)
        .args(["run", "--sim", "field", "--seed", &args.seed.to_string()])
        .args(["--duration-s", &duration_s.to_string(), "--speed", &args.speed.to_string()])
        // A vehicle's day sped up: its recording an observer, as in real time.
        .args(["--recording", "observer"])
        .args(["--no-cpu-latency-limit", "--instance", &instance, "--out"])
        .arg(&run_dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("starting conemap run")?;
    let launcher = child.id() as i32;
    let path = samples_path(args);
    let mut out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let progress = indicatif::ProgressBar::new(wall_s.ceil() as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template("soak {elapsed_precise} [{bar:40}] {pos}/{len} s {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let deadline = Duration::from_secs_f64(wall_s * 1.25 + 180.0);
    let every = Duration::from_secs_f64(args.every_s);
    let mut next = started;
    let exit_code = loop {
        if let Some(status) = child.try_wait()? {
            break status.code();
        }
        if started.elapsed() > deadline {
            tracing::error!("the run is past its deadline: killed");
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        if Instant::now() >= next {
            // A sample late (a busy machine) moves the next one on, no burst to catch up.
            let now = Instant::now();
            next = if next + every < now { now + every } else { next + every };
            let mut processes = BTreeMap::new();
            if let Some(p) = sample_process(launcher) {
                processes.insert("launcher".to_string(), p);
            }
            for (name, pid) in service_pids(&run_dir) {
                if let Some(p) = sample_process(pid) {
                    processes.insert(name, p);
                }
            }
            let sample = Sample { t_s: started.elapsed().as_secs_f64(), processes, outputs: output_sizes(&run_dir) };
            let rss: u64 = sample.processes.values().map(|p| p.rss_kib).sum();
            progress.set_position(sample.t_s as u64);
            progress.set_message(format!(
                "RSS {} MiB, outputs {} MiB",
                rss / 1024,
                sample.outputs.get("total").copied().unwrap_or(0) >> 20
            ));
            writeln!(out, "{}", serde_json::to_string(&sample)?)
                .with_context(|| format!("writing {}", path.display()))?;
            out.flush()?;
        }
        std::thread::sleep(Duration::from_millis(200).min(every));
    };
    progress.finish_and_clear();
    let code = exit_code.map_or_else(|| "killed".to_string(), |c| c.to_string());
    std::fs::write(args.work.join("exit_code"), format!("{code}\n"))?;
    Ok(exit_code)
}

fn read_samples(path: &Path) -> anyhow::Result<Vec<Sample>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut samples = Vec::new();
    for (i, line) in text.lines().enumerate() {
        match serde_json::from_str(line) {
            Ok(s) => samples.push(s),
            // A soak cut short may end in half a line; anything else is an error.
            Err(_) if i + 1 == text.lines().count() => {
                tracing::warn!(line = i + 1, "the last sample is cut short: skipped")
            }
            Err(e) => bail!("{} line {}: {e}", path.display(), i + 1),
        }
    }
    anyhow::ensure!(!samples.is_empty(), "{}: no samples", path.display());
    Ok(samples)
}

/// The nearest-rank median ([`formats::stats::percentile_sorted`]), 0 for none.
fn median(values: &mut [u64]) -> u64 {
    values.sort_unstable();
    formats::stats::percentile_sorted(values, 0.5).unwrap_or(0)
}

/// The report from the samples: the flat window is the run's closing
/// `flat_share`; its start and end are the medians over its first and last
/// tenths (a single sample is one allocation's noise).
pub fn analyse(args: &SoakArgs, samples: &[Sample], exit_code: Option<i32>) -> SoakReport {
    let (first_t, last_t) = (samples.first().map_or(0.0, |s| s.t_s), samples.last().map_or(0.0, |s| s.t_s));
    let span = last_t - first_t;
    let window_start_s = last_t - span * args.flat_share;
    let tenth = (span * args.flat_share / 10.0).max(args.every_s * 1.5);
    let names: std::collections::BTreeSet<&String> = samples.iter().flat_map(|s| s.processes.keys()).collect();
    let processes = names
        .into_iter()
        .map(|name| {
            let seen: Vec<(f64, ProcessSample)> =
                samples.iter().filter_map(|s| s.processes.get(name).map(|p| (s.t_s, *p))).collect();
            let rss_in = |from: f64, to: f64| {
                let mut v: Vec<u64> =
                    seen.iter().filter(|(t, _)| *t >= from && *t <= to).map(|(_, p)| p.rss_kib).collect();
                median(&mut v)
            };
            let start = rss_in(window_start_s, window_start_s + tenth);
            let end = rss_in(last_t - tenth, last_t);
            let growth_pct = if start > 0 { (end as f64 - start as f64) / start as f64 * 100.0 } else { 0.0 };
            let window_max = seen.iter().filter(|(t, _)| *t >= window_start_s).map(|(_, p)| p.rss_kib).max();
            let pids: std::collections::BTreeSet<i32> = seen.iter().map(|(_, p)| p.pid).collect();
            ProcessRow {
                process: name.clone(),
                samples: seen.len(),
                rss_first_kib: seen.first().map_or(0, |(_, p)| p.rss_kib),
                rss_window_start_kib: start,
                rss_end_kib: end,
                growth_pct,
                rss_window_max_kib: window_max.unwrap_or(0),
                fds: [
                    seen.iter().map(|(_, p)| p.fds).min().unwrap_or(0),
                    seen.iter().map(|(_, p)| p.fds).max().unwrap_or(0),
                ],
                cpu_s: seen.last().map_or(0.0, |(_, p)| p.cpu_s),
                pids: pids.len(),
                flat: growth_pct < args.max_growth_pct,
            }
        })
        .collect();
    let kinds: std::collections::BTreeSet<&String> = samples.iter().flat_map(|s| s.outputs.keys()).collect();
    let hours = span * args.flat_share / 3600.0;
    let outputs = kinds
        .into_iter()
        .map(|kind| {
            let at = |s: &Sample| s.outputs.get(kind).copied().unwrap_or(0);
            let in_window = samples.iter().find(|s| s.t_s >= window_start_s).map_or(0, at);
            let end = samples.last().map_or(0, at);
            OutputRow {
                kind: kind.clone(),
                bytes_end: end,
                bytes_max: samples.iter().map(at).max().unwrap_or(0),
                window_bytes_per_hour: if hours > 0.0 { (end as f64 - in_window as f64) / hours } else { 0.0 },
            }
        })
        .collect();
    let summary = conemap::summary::Summary::read(&run_dir(args).join("summary.json")).ok();
    let incomplete = summary.as_ref().map(|s| s.incomplete.clone()).unwrap_or_default();
    SoakReport {
        command: command_line(args),
        hours: args.hours,
        speed: args.speed,
        sampled_s: span,
        samples: samples.len(),
        window_start_s,
        max_growth_pct: args.max_growth_pct,
        exit_code,
        status: summary.as_ref().map(|s| s.status.clone()),
        bins: summary.as_ref().map(|s| s.bins),
        incomplete,
        processes,
        outputs,
    }
}

fn command_line(args: &SoakArgs) -> String {
    let mut c = format!(
        "conemap-lab soak --hours {} --speed {} --seed {} --every-s {} --flat-share {} --max-growth-pct {} --work {} --report {}",
        args.hours,
        args.speed,
        args.seed,
        args.every_s,
        args.flat_share,
        args.max_growth_pct,
        args.work.display(),
        args.report.display()
    );
    if args.report_only {
        c.push_str(" --report-only");
    }
    c
}

fn mib(kib: u64) -> String {
    format!("{:.1}", kib as f64 / 1024.0)
}

/// The Markdown report.
pub fn render(report: &SoakReport, plot: Option<&str>) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Soak\n");
    let _ = writeln!(md, "Written by `{}`; do not edit by hand.\n", report.command);
    let _ = writeln!(
        md,
        "The built-in field drive at {}x for {:.2} h of wall time ({:.1} h of driving), every service its own process, the visualiser recording. Sampled from outside the processes every few seconds: {} samples over {:.2} h. Memory must stay flat over the run's last {:.2} h (from {:.0} s): the median resident memory over the window's last tenth at most {} % above its first tenth's.\n",
        report.speed,
        report.hours,
        report.hours * report.speed,
        report.samples,
        report.sampled_s / 3600.0,
        (report.sampled_s - report.window_start_s.max(0.0)).max(0.0) / 3600.0,
        report.window_start_s,
        report.max_growth_pct
    );
    let exit =
        report.exit_code.map_or_else(|| "none (killed at its deadline, or cut short)".to_string(), |c| c.to_string());
    let _ = writeln!(
        md,
        "**The run**: exit {exit}, status {}, {} bins mapped.{}\n",
        report.status.as_deref().unwrap_or("(no summary)"),
        report.bins.map_or_else(|| "?".to_string(), |b| b.to_string()),
        if report.incomplete.is_empty() {
            String::new()
        } else {
            format!(" Incomplete: {}.", report.incomplete.join("; "))
        }
    );
    let _ = writeln!(md, "**Verdict**: {}\n", if report.held() { "held" } else { "did not hold" });
    let _ = writeln!(
        md,
        "| process | samples | RSS first (MiB) | window start (MiB) | end (MiB) | growth | window max (MiB) | open files | CPU (s) | pids | flat |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    for p in &report.processes {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:+.2} % | {} | {}-{} | {:.0} | {} | {} |",
            p.process,
            p.samples,
            mib(p.rss_first_kib),
            mib(p.rss_window_start_kib),
            mib(p.rss_end_kib),
            p.growth_pct,
            mib(p.rss_window_max_kib),
            p.fds[0],
            p.fds[1],
            p.cpu_s,
            p.pids,
            if p.flat { "yes" } else { "**no**" }
        );
    }
    let _ = writeln!(md, "\n| output | at the end (MiB) | most (MiB) | growth in the window (MiB/h) |");
    let _ = writeln!(md, "|---|---|---|---|");
    for o in &report.outputs {
        let _ = writeln!(
            md,
            "| {} | {:.1} | {:.1} | {:.1} |",
            o.kind,
            o.bytes_end as f64 / 1048576.0,
            o.bytes_max as f64 / 1048576.0,
            o.window_bytes_per_hour / 1048576.0
        );
    }
    if let Some(plot) = plot {
        let _ = writeln!(md, "\n![resident memory per process against wall time]({plot})");
    }
    md
}

fn write_report(args: &SoakArgs, report: &SoakReport, samples: &[Sample]) -> anyhow::Result<()> {
    if let Some(dir) = args.report.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let png = args.report.with_extension("png");
    let plot = match plot_rss(&png, samples) {
        Ok(()) => png.file_name().and_then(|n| n.to_str()).map(String::from),
        Err(e) => {
            tracing::warn!("no plot: {e:#}");
            None
        }
    };
    std::fs::write(&args.report, render(report, plot.as_deref()))
        .with_context(|| format!("writing {}", args.report.display()))?;
    let json = args.report.with_extension("json");
    std::fs::write(&json, serde_json::to_vec_pretty(report)?).with_context(|| format!("writing {}", json.display()))?;
    Ok(())
}

/// Resident memory of each process against wall time.
fn plot_rss(path: &Path, samples: &[Sample]) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let names: std::collections::BTreeSet<&String> = samples.iter().flat_map(|s| s.processes.keys()).collect();
    let t_max = samples.last().map_or(1.0, |s| s.t_s / 3600.0).max(1e-3);
    let rss_max =
        samples.iter().flat_map(|s| s.processes.values().map(|p| p.rss_kib as f64 / 1024.0)).fold(1.0, f64::max) * 1.1;
    let root = BitMapBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Resident memory per process", ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, 0.0..rss_max)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart.configure_mesh().x_desc("wall time (h)").y_desc("RSS (MiB)").draw().map_err(|e| anyhow::anyhow!("{e}"))?;
    for (i, name) in names.into_iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let points: Vec<(f64, f64)> = samples
            .iter()
            .filter_map(|s| s.processes.get(name).map(|p| (s.t_s / 3600.0, p.rss_kib as f64 / 1024.0)))
            .collect();
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> SoakArgs {
        SoakArgs {
            hours: 1.0,
            speed: 10.0,
            seed: 1,
            every_s: 60.0,
            flat_share: 0.75,
            max_growth_pct: 5.0,
            work: PathBuf::from("/nonexistent/soak"),
            report: PathBuf::from("/nonexistent/soak.md"),
            report_only: true,
        }
    }

    fn sample(t_s: f64, rss_kib: u64) -> Sample {
        let p = ProcessSample { pid: 7, rss_kib, fds: 9, cpu_s: t_s / 10.0 };
        Sample {
            t_s,
            processes: BTreeMap::from([("mapper".to_string(), p)]),
            outputs: BTreeMap::from([("total".to_string(), (t_s as u64) * 1000)]),
        }
    }

    #[test]
    fn growth_is_measured_over_the_closing_window_only() {
        // Warm-up from 10 to 100 MiB in the first quarter, flat after.
        let flat: Vec<Sample> =
            (0..=60).map(|m| sample(m as f64 * 60.0, if m < 15 { 10_240 + m * 6_000 } else { 102_400 })).collect();
        let r = analyse(&args(), &flat, Some(0));
        assert_eq!(r.processes.len(), 1);
        assert!(r.processes[0].growth_pct.abs() < 1e-9, "{:?}", r.processes[0]);
        assert!(r.held());
        // A leak of 10 % over the window fails it.
        let leak: Vec<Sample> = (0..=60).map(|m| sample(m as f64 * 60.0, 100_000 + m * 250)).collect();
        let r = analyse(&args(), &leak, Some(0));
        assert!(r.processes[0].growth_pct > 5.0, "{:?}", r.processes[0]);
        assert!(!r.held());
        // A run that did not end complete does not hold either.
        assert!(!analyse(&args(), &flat, Some(3)).held());
    }

    #[test]
    fn outputs_are_told_apart_by_name() {
        assert_eq!(output_kind(Path::new("events.3.log")), "events.log");
        assert_eq!(output_kind(Path::new("run.1.rrd")), "run.rrd");
        assert_eq!(output_kind(Path::new("logs/mapper.log")), "logs");
        assert_eq!(output_kind(Path::new("state/mapper.journal")), "mapper journal");
        assert_eq!(output_kind(Path::new("summary.json")), "other");
    }

    #[test]
    fn a_process_is_sampled_from_proc() {
        let me = sample_process(std::process::id() as i32).expect("this process");
        assert!(me.rss_kib > 100 && me.fds >= 3, "{me:?}");
    }
}
