//! `conemap-lab fleet-sim`: simulated vehicles, each a whole pipeline of its
//! own (separate processes, separate iceoryx2 instances) with its fleet
//! bridge, drive past one randomised held-out site one pass after another,
//! into one fleet service (in this process, over Zenoh on localhost). Between
//! passes a crew moves cones. After each pass the fleet's map is scored
//! against where the cones then are: the single pass's error, the fused
//! error, whether a moved cone is reported at its new place, and whether a
//! cone that stayed put was ever moved.
//!
//! Writes `OUT/fleet-sim.json` and `OUT/fleet-sim.md`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use formats::LocalFrame;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt as _, SeedableRng as _};
use serde::Serialize;

use conemap::cli::{drive_site, held_out_site, resolve_model};

/// The layout the fleet is simulated past unless `--layout` says otherwise:
/// a validation layout (a lane shift of eleven cones, passed twice in 112 s),
/// the one `reports/fleet/fleet-sim.md` reports.
pub const FLEET_SIM_LAYOUT: u64 = sim_feeder::sites::TEST_LAYOUTS_FROM + 54;
use conemap::launch::{self, RunPlan};
use conemap::pipeline::PipelineConfig;

/// `conemap-lab fleet-sim` arguments.
#[derive(Debug, clap::Args)]
pub struct FleetSimArgs {
    /// Simulated vehicles (each pass is driven by the next, in turn).
    #[arg(long, default_value_t = 2)]
    pub vehicles: u32,
    /// Passes in all.
    #[arg(long, default_value_t = 10)]
    pub passes: u32,
    /// The held-out layout driven past (from 1000000).
    #[arg(long, default_value_t = FLEET_SIM_LAYOUT)]
    pub layout: u64,
    /// Seed: pass `p` drives with simulator seed `seed + p`; the crew's moves are drawn from it.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Before every this many passes (from the first such pass on) the crew
    /// moves one cone, drawn at random; 0: never.
    #[arg(long, default_value_t = 5)]
    pub move_every: u32,
    /// How far a moved cone is moved, metres (a random direction).
    #[arg(long, default_value_t = 2.0)]
    pub move_m: f64,
    /// A moved cone is "at its new place" once the feed puts it within this of it, metres.
    #[arg(long, default_value_t = 0.5)]
    pub at_place_m: f64,
    /// Feed speed against sensor time (0: as fast as each pipeline takes it).
    #[arg(long, default_value_t = 0.0)]
    pub speed: f64,
    /// Denoising method of every vehicle (default: the `conemap run` default).
    #[arg(long)]
    pub method: Option<denoisers::MethodName>,
    /// Output directory (each pass's run under `OUT/passes/`, the fleet's store under `OUT/fleet`).
    #[arg(long, default_value = "out/fleet-sim")]
    pub out: PathBuf,
    /// Also write fleet-sim.md and fleet-sim.json here (e.g. reports/fleet).
    #[arg(long)]
    pub docs: Option<PathBuf>,
    /// Where the fleet serves HTTP while the passes run.
    #[arg(long, default_value = "127.0.0.1:0")]
    pub http: std::net::SocketAddr,
}

/// One pass, scored.
#[derive(Debug, Clone, Serialize)]
pub struct PassRow {
    /// Pass index.
    pub pass: u32,
    /// Which vehicle drove it.
    pub vehicle: String,
    /// Cones the crew moved just before it: `(radio id, [east, north] m)`.
    pub moved_before: Vec<(u32, [f64; 2])>,
    /// Median error of the pass's own localised cones, m.
    pub single_median_m: Option<f64>,
    /// Median error of the fleet's cones after the pass, m.
    pub fused_median_m: Option<f64>,
    /// The fleet's cones after the pass, and the true ones.
    pub fused_cones: usize,
    /// True cones.
    pub true_cones: usize,
    /// Wall seconds of the pass's pipeline.
    pub wall_s: f64,
}

/// One crew move, followed.
#[derive(Debug, Clone, Serialize)]
pub struct MoveRow {
    /// The cone.
    pub anchor_id: u32,
    /// The pass driven first after it moved.
    pub before_pass: u32,
    /// Passes driven (from that one) until the feed put it within `at_place_m` of its new place.
    pub passes_to_new_place: Option<u32>,
}

/// What `fleet-sim` writes.
#[derive(Debug, Clone, Serialize)]
pub struct FleetSimReport {
    /// The layout and its cones.
    pub layout: u64,
    /// Vehicles.
    pub vehicles: u32,
    /// Seed.
    pub seed: u64,
    /// Method of every vehicle.
    pub method: String,
    /// Every pass.
    pub passes: Vec<PassRow>,
    /// Every move.
    pub moves: Vec<MoveRow>,
    /// Times the fleet gave a cone a new track (moved it) with no crew move
    /// since its last one: must be 0.
    pub stationary_moved: u32,
    /// After the first 10 passes (or all, if fewer): the fused median error of
    /// the cones not moved so far over the median single-pass error of the same
    /// cones over those passes.
    pub fused_over_single_at_10: Option<f64>,
    /// The fleet's counters at the end.
    pub fleet: serde_json::Value,
}

/// The nearest-rank median ([`formats::stats::median`]), none for none.
fn median(v: Vec<f64>) -> Option<f64> {
    (!v.is_empty()).then(|| formats::stats::median(&v))
}

/// Run the simulated fleet; the report is also written to `OUT`.
pub fn run(args: &FleetSimArgs) -> anyhow::Result<FleetSimReport> {
    anyhow::ensure!(args.vehicles >= 1 && args.passes >= 1, "--vehicles and --passes must be at least 1");
    anyhow::ensure!(args.move_m.is_finite() && args.move_m >= 0.0, "--move-m {}: a distance", args.move_m);
    let site = held_out_site(args.layout)?;
    let frame = LocalFrame::new(site.origin_lat_lon_deg[0], site.origin_lat_lon_deg[1]);
    let out = std::path::absolute(&args.out)?;
    let _ = std::fs::remove_dir_all(out.join("vehicles"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let local = conemap::fleet::LocalFleet::start(out.join("fleet"), args.http)?;
    let endpoint = local.endpoint.clone();
    println!("fleet: feed http://{0}/wzdx, page http://{0}/ (zenoh {endpoint})", local.http());

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed ^ 0xF1EE7);
    let mut moved: BTreeMap<u32, [f64; 2]> = BTreeMap::new();
    let mut rows = Vec::new();
    let mut moves: Vec<MoveRow> = Vec::new();
    let mut tracks: BTreeMap<u32, u64> = BTreeMap::new();
    // Cones moved by the crew whose move the fleet has not yet followed with a new track.
    let mut unfollowed: std::collections::BTreeSet<u32> = std::collections::BTreeSet::new();
    let mut stationary_moved = 0;
    let mut method = String::new();
    // (pass, cone, error) of every pass's own localised cones.
    let mut single_errors: Vec<(u32, u32, f64)> = Vec::new();
    let mut fused_over_single_at_10 = None;
    let ratio_after = args.passes.min(10);
    let bar = ProgressBar::new(u64::from(args.passes));
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} passes {msg} [{elapsed}]")?);
    for p in 0..args.passes {
        let mut moved_before = Vec::new();
        if args.move_every > 0 && p > 0 && p % args.move_every == 0 && args.move_m > 0.0 {
            let cone = site.cones[rng.random_range(0..site.cones.len())].anchor_id;
            let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let by = [args.move_m * angle.cos(), args.move_m * angle.sin()];
            let total = moved.entry(cone).or_insert([0.0, 0.0]);
            *total = [total[0] + by[0], total[1] + by[1]];
            moved_before.push((cone, by));
            unfollowed.insert(cone);
            moves.push(MoveRow { anchor_id: cone, before_pass: p, passes_to_new_place: None });
        }
        let vehicle = format!("sim-{}", p % args.vehicles);
        let mut pipeline = PipelineConfig::default();
        drive_site(
            &mut pipeline,
            args.layout,
            args.seed + u64::from(p),
            moved.iter().map(|(k, v)| (*k, *v)).collect(),
            None,
        )?;
        pipeline.ingest.speed = args.speed;
        if let Some(m) = &args.method {
            pipeline.denoiser.method = *m;
        }
        pipeline.fleet = Some(true);
        pipeline.fleet_bridge.vehicle = vehicle.clone();
        pipeline.fleet_bridge.zenoh.connect = vec![endpoint.clone()];
        pipeline.fleet_bridge.state = out.join("vehicles").join(format!("{vehicle}.json"));
        pipeline.check()?;
        resolve_model(&mut pipeline, None)?;
        pipeline.denoiser.method.as_str().clone_into(&mut method);
        let plan = RunPlan {
            out: out.join("passes").join(format!("{p:03}")),
            instance: format!("fleetsim-{}-{p}", std::process::id()),
            pipeline,
            visualiser: false,
            event_log: false,
            limit_cpu_latency: false,
            record_ranges: false,
            fleet_bridge: true,
        };
        let started = Instant::now();
        let outcome = launch::run(&plan)?;
        anyhow::ensure!(outcome.all_ok(), "pass {p} ({vehicle}) did not end cleanly: {}", outcome.problems_text());
        let truth: BTreeMap<u32, [f64; 2]> = site
            .clone()
            .with_moved(&moved.iter().map(|(k, v)| (*k, *v)).collect::<Vec<_>>())
            .map_err(anyhow::Error::msg)?
            .cones_geodetic()
            .into_iter()
            .map(|(id, lat, lon)| (id, frame.to_local(lat, lon)))
            .collect();
        let single: Vec<f64> = outcome.summary.cones.iter().filter_map(|c| c.error_m).collect();
        single_errors.extend(outcome.summary.cones.iter().filter_map(|c| Some((p, c.anchor_id, c.error_m?))));
        let served = local.served();
        let mut fused = Vec::new();
        let mut fused_unmoved = Vec::new();
        for c in &served.feed.page.cones {
            let Some(id) = c.anchor_id else { continue };
            let Some(t) = truth.get(&id) else { continue };
            let at = frame.to_local(c.lat_deg, c.lon_deg);
            let error = (at[0] - t[0]).hypot(at[1] - t[1]);
            if c.passes > 0 {
                fused.push(error);
                if !moved.contains_key(&id) {
                    fused_unmoved.push(error);
                }
            }
            // A new track for a cone is the fleet moving it: right once after each crew move, wrong otherwise.
            if let Some(previous) = tracks.insert(id, c.track_id)
                && previous != c.track_id
                && !unfollowed.remove(&id)
            {
                stationary_moved += 1;
            }
            for m in moves.iter_mut().filter(|m| m.anchor_id == id && m.passes_to_new_place.is_none()) {
                if error <= args.at_place_m && c.passes > 0 {
                    m.passes_to_new_place = Some(p - m.before_pass + 1);
                }
            }
        }
        if p + 1 == ratio_after {
            // Over the cones not moved so far, in both.
            let single_unmoved: Vec<f64> =
                single_errors.iter().filter(|(_, id, _)| !moved.contains_key(id)).map(|(_, _, e)| *e).collect();
            fused_over_single_at_10 = median(fused_unmoved).zip(median(single_unmoved)).map(|(f, s)| f / s);
        }
        let row = PassRow {
            pass: p,
            vehicle,
            moved_before,
            single_median_m: median(single),
            fused_median_m: median(fused),
            fused_cones: served.feed.page.cones.len(),
            true_cones: truth.len(),
            wall_s: started.elapsed().as_secs_f64(),
        };
        bar.set_message(format!(
            "single {:.3} m, fused {:.3} m",
            row.single_median_m.unwrap_or(f64::NAN),
            row.fused_median_m.unwrap_or(f64::NAN)
        ));
        bar.inc(1);
        rows.push(row);
    }
    bar.finish();
    let fleet = serde_json::to_value(&local.served().health)?;
    local.stop()?;
    let report = FleetSimReport {
        layout: args.layout,
        vehicles: args.vehicles,
        seed: args.seed,
        method,
        passes: rows,
        moves,
        stationary_moved,
        fused_over_single_at_10,
        fleet,
    };
    for dir in std::iter::once(&out).chain(args.docs.as_ref()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(dir.join("fleet-sim.json"), serde_json::to_vec_pretty(&report)?)?;
        std::fs::write(dir.join("fleet-sim.md"), markdown(&report, args))?;
    }
    Ok(report)
}

fn markdown(r: &FleetSimReport, args: &FleetSimArgs) -> String {
    let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
    let mut s = format!(
        "# Simulated fleet: {} vehicles, {} passes past held-out layout {}\n\n\
         Written by `conemap-lab fleet-sim --vehicles {} --passes {} --layout {} --seed {} --move-every {} --move-m {}`. \
         Every pass is a whole pipeline (method `{}`) with its fleet bridge, into one fleet service over Zenoh on \
         localhost. Layout {} is held out: no shipped model was trained on it.\n\n",
        r.vehicles,
        r.passes.len(),
        r.layout,
        r.vehicles,
        args.passes,
        r.layout,
        r.seed,
        args.move_every,
        args.move_m,
        r.method,
        r.layout
    );
    s += &format!(
        "- Fused after {} passes over single pass (median error, cones not moved by then): **{}** (must be at most 0.5 at 10)\n",
        r.passes.len().min(10),
        f(r.fused_over_single_at_10)
    );
    let worst = r.moves.iter().map(|m| m.passes_to_new_place).max().flatten();
    let all_found = r.moves.iter().all(|m| m.passes_to_new_place.is_some());
    s += &format!(
        "- Moved cones ({} moves of {} m): reported within {} m of the new place within **{}** passes{} (must be at most 3)\n",
        r.moves.len(),
        args.move_m,
        args.at_place_m,
        worst.map_or("-".into(), |w| w.to_string()),
        if all_found { "" } else { "; some never were" }
    );
    s += &format!("- Cones that stayed put but were moved by the fleet: **{}** (must be 0)\n\n", r.stationary_moved);
    s += "| pass | vehicle | moved before | single-pass median m | fused median m | fleet cones / true | wall s |\n|---|---|---|---|---|---|---|\n";
    for p in &r.passes {
        let moved: Vec<String> = p.moved_before.iter().map(|(id, _)| id.to_string()).collect();
        s += &format!(
            "| {} | {} | {} | {} | {} | {} / {} | {:.1} |\n",
            p.pass,
            p.vehicle,
            moved.join(" "),
            f(p.single_median_m),
            f(p.fused_median_m),
            p.fused_cones,
            p.true_cones,
            p.wall_s
        );
    }
    s += "\n| moved cone | before pass | passes to the new place |\n|---|---|---|\n";
    for m in &r.moves {
        s += &format!(
            "| {} | {} | {} |\n",
            m.anchor_id,
            m.before_pass,
            m.passes_to_new_place.map_or("never".into(), |n| n.to_string())
        );
    }
    s
}
