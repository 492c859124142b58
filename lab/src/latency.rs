//! `conemap-lab latency`: the pipeline's latency, measured by the pipeline
//! itself, then the IPC hop alone (`conemap-lab hop`), in one go.
//!
//! The drive is either full load, a drive past twelve cones (every anchor
//! slot in use, all in range the whole time) written as a raw event log and
//! replayed in real time through every service with the paper's H = 256
//! model, or (`--route-s`) a stretch of the simulated route driven in real
//! time with the product's default model. The mapper's histogram of each
//! bin's stamps gives the end-to-end latency (bin close to map published)
//! and each stage's share.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use denoisers::proposed::{ProposedConfig, ProposedDenoiser};
use formats::LocalFrame;
use formats::eventlog::{self, Event};
use ipc_types::N_MAX_ANCHORS;
use rand::RngExt;
use rand_distr::StandardNormal;

use ingest_service::source::RouteSpec;

use conemap::launch::{self, RunPlan};
use conemap::pipeline::PipelineConfig;

/// The latency bench's settings.
#[derive(Debug, Clone, clap::Parser)]
pub struct LatencyArgs {
    /// Seconds of driving (replayed in real time).
    #[arg(long, default_value_t = 30.0)]
    pub duration_s: f64,
    /// Drive this many seconds of the simulated route (24 zones from the
    /// first validation layout, `run --sim route`) in real time instead of
    /// the twelve-cone drive, with the default model (`--model` still picks
    /// one); `--duration-s` is then unused.
    #[arg(long, value_name = "S")]
    pub route_s: Option<f64>,
    /// Model directory; default: an H = 256 model with seeded, untrained
    /// weights (latency does not depend on the weights' values).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Seed of the drive's noise and of the default model's weights.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Leave the visualiser out.
    #[arg(long)]
    pub no_visualiser: bool,
    /// Do not hold the 0 us CPU latency limit (idle CPUs halt between bins).
    #[arg(long)]
    pub no_cpu_latency_limit: bool,
    /// Output directory.
    #[arg(long, default_value = "out/latency")]
    pub out: PathBuf,
    /// Also write the table as Markdown here (e.g. reports/latency.md), and
    /// its figures as JSON beside it (reports/latency.json).
    #[arg(long)]
    pub markdown: Option<PathBuf>,
}

/// The drive past twelve cones as a raw event log.
pub fn twelve_cone_drive(duration_s: f64, seed: u64) -> Vec<Event> {
    let origin = [40.4237, -86.9212];
    let frame = LocalFrame::new(origin[0], origin[1]);
    let lever = binner_service::BinnerServiceConfig::default().lever_arm;
    let mut rng = formats::rng_for(seed, 1);
    let cones: Vec<(u32, [f64; 2])> = (0..N_MAX_ANCHORS)
        .map(|i| {
            let side = if i % 2 == 0 { 4.0 } else { 9.0 };
            (0x4000 + i as u32, [-30.0 + 5.5 * i as f64, side + 0.3 * (i % 3) as f64])
        })
        .collect();
    let mut events = vec![Event::Origin { lat_deg: origin[0], lon_deg: origin[1] }];
    for (id, p) in &cones {
        let [lat_deg, lon_deg] = frame.to_geodetic(*p);
        events.push(Event::Anchor { anchor_id: *id, lat_deg, lon_deg });
    }
    // Back and forth past the cones along the road, so that the radios stay
    // within their reach (the ingest gate's default longest range) however
    // long the drive: east from 120 m west of the cones to 120 m east,
    // then back.
    let speed_mps = 10.0;
    let half_m = 120.0;
    let lap_s = 2.0 * half_m / speed_mps;
    let east_rad = std::f64::consts::FRAC_PI_2;
    let going_east = |t_s: f64| ((t_s / lap_s).floor() as u64).is_multiple_of(2);
    let heading_at = |t_s: f64| if going_east(t_s) { east_rad } else { -east_rad };
    let antenna_at = |t_s: f64| {
        let along = speed_mps * (t_s % lap_s);
        [if going_east(t_s) { -half_m + along } else { half_m - along }, 0.0]
    };
    let mut timed: Vec<(u64, Event)> = Vec::new();
    let pose_hz = 20.0;
    for k in 0..(duration_s * pose_hz) as u64 {
        let t_s = k as f64 / pose_hz;
        let [lat_deg, lon_deg] = frame.to_geodetic(antenna_at(t_s));
        let t_nanos = (t_s * 1e9).round() as u64;
        let heading_deg = heading_at(t_s).to_degrees().rem_euclid(360.0);
        timed.push((t_nanos, Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m: None }));
    }
    let range_hz = 10.0;
    for (i, (id, p)) in cones.iter().enumerate() {
        let phase_s = i as f64 / (range_hz * N_MAX_ANCHORS as f64);
        for k in 0..(duration_s * range_hz) as u64 {
            let t_s = phase_s + k as f64 / range_hz;
            if t_s >= duration_s {
                break;
            }
            let tag = lever.tag_from_antenna(antenna_at(t_s), heading_at(t_s));
            let d = ((tag[0] - p[0]).powi(2) + (tag[1] - p[1]).powi(2)).sqrt();
            let noise: f64 = rng.sample(StandardNormal);
            let t_nanos = (t_s * 1e9).round() as u64;
            let range_m = (d + 0.05 * noise).max(0.0) as f32;
            timed.push((t_nanos, Event::Range { t_nanos, anchor_id: *id, range_m, labels: None }));
        }
    }
    timed.sort_by_key(|(t, e)| (*t, matches!(e, Event::Range { .. })));
    events.extend(timed.into_iter().map(|(_, e)| e));
    events
}

fn default_model(dir: &Path, seed: u64) -> anyhow::Result<PathBuf> {
    let model_dir = dir.join("model-h256-untrained");
    ProposedDenoiser::seeded(ProposedConfig::paper(), seed).save(&model_dir)?;
    Ok(model_dir)
}

/// Run the bench; prints and returns the Markdown table.
pub fn run(args: &LatencyArgs) -> anyhow::Result<String> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut pipeline = PipelineConfig::default();
    let drive = if let Some(route_s) = args.route_s {
        // The default route's zones, from the first validation layout.
        let route = sim_feeder::route::RouteConfig::default();
        let spec = RouteSpec {
            first_layout: sim_feeder::sites::TEST_LAYOUTS_FROM,
            zones: route.zones,
            duration_s: route_s,
            moved_share: route.moved_share,
            alone: None,
        };
        conemap::cli::drive_route(&mut pipeline, spec, args.seed)?;
        conemap::cli::resolve_model(&mut pipeline, args.model.as_deref())?;
        format!(
            "{route_s} s of the simulated route ({} zones from layout {}, seed {}) driven in real time through every \
             service as its own process",
            spec.zones, spec.first_layout, args.seed
        )
    } else {
        let log = std::path::absolute(args.out.join("twelve-cones.log"))?;
        std::fs::write(&log, eventlog::to_text(&twelve_cone_drive(args.duration_s, args.seed)))
            .with_context(|| format!("writing {}", log.display()))?;
        pipeline.ingest.source = ingest_service::service::SourceConfig::Log { path: log };
        pipeline.denoiser.method = denoisers::MethodName::Proposed;
        pipeline.denoiser.model = Some(match &args.model {
            Some(m) => std::path::absolute(m)?,
            None => std::path::absolute(default_model(&args.out, args.seed)?)?,
        });
        format!(
            "{} s of driving past {} cones replayed in real time through every service as its own process",
            args.duration_s, N_MAX_ANCHORS
        )
    };
    pipeline.ingest.speed = 1.0;
    let model = pipeline.denoiser.model.clone().unwrap_or_default();
    let plan = RunPlan {
        out: args.out.join("run"),
        instance: format!("conemap-latency-{}", std::process::id()),
        pipeline,
        visualiser: !args.no_visualiser,
        event_log: false,
        limit_cpu_latency: !args.no_cpu_latency_limit,
        record_ranges: false,
        fleet_bridge: false,
    };
    let outcome = launch::run(&plan)?;
    if !outcome.all_ok() || !outcome.summary.incomplete.is_empty() {
        // A failure is also among what the summary counts incomplete.
        anyhow::bail!("the pipeline did not end cleanly: {}", outcome.summary.incomplete.join("; "));
    }
    let s = &outcome.summary;
    let mut md = String::new();
    let _ = writeln!(md, "# Pipeline latency\n");
    let _ = writeln!(
        md,
        "Written by `cargo run --release -p conemap-lab -- latency{}{}{}`: {drive} ({} bins), denoiser `{}` from `{}`{}; \
         CPU latency limit: {}. Host monotonic clock stamps carried by every bin; microseconds.\n",
        args.route_s.map(|r| format!(" --route-s {r}")).unwrap_or_default(),
        if args.no_visualiser { " --no-visualiser" } else { "" },
        if args.no_cpu_latency_limit { " --no-cpu-latency-limit" } else { "" },
        s.bins,
        plan.pipeline.denoiser.method.as_str(),
        model.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default(),
        if args.no_visualiser { "" } else { ", visualiser recording" },
        s.cpu_latency_limit,
    );
    let _ = writeln!(md, "| span | count | p50 us | p99 us | max us | mean us |");
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    for (name, l) in &s.latency {
        let _ = writeln!(
            md,
            "| {name} | {} | {:.1} | {:.1} | {:.1} | {:.1} |",
            l.count, l.p50_us, l.p99_us, l.max_us, l.mean_us
        );
    }
    let dropped: u64 = s.stages.iter().map(|st| st.dropped).sum();
    let _ = writeln!(md, "\nMessages dropped in all stages: {dropped}.");
    let _ = writeln!(
        md,
        "\nAnticipated wake-up (`runtime::pace`: a stage polls for its main input around the predicted arrival, at \
         most {} of each period):\n\n| stage | windows | caught | polled, share of the run |\n|---|---|---|---|",
        runtime::pace::DEFAULT_SPIN_SHARE
    );
    for st in &s.stages {
        if let Some(pace) = st.pace {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.2} % |",
                st.service,
                pace.windows,
                pace.caught,
                100.0 * pace.polled_nanos as f64 * 1e-9 / s.wall_s.max(1e-9)
            );
        }
    }

    // The hop alone, without a pipeline around it, at the bin rate and faster.
    let _ = writeln!(
        md,
        "\n## The IPC hop alone\n\n`conemap-lab hop`: aligned bins from one process to another, at a fixed rate. The \
         receiver waits as every stage does: asleep in a WaitSet, and with a spin share above 0 awake and polling \
         around the predicted arrival. Hop is send stamp to receive stamp; send call is the sender's loan, stamp, \
         send and notify; polled is the receiver's polling as a share of the time. Microseconds.\n\n\
         | rate Hz | CPU latency limit | spin share | messages | hop p50 | hop p99 | send call p50 | send call p99 | \
         caught / windows | polled |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    let limits: &[bool] = if args.no_cpu_latency_limit { &[false] } else { &[true, false] };
    let mut hops = Vec::new();
    for (rate_hz, messages) in [(10.0, 300), (100.0, 1000), (1000.0, 2000)] {
        for &limit in limits {
            for spin_share in [runtime::pace::DEFAULT_SPIN_SHARE, 0.0] {
                let r = crate::hop::measure(rate_hz, messages, limit, spin_share)?;
                hops.push(HopRow {
                    rate_hz,
                    cpu_latency_limit: if limit { "held" } else { "off" },
                    spin_share,
                    hop: r.hop,
                    send_call: r.send_call,
                    pace: r.pace,
                    polled_share: r.polled_share(),
                });
                let _ = writeln!(
                    md,
                    "| {rate_hz} | {} | {spin_share} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} / {} | {:.2} % |",
                    r.cpu_latency_limit,
                    r.hop.count,
                    r.hop.p50_us,
                    r.hop.p99_us,
                    r.send_call.p50_us,
                    r.send_call.p99_us,
                    r.pace.caught,
                    r.pace.windows,
                    100.0 * r.polled_share()
                );
            }
        }
    }
    println!("{md}");
    if let Some(path) = &args.markdown {
        std::fs::write(path, &md).with_context(|| format!("writing {}", path.display()))?;
        let report = LatencyReport {
            route_s: args.route_s,
            bins: s.bins,
            latency: s.latency.clone(),
            pace: s.stages.iter().filter_map(|st| st.pace.map(|p| (st.service.clone(), p))).collect(),
            hop: hops,
        };
        let json = path.with_extension("json");
        std::fs::write(&json, serde_json::to_vec_pretty(&report)?)
            .with_context(|| format!("writing {}", json.display()))?;
    }
    Ok(md)
}

/// One row of the hop table.
#[derive(Debug, serde::Serialize)]
struct HopRow {
    rate_hz: f64,
    /// `held` or `off`.
    cpu_latency_limit: &'static str,
    spin_share: f64,
    hop: runtime::LatencySummary,
    send_call: runtime::LatencySummary,
    pace: runtime::PaceStats,
    polled_share: f64,
}

/// What `--markdown X.md` also writes, as X.json: the figures the
/// README quotes.
#[derive(Debug, serde::Serialize)]
struct LatencyReport {
    /// The route's seconds, if the drive was the route.
    route_s: Option<f64>,
    bins: u64,
    /// Every span the pipeline measured.
    latency: std::collections::BTreeMap<String, runtime::LatencySummary>,
    /// Each stage's anticipated wake-up.
    pace: std::collections::BTreeMap<String, runtime::PaceStats>,
    /// The hop alone.
    hop: Vec<HopRow>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_drive_uses_every_slot_and_is_seeded() {
        let a = twelve_cone_drive(2.0, 3);
        assert_eq!(a, twelve_cone_drive(2.0, 3));
        assert_ne!(a, twelve_cone_drive(2.0, 4));
        let anchors = a.iter().filter(|e| matches!(e, Event::Anchor { .. })).count();
        assert_eq!(anchors, N_MAX_ANCHORS);
        let ranges = a.iter().filter(|e| matches!(e, Event::Range { .. })).count();
        assert_eq!(ranges, N_MAX_ANCHORS * 20);
        // Times never go backwards.
        let times: Vec<u64> = a.iter().filter_map(ingest_service::source::event_time).collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn a_long_drive_keeps_every_range_within_the_radios_reach() {
        let max_m = ingest_service::parse::gate::DEFAULT_MAX_RANGE_M;
        let drive = twelve_cone_drive(600.0, 1);
        let ranges: Vec<f32> = drive
            .iter()
            .filter_map(|e| if let Event::Range { range_m, .. } = e { Some(*range_m) } else { None })
            .collect();
        assert_eq!(ranges.len(), N_MAX_ANCHORS * 6000);
        assert!(ranges.iter().all(|r| *r <= max_m), "longest {:?} m", ranges.iter().copied().reduce(f32::max));
        // It passes the cones again and again: ranges near the shortest recur.
        assert!(ranges.iter().filter(|r| **r < 10.0).count() > 1000);
    }
}
