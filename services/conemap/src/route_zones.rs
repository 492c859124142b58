//! `conemap eval-route`: each zone of a route against the same zone alone.
//!
//! One `conemap run --sim route` maps every zone of the route; then each
//! zone's layout runs as a site of its own (`--sim site --layout L`) twice:
//! at the site's own pass speeds, and with every pass at the speed the
//! route passes that zone (`--pass-speed`, the mean of its passes'). Every
//! run is at `--speed 0` without the visualiser. Each zone's score is the
//! median error of its published cones, the cone the crew moved between
//! the route's passes left out of all three. The report
//! (`report.json`, `report.md`) has the zones side by side, and the median
//! of the zones' medians of each.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};
use serde::Serialize;

use crate::cli::{DEFAULT_LAYOUT, DEFAULT_ROUTE_S, EXIT_INCOMPLETE};
use crate::summary::{PUBLISHED_STATUSES, Summary};

/// The zone-by-zone comparison of a route.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalRouteArgs {
    /// Work zones along the road.
    #[arg(long, default_value_t = 24)]
    pub zones: usize,
    /// The first zone's layout (held-out ids only); zone k is layout + k.
    #[arg(long, default_value_t = DEFAULT_LAYOUT)]
    pub layout: u64,
    /// The route's driving, out and back, seconds.
    #[arg(long, default_value_t = DEFAULT_ROUTE_S)]
    pub duration_s: f64,
    /// Share of the zones where the crew moves a cone while the vehicle turns.
    #[arg(long, default_value_t = 0.25)]
    pub moved_share: f64,
    /// Simulator seed of every run.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Runs and the report go here.
    #[arg(long, default_value = "out/eval-route")]
    pub out: PathBuf,
    /// Keep runs already finished in `--out` (their summary.json).
    #[arg(long)]
    pub resume: bool,
}

/// One zone of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ZoneRow {
    /// Its layout id.
    pub layout: u64,
    /// Its site family.
    pub family: String,
    /// Cones scored (the moved one left out).
    pub cones: usize,
    /// The route's speed on each pass by it, m/s.
    pub route_speeds_mps: Vec<f64>,
    /// Median error of its published cones alone, at the site's own speeds, m.
    pub alone_m: Option<f64>,
    /// The same, every pass at the route's speed by the zone, m.
    pub alone_at_route_speed_m: Option<f64>,
    /// The same on the route, m.
    pub route_m: Option<f64>,
}

/// The report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RouteZonesReport {
    /// The route's first layout, zones, seconds, moved share and seed.
    pub layout: u64,
    pub zones: usize,
    pub duration_s: f64,
    pub moved_share: f64,
    pub seed: u64,
    /// Zone by zone.
    pub rows: Vec<ZoneRow>,
    /// Medians over the zones scored in all three of their medians, m.
    pub median_alone_m: f64,
    pub median_alone_at_route_speed_m: f64,
    pub median_route_m: f64,
    /// Zones scored in all three.
    pub zones_scored: usize,
    /// Of those, zones whose route median is at most 1.1x its median alone,
    /// and at most 1.1x alone at the route's speed.
    pub within_1_1_of_alone: usize,
    pub within_1_1_of_alone_at_route_speed: usize,
    /// Runs whose summary was not complete (lost or refused something), by directory.
    pub incomplete_runs: Vec<String>,
}

/// The median of `v` (none when empty).
fn median(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| formats::stats::median(v))
}

/// `conemap run ARGS --out OUT` as fast as it goes, unless `resume` finds it done; its summary.
fn run(args: &[String], out: &Path, instance: &str, resume: bool) -> anyhow::Result<Summary> {
    let summary = out.join("summary.json");
    if !(resume && summary.is_file()) {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let exe = std::env::current_exe().context("locating the conemap executable")?;
        let done = Command::new(exe)
            .arg("run")
            .args(args)
            .args(["--speed", "0", "--no-visualiser", "--no-event-log", "--no-cpu-latency-limit"])
            .args(["--instance", instance])
            .arg("--out")
            .arg(out)
            .output()
            .context("starting conemap run")?;
        std::fs::write(out.join("run.log"), [done.stdout.as_slice(), done.stderr.as_slice()].concat())?;
        if !(done.status.success() || done.status.code() == Some(i32::from(EXIT_INCOMPLETE))) {
            bail!("conemap run {} failed with {} (see {})", args.join(" "), done.status, out.join("run.log").display());
        }
    }
    serde_json::from_slice(&std::fs::read(&summary).with_context(|| format!("reading {}", summary.display()))?)
        .with_context(|| format!("{} is not a run summary", summary.display()))
}

/// The median error of the published cones of `summary` among `ids`.
fn zone_median(summary: &Summary, ids: &[u32]) -> Option<f64> {
    let errors: Vec<f64> = summary
        .cones
        .iter()
        .filter(|c| ids.contains(&c.anchor_id) && PUBLISHED_STATUSES.contains(&c.status.as_str()))
        .filter_map(|c| c.error_m)
        .collect();
    median(&errors)
}

/// Run the route and every zone alone, and write the report into `--out`.
pub fn run_eval(args: &EvalRouteArgs) -> anyhow::Result<RouteZonesReport> {
    let spec = ingest_service::source::RouteSpec {
        first_layout: args.layout,
        zones: args.zones,
        duration_s: args.duration_s,
        moved_share: args.moved_share,
    };
    let route = crate::cli::route(&spec)?;
    let pid = std::process::id();
    let seed = args.seed.to_string();
    let bar = indicatif::ProgressBar::new(1 + 2 * route.zones.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message("the route");
    let route_args: Vec<String> = [
        "--sim",
        "route",
        "--zones",
        &args.zones.to_string(),
        "--layout",
        &args.layout.to_string(),
        "--duration-s",
        &args.duration_s.to_string(),
        "--moved-share",
        &args.moved_share.to_string(),
        "--seed",
        &seed,
    ]
    .map(String::from)
    .to_vec();
    let mut incomplete = Vec::new();
    let mut note = |summary: &Summary, out: &Path| {
        if summary.status != "complete" {
            incomplete.push(out.display().to_string());
        }
    };
    let on_route = run(&route_args, &args.out.join("route"), &format!("evr-{pid}-route"), args.resume)?;
    note(&on_route, &args.out.join("route"));
    bar.inc(1);
    let mut rows = Vec::with_capacity(route.zones.len());
    for zone in &route.zones {
        let layout = zone.layout_id;
        bar.set_message(format!("layout {layout}"));
        let speeds = route.pass_speeds_mps(zone.station_m);
        let site = crate::cli::held_out_site(layout)?;
        // The moved cone is the route's (by its id there); the site's cones in the same order.
        let moved = zone.cones.iter().position(|c| Some(c.anchor_id) == zone.moved);
        let keep = |k: usize| Some(k) != moved;
        let route_ids: Vec<u32> =
            zone.cones.iter().enumerate().filter(|(k, _)| keep(*k)).map(|(_, c)| c.anchor_id).collect();
        let site_ids: Vec<u32> =
            site.cones.iter().enumerate().filter(|(k, _)| keep(*k)).map(|(_, c)| c.anchor_id).collect();
        let site_args = ["--sim", "site", "--layout", &layout.to_string(), "--seed", &seed].map(String::from).to_vec();
        let alone_out = args.out.join(format!("alone/{layout}"));
        let alone = run(&site_args, &alone_out, &format!("evr-{pid}-{layout}"), args.resume)?;
        note(&alone, &alone_out);
        bar.inc(1);
        let at_speed = match median(&speeds) {
            Some(v) => {
                let mut fast = site_args.clone();
                fast.extend(["--pass-speed".to_string(), format!("{v:.2}")]);
                let out = args.out.join(format!("alone-at-route-speed/{layout}"));
                let summary = run(&fast, &out, &format!("evr-{pid}-{layout}-fast"), args.resume)?;
                note(&summary, &out);
                Some(summary)
            }
            None => None,
        };
        bar.inc(1);
        rows.push(ZoneRow {
            layout,
            family: zone.family.clone(),
            cones: route_ids.len(),
            route_speeds_mps: speeds.iter().map(|v| (v * 100.0).round() / 100.0).collect(),
            alone_m: zone_median(&alone, &site_ids),
            alone_at_route_speed_m: at_speed.as_ref().and_then(|s| zone_median(s, &site_ids)),
            route_m: zone_median(&on_route, &route_ids),
        });
    }
    bar.finish_and_clear();
    let scored: Vec<(f64, f64, f64)> =
        rows.iter().filter_map(|r| Some((r.alone_m?, r.alone_at_route_speed_m?, r.route_m?))).collect();
    let of = |f: fn(&(f64, f64, f64)) -> f64| median(&scored.iter().map(f).collect::<Vec<_>>()).unwrap_or(f64::NAN);
    let report = RouteZonesReport {
        layout: args.layout,
        zones: args.zones,
        duration_s: args.duration_s,
        moved_share: args.moved_share,
        seed: args.seed,
        median_alone_m: of(|s| s.0),
        median_alone_at_route_speed_m: of(|s| s.1),
        median_route_m: of(|s| s.2),
        zones_scored: scored.len(),
        within_1_1_of_alone: scored.iter().filter(|s| s.2 <= 1.1 * s.0).count(),
        within_1_1_of_alone_at_route_speed: scored.iter().filter(|s| s.2 <= 1.1 * s.1).count(),
        incomplete_runs: incomplete,
        rows,
    };
    std::fs::write(args.out.join("report.json"), serde_json::to_vec_pretty(&report)?)?;
    std::fs::write(args.out.join("report.md"), markdown(&report))?;
    println!(
        "eval-route: median of zone medians {:.3} m on the route, {:.3} m alone ({:.2}x), {:.3} m alone at the route's speed ({:.2}x); {}",
        report.median_route_m,
        report.median_alone_m,
        report.median_route_m / report.median_alone_m,
        report.median_alone_at_route_speed_m,
        report.median_route_m / report.median_alone_at_route_speed_m,
        args.out.join("report.md").display()
    );
    Ok(report)
}

/// The report for people.
fn markdown(r: &RouteZonesReport) -> String {
    let mut s = String::new();
    let last = r.layout + r.zones as u64 - 1;
    let _ = writeln!(
        s,
        "# Each zone of a route against the same zone alone\n\nWritten by `conemap eval-route --zones {} --layout {} \
         --duration-s {} --moved-share {} --seed {}`. The route: `conemap run --sim route` past held-out layouts \
         {}..{last}, out and back. Alone: each layout as a site of its own (`--sim site --layout L`), at its own pass \
         speeds and with every pass at the route's speed by it (`--pass-speed`, the median of its passes'). Every run \
         at `--speed 0`. A zone's figure is the median error of its published cones, the cone the crew moved between \
         the route's passes left out; nothing was chosen on these layouts.\n",
        r.zones, r.layout, r.duration_s, r.moved_share, r.seed, r.layout
    );
    let _ = writeln!(
        s,
        "Median of the {} zones' medians: **{:.3} m on the route**, {:.3} m alone ({:.2}x), {:.3} m alone at the \
         route's speed ({:.2}x). Zones within 1.1x of alone: {}; of alone at the route's speed: {}.\n",
        r.zones_scored,
        r.median_route_m,
        r.median_alone_m,
        r.median_route_m / r.median_alone_m,
        r.median_alone_at_route_speed_m,
        r.median_route_m / r.median_alone_at_route_speed_m,
        r.within_1_1_of_alone,
        r.within_1_1_of_alone_at_route_speed
    );
    if !r.incomplete_runs.is_empty() {
        let _ = writeln!(s, "Runs not complete (scored all the same): {}.\n", r.incomplete_runs.join(", "));
    }
    let _ = writeln!(
        s,
        "| layout | family | cones | route speeds (m/s) | alone (m) | alone at route speed (m) | route (m) |\n|---|---|---|---|---|---|---|"
    );
    let m = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    for row in &r.rows {
        let speeds: Vec<String> = row.route_speeds_mps.iter().map(|v| format!("{v:.1}")).collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            row.layout,
            row.family,
            row.cones,
            speeds.join(", "),
            m(row.alone_m),
            m(row.alone_at_route_speed_m),
            m(row.route_m)
        );
    }
    s
}
