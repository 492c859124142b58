//! `conemap latency`: the pipeline's latency at full load, measured by the
//! pipeline itself. A drive past twelve cones (every anchor slot in use,
//! all in range the whole time) is written as a raw event log and replayed
//! in real time through every service, with the paper's H = 256 model;
//! the mapper's histogram of each bin's stamps gives the end-to-end latency
//! (bin close to map published) and each stage's share.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use denoisers::proposed::{ProposedConfig, ProposedDenoiser, ProposedNet};
use formats::LocalFrame;
use formats::eventlog::{self, Event};
use ipc_types::N_MAX_ANCHORS;
use rand::RngExt;
use rand_distr::StandardNormal;

use crate::launch::{self, RunPlan};
use crate::pipeline::PipelineConfig;

/// The latency bench's settings.
#[derive(Debug, Clone, clap::Parser)]
pub struct LatencyArgs {
    /// Seconds of driving (replayed in real time).
    #[arg(long, default_value_t = 30.0)]
    pub duration_s: f64,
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
    /// Also write the table as Markdown here (e.g. docs/latency.md).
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
    let speed_mps = 10.0;
    let heading_rad = std::f64::consts::FRAC_PI_2; // east
    let antenna_at = |t_s: f64| [-0.5 * duration_s * speed_mps + speed_mps * t_s, 0.0];
    let mut timed: Vec<(u64, Event)> = Vec::new();
    let pose_hz = 20.0;
    for k in 0..(duration_s * pose_hz) as u64 {
        let t_s = k as f64 / pose_hz;
        let [lat_deg, lon_deg] = frame.to_geodetic(antenna_at(t_s));
        let t_nanos = (t_s * 1e9).round() as u64;
        timed.push((
            t_nanos,
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg: heading_rad.to_degrees(), sigma_m: None },
        ));
    }
    let range_hz = 10.0;
    for (i, (id, p)) in cones.iter().enumerate() {
        let phase_s = i as f64 / (range_hz * N_MAX_ANCHORS as f64);
        for k in 0..(duration_s * range_hz) as u64 {
            let t_s = phase_s + k as f64 / range_hz;
            if t_s >= duration_s {
                break;
            }
            let tag = lever.tag_from_antenna(antenna_at(t_s), heading_rad);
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
    let config = ProposedConfig::paper();
    let net = ProposedNet::seeded(&config, &burn::tensor::Device::flex(), seed);
    let model_dir = dir.join("model-h256-untrained");
    ProposedDenoiser::new(net, config, None, Vec::new()).save(&model_dir)?;
    Ok(model_dir)
}

/// Run the bench; prints and returns the Markdown table.
pub fn run(args: &LatencyArgs) -> anyhow::Result<String> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let log = std::path::absolute(args.out.join("twelve-cones.log"))?;
    std::fs::write(&log, eventlog::to_text(&twelve_cone_drive(args.duration_s, args.seed)))
        .with_context(|| format!("writing {}", log.display()))?;
    let model = match &args.model {
        Some(m) => std::path::absolute(m)?,
        None => std::path::absolute(default_model(&args.out, args.seed)?)?,
    };
    let mut pipeline = PipelineConfig::default();
    pipeline.ingest.source = ingest_service::service::SourceConfig::Log { path: log };
    pipeline.ingest.speed = 1.0;
    pipeline.denoiser.method = "proposed".into();
    pipeline.denoiser.model = Some(model.clone());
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
        let mut problems = outcome.problems.clone();
        problems.extend(outcome.summary.incomplete.iter().cloned());
        anyhow::bail!("the pipeline did not end cleanly: {}", problems.join("; "));
    }
    let s = &outcome.summary;
    let mut md = String::new();
    let _ = writeln!(md, "# Pipeline latency\n");
    let _ = writeln!(
        md,
        "Written by `cargo run --release -p conemap -- latency{}{}`: {} s of driving past {} cones replayed in real \
         time through every service as its own process ({} bins), denoiser `proposed` from `{}`{}; CPU latency limit: \
         {}. Host monotonic clock stamps carried by every bin; microseconds.\n",
        if args.no_visualiser { " --no-visualiser" } else { "" },
        if args.no_cpu_latency_limit { " --no-cpu-latency-limit" } else { "" },
        args.duration_s,
        N_MAX_ANCHORS,
        s.bins,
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

    // The hop alone, without a pipeline around it, at the bin rate and faster.
    let _ = writeln!(
        md,
        "\n## The IPC hop alone\n\n`conemap hop`: aligned bins from one process to another sleeping in a WaitSet, at a \
         fixed rate; hop is send stamp to receive stamp, send call is the sender's loan, stamp, send and notify. \
         Microseconds.\n\n| rate Hz | CPU latency limit | messages | hop p50 | hop p99 | send call p50 | send call p99 |\n\
         |---|---|---|---|---|---|---|"
    );
    let limits: &[bool] = if args.no_cpu_latency_limit { &[false] } else { &[true, false] };
    for (rate_hz, messages) in [(10.0, 200), (100.0, 1000), (1000.0, 2000)] {
        for &limit in limits {
            let r = crate::hop::measure(rate_hz, messages, limit)?;
            let _ = writeln!(
                md,
                "| {rate_hz} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} |",
                r.cpu_latency_limit, r.hop.count, r.hop.p50_us, r.hop.p99_us, r.send_call.p50_us, r.send_call.p99_us
            );
        }
    }
    println!("{md}");
    if let Some(path) = &args.markdown {
        std::fs::write(path, &md).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(md)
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
}
