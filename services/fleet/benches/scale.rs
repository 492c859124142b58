//! The fleet at scale: one fleet service (its own process) and simulated
//! vehicles publishing their pass reports over Zenoh at 1 Hz each, for
//! minutes. Midway every publisher pauses, the service is killed (SIGKILL)
//! and started again, and its map must come back unchanged. Prints a table
//! and writes `OUT/scale.json` and `OUT/scale.md`.
//!
//! `cargo bench -p fleet --bench scale -- --vehicles 1000 --minutes 10 --out reports/fleet`
//!
//! Under `cargo test` (no `--bench` flag) it runs a small fleet for 15 s
//! instead, into a temporary directory, and fails unless the map came back
//! whole after the kill and nothing was lost before it.
//!
//! What is measured:
//! * **update to feed**: each report's age when the feed served with it went
//!   up (the service's `age_at_feed_us`: publishers stamp their send time
//!   into `end_unix_nanos`), p50/p99/max, before the kill and after it;
//! * the service's resident memory, sampled every 2 s;
//! * messages sent and taken in: what Zenoh dropped under load (its
//!   publishers drop rather than block, as a vehicle's do) is the difference,
//!   counted, never silent;
//! * the kill and restart: the cones before and after, compared whole.

#![allow(clippy::expect_used, clippy::unwrap_used, clippy::print_stdout)]

use std::path::PathBuf;
use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use clap::Parser;
use fleet::report::{ConeReport, PassReport};
use fleet::service::{FleetConfig, ZenohSettings, now_unix_nanos, start, vehicle_key};
use formats::LocalFrame;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde_json::{Value, json};

/// Set in the service's process: `STORE|HTTP|ZENOH ENDPOINT`.
const SERVE_ENV: &str = "CONEMAP_FLEET_SCALE_SERVE";

#[derive(Debug, Parser)]
struct Args {
    /// Simulated vehicles, each publishing once a second.
    #[arg(long, default_value_t = 1000)]
    vehicles: usize,
    /// Minutes of publishing.
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Work zones the vehicles drive past (ten cones each).
    #[arg(long, default_value_t = 100)]
    sites: usize,
    /// Seconds per pass (each vehicle closes one and opens the next this often).
    #[arg(long, default_value_t = 30.0)]
    pass_s: f64,
    /// Zenoh sessions the vehicles share (one task each).
    #[arg(long, default_value_t = 8)]
    sessions: usize,
    /// Kill and restart the service after this share of the run.
    #[arg(long, default_value_t = 0.5)]
    kill_at: f64,
    /// Where scale.json and scale.md go (relative: to the workspace root,
    /// not the package directory `cargo bench` runs in).
    #[arg(long, default_value = "target/fleet-scale")]
    out: PathBuf,
    /// Seed of the sites and the noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Passed by `cargo bench`.
    #[arg(long, hide = true)]
    bench: bool,
}

fn serve(spec: &str) -> anyhow::Result<()> {
    let mut parts = spec.split('|');
    let (store, http, zenoh) = (parts.next().unwrap(), parts.next().unwrap(), parts.next().unwrap());
    let config = FleetConfig {
        store: store.into(),
        http: http.parse()?,
        zenoh: ZenohSettings { listen: vec![zenoh.into()], ..ZenohSettings::default() },
        ..FleetConfig::default()
    };
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(async {
        let running = start(config, async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).unwrap();
            term.recv().await;
        })
        .await?;
        Ok(running.task.await??)
    })
}

struct Server {
    child: Child,
}

fn spawn_server(spec: &str, base: &str) -> Server {
    let child = Command::new(std::env::current_exe().unwrap()).env(SERVE_ENV, spec).spawn().unwrap();
    let server = Server { child };
    let started = Instant::now();
    while get(&format!("{base}/health")).is_none() {
        assert!(started.elapsed() < Duration::from_secs(120), "the fleet service did not come up");
        std::thread::sleep(Duration::from_millis(50));
    }
    server
}

fn get(url: &str) -> Option<Value> {
    let mut r = ureq::get(url).call().ok()?;
    serde_json::from_str(&r.body_mut().read_to_string().ok()?).ok()
}

fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse().ok())
}

/// One simulated vehicle.
struct Vehicle {
    id: String,
    site: usize,
    pass: u64,
    pass_started: Instant,
    pass_start_unix: u64,
    cones: Vec<ConeReport>,
    path: Vec<[f64; 2]>,
}

struct Site {
    frame: LocalFrame,
    cones: Vec<(u32, [f64; 2])>,
}

fn sites(n: usize, seed: u64) -> Vec<Site> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let jitter = Normal::new(0.0, 3.0).unwrap();
    (0..n)
        .map(|s| {
            // Ten zones a kilometre apart per row of latitude.
            let frame = LocalFrame::new(48.0 + 0.01 * (s / 10) as f64, 11.0 + 0.015 * (s % 10) as f64);
            let cones = (0..10u32)
                .map(|k| {
                    (
                        s as u32 * 100 + k,
                        [6.0 * f64::from(k) + jitter.sample(&mut rng), 4.0 + jitter.sample(&mut rng).abs()],
                    )
                })
                .collect();
            Site { frame, cones }
        })
        .collect()
}

impl Vehicle {
    /// A new pass: this pass's map of its site, with its own noise.
    fn open(&mut self, site: &Site, rng: &mut rand_chacha::ChaCha8Rng) {
        let noise = Normal::new(0.0, 0.1).unwrap();
        self.cones = site
            .cones
            .iter()
            .map(|(id, p)| {
                let noisy = [p[0] + noise.sample(rng), p[1] + noise.sample(rng)];
                ConeReport::at_local(&site.frame, Some(*id), noisy, [0.01, 0.0, 0.01], 100)
            })
            .collect();
        self.path = [[-30.0, 0.0], [90.0, 0.0]].iter().map(|p| site.frame.to_geodetic(*p)).collect();
        self.pass_started = Instant::now();
        self.pass_start_unix = now_unix_nanos();
    }

    fn report(&self, closed: bool) -> PassReport {
        PassReport {
            vehicle: self.id.clone(),
            pass: self.pass,
            closed,
            start_unix_nanos: self.pass_start_unix,
            // The send time: the service's age at feed is then publish to feed.
            end_unix_nanos: now_unix_nanos(),
            path: self.path.clone(),
            range_limit_m: 40.0,
            cones: self.cones.clone(),
        }
    }
}

/// What the publishing tasks share with the bench's loop.
#[derive(Clone)]
struct Control {
    sites: Arc<Vec<Site>>,
    pass: Duration,
    paused: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    failed: Arc<AtomicU64>,
}

/// Publish for the vehicles of one session until `stop`, skipping while `paused`.
async fn publish(endpoint: String, mut vehicles: Vec<Vehicle>, seed: u64, c: Control) {
    let Control { sites, pass, paused, stop, sent, failed } = c;
    let settings = ZenohSettings { mode: "client".into(), connect: vec![endpoint], ..ZenohSettings::default() };
    let session = zenoh::open(settings.config().unwrap()).await.unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for v in &mut vehicles {
        v.open(&sites[v.site], &mut rng);
    }
    let keys: Vec<String> = vehicles.iter().map(|v| vehicle_key(&v.id)).collect();
    // One vehicle per tick, so that each sends once a second, spread evenly.
    let mut tick = tokio::time::interval(Duration::from_secs(1) / vehicles.len().max(1) as u32);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut next = 0;
    while !stop.load(Ordering::Relaxed) {
        tick.tick().await;
        if paused.load(Ordering::Relaxed) {
            continue;
        }
        let v = &mut vehicles[next];
        let closed = v.pass_started.elapsed() >= pass;
        let body = serde_json::to_vec(&v.report(closed)).unwrap();
        match session.put(&keys[next], body).await {
            Ok(()) => sent.fetch_add(1, Ordering::Relaxed),
            Err(_) => failed.fetch_add(1, Ordering::Relaxed),
        };
        if closed {
            v.pass += 1;
            let site = v.site;
            v.open(&sites[site], &mut rng);
        }
        next = (next + 1) % vehicles.len();
    }
    let _ = session.close().await;
}

/// Wait until the service's report count stops moving (everything sent has been taken in).
fn settle(base: &str) -> Value {
    let mut last = get(&format!("{base}/health")).unwrap();
    loop {
        std::thread::sleep(Duration::from_millis(1500));
        let now = get(&format!("{base}/health")).unwrap();
        if now["counters"]["reports"] == last["counters"]["reports"] {
            return now;
        }
        last = now;
    }
}

fn main() -> anyhow::Result<()> {
    if let Ok(spec) = std::env::var(SERVE_ENV) {
        return serve(&spec);
    }
    // `cargo bench` passes --bench; `cargo test` passes none (but maybe its test filters).
    let smoke = !std::env::args().any(|a| a == "--bench");
    let mut args = if smoke { Args::parse_from(["scale"]) } else { Args::parse() };
    if smoke {
        args = Args {
            vehicles: 20,
            minutes: 0.25,
            sites: 2,
            pass_s: 4.0,
            sessions: 2,
            kill_at: 0.5,
            out: std::env::temp_dir().join(format!("conemap-fleet-scale-smoke-{}", std::process::id())),
            seed: args.seed,
            bench: false,
        };
    }
    let out = if args.out.is_relative() {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(&args.out)
    } else {
        args.out.clone()
    };
    let free = || std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let (http_port, zenoh_port) = (free(), free());
    let store = std::env::temp_dir().join(format!("conemap-fleet-scale-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&store);
    let endpoint = format!("tcp/127.0.0.1:{zenoh_port}");
    let spec = format!("{}|127.0.0.1:{http_port}|{endpoint}", store.display());
    let base = format!("http://127.0.0.1:{http_port}");
    let mut server = spawn_server(&spec, &base);

    let sites = Arc::new(sites(args.sites, args.seed));
    let paused = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let failed = Arc::new(AtomicU64::new(0));
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let mut groups: Vec<Vec<Vehicle>> = (0..args.sessions.max(1)).map(|_| Vec::new()).collect();
    for v in 0..args.vehicles {
        let n = groups.len();
        groups[v % n].push(Vehicle {
            id: format!("sim-{v:04}"),
            site: v % args.sites.max(1),
            pass: 0,
            pass_started: Instant::now(),
            pass_start_unix: 0,
            cones: Vec::new(),
            path: Vec::new(),
        });
    }
    let pass = Duration::from_secs_f64(args.pass_s);
    let control = Control {
        sites: sites.clone(),
        pass,
        paused: paused.clone(),
        stop: stop.clone(),
        sent: sent.clone(),
        failed: failed.clone(),
    };
    let tasks: Vec<_> = groups
        .into_iter()
        .enumerate()
        .map(|(i, vehicles)| rt.spawn(publish(endpoint.clone(), vehicles, args.seed + 1 + i as u64, control.clone())))
        .collect();

    let total = Duration::from_secs_f64(args.minutes * 60.0);
    let kill_at = total.mul_f64(args.kill_at.clamp(0.0, 1.0));
    let started = Instant::now();
    let mut rss: Vec<(f64, u64)> = Vec::new();
    let mut killed: Option<Value> = None;
    let mut last_print = Instant::now();
    let bar = indicatif::ProgressBar::new(total.as_secs());
    while started.elapsed() < total {
        std::thread::sleep(Duration::from_secs(2));
        if let Some(kib) = rss_kib(server.child.id()) {
            rss.push((started.elapsed().as_secs_f64(), kib));
        }
        bar.set_position(started.elapsed().as_secs());
        if last_print.elapsed() > Duration::from_secs(30) {
            last_print = Instant::now();
            if let Some(h) = get(&format!("{base}/health")) {
                bar.set_message(format!("cones {} age p99 {} us", h["cones"], h["age_at_feed_us"]["p99_us"]));
            }
        }
        if killed.is_none() && started.elapsed() >= kill_at {
            paused.store(true, Ordering::Relaxed);
            let before = settle(&base);
            let cones_before = get(&format!("{base}/cones.json")).unwrap();
            let sent_before = sent.load(Ordering::Relaxed);
            server.child.kill()?;
            server.child.wait()?;
            let t = Instant::now();
            server = spawn_server(&spec, &base);
            let restart_s = t.elapsed().as_secs_f64();
            let after = get(&format!("{base}/health")).unwrap();
            let cones_after = get(&format!("{base}/cones.json")).unwrap();
            killed = Some(json!({
                "at_s": started.elapsed().as_secs_f64(),
                "health_before": before,
                "health_after": after,
                "sent_before": sent_before,
                "cones_before": cones_before["cones"].as_array().map_or(0, Vec::len),
                "cones_equal": cones_before["cones"] == cones_after["cones"],
                "restart_s": restart_s,
            }));
            paused.store(false, Ordering::Relaxed);
        }
    }
    bar.finish();
    paused.store(true, Ordering::Relaxed);
    let last = settle(&base);
    stop.store(true, Ordering::Relaxed);
    for t in tasks {
        rt.block_on(t)?;
    }
    let sent = sent.load(Ordering::Relaxed);
    // Reports taken in: before the kill, plus since the restart (a restart rebuilds
    // the map from its store but counts afresh only what arrives).
    let taken = |h: &Value| h["counters"]["reports"].as_u64().unwrap_or(0) + h["undecodable"].as_u64().unwrap_or(0);
    let received = match &killed {
        Some(k) => taken(&k["health_before"]) + taken(&last) - taken(&k["health_after"]),
        None => taken(&last),
    };
    let _ = Command::new("kill").args(["-TERM", &server.child.id().to_string()]).status();
    server.child.wait()?;
    let rss_kib: Vec<u64> = rss.iter().map(|(_, k)| *k).collect();
    let result = json!({
        "vehicles": args.vehicles,
        "rate_hz_per_vehicle": 1.0,
        "minutes": args.minutes,
        "sites": args.sites,
        "pass_s": args.pass_s,
        "sessions": args.sessions,
        "sent": sent,
        "send_errors": failed.load(Ordering::Relaxed),
        "received": received,
        "lost_in_transport": sent.saturating_sub(received),
        // Before the kill (under load alone) and after it (including while the
        // sessions reconnected to the restarted service: a vehicle's open
        // passes are superseded by its next send, its closed ones resent until acknowledged).
        "lost_before_kill": killed.as_ref().map(|k| k["sent_before"].as_u64().unwrap_or(0).saturating_sub(taken(&k["health_before"]))),
        "final_health": last,
        "kill_restart": killed,
        "rss_kib": {
            "first": rss_kib.first(),
            "max": rss_kib.iter().max(),
            "last": rss_kib.last(),
            "samples": rss,
        },
    });
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("scale.json"), serde_json::to_vec_pretty(&result)?)?;
    let md = markdown(&result, &args);
    std::fs::write(out.join("scale.md"), &md)?;
    println!("{md}");
    let _ = std::fs::remove_dir_all(&store);
    if smoke {
        anyhow::ensure!(result["kill_restart"]["cones_equal"] == true, "the map did not come back whole: {result}");
        anyhow::ensure!(result["lost_before_kill"] == 0, "reports lost before the kill: {result}");
        anyhow::ensure!(result["final_health"]["cones"] == 20, "two sites of ten cones: {result}");
        std::fs::remove_dir_all(&out)?;
    }
    Ok(())
}

fn markdown(r: &Value, args: &Args) -> String {
    let k = &r["kill_restart"];
    let seg = |h: &Value| {
        format!(
            "p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (n = {})",
            h["p50_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
            h["p99_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
            h["max_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
            h["n"]
        )
    };
    let mib = |v: &Value| v.as_f64().map_or("-".into(), |k| format!("{:.1}", k / 1024.0));
    format!(
        "# The fleet at scale\n\n\
         Written by `cargo bench -p fleet --bench scale -- --vehicles {} --minutes {} --sites {} --pass-s {} --sessions {} --out {}`: \
         one fleet service in its own process; {} simulated vehicles publishing their open pass once a second over Zenoh \
         (TCP on localhost, {} client sessions), each closing a pass every {} s, past {} work zones of ten cones.\n\n\
         | figure | value |\n|---|---|\n\
         | messages sent | {} |\n\
         | taken in by the service | {} |\n\
         | lost in transport (counted: sent less taken in) | {} |\n\
         | of which before the kill (under load alone) | {} |\n\
         | update to feed, before the kill | {} |\n\
         | update to feed, after the restart | {} |\n\
         | resident memory, MiB: first / max / last sample | {} / {} / {} |\n\
         | cones in the feed at the end | {} |\n\
         | kill (SIGKILL) at | {:.0} s |\n\
         | cones before the kill / map equal after the restart | {} / {} |\n\
         | restart to serving | {:.2} s |\n\
         | what the restart found | {} |\n",
        args.vehicles,
        args.minutes,
        args.sites,
        args.pass_s,
        args.sessions,
        args.out.display(),
        args.vehicles,
        args.sessions,
        args.pass_s,
        args.sites,
        r["sent"],
        r["received"],
        r["lost_in_transport"],
        r["lost_before_kill"],
        seg(&k["health_before"]["age_at_feed_us"]),
        seg(&r["final_health"]["age_at_feed_us"]),
        mib(&r["rss_kib"]["first"]),
        mib(&r["rss_kib"]["max"]),
        mib(&r["rss_kib"]["last"]),
        r["final_health"]["cones"],
        k["at_s"].as_f64().unwrap_or(f64::NAN),
        k["cones_before"],
        k["cones_equal"],
        k["restart_s"].as_f64().unwrap_or(f64::NAN),
        k["health_after"]["recovered"],
    )
}
