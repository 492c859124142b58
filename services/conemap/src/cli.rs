//! The command line: `conemap run` starts the pipeline, `conemap service
//! NAME --config FILE` is how the launcher starts each service as its own
//! process (and how a deployment can start one by hand).

use formats::eventlog::RunDescription;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

use crate::Error;
use crate::launch::{self, RunPlan};
use crate::pipeline::PipelineConfig;
pub use crate::pipeline::ServiceName;
pub use crate::sources::resolve_model;
#[cfg(feature = "sim")]
pub use crate::sources::{DEFAULT_LAYOUT, DEFAULT_ROUTE_S, Sim, drive_route, drive_site, held_out_site, route};
pub use crate::summary::EXIT_INCOMPLETE;

/// conemap: map road work zones from UWB-equipped cones, live.
#[derive(Debug, Parser)]
#[command(version)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The product's commands (the lab, `conemap-lab`, runs each of them too).
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Start every service as its own process and run the pipeline to its end.
    Run(Box<RunArgs>),
    /// Fit each radio's range bias and scale from drives past surveyed
    /// cones, and a prior for radios without a fit; writes a calibration TOML
    /// for `run --calibration`.
    Calibrate(crate::calibrate::CalibrateArgs),
    /// Real recordings into event logs and surveys: the LIAS-CUHKSZ dataset,
    /// or CSV files of ranges and poses.
    Import(crate::calibrate::ImportArgs),
    /// Run the fleet service: every vehicle's pass reports from Zenoh fused
    /// into one map, served as a WZDx feed and a page over HTTP.
    Fleet(crate::fleet::FleetArgs),
    /// Run one service in this process (the launcher's way of starting them).
    Service {
        /// Which service.
        #[arg(value_enum)]
        name: ServiceName,
        /// Its TOML config.
        #[arg(long)]
        config: PathBuf,
    },
}

/// How the visualiser takes the topics (`conemap run --recording`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Recording {
    /// Lossless unless the source is real time (live devices, or a feed at speed 1).
    Auto,
    /// A stage the pipeline waits for.
    Lossless,
    /// Never waited for.
    Observer,
}

/// `conemap run`.
#[derive(Debug, Parser)]
pub struct RunArgs {
    /// The built-in simulator's flags (`--sim`, `--layout`, `--seed` ...).
    #[cfg(feature = "sim")]
    #[command(flatten)]
    sim: crate::sources::SimArgs,
    /// Feed speed against sensor time (1: real time; 0: as fast as the pipeline takes it).
    #[arg(long)]
    speed: Option<f64>,
    /// Replay a raw event log recorded by an earlier run.
    #[arg(long)]
    #[cfg_attr(feature = "sim", arg(conflicts_with = "sim"))]
    replay: Option<PathBuf>,
    /// Pipeline TOML (sections `[ingest]`, `[binner]`, `[denoiser]`, `[mapper]`, `[visualiser]`),
    /// e.g. real serial devices.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
    /// The denoiser's flags (`--method`, `--model`), as the denoiser service takes them.
    #[command(flatten)]
    denoiser: denoiser_service::DenoiserArgs,
    /// The mapper's flags (`--loss`, `--ranges`, the heights ...), as the mapper service takes them.
    #[command(flatten)]
    mapper: mapper_service::MapperArgs,
    /// Range calibration to apply to every range (`conemap calibrate`'s
    /// TOML; overrides the config's `[calibration] file`).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Do not record the raw events to OUT/events.log.
    #[arg(long)]
    no_event_log: bool,
    /// Record every range the mapper is given, with the tag position it was
    /// solved against, to OUT/ranges.csv; where the source knows the cones'
    /// places, the summary scores them against the slant reference.
    #[arg(long)]
    record_ranges: bool,
    /// Do not start the visualiser (no OUT/run.rrd).
    #[arg(long)]
    no_visualiser: bool,
    /// How the visualiser (and the fleet bridge) take the topics: `auto` (lossless where the
    /// source is not real time: a simulation or replay at any speed but 1;
    /// an observer on live devices and at real time), `lossless` (a stage
    /// the pipeline waits for: nothing is left unrecorded, the pipeline goes
    /// at the recording's pace) or `observer` (never waited for: what it
    /// cannot keep up with is counted, not recorded).
    #[arg(long, value_enum, default_value_t = Recording::Auto)]
    recording: Recording,
    /// Do not hold the 0 us PM QoS CPU latency limit (idle CPUs may halt:
    /// less power, slower wake-ups).
    #[arg(long)]
    no_cpu_latency_limit: bool,
    /// Also stream the recording to a running Rerun viewer at this URL
    /// (without one: a viewer started on this machine with `rerun`).
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = visualiser::DEFAULT_VIEWER_URL)]
    connect: Option<String>,
    /// Start the Rerun viewer (`$CONEMAP_RERUN`, else `rerun` on PATH, else
    /// .venv/bin/rerun) and stream the recording to it as the run goes; it
    /// stays open after the run.
    #[arg(long, conflicts_with_all = ["connect", "serve_web", "no_visualiser"])]
    spawn: bool,
    /// Serve Rerun's web viewer at this port (default 9090) and stream the
    /// recording to it: open the page printed in a browser. Its process
    /// stays up after the run, serving what was recorded, until stopped.
    #[arg(long, value_name = "PORT", num_args = 0..=1, default_missing_value = "9090",
          conflicts_with_all = ["connect", "no_visualiser"])]
    serve_web: Option<u16>,
    /// Write the recording to this file instead of OUT/run.rrd.
    #[arg(long, value_name = "FILE.rrd", conflicts_with = "no_visualiser")]
    save: Option<PathBuf>,
    /// iceoryx2 instance name (default: unique to this run).
    #[arg(long)]
    instance: Option<String>,
    /// Send this run's map to a fleet service over Zenoh, connecting to
    /// this endpoint (`tcp/127.0.0.1:7447` for `conemap fleet` on this
    /// machine, or a Zenoh router's); starts the fleet bridge.
    #[arg(long)]
    fleet: Option<String>,
    /// This vehicle's id in the fleet (default: `[fleet_bridge] vehicle`, else the host name).
    #[arg(long)]
    vehicle: Option<String>,
    /// The fleet bridge's outbox (pass counter, passes not yet
    /// acknowledged), kept between runs (default `[fleet_bridge] state`).
    #[arg(long)]
    fleet_state: Option<PathBuf>,
    /// Serve this run's map as the fleet does (`/wzdx`, `/health`,
    /// `/cones.json`, the page) at this address, from a fleet service in
    /// this process fed by the run's own bridge; after the run, until Ctrl-C.
    #[arg(long, conflicts_with = "fleet")]
    serve: Option<std::net::SocketAddr>,
}

/// Run the command line.
///
/// The exit code: 0 for a complete run; [`EXIT_INCOMPLETE`] for one that
/// ran to its end but lost, refused or left unrecorded some of its input
/// (the summary says what, counted); 1 for a failure.
pub fn main(cli: Cli) -> crate::Result<ExitCode> {
    run_command(cli.command)
}

/// Run one of the product's commands.
pub fn run_command(command: Command) -> crate::Result<ExitCode> {
    match command {
        Command::Run(args) => {
            runtime::config::init_tracing("conemap");
            let plan = plan(&args)?;
            if let Some(source) = crate::sources::describe(&plan.pipeline.ingest.source)? {
                println!("source: {source}");
            }
            let model = plan.pipeline.denoiser.model.as_ref().map_or("none".into(), |d| d.display().to_string());
            println!("denoiser: {}, model {model}", plan.pipeline.denoiser.method.as_str());
            let m = &plan.pipeline.mapper;
            println!(
                "mapper: {} loss, {} ranges, tag antenna {} m, cone antennas {} m ({} set per cone)",
                m.solver.loss(),
                m.ranges,
                m.heights.tag_m,
                m.heights.cone_m,
                m.heights.cones_m.len()
            );
            let mut plan = plan;
            let viewer = if args.spawn {
                Some(visualiser::viewer::ViewerKind::Native)
            } else {
                args.serve_web.map(|port| visualiser::viewer::ViewerKind::Web { port })
            };
            if let Some(kind) = viewer {
                let here = std::env::current_dir()
                    .map_err(|source| Error::Os { what: "reading the working directory", source })?;
                let exe = visualiser::viewer::executable(&here);
                std::fs::create_dir_all(&plan.out).map_err(formats::IoError::at("creating", &plan.out))?;
                let log = plan.out.join("viewer.log");
                let started = visualiser::viewer::start(kind, exe.as_deref(), &log)?;
                println!(
                    "viewer: {} (pid {}, its output in {}), streaming to {}",
                    started.executable,
                    started.pid,
                    log.display(),
                    started.grpc_url
                );
                if let Some(url) = &started.web_url {
                    println!("viewer: open {url}");
                }
                plan.pipeline.visualiser.connect = Some(started.grpc_url);
            }
            let local = match args.serve {
                Some(addr) => {
                    let local = crate::fleet::LocalFleet::start(plan.out.join("fleet-store"), addr)?;
                    plan.fleet_bridge = true;
                    plan.pipeline.fleet = Some(true);
                    plan.pipeline.fleet_bridge.zenoh.connect = vec![local.endpoint.clone()];
                    if args.fleet_state.is_none() {
                        // This run's map alone: a fresh pass counter beside a fresh store.
                        let outbox = plan.out.join("fleet-outbox.json");
                        let _ = std::fs::remove_file(&outbox);
                        plan.pipeline.fleet_bridge.state = outbox;
                    }
                    println!(
                        "serving: the feeds at http://{0}/wzdx and http://{0}/wzdx/workzones, the page at http://{0}/",
                        local.http()
                    );
                    Some(local)
                }
                None => None,
            };
            let outcome = launch::run(&plan)?;
            println!("{}", outcome.summary.render());
            if let Some(local) = local {
                println!("serving the run's map at http://{}/ until Ctrl-C", local.http());
                local.serve_until_signalled();
                local.stop()?;
            }
            if !outcome.all_ok() {
                return Err(Error::NotClean(outcome.problems_text()));
            }
            if !outcome.summary.incomplete.is_empty() {
                eprintln!("conemap run: incomplete: {}", outcome.summary.incomplete.join("; "));
                return Ok(ExitCode::from(EXIT_INCOMPLETE));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Calibrate(args) => crate::calibrate::calibrate(&args).map(|_| ExitCode::SUCCESS),
        Command::Import(args) => crate::calibrate::import(&args).map(|()| ExitCode::SUCCESS),
        Command::Fleet(args) => {
            runtime::config::init_tracing("conemap");
            crate::fleet::run(&args).map(|()| ExitCode::SUCCESS)
        }
        Command::Service { name, config } => run_service(name, &config).map(|()| ExitCode::SUCCESS),
    }
}

fn read_toml<T: serde::de::DeserializeOwned + Default>(path: &Path) -> crate::Result<T> {
    Ok(runtime::config::load(Some(path))?)
}

fn run_service(name: ServiceName, config: &Path) -> crate::Result<()> {
    runtime::config::init_tracing(name.as_str());
    runtime::parent::stop_with_launcher()?;
    match name {
        ServiceName::Ingest => ingest_service::service::run(&read_toml(config)?).map(drop)?,
        ServiceName::Binner => binner_service::run(&read_toml(config)?).map(drop)?,
        ServiceName::Denoiser => denoiser_service::run(&read_toml(config)?).map(drop)?,
        ServiceName::Mapper => mapper_service::run(&read_toml(config)?).map(drop)?,
        ServiceName::Visualiser => visualiser::run(&read_toml(config)?).map(drop)?,
        ServiceName::FleetBridge => fleet_bridge::service::run(&read_toml(config)?).map(drop)?,
    }
    Ok(())
}

/// What made this run, for the head of its recording.
fn describe_run(p: &PipelineConfig, recorded: Option<&RunDescription>) -> RunDescription {
    use ingest_service::service::SourceConfig;
    let source = match &p.ingest.source {
        SourceConfig::Sim { seed, duration_s } => format!("field simulator seed {seed}, {duration_s} s"),
        SourceConfig::Route { first_layout, zones, seed, duration_s, moved_share, alone } => format!(
            "route of {zones} zones from layout {first_layout}, seed {seed}, {duration_s} s, moved share {moved_share}{}",
            alone.map(|l| format!(", layout {l}'s radios alone")).unwrap_or_default()
        ),
        SourceConfig::Site { layout, seed, moved, pass_speed_mps } => format!(
            "site layout {layout} seed {seed}{}{}",
            if moved.is_empty() { "" } else { ", cones moved" },
            pass_speed_mps.map(|v| format!(", passes at {v} m/s")).unwrap_or_default()
        ),
        SourceConfig::Log { path } => {
            let original = recorded.map(|d| format!(" ({})", d.source)).unwrap_or_default();
            format!("replay of {}{original}", path.display())
        }
        SourceConfig::Serial(serial) => format!(
            "serial UWB {}{}",
            serial.uwb.path.display(),
            serial.nmea.as_ref().map(|n| format!(" + NMEA {}", n.path.display())).unwrap_or_default()
        ),
    };
    RunDescription {
        source,
        lever_arm: p.binner.lever_arm,
        tag_height_m: p.mapper.heights.tag_m,
        cone_height_m: p.mapper.heights.cone_m,
        cone_heights_m: p.mapper.heights.cones_m.clone(),
        calibration: p.calibration.as_ref().map(|c| c.file.clone()),
        method: p.denoiser.method.as_str().to_string(),
        model: p.denoiser.model.clone(),
    }
}

/// A replay without `--config` maps as the recorded run did: its lever arm,
/// heights, calibration, method and model from the log's description (flags
/// still override them). Said on stderr.
fn apply_run_description(p: &mut PipelineConfig, log: &Path, d: &RunDescription) -> crate::Result<()> {
    p.binner.lever_arm = d.lever_arm;
    p.mapper.heights.tag_m = d.tag_height_m;
    p.mapper.heights.cone_m = d.cone_height_m;
    p.mapper.heights.cones_m = d.cone_heights_m.clone();
    if let Some(file) = &d.calibration {
        if !file.is_file() {
            return Err(Error::EventLog {
                path: log.into(),
                problem: format!(
                    "its run was calibrated with {}, which is not there; give --config to replay without it",
                    file.display()
                ),
            });
        }
        p.calibration = Some(crate::pipeline::CalibrationSection { file: file.clone() });
    }
    p.denoiser.method = d
        .method
        .parse()
        .map_err(|e| Error::EventLog { path: log.into(), problem: format!("its run's method `{}`: {e}", d.method) })?;
    if let Some(model) = d.model.as_ref().filter(|m| m.is_dir()) {
        p.denoiser.model = Some(model.clone());
    }
    eprintln!(
        "replay: lever arm, antenna heights, calibration, method and model as recorded in {} ({}); --config overrides them",
        log.display(),
        d.source
    );
    Ok(())
}

/// The run's settings: the config file's (if any), then the flags.
fn plan(args: &RunArgs) -> crate::Result<RunPlan> {
    let mut p: PipelineConfig = match &args.config {
        Some(path) => read_toml(path)?,
        None => PipelineConfig::default(),
    };
    use ingest_service::service::SourceConfig;
    // What made the recording replayed: read once, from its head. A log that
    // cannot be read is reported by ingest, named.
    let recorded = match &args.replay {
        Some(path) if path.is_file() => {
            RunDescription::from_log(path).map_err(|problem| Error::EventLog { path: path.clone(), problem })?
        }
        _ => None,
    };
    #[cfg(feature = "sim")]
    args.sim.apply(&mut p, args.replay.is_some(), args.config.is_some())?;
    #[cfg(not(feature = "sim"))]
    if args.replay.is_none() && args.config.is_none() {
        return Err(Error::NoSimulator);
    }
    if let Some(path) = &args.replay {
        p.ingest.source =
            SourceConfig::Log { path: std::path::absolute(path).map_err(formats::IoError::at("resolving", path))? };
        if let (None, Some(d)) = (&args.config, &recorded) {
            apply_run_description(&mut p, path, d)?;
        }
    }
    if let Some(speed) = args.speed {
        p.ingest.speed = speed;
    }
    if let Some(method) = args.denoiser.method {
        p.denoiser.method = method;
    }
    args.mapper.apply(&mut p.mapper);
    if let Some(instance) = &args.instance {
        p.instance = Some(instance.clone());
    }
    if let Some(file) = &args.calibration {
        p.calibration = Some(crate::pipeline::CalibrationSection { file: file.clone() });
    }
    if let Some(c) = &mut p.calibration {
        c.file = std::path::absolute(&c.file).map_err(formats::IoError::at("resolving", &c.file))?;
        p.ingest.calibration = Some(c.file.clone());
        p.denoiser.calibration = Some(c.file.clone());
    }
    if let Some(endpoint) = &args.fleet {
        p.fleet = Some(true);
        p.fleet_bridge.zenoh.connect = vec![endpoint.clone()];
    }
    if let Some(vehicle) = &args.vehicle {
        p.fleet_bridge.vehicle = vehicle.clone();
    }
    if let Some(state) = &args.fleet_state {
        p.fleet_bridge.state = state.clone();
    }
    p.check()?;
    resolve_model(&mut p, args.denoiser.model.as_deref())?;
    p.ingest.describe = Some(describe_run(&p, recorded.as_ref()));
    if let Some(url) = &args.connect {
        p.visualiser.connect = Some(url.clone());
    }
    if let Some(save) = &args.save {
        p.visualiser.out = Some(std::path::absolute(save).map_err(formats::IoError::at("resolving", save))?);
    }
    // The residuals are taken over the mapper's own antenna heights.
    p.visualiser.heights = p.mapper.heights.clone();
    let instance = p.instance.clone().unwrap_or_else(|| format!("conemap-{}", std::process::id()));
    let visualiser = !args.no_visualiser && p.record.unwrap_or(true);
    p.visualiser.lossless = match args.recording {
        Recording::Lossless => true,
        Recording::Observer => false,
        Recording::Auto => !p.ingest.real_time(),
    };
    // The fleet bridge observes the same way: every map of a replay, the same passes.
    p.fleet_bridge.lossless = p.visualiser.lossless;
    let p_fleet = p.fleet.unwrap_or(false);
    let limit_cpu_latency = !args.no_cpu_latency_limit && p.limit_cpu_latency.unwrap_or(true);
    Ok(RunPlan {
        out: args.out.clone(),
        instance,
        pipeline: p,
        visualiser,
        event_log: !args.no_event_log,
        limit_cpu_latency,
        record_ranges: args.record_ranges,
        fleet_bridge: p_fleet,
    })
}
