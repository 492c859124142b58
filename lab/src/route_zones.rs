//! `conemap-lab eval-route`: each zone of a route against the same zone alone.
//!
//! One `conemap run --sim route` maps every zone of the route; then each
//! zone runs alone three ways:
//! - passed as the route passes it: the same route with that zone's radios
//!   only (`--sim route --alone L`), so the same poses and the same ranges,
//!   without the hours and the other zones. This is the control of what a
//!   long run past many zones costs a zone;
//! - as a site of its own (`--sim site --layout L`), at the site's own pass
//!   speeds: two to eight passes at lateral offsets and bends of its own;
//! - the same site with every pass at the speed the route passes that zone
//!   (`--pass-speed`, the median of its passes').
//!
//! Every run is at `--speed 0` without the visualiser. Each zone's score is
//! the median error of its published cones, the cone the crew moved between
//! the route's passes left out of all four. The route's map is also checked
//! zone by zone: each true zone's published cones should make one mapped
//! zone of their own (none split, none merged). The report (`report.json`,
//! `report.md`) has the zones side by side, and the median of the zones'
//! medians of each.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};
use serde::Serialize;

use conemap::cli::{DEFAULT_LAYOUT, DEFAULT_ROUTE_S, EXIT_INCOMPLETE};
use conemap::summary::{PUBLISHED_STATUSES, Summary};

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
    /// The pipeline's settings for every run (`conemap run --config`), e.g.
    /// a mapper setting tried on validation layouts.
    #[arg(long)]
    pub config: Option<PathBuf>,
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
    /// Median error of its published cones alone, passed as the route passes it, m.
    pub alone_on_route_m: Option<f64>,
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
    /// The settings file every run took, if any.
    pub config: Option<String>,
    /// Zone by zone.
    pub rows: Vec<ZoneRow>,
    /// Medians over the zones scored in all four of their medians, m.
    pub median_alone_on_route_m: f64,
    pub median_alone_m: f64,
    pub median_alone_at_route_speed_m: f64,
    pub median_route_m: f64,
    /// Zones scored in all four.
    pub zones_scored: usize,
    /// Of those, zones whose route median is at most 1.1x its median alone
    /// passed as on the route, alone, and alone at the route's speed.
    pub within_1_1_of_alone_on_route: usize,
    pub within_1_1_of_alone: usize,
    pub within_1_1_of_alone_at_route_speed: usize,
    /// Runs whose summary was not complete (lost or refused something), by directory.
    pub incomplete_runs: Vec<String>,
    /// The route's map against its true zones.
    pub zoning: Zoning,
}

/// The route's mapped zones against its true ones.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Zoning {
    /// True zones with a published cone.
    pub true_zones: usize,
    /// Zones in the route's map.
    pub mapped_zones: usize,
    /// True zones whose published cones make exactly one mapped zone that
    /// holds no other zone's cone.
    pub one_to_one: usize,
    /// True zones whose cones fall in two or more mapped zones.
    pub split: Vec<u64>,
    /// Mapped zones (by key radio id) holding cones of two or more true zones.
    pub merged: Vec<u32>,
}

/// How the zones of `map` cover `truth` (each true zone's layout and its
/// cones' radio ids).
pub fn zoning(map: &[mapper::zones::MappedZone], truth: &[(u64, Vec<u32>)]) -> Zoning {
    let zone_of = |id: u32| truth.iter().find(|(_, ids)| ids.contains(&id)).map(|(layout, _)| *layout);
    let merged: Vec<u32> = map
        .iter()
        .filter(|z| {
            let mut layouts: Vec<Option<u64>> = z.anchor_ids.iter().map(|&id| zone_of(id)).collect();
            layouts.sort_unstable();
            layouts.dedup();
            layouts.len() > 1
        })
        .map(|z| z.key_anchor_id)
        .collect();
    let mut out = Zoning { mapped_zones: map.len(), merged, ..Zoning::default() };
    for (layout, ids) in truth {
        let holding: Vec<&mapper::zones::MappedZone> =
            map.iter().filter(|z| z.anchor_ids.iter().any(|id| ids.contains(id))).collect();
        match holding.as_slice() {
            [] => continue,
            [one] => {
                out.true_zones += 1;
                if !out.merged.contains(&one.key_anchor_id) {
                    out.one_to_one += 1;
                }
            }
            _ => {
                out.true_zones += 1;
                out.split.push(*layout);
            }
        }
    }
    out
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
    Ok(Summary::read(&summary)?)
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
        alone: None,
    };
    let route = conemap::cli::route(&spec)?;
    let pid = std::process::id();
    let seed = args.seed.to_string();
    let bar = indicatif::ProgressBar::new(1 + 3 * route.zones.len() as u64);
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
    let with_config = |mut run_args: Vec<String>| {
        if let Some(c) = &args.config {
            run_args.extend(["--config".to_string(), c.display().to_string()]);
        }
        run_args
    };
    let route_args = with_config(route_args);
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
        let site = conemap::cli::held_out_site(layout)?;
        // The moved cone is the route's (by its id there); the site's cones in the same order.
        let moved = zone.cones.iter().position(|c| Some(c.anchor_id) == zone.moved);
        let keep = |k: usize| Some(k) != moved;
        let route_ids: Vec<u32> =
            zone.cones.iter().enumerate().filter(|(k, _)| keep(*k)).map(|(_, c)| c.anchor_id).collect();
        let site_ids: Vec<u32> =
            site.cones.iter().enumerate().filter(|(k, _)| keep(*k)).map(|(_, c)| c.anchor_id).collect();
        let mut on_route_args = route_args.clone();
        on_route_args.extend(["--alone".to_string(), layout.to_string()]);
        let on_route_out = args.out.join(format!("alone-on-route/{layout}"));
        let alone_on_route = run(&on_route_args, &on_route_out, &format!("evr-{pid}-{layout}-r"), args.resume)?;
        note(&alone_on_route, &on_route_out);
        bar.inc(1);
        let site_args =
            with_config(["--sim", "site", "--layout", &layout.to_string(), "--seed", &seed].map(String::from).to_vec());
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
            alone_on_route_m: zone_median(&alone_on_route, &route_ids),
            alone_m: zone_median(&alone, &site_ids),
            alone_at_route_speed_m: at_speed.as_ref().and_then(|s| zone_median(s, &site_ids)),
            route_m: zone_median(&on_route, &route_ids),
        });
    }
    bar.finish_and_clear();
    let map_file = args.out.join("route/map.json");
    let map: mapper::map_file::MapFile =
        serde_json::from_slice(&std::fs::read(&map_file).with_context(|| format!("reading {}", map_file.display()))?)
            .with_context(|| format!("{} is not a map file", map_file.display()))?;
    let published: Vec<u32> = on_route
        .cones
        .iter()
        .filter(|c| PUBLISHED_STATUSES.contains(&c.status.as_str()))
        .map(|c| c.anchor_id)
        .collect();
    let truth: Vec<(u64, Vec<u32>)> = route
        .zones
        .iter()
        .map(|z| (z.layout_id, z.cones.iter().map(|c| c.anchor_id).filter(|id| published.contains(id)).collect()))
        .collect();
    let scored: Vec<[f64; 4]> = rows
        .iter()
        .filter_map(|r| Some([r.alone_on_route_m?, r.alone_m?, r.alone_at_route_speed_m?, r.route_m?]))
        .collect();
    let of = |k: usize| median(&scored.iter().map(|s| s[k]).collect::<Vec<_>>()).unwrap_or(f64::NAN);
    let within = |k: usize| scored.iter().filter(|s| s[3] <= 1.1 * s[k]).count();
    let report = RouteZonesReport {
        layout: args.layout,
        zones: args.zones,
        duration_s: args.duration_s,
        moved_share: args.moved_share,
        seed: args.seed,
        config: args.config.as_ref().map(|p| p.display().to_string()),
        median_alone_on_route_m: of(0),
        median_alone_m: of(1),
        median_alone_at_route_speed_m: of(2),
        median_route_m: of(3),
        zones_scored: scored.len(),
        within_1_1_of_alone_on_route: within(0),
        within_1_1_of_alone: within(1),
        within_1_1_of_alone_at_route_speed: within(2),
        incomplete_runs: incomplete,
        zoning: zoning(&map.zones, &truth),
        rows,
    };
    std::fs::write(args.out.join("report.json"), serde_json::to_vec_pretty(&report)?)?;
    std::fs::write(args.out.join("report.md"), markdown(&report))?;
    println!(
        "eval-route: median of zone medians {:.3} m on the route, {:.3} m alone passed as on the route ({:.2}x), {:.3} m alone ({:.2}x), {:.3} m alone at the route's speed ({:.2}x); {}",
        report.median_route_m,
        report.median_alone_on_route_m,
        report.median_route_m / report.median_alone_on_route_m,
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
    let config = r.config.as_ref().map(|c| format!(" --config {c}")).unwrap_or_default();
    let chosen = if r.layout >= sim_feeder::sites::FINAL_TEST_LAYOUTS_FROM {
        "nothing was chosen on these layouts"
    } else {
        "these are validation layouts, where settings are chosen"
    };
    let _ = writeln!(
        s,
        "# Each zone of a route against the same zone alone\n\nWritten by `conemap-lab eval-route --zones {} --layout {} \
         --duration-s {} --moved-share {} --seed {}{config}`. The route: `conemap run --sim route` past held-out layouts \
         {}..{last}, out and back. Each zone alone three ways: passed as the route passes it (the same route with \
         that zone's radios only, `--sim route --alone L`: the same poses and ranges, without the hours and the \
         other zones); as a site of its own (`--sim site --layout L`), at its own pass speeds; and that site with \
         every pass at the route's speed by it (`--pass-speed`, the median of its passes'). Every run at `--speed \
         0`. A zone's figure is the median error of its published cones, the cone the crew moved between the \
         route's passes left out; {chosen}.\n",
        r.zones, r.layout, r.duration_s, r.moved_share, r.seed, r.layout
    );
    let x = |v: f64| r.median_route_m / v;
    let _ = writeln!(
        s,
        "Median of the {} zones' medians: **{:.3} m on the route**; alone passed as on the route {:.3} m ({:.2}x), \
         alone {:.3} m ({:.2}x), alone at the route's speed {:.3} m ({:.2}x). Zones within 1.1x: {} of alone passed \
         as on the route, {} of alone, {} of alone at the route's speed.\n",
        r.zones_scored,
        r.median_route_m,
        r.median_alone_on_route_m,
        x(r.median_alone_on_route_m),
        r.median_alone_m,
        x(r.median_alone_m),
        r.median_alone_at_route_speed_m,
        x(r.median_alone_at_route_speed_m),
        r.within_1_1_of_alone_on_route,
        r.within_1_1_of_alone,
        r.within_1_1_of_alone_at_route_speed
    );
    let z = &r.zoning;
    let list = |v: Vec<String>| if v.is_empty() { "none".to_string() } else { v.join(", ") };
    let _ = writeln!(
        s,
        "Zones in the route's map: {} for {} true zones with a published cone; {} one to one; split: {}; merged: {}.\n",
        z.mapped_zones,
        z.true_zones,
        z.one_to_one,
        list(z.split.iter().map(u64::to_string).collect()),
        list(z.merged.iter().map(|k| format!("zone of radio {k}")).collect())
    );
    if !r.incomplete_runs.is_empty() {
        let _ = writeln!(s, "Runs not complete (scored all the same): {}.\n", r.incomplete_runs.join(", "));
    }
    let _ = writeln!(
        s,
        "| layout | family | cones | route speeds (m/s) | alone, passed as on the route (m) | alone (m) | alone at \
         route speed (m) | route (m) |\n|---|---|---|---|---|---|---|---|"
    );
    let m = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    for row in &r.rows {
        let speeds: Vec<String> = row.route_speeds_mps.iter().map(|v| format!("{v:.1}")).collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            row.layout,
            row.family,
            row.cones,
            speeds.join(", "),
            m(row.alone_on_route_m),
            m(row.alone_m),
            m(row.alone_at_route_speed_m),
            m(row.route_m)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use mapper::zones::MappedZone;

    fn zone(key: u32, ids: &[u32]) -> MappedZone {
        MappedZone {
            key_anchor_id: key,
            anchor_ids: ids.to_vec(),
            heading_deg: None,
            impact: wzdx::VehicleImpact::Unknown,
        }
    }

    #[test]
    fn a_zone_split_or_two_merged_are_named_and_the_rest_count_one_to_one() {
        let truth = vec![(1, vec![1, 2, 3]), (2, vec![10, 11]), (3, vec![20, 21]), (4, vec![30]), (5, vec![])];
        let map = [zone(1, &[1, 2, 3]), zone(10, &[10]), zone(11, &[11]), zone(20, &[20, 21, 30])];
        let z = zoning(&map, &truth);
        assert_eq!(z.mapped_zones, 4);
        assert_eq!(z.true_zones, 4, "a zone with no published cone is not counted");
        assert_eq!(z.one_to_one, 1, "{z:?}");
        assert_eq!(z.split, vec![2]);
        assert_eq!(z.merged, vec![20]);
    }
}
