//! `conemap-lab hop`: the IPC hop alone, between two processes. One process
//! publishes aligned bins at a fixed rate, the other waits as every stage
//! does (`Runtime::run_paced`: asleep in a WaitSet, awake and polling when
//! the next bin is due, see `runtime::pace`) and stamps each on arrival;
//! the histogram of arrival minus send is the one-way hop, without a
//! pipeline's compute around it. The sender's own send call is timed too:
//! at a low rate it is where a cold cache shows first.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::Context;
use ipc_types::{AlignedBin, Stage, topics};
use runtime::{Flow, LatencyHistogram, LatencySummary, PaceStats, Paced, Pacer, Runtime};

/// The hop bench's settings.
#[derive(Debug, Clone, clap::Parser)]
pub struct HopArgs {
    /// Messages per second (10: the pipeline's bin rate).
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// Messages to send.
    #[arg(long, default_value_t = 300)]
    pub messages: u64,
    /// Do not hold the 0 us CPU latency limit (as `conemap run` does by default).
    #[arg(long)]
    pub no_cpu_latency_limit: bool,
    /// The share of each period the receiver may poll for the next message
    /// (0: always asleep in the WaitSet until notified).
    #[arg(long, default_value_t = runtime::pace::DEFAULT_SPIN_SHARE)]
    pub spin_share: f64,
    /// Internal: run as the receiving process, writing the summary here.
    #[arg(long, hide = true)]
    pub receive_into: Option<PathBuf>,
    /// Internal: the instance to join.
    #[arg(long, hide = true)]
    pub instance: Option<String>,
}

/// What the receiving process writes.
#[derive(serde::Serialize, serde::Deserialize)]
struct Received {
    hop: LatencySummary,
    pace: PaceStats,
}

fn receive(instance: &str, out: &std::path::Path, spin_share: f64) -> anyhow::Result<()> {
    let rt = Runtime::new_named(instance, "hop-receiver", Stage::Denoiser)?;
    let sub = rt.subscriber::<AlignedBin>(topics::BINS)?;
    let mut hop = LatencyHistogram::new();
    let mut pacer = Pacer::new(spin_share);
    let ready = || sub.has_samples();
    let pace = pacer.enabled().then_some(Paced { pacer: &mut pacer, ready: &ready });
    rt.run_paced(&[sub.listener()], Duration::from_millis(100), pace, || {
        sub.drain(|b| {
            hop.record_span(
                b.header.stamp(Stage::Binner).sent_mono_nanos,
                b.header.stamp(Stage::Denoiser).received_mono_nanos,
            )
        });
        if sub.ended() { Flow::Stop } else { Flow::Continue }
    })?;
    let received = Received { hop: hop.summary(), pace: pacer.stats() };
    std::fs::write(out, serde_json::to_vec(&received)?).with_context(|| format!("writing {}", out.display()))
}

/// What one hop measurement gives.
#[derive(Debug, Clone)]
pub struct HopResult {
    /// Messages per second.
    pub rate_hz: f64,
    /// The CPU latency limit during the measurement: held, off, or why not held.
    pub cpu_latency_limit: String,
    /// Send stamp to receive stamp, in the receiving process.
    pub hop: LatencySummary,
    /// The sender's send call alone (loan, stamp, send, notify).
    pub send_call: LatencySummary,
    /// The share of each period the receiver could poll.
    pub spin_share: f64,
    /// What the receiver's anticipation did.
    pub pace: PaceStats,
}

impl HopResult {
    /// The receiver's polling as a share of the time measured.
    pub fn polled_share(&self) -> f64 {
        self.pace.polled_nanos as f64 * 1e-9 * self.rate_hz / self.hop.count.max(1) as f64
    }
}

/// Measure the hop: `messages` aligned bins at `rate_hz` to a receiving process.
pub fn measure(rate_hz: f64, messages: u64, limit_cpu_latency: bool, spin_share: f64) -> anyhow::Result<HopResult> {
    anyhow::ensure!(rate_hz > 0.0 && rate_hz.is_finite(), "--rate-hz must be positive");
    anyhow::ensure!((0.0..=0.5).contains(&spin_share), "--spin-share must be from 0 to 0.5");
    let (_limit, cpu_latency_limit) = conemap::launch::hold_cpu_latency(limit_cpu_latency);
    let instance = format!("conemap-hop-{}", std::process::id());
    let out = std::env::temp_dir().join(format!("{instance}.json"));
    let mut child = Command::new(std::env::current_exe()?)
        .args(["hop", "--instance", &instance, "--spin-share", &spin_share.to_string(), "--receive-into"])
        .arg(&out)
        .spawn()
        .context("starting the receiving process")?;
    let rt = Runtime::new_named(&instance, "hop-sender", Stage::Binner)?;
    let mut publisher = rt.publisher::<AlignedBin>(topics::BINS)?;
    anyhow::ensure!(publisher.wait_for_subscribers(1, Duration::from_secs(30)), "the receiver did not subscribe");
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let start = Instant::now();
    let mut send_call = LatencyHistogram::new();
    for k in 0..messages {
        if let Some(ahead) = (period * k as u32).checked_sub(start.elapsed()) {
            std::thread::sleep(ahead);
        }
        let before = runtime::clock::mono_nanos();
        publisher.send_with(|b| b.index = k)?;
        send_call.record_span(before, runtime::clock::mono_nanos());
    }
    publisher.send_end_of_stream(0)?;
    let status = child.wait()?;
    anyhow::ensure!(status.success(), "the receiving process failed: {status}");
    let Received { hop, pace } = serde_json::from_slice(&std::fs::read(&out)?)?;
    let _ = std::fs::remove_file(&out);
    Ok(HopResult { rate_hz, cpu_latency_limit, hop, send_call: send_call.summary(), spin_share, pace })
}

/// Run the bench and print it (or, with `--receive-into`, be its receiving side: `None`).
pub fn run(args: &HopArgs) -> anyhow::Result<Option<HopResult>> {
    if let (Some(out), Some(instance)) = (&args.receive_into, &args.instance) {
        receive(instance, out, args.spin_share)?;
        return Ok(None);
    }
    let r = measure(args.rate_hz, args.messages, !args.no_cpu_latency_limit, args.spin_share)?;
    println!(
        "IPC hop, {} messages at {} Hz (CPU latency limit {}): p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        r.hop.count, r.rate_hz, r.cpu_latency_limit, r.hop.p50_us, r.hop.p99_us, r.hop.max_us
    );
    println!(
        "  of which the sender's send call (loan, stamp, send, notify): p50 {:.1} us, p99 {:.1} us",
        r.send_call.p50_us, r.send_call.p99_us
    );
    println!(
        "  the receiver polled {} windows (spin share {}), caught {} there, for {:.2} % of the time",
        r.pace.windows,
        r.spin_share,
        r.pace.caught,
        100.0 * r.polled_share()
    );
    Ok(Some(r))
}
