//! `conemap-lab faults`: the reliability table a user reads before trusting the
//! pipeline. Every fault is injected into real runs (real processes, real
//! signals, real files), each run is compared with the same drive run
//! without the fault, and the table says, per fault, how often the run
//! ended complete, ended incomplete with its losses counted, failed with a
//! named error, hung, or lied (exit 0 with the map off or bins missing).
//!
//! Faults: SIGKILL of each service at a random moment (the launcher starts
//! it again), SIGSTOP/SIGCONT of each service, a replayed log with a clock
//! jump, a 10 s GNSS outage, a UWB module reboot, more anchors than slots,
//! hostile bytes; an output directory that cannot be written, and a full
//! disk (a 256 KiB tmpfs, where the machine lets us mount one).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use formats::LocalFrame;
use formats::eventlog::{self, Event};
use mapper::map_file::MapFile;
use rand::{Rng as _, RngExt as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use conemap::cli::EXIT_INCOMPLETE;
use conemap::failure::{Failure, PANIC_EXIT_CODE};

mod devices;

/// The arguments of `conemap-lab faults`.
#[derive(Debug, Clone, clap::Args)]
pub struct FaultsArgs {
    /// Kills of each service (SIGKILL at a random moment).
    #[arg(long, default_value_t = 20)]
    pub kills: usize,
    /// Stops of each service (SIGSTOP, then SIGCONT 0.2 to 2 s later).
    #[arg(long, default_value_t = 5)]
    pub stops: usize,
    /// Unplugs of each device (the drive sent over ptys in real time, one
    /// unplugged 1 to 3 s, then plugged back in).
    #[arg(long, default_value_t = 3)]
    pub unplugs: usize,
    /// Seed of the drive and of every random moment.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seconds of the simulated field drive.
    #[arg(long, default_value_t = 40.0)]
    pub duration_s: f64,
    /// Replay speed.
    #[arg(long, default_value_t = 8.0)]
    pub speed: f64,
    /// How far a cone may be from the uninterrupted run's to count as the
    /// same map, metres.
    #[arg(long, default_value_t = 0.05)]
    pub tolerance_m: f64,
    /// Where the runs go (each trial's output, its `trial.json`).
    #[arg(long, default_value = "out/faults")]
    pub work: PathBuf,
    /// The report (Markdown; the JSON beside it).
    #[arg(long, default_value = "reports/reliability.md")]
    pub report: PathBuf,
    /// Only the faults whose name contains one of these (comma-separated).
    #[arg(long)]
    pub only: Option<String>,
    /// Keep the trials already in `--work` (their `trial.json`).
    #[arg(long)]
    pub resume: bool,
}

/// How one trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Exit 0, the map within tolerance of the uninterrupted run's.
    Complete,
    /// Exit 3: something lost, refused or not recorded, and the summary
    /// counts it.
    Incomplete,
    /// Exit 1 with a named error (the fault made the run impossible).
    Failed,
    /// Not ended by the deadline: killed by this harness.
    Hung,
    /// Exit 0 although the map is off or bins are missing.
    Lied,
    /// Died of a signal, or a panic in its output.
    Crashed,
}

/// A trial's verdict from what the run says of itself, by kind: `exit` is
/// the launcher's exit code (`None`: still running at the deadline, killed
/// by this harness; `Some(None)`: a signal ended it), `failures` its
/// summary's, `incomplete` whether the summary counts anything lost, and
/// `same_map` whether the map is within tolerance of the uninterrupted
/// run's. A panic anywhere (the launcher's own exit code, or a service's
/// failure of kind `panicked`) is a crash whatever else the run did.
fn judge(exit: Option<Option<i32>>, failures: &[Failure], incomplete: bool, same_map: bool) -> Verdict {
    let Some(code) = exit else { return Verdict::Hung };
    if code == Some(PANIC_EXIT_CODE) || failures.iter().any(Failure::is_panic) {
        return Verdict::Crashed;
    }
    match code {
        Some(0) if same_map => Verdict::Complete,
        Some(0) => Verdict::Lied,
        Some(c) if c == i32::from(EXIT_INCOMPLETE) && incomplete => Verdict::Incomplete,
        Some(1) => Verdict::Failed,
        _ => Verdict::Crashed,
    }
}

/// One trial's record (`trial.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Trial {
    /// The fault's name.
    pub fault: String,
    /// Which trial of it.
    pub index: usize,
    /// What was done, when.
    pub action: String,
    /// The run's exit code (`None`: a signal ended it).
    pub exit_code: Option<i32>,
    /// The verdict.
    pub verdict: Verdict,
    /// The farthest a cone is from the uninterrupted run's, metres
    /// (`None`: no map, or a cone missing).
    pub max_cone_shift_m: Option<f64>,
    /// Bins mapped (the uninterrupted run: [`Report::reference_bins`]).
    pub bins: u64,
    /// What the summary says was lost, refused or not recorded.
    pub incomplete: Vec<String>,
    /// The first lines of the error, when it failed.
    pub error: Option<String>,
    /// Wall seconds.
    pub wall_s: f64,
}

/// The whole table (`reliability.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    /// The command line that wrote it.
    pub command: String,
    /// Bins of the uninterrupted run.
    pub reference_bins: u64,
    /// Every trial.
    pub trials: Vec<Trial>,
}

const SERVICES: [&str; 5] = ["ingest", "binner", "denoiser", "mapper", "visualiser"];

/// The launcher running one trial.
struct RunningTrial {
    child: Child,
    out: PathBuf,
    started: Instant,
}

fn exe() -> anyhow::Result<PathBuf> {
    std::env::current_exe().context("locating the conemap executable")
}

impl FaultsArgs {
    fn drive_args(&self) -> Vec<String> {
        vec![
            "--sim".into(),
            "field".into(),
            "--seed".into(),
            self.seed.to_string(),
            "--duration-s".into(),
            self.duration_s.to_string(),
        ]
    }

    /// Seconds the drive takes at `--speed`.
    fn drive_wall_s(&self) -> f64 {
        self.duration_s / self.speed
    }

    fn deadline(&self) -> Duration {
        Duration::from_secs_f64(self.drive_wall_s() * 2.0 + 90.0)
    }

    fn start(&self, name: &str, source: &[String], out: &Path) -> anyhow::Result<RunningTrial> {
        let _ = std::fs::remove_dir_all(out);
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let log = std::fs::File::create(out.join("launcher.log"))?;
        let instance: String = format!("flt-{}-{name}", std::process::id())
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '-' })
            .take(60)
            .collect();
        let child = Command::new(exe()?)
            .arg("run")
            .args(source)
            // The vehicle's pipeline sped up: its recording an observer, as in real time.
            .args(["--recording", "observer"])
            .args(["--speed", &self.speed.to_string(), "--no-cpu-latency-limit", "--instance", &instance, "--out"])
            .arg(out)
            .env("RUST_BACKTRACE", "0")
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .context("starting conemap run")?;
        Ok(RunningTrial { child, out: out.to_path_buf(), started: Instant::now() })
    }
}

/// The process id of `service` in a running trial, once the launcher has written it.
fn pid_of(out: &Path, service: &str, within: Duration) -> Option<i32> {
    let until = Instant::now() + within;
    while Instant::now() < until {
        if let Ok(bytes) = std::fs::read(out.join("pids.json"))
            && let Ok(pids) = serde_json::from_slice::<BTreeMap<String, i32>>(&bytes)
            && let Some(pid) = pids.get(service)
        {
            return Some(*pid);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

/// The process id of `service` `at_s` into a trial's drive: looked up once
/// the launcher has written it (the services start after, the drive from
/// then), waited out, and looked up again (a restart may have changed it).
fn pid_at(out: &Path, service: &str, at_s: f64) -> Option<i32> {
    let pid = pid_of(out, service, Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs_f64(at_s));
    pid_of(out, service, Duration::from_secs(1)).or(pid)
}

/// SIGSTOP `pid`, and SIGCONT it `pause_s` later.
fn pause(pid: i32, pause_s: f64) {
    send(pid, rustix::process::Signal::STOP);
    std::thread::sleep(Duration::from_secs_f64(pause_s));
    send(pid, rustix::process::Signal::CONT);
}

fn send(pid: i32, signal: rustix::process::Signal) {
    if let Some(pid) = rustix::process::Pid::from_raw(pid) {
        let _ = rustix::process::kill_process(pid, signal);
    }
}

/// The farthest a cone of `map` is from its place in `reference`, metres;
/// `None` if a localised cone of the reference is missing.
fn max_shift(reference: &MapFile, map: &MapFile) -> Option<f64> {
    let frame = LocalFrame::new(reference.origin_lat_lon_deg[0], reference.origin_lat_lon_deg[1]);
    let mut worst: f64 = 0.0;
    for r in reference.cones.iter().filter(|c| c.status == "localised") {
        let c = map.cones.iter().find(|c| c.anchor_id == r.anchor_id && c.status == "localised")?;
        let a = frame.to_local(r.lat_lon_deg[0], r.lat_lon_deg[1]);
        let b = frame.to_local(c.lat_lon_deg[0], c.lat_lon_deg[1]);
        worst = worst.max(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt());
    }
    Some(worst)
}

fn read_map(out: &Path) -> Option<MapFile> {
    std::fs::read(out.join("map.json")).ok().and_then(|b| serde_json::from_slice(&b).ok())
}

/// Wait for the trial's end (killing it at the deadline) and judge it.
fn finish(
    args: &FaultsArgs,
    mut run: RunningTrial,
    reference: Option<&MapFile>,
    fault: &str,
    index: usize,
    action: String,
) -> anyhow::Result<Trial> {
    let deadline = args.deadline();
    let status = loop {
        if let Some(status) = run.child.try_wait()? {
            break Some(status);
        }
        if run.started.elapsed() > deadline {
            let _ = run.child.kill();
            let _ = run.child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let wall_s = run.started.elapsed().as_secs_f64();
    let launcher_log = std::fs::read_to_string(run.out.join("launcher.log")).unwrap_or_default();
    let summary = conemap::summary::Summary::read(&run.out.join("summary.json")).ok();
    let map = read_map(&run.out);
    let bins = map.as_ref().map_or(0, |m| m.bins);
    let max_cone_shift_m = match (reference, &map) {
        (Some(r), Some(m)) => max_shift(r, m),
        _ => None,
    };
    let exit_code = status.and_then(|s| s.code());
    let same_map = reference.is_none_or(|r| {
        max_cone_shift_m.is_some_and(|d| d <= args.tolerance_m) && map.as_ref().is_some_and(|m| m.bins >= r.bins)
    });
    let (failures, incomplete) = summary.map(|s| (s.failures, s.incomplete)).unwrap_or_default();
    let verdict = judge(status.map(|s| s.code()), &failures, !incomplete.is_empty(), same_map);
    // The launcher's `Error: ...` and its causes.
    let error = (verdict == Verdict::Failed || verdict == Verdict::Crashed).then(|| {
        let from = launcher_log.find("Error: ").map_or(launcher_log.len(), |i| i);
        let lines: Vec<&str> = launcher_log[from..].lines().map(str::trim).filter(|l| !l.is_empty()).take(4).collect();
        lines.join(" | ")
    });
    Ok(Trial {
        fault: fault.to_string(),
        index,
        action,
        exit_code,
        verdict,
        max_cone_shift_m,
        bins,
        incomplete,
        error,
        wall_s,
    })
}

/// A signal fault: `signal` to `service` at a random moment.
fn signal_trial(
    args: &FaultsArgs,
    reference: &MapFile,
    service: &str,
    stop: bool,
    index: usize,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Trial> {
    let fault = format!("{} {service}", if stop { "stop/continue" } else { "kill -9" });
    let out = args.work.join(fault.replace([' ', '/'], "-")).join(index.to_string());
    let run = args.start(&format!("{}{service}{index}", if stop { "s" } else { "k" }), &args.drive_args(), &out)?;
    // Any moment of the drive, from just after start-up to just before its end.
    let at_s = 0.2 + rng.random::<f64>() * (args.drive_wall_s() - 0.4).max(0.1);
    let pid = pid_at(&out, service, at_s);
    let action = match pid {
        None => format!("no {service} pid found"),
        Some(pid) if stop => {
            let pause_s = 0.2 + rng.random::<f64>() * 1.8;
            pause(pid, pause_s);
            format!("SIGSTOP at {at_s:.2} s, SIGCONT {pause_s:.2} s later")
        }
        Some(pid) => {
            send(pid, rustix::process::Signal::KILL);
            format!("SIGKILL at {at_s:.2} s")
        }
    };
    finish(args, run, Some(reference), &fault, index, action)
}

/// The visualiser stopped before the drive ends and continued after it.
const ACROSS_THE_END: &str = "stop visualiser across the end";

/// The reference run's own recording replayed: the same map, to the bit.
const REPLAY: &str = "replay of its recording";

/// [`ACROSS_THE_END`]: SIGSTOP at most a second before the drive's end,
/// SIGCONT 2-4 s later, when every other service has finished.
fn across_the_end_trial(
    args: &FaultsArgs,
    reference: &MapFile,
    index: usize,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Trial> {
    let out = args.work.join(ACROSS_THE_END.replace(' ', "-")).join(index.to_string());
    let run = args.start(&format!("end{index}"), &args.drive_args(), &out)?;
    let at_s = (args.drive_wall_s() - rng.random::<f64>()).max(0.2);
    let action = match pid_at(&out, "visualiser", at_s) {
        None => "no visualiser pid found".to_string(),
        Some(pid) => {
            let pause_s = 2.0 + rng.random::<f64>() * 2.0;
            pause(pid, pause_s);
            format!("SIGSTOP at {at_s:.2} s of a {:.2} s drive, SIGCONT {pause_s:.2} s later", args.drive_wall_s())
        }
    };
    finish(args, run, Some(reference), ACROSS_THE_END, index, action)
}

/// The drive sent by live devices over ptys in real time, `unplug` done on
/// the way; compared with `reference` (the same, nothing unplugged).
fn device_trial(
    args: &FaultsArgs,
    reference: Option<&MapFile>,
    events: &[Event],
    done: Option<devices::DeviceFault>,
    fault: &str,
    index: usize,
) -> anyhow::Result<Trial> {
    let out = device_dir(args, fault, index);
    let dev = out.with_extension("dev");
    let _ = std::fs::remove_dir_all(&dev);
    std::fs::create_dir_all(&dev)?;
    let config = dev.join("pipeline.toml");
    std::fs::write(&config, devices::pipeline_toml(&dev))?;
    let source = vec!["--config".to_string(), config.display().to_string()];
    let run = args.start(&format!("d{}{index}", fault.len()), &source, &out)?;
    let lines = devices::device_lines(events);
    // The devices stay plugged in until the run has ended (on its idle timeout).
    let _plugged = devices::play(&dev, &lines, done, || pid_of(&out, "ingest", Duration::from_millis(1)).is_some())?;
    let action = done.map_or_else(|| "the drive from the devices, in real time".to_string(), |d| d.describe());
    // Only an unplug is judged against the reference's map; what loses
    // nothing is judged by its exit and counts, its shift shown.
    let judged = reference.filter(|_| matches!(done, Some(devices::DeviceFault::Unplug(_))));
    let mut trial = finish(args, run, judged, fault, index, action)?;
    if judged.is_none() {
        trial.max_cone_shift_m = reference.zip(read_map(&out)).and_then(|(r, m)| max_shift(r, &m));
    }
    Ok(trial)
}

fn device_dir(args: &FaultsArgs, fault: &str, index: usize) -> PathBuf {
    args.work.join(fault.replace([' ', '/', '(', ')'], "-")).join(index.to_string())
}

/// The device faults: the drive from live devices as it is (their
/// reference), then each device unplugged `args.unplugs` times.
fn device_trials(args: &FaultsArgs, events: &[Event], rng: &mut ChaCha8Rng) -> anyhow::Result<Vec<Trial>> {
    let reference = device_trial(args, None, events, None, "live devices (reference)", 0)?;
    let Some(reference_map) = read_map(&device_dir(args, "live devices (reference)", 0)) else {
        return Ok(vec![reference]);
    };
    let mut trials = vec![reference];
    let drive_s = args.duration_s;
    for port in [devices::Port::Uwb, devices::Port::Gnss] {
        for index in 0..args.unplugs {
            let at_s = 2.0 + rng.random::<f64>() * (drive_s - 8.0).max(1.0);
            let for_s = 1.0 + rng.random::<f64>() * 2.0;
            let fault = format!("unplug {}", port.name());
            let unplug = devices::DeviceFault::Unplug(devices::Unplug { port, at_s, for_s });
            trials.push(device_trial(args, Some(&reference_map), events, Some(unplug), &fault, index)?);
        }
    }
    let after_s = 1.0 + rng.random::<f64>() * 2.0;
    for (fault, done) in [
        ("receiver chatter", devices::DeviceFault::Chatter),
        ("binary junk between sentences", devices::DeviceFault::BinaryJunk),
        ("GNSS plugged in late", devices::DeviceFault::LatePlug { after_s }),
    ] {
        trials.push(device_trial(args, Some(&reference_map), events, Some(done), fault, 0)?);
    }
    Ok(trials)
}

/// The uninterrupted run's event log, changed by `edit`, replayed.
fn input_trial(
    args: &FaultsArgs,
    reference: &MapFile,
    events: &[Event],
    fault: &str,
    action: &str,
    edit: impl FnOnce(&[Event]) -> String,
) -> anyhow::Result<Trial> {
    let dir = args.work.join(fault.replace([' ', '/', '>'], "-"));
    std::fs::create_dir_all(&dir)?;
    let log = dir.join("input.log");
    std::fs::write(&log, edit(events))?;
    let source = vec!["--replay".to_string(), log.display().to_string()];
    let run = args.start(&format!("i{}", fault.len()), &source, &dir.join("0"))?;
    // A changed input may change the map: judged on being counted, not on the shift.
    let mut trial = finish(args, run, None, fault, 0, action.to_string())?;
    trial.max_cone_shift_m = read_map(&dir.join("0")).and_then(|m| max_shift(reference, &m));
    Ok(trial)
}

fn time_of(e: &Event) -> Option<u64> {
    match e {
        Event::Pose { t_nanos, .. } | Event::Range { t_nanos, .. } => Some(*t_nanos),
        _ => None,
    }
}

fn text(events: impl IntoIterator<Item = String>) -> String {
    let mut s = format!("{}\n", eventlog::HEADER);
    for line in events {
        s.push_str(&line);
        s.push('\n');
    }
    s
}

fn lines(events: &[Event]) -> impl Iterator<Item = String> + '_ {
    events.iter().map(Event::to_string)
}

/// Every fault that edits the input: name, what it does, the edit.
type Edit = (&'static str, &'static str, Box<dyn Fn(&[Event], u64) -> String>);

fn input_faults() -> Vec<Edit> {
    vec![
        (
            "clock jump",
            "one range stamped 1e18 ns and one pose an hour ahead, mid-drive",
            Box::new(|events, t0| {
                let mid = t0 + 20_000_000_000;
                let mut out: Vec<String> = Vec::new();
                let mut done = false;
                for e in events {
                    out.push(e.to_string());
                    if !done && time_of(e).is_some_and(|t| t > mid) {
                        done = true;
                        out.push(format!("range,1000000000000000000,{},5.0000", first_anchor(events)));
                        out.push(format!("pose,{},0.0,0.0,0.0", mid + 3_600_000_000_000));
                    }
                }
                text(out)
            }),
        ),
        (
            "future-stamped ranges",
            "three ranges in a row stamped an hour ahead, mid-drive, the poses on time",
            Box::new(|events, t0| {
                let mid = t0 + 20_000_000_000;
                let mut left = 3;
                let out = events.iter().map(|e| match *e {
                    Event::Range { t_nanos, anchor_id, range_m, labels } if left > 0 && t_nanos > mid => {
                        left -= 1;
                        Event::Range { t_nanos: t_nanos + 3_600_000_000_000, anchor_id, range_m, labels }.to_string()
                    }
                    _ => e.to_string(),
                });
                text(out.collect::<Vec<_>>())
            }),
        ),
        (
            "GNSS outage",
            "no pose for 10 s mid-drive",
            Box::new(|events, t0| {
                let (a, b) = (t0 + 15_000_000_000, t0 + 25_000_000_000);
                text(
                    events
                        .iter()
                        .filter(|e| !matches!(e, Event::Pose { t_nanos, .. } if (a..b).contains(t_nanos)))
                        .map(Event::to_string),
                )
            }),
        ),
        (
            "UWB module reboot",
            "no range for 3 s, then its boot banner as lines",
            Box::new(|events, t0| {
                let (a, b) = (t0 + 20_000_000_000, t0 + 23_000_000_000);
                let mut out = Vec::new();
                let mut banner = false;
                for e in events {
                    if matches!(e, Event::Range { t_nanos, .. } if (a..b).contains(t_nanos)) {
                        continue;
                    }
                    if !banner && time_of(e).is_some_and(|t| t >= b) {
                        banner = true;
                        out.extend(
                            ["DWM1001 PANS R2.0", "Copyright: 2016-2019 LEAPS and Decawave", "dwm> lec", ""]
                                .map(String::from),
                        );
                    }
                    out.push(e.to_string());
                }
                text(out)
            }),
        ),
        (
            "more than 12 anchors",
            "20 stray anchor ids ranged once each, before the real cones",
            Box::new(|events, t0| {
                let mut out: Vec<String> = Vec::new();
                let mut done = false;
                for e in events {
                    if !done && time_of(e).is_some() {
                        done = true;
                        out.extend((0..20).map(|i| format!("range,{},{},{}.0000", t0 + i, 900_000 + i, 20 + i)));
                    }
                    out.push(e.to_string());
                }
                text(out)
            }),
        ),
        (
            "hostile log",
            "2000 lines of random bytes (not UTF-8, over-long, bad fields) among the events",
            Box::new(|events, t0| {
                let mut rng = formats::rng_for(t0, 1);
                let mut s = format!("{}\n", eventlog::HEADER).into_bytes();
                for (i, line) in lines(events).enumerate() {
                    s.extend_from_slice(line.as_bytes());
                    s.push(b'\n');
                    if i % 2 == 1 && i < 4000 {
                        let len = if i % 50 == 1 { 10_000 } else { 1 + (rng.random::<f64>() * 80.0) as usize };
                        s.extend((0..len).map(|_| (rng.random::<f64>() * 256.0) as u8).filter(|b| *b != b'\n'));
                        s.push(b'\n');
                    }
                }
                String::from_utf8_lossy(&s).into_owned()
            }),
        ),
    ]
}

fn first_anchor(events: &[Event]) -> u32 {
    events
        .iter()
        .find_map(|e| match e {
            Event::Range { anchor_id, .. } => Some(*anchor_id),
            _ => None,
        })
        .unwrap_or(1)
}

/// An output that cannot be written: `--out` below a regular file; and a
/// full disk, where a small tmpfs can be mounted.
fn output_trials(args: &FaultsArgs, reference: &MapFile, rng: &mut ChaCha8Rng) -> anyhow::Result<Vec<Trial>> {
    let mut trials = Vec::new();
    let dir = args.work.join("unwritable-output");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join("a-file"), b"not a directory")?;
    let blocked = dir.join("a-file/out");
    let log = std::fs::File::create(dir.join("launcher.log"))?;
    let child = Command::new(exe()?)
        .arg("run")
        .args(args.drive_args())
        .args(["--recording", "observer"])
        .args(["--speed", &args.speed.to_string(), "--no-cpu-latency-limit", "--instance", "flt-unwritable", "--out"])
        .arg(&blocked)
        .env("RUST_BACKTRACE", "0")
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()?;
    let run = RunningTrial { child, out: dir.clone(), started: Instant::now() };
    let mut trial = finish(args, run, None, "unwritable output", 0, "--out below a regular file".into())?;
    trial.max_cone_shift_m = None;
    trials.push(trial);

    let disk = args.work.join("full-disk");
    if mount_tmpfs(&disk, "256k")? {
        let run = args.start("full", &args.drive_args(), &disk.join("0"))?;
        let trial = finish(args, run, Some(reference), "full disk", 0, "--out on a 256 KiB tmpfs".into());
        // What the run left, kept past the unmount.
        let kept = args.work.join("full-disk-kept");
        let _ = std::fs::remove_dir_all(&kept);
        let _ = Command::new("cp").arg("-a").arg(disk.join("0")).arg(&kept).status();
        let _ = Command::new("umount").arg(&disk).status();
        trials.push(trial?);
        trials.push(disk_fills_mid_run(args, reference, rng)?);
    } else {
        tracing::warn!("could not mount a tmpfs (not root?): the full-disk faults are not run");
    }
    Ok(trials)
}

/// A fresh directory at `dir` with a tmpfs of `size` mounted on it; false
/// where none can be mounted (not root).
fn mount_tmpfs(dir: &Path, size: &str) -> anyhow::Result<bool> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir)?;
    Ok(Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
        .arg(dir)
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success()))
}

/// `--out` on a 64 MiB tmpfs that fills up at a random moment of the first
/// half of the drive (a filler file written until the disk is full; the
/// drive at most 2x, so that there is a second half) and is freed 2 s later.
fn disk_fills_mid_run(args: &FaultsArgs, reference: &MapFile, rng: &mut ChaCha8Rng) -> anyhow::Result<Trial> {
    let disk = args.work.join("disk-fills");
    anyhow::ensure!(mount_tmpfs(&disk, "64m")?, "could not mount a tmpfs at {}", disk.display());
    let out = disk.join("0");
    // Slower, so the disk is full and freed again well inside the drive.
    let slow = FaultsArgs { speed: args.speed.min(2.0), ..args.clone() };
    let run = slow.start("fill", &slow.drive_args(), &out)?;
    let _ = pid_of(&out, "mapper", Duration::from_secs(30));
    let at_s = 2.0 + rng.random::<f64>() * (slow.drive_wall_s() * 0.5 - 2.0).max(0.1);
    std::thread::sleep(Duration::from_secs_f64(at_s));
    let filler = disk.join("filler");
    let written = fill(&filler);
    std::thread::sleep(Duration::from_secs(2));
    let _ = std::fs::remove_file(&filler);
    let action = format!("the disk filled {at_s:.2} s into the drive ({} MiB written), freed 2 s later", written >> 20);
    let trial = finish(&slow, run, Some(reference), "disk fills mid-run", 0, action);
    let kept = args.work.join("disk-fills-kept");
    let _ = std::fs::remove_dir_all(&kept);
    let _ = Command::new("cp").arg("-a").arg(&out).arg(&kept).status();
    let _ = Command::new("umount").arg(&disk).status();
    trial
}

/// Write zeros to `path` until the disk is full; the bytes written.
fn fill(path: &Path) -> u64 {
    use std::io::Write as _;
    let Ok(mut f) = std::fs::File::create(path) else { return 0 };
    let chunk = vec![0u8; 1 << 16];
    let mut written = 0u64;
    while f.write_all(&chunk).is_ok() {
        written += chunk.len() as u64;
    }
    // What fits of a last chunk, to the last block.
    let small = [0u8; 4096];
    while f.write_all(&small).is_ok() {
        written += small.len() as u64;
    }
    written
}

fn trial_path(args: &FaultsArgs, fault: &str, index: usize) -> PathBuf {
    args.work.join("trials").join(format!("{}-{index}.json", fault.replace([' ', '/', '>'], "-")))
}

/// Run every fault and write the report.
pub fn run(args: &FaultsArgs) -> anyhow::Result<Report> {
    if !(args.speed.is_finite() && args.speed > 0.0 && args.duration_s.is_finite() && args.duration_s >= 10.0) {
        bail!("give a drive of at least 10 s (--duration-s) and a positive --speed");
    }
    std::fs::create_dir_all(args.work.join("trials"))?;
    let wanted =
        |fault: &str| args.only.as_deref().is_none_or(|only| only.split(',').any(|o| fault.contains(o.trim())));
    // The uninterrupted run: what every other is compared with.
    let reference_dir = args.work.join("reference");
    let run = args.start("ref", &args.drive_args(), &reference_dir)?;
    let reference_trial = finish(args, run, None, "none (reference)", 0, "the drive as it is".into())?;
    if reference_trial.verdict != Verdict::Complete {
        bail!(
            "the uninterrupted run did not complete ({:?}): see {}",
            reference_trial.verdict,
            reference_dir.display()
        );
    }
    let reference = read_map(&reference_dir).context("the reference run wrote no map.json")?;
    let events = eventlog::parse_text(&std::fs::read_to_string(reference_dir.join("events.log"))?)
        .map_err(|e| anyhow::anyhow!("the reference run's events.log: {e}"))?;
    let t0 = events.iter().find_map(time_of).unwrap_or(0);

    let mut plan: Vec<(String, usize)> = Vec::new();
    for service in SERVICES {
        plan.extend((0..args.kills).map(|i| (format!("kill -9 {service}"), i)));
        plan.extend((0..args.stops).map(|i| (format!("stop/continue {service}"), i)));
    }
    plan.extend((0..args.stops.min(3)).map(|i| (ACROSS_THE_END.to_string(), i)));
    for (name, _, _) in input_faults() {
        plan.push((name.to_string(), 0));
    }
    plan.push((REPLAY.to_string(), 0));
    plan.push(("output".to_string(), 0));
    plan.push(("devices".to_string(), 0));
    plan.retain(|(f, _)| {
        wanted(f)
            || (f == "output" && (wanted("unwritable output") || wanted("full disk") || wanted("disk fills")))
            || (f == "devices" && ["unplug", "live devices", "chatter", "junk", "late"].into_iter().any(&wanted))
    });

    let bar = indicatif::ProgressBar::new(plan.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut trials = vec![reference_trial];
    let mut rng = formats::rng_for(args.seed, 0xfa17);
    let edits = input_faults();
    for (fault, index) in &plan {
        bar.set_message(format!("{fault} #{index}"));
        let path = trial_path(args, fault, *index);
        // Every trial draws its moments, kept or not, so that a resumed table is the same table.
        let mut trial_rng = formats::rng_for(rng.next_u64(), 0);
        if args.resume
            && let Some(kept) = std::fs::read(&path).ok().and_then(|b| serde_json::from_slice::<Vec<Trial>>(&b).ok())
        {
            trials.extend(kept);
            bar.inc(1);
            continue;
        }
        let done: Vec<Trial> = if let Some(service) = fault.strip_prefix("kill -9 ") {
            vec![signal_trial(args, &reference, service, false, *index, &mut trial_rng)?]
        } else if let Some(service) = fault.strip_prefix("stop/continue ") {
            vec![signal_trial(args, &reference, service, true, *index, &mut trial_rng)?]
        } else if fault == ACROSS_THE_END {
            vec![across_the_end_trial(args, &reference, *index, &mut trial_rng)?]
        } else if fault == REPLAY {
            let source = vec!["--replay".to_string(), reference_dir.join("events.log").display().to_string()];
            let run = args.start("replay", &source, &args.work.join("replay").join("0"))?;
            vec![finish(
                args,
                run,
                Some(&reference),
                REPLAY,
                0,
                "run --replay of the reference run's events.log".into(),
            )?]
        } else if fault == "output" {
            output_trials(args, &reference, &mut trial_rng)?
        } else if fault == "devices" {
            device_trials(args, &events, &mut trial_rng)?
        } else {
            let (name, action, edit) =
                edits.iter().find(|(n, _, _)| n == fault).context("an input fault without its edit")?;
            vec![input_trial(args, &reference, &events, name, action, |e| edit(e, t0))?]
        };
        std::fs::write(&path, serde_json::to_vec_pretty(&done)?)?;
        trials.extend(done);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let report = Report { command: command_line(args), reference_bins: reference.bins, trials };
    write_report(args, &report)?;
    Ok(report)
}

fn command_line(args: &FaultsArgs) -> String {
    let mut s = format!(
        "conemap-lab faults --kills {} --stops {} --unplugs {} --seed {} --duration-s {} --speed {} --tolerance-m {} --work {} --report {}",
        args.kills,
        args.stops,
        args.unplugs,
        args.seed,
        args.duration_s,
        args.speed,
        args.tolerance_m,
        args.work.display(),
        args.report.display()
    );
    if let Some(only) = &args.only {
        let _ = write!(s, " --only '{only}'");
    }
    if args.resume {
        s.push_str(" --resume");
    }
    s
}

fn write_report(args: &FaultsArgs, report: &Report) -> anyhow::Result<()> {
    if let Some(dir) = args.report.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(args.report.with_extension("json"), serde_json::to_vec_pretty(report)?)?;
    std::fs::write(&args.report, render(args, report)).with_context(|| format!("writing {}", args.report.display()))
}

/// The Markdown table.
pub fn render(args: &FaultsArgs, report: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Reliability: faults injected into real runs\n");
    let _ = writeln!(s, "Written by `{}`.\n", report.command);
    let _ = writeln!(
        s,
        "Every run is the built-in field drive (seed {}, {} s at {}x, every service its own process, visualiser recording) with one fault. \
         Each is compared with the same drive run without it ({} bins): **complete** is exit 0 with every cone within {} m of the uninterrupted run's; \
         **incomplete** is exit 3 with what was lost, refused or not recorded counted in the summary; **failed** is exit 1 with a named error; \
         **hung** is a run not over {:.0} s after it began (killed here); **lied** is exit 0 with a cone off or bins missing; **crashed** is a panic or a death by signal. \
         Input faults change the drive, so their map is not expected to match: the shift is shown, not judged. \
         The device faults send the same drive as a DWM1001 (`lec`) and an RTK/INS unit (NMEA) would, in real time, over real \
         pseudo-terminals behind stable links (as `/dev/serial/by-id/...`); they are compared with that drive from the devices \
         without the fault (its own reference: the host stamps live data as it arrives, so no two such runs are the same to the bit, \
         and a cone a drive barely fixes can move decimetres between them). The device faults that lose nothing (chatter, a late plug) \
         are judged by their exit and counts like the input faults: their shift is shown, not judged.\n",
        args.seed,
        args.duration_s,
        args.speed,
        report.reference_bins,
        args.tolerance_m,
        args.deadline().as_secs_f64()
    );
    let mut by_fault: BTreeMap<&str, Vec<&Trial>> = BTreeMap::new();
    let mut order: Vec<&str> = Vec::new();
    for t in &report.trials {
        if !by_fault.contains_key(t.fault.as_str()) {
            order.push(&t.fault);
        }
        by_fault.entry(&t.fault).or_default().push(t);
    }
    let _ = writeln!(
        s,
        "| fault | runs | complete | incomplete (counted) | failed | hung | lied | crashed | cone shift max (m) | within {} m |",
        args.tolerance_m
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    for fault in &order {
        let ts = &by_fault[fault];
        let n = |v: Verdict| ts.iter().filter(|t| t.verdict == v).count();
        let shifts: Vec<f64> = ts.iter().filter_map(|t| t.max_cone_shift_m).collect();
        let worst = if shifts.len() == ts.len() && !shifts.is_empty() {
            format!("{:.3}", shifts.iter().copied().fold(0.0, f64::max))
        } else if shifts.is_empty() {
            "-".to_string()
        } else {
            format!(
                "{:.3} ({} without a full map)",
                shifts.iter().copied().fold(0.0, f64::max),
                ts.len() - shifts.len()
            )
        };
        let within = ts.iter().filter(|t| t.max_cone_shift_m.is_some_and(|d| d <= args.tolerance_m)).count();
        let _ = writeln!(
            s,
            "| {fault} | {} | {} | {} | {} | {} | {} | {} | {worst} | {within} |",
            ts.len(),
            n(Verdict::Complete),
            n(Verdict::Incomplete),
            n(Verdict::Failed),
            n(Verdict::Hung),
            n(Verdict::Lied),
            n(Verdict::Crashed),
        );
    }
    let _ = writeln!(s, "\n## What was lost, by fault\n");
    for fault in &order {
        let ts = &by_fault[fault];
        let mut counted: BTreeMap<String, usize> = BTreeMap::new();
        for t in ts.iter() {
            for line in &t.incomplete {
                // "service: 12 what (details)" -> "service: N what", tallied over the runs.
                let head = line.split(" (").next().unwrap_or(line);
                let mut key = String::with_capacity(head.len());
                let mut in_number = false;
                for c in head.chars() {
                    let digit = c.is_ascii_digit();
                    if !digit {
                        key.push(c);
                    } else if !in_number {
                        key.push('N');
                    }
                    in_number = digit;
                }
                *counted.entry(key).or_default() += 1;
            }
        }
        let errors: Vec<&str> = ts.iter().filter_map(|t| t.error.as_deref()).filter(|e| !e.is_empty()).collect();
        if counted.is_empty() && errors.is_empty() {
            continue;
        }
        let _ = writeln!(s, "- **{fault}**:");
        for (what, runs) in &counted {
            let _ = writeln!(s, "  - {what}: in {runs} of {} runs", ts.len());
        }
        if let Some(e) = errors.first() {
            let _ = writeln!(s, "  - error: `{}`", e.chars().take(300).collect::<String>().replace('`', "'"));
        }
    }
    let _ = writeln!(s, "\n## Every run\n");
    let _ = writeln!(s, "| fault | # | what was done | exit | verdict | bins | cone shift max (m) | incomplete |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for t in &report.trials {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:?} | {} | {} | {} |",
            t.fault,
            t.index,
            t.action,
            t.exit_code.map_or("signal".to_string(), |c| c.to_string()),
            t.verdict,
            t.bins,
            t.max_cone_shift_m.map_or("-".to_string(), |d| format!("{d:.4}")),
            t.incomplete.join("; ").replace('|', "/")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trial_is_judged_by_the_kinds_of_its_failures_not_by_its_logs() {
        let log = PathBuf::from("logs/mapper.log");
        let panicked = [Failure::Panicked { service: "mapper".into(), log: log.clone() }];
        let failed = [Failure::Failed { service: "mapper".into(), code: 1, log }];
        let incomplete = i32::from(EXIT_INCOMPLETE);
        assert_eq!(judge(None, &[], false, true), Verdict::Hung);
        assert_eq!(judge(Some(Some(0)), &[], false, true), Verdict::Complete);
        assert_eq!(judge(Some(Some(0)), &[], false, false), Verdict::Lied);
        assert_eq!(judge(Some(Some(incomplete)), &[], true, true), Verdict::Incomplete);
        assert_eq!(judge(Some(Some(incomplete)), &[], false, true), Verdict::Crashed, "exit 3 with nothing counted");
        assert_eq!(judge(Some(Some(1)), &failed, true, false), Verdict::Failed);
        // A service's panic is a crash, even where the launcher itself ended as it should for a failure.
        assert_eq!(judge(Some(Some(1)), &panicked, true, false), Verdict::Crashed);
        assert_eq!(judge(Some(Some(incomplete)), &panicked, true, true), Verdict::Crashed);
        // The launcher's own panic, and a signal that ended it.
        assert_eq!(judge(Some(Some(PANIC_EXIT_CODE)), &[], false, true), Verdict::Crashed);
        assert_eq!(judge(Some(None), &[], false, true), Verdict::Crashed);
    }
}
