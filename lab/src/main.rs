//! `conemap-lab`: the lab's tools on top of the product (the `conemap`
//! library): fault injection, the soak, the evaluations on drives and
//! routes, the fleet simulation and the latency and hop benches. It runs
//! every product command too (`conemap-lab run ...`), which is how its tools
//! start their pipelines: each run is this executable's own `run`.

mod drives;
mod faults;
mod fleet_sim;
mod hop;
mod latency;
mod route_zones;
mod soak;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// conemap's lab: fault injection, soak, evaluations and benches, on top of
/// every command of the product.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Lab,
}

// Parsed once per process: the size of its largest variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Lab {
    /// Measure the pipeline's latency at twelve anchors and H = 256.
    Latency(latency::LatencyArgs),
    /// Measure the IPC hop alone: two processes, WaitSet wake-up.
    Hop(hop::HopArgs),
    /// Every method through the live pipeline on drives it never saw: held-out
    /// simulated sites, or recorded logs with surveyed cones.
    EvalDrives(drives::EvalDrivesArgs),
    /// Each zone of a simulated route against the same zone alone, at its
    /// own speeds and at the route's: the per-zone table (report.md).
    EvalRoute(route_zones::EvalRouteArgs),
    /// Inject every fault into real runs (kill -9 and stop/continue of each
    /// service, hostile and broken input, unwritable output) and write the
    /// reliability table (reports/reliability.md).
    Faults(faults::FaultsArgs),
    /// Run the pipeline for hours on the built-in drive, sampling every
    /// process's memory, open files and CPU and every output's size, and
    /// write the soak report (reports/soak.md).
    Soak(soak::SoakArgs),
    /// Drive simulated vehicles (each a whole pipeline with its fleet
    /// bridge) past one held-out site pass after pass, cones moved between
    /// passes, into one fleet service; score the fused map after each pass
    /// (OUT/fleet-sim.md).
    FleetSim(fleet_sim::FleetSimArgs),
    #[command(flatten)]
    Product(conemap::cli::Command),
}

fn main() -> anyhow::Result<ExitCode> {
    match Cli::parse().command {
        Lab::Latency(args) => {
            runtime::config::init_tracing("conemap");
            latency::run(&args).map(|_| ExitCode::SUCCESS)
        }
        Lab::Hop(args) => hop::run(&args).map(|_| ExitCode::SUCCESS),
        Lab::EvalDrives(args) => {
            runtime::config::init_tracing("conemap");
            drives::run(&args).map(|_| ExitCode::SUCCESS)
        }
        Lab::EvalRoute(args) => {
            runtime::config::init_tracing("conemap");
            route_zones::run_eval(&args).map(|_| ExitCode::SUCCESS)
        }
        Lab::Faults(args) => {
            runtime::config::init_tracing("conemap");
            let report = faults::run(&args)?;
            let bad = report.trials.iter().filter(|t| {
                matches!(t.verdict, faults::Verdict::Hung | faults::Verdict::Lied | faults::Verdict::Crashed)
            });
            let bad = bad.count();
            println!("{} runs; {bad} hung, lied or crashed; table in {}", report.trials.len(), args.report.display());
            Ok(if bad == 0 { ExitCode::SUCCESS } else { ExitCode::FAILURE })
        }
        Lab::Soak(args) => {
            runtime::config::init_tracing("conemap");
            let report = soak::run(&args)?;
            println!(
                "the soak held: {} samples over {:.2} h, run complete, no process grew {} % or more; report in {}",
                report.samples,
                report.sampled_s / 3600.0,
                args.max_growth_pct,
                args.report.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Lab::FleetSim(args) => {
            runtime::config::init_tracing("conemap");
            let r = fleet_sim::run(&args)?;
            println!(
                "{} passes; fused/single after 10: {}; stationary cones moved: {}; report in {}",
                r.passes.len(),
                r.fused_over_single_at_10.map_or("-".into(), |v| format!("{v:.3}")),
                r.stationary_moved,
                args.out.join("fleet-sim.md").display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Lab::Product(command) => Ok(conemap::cli::run_command(command)?),
    }
}
