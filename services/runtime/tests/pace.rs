//! Anticipated wake-up between two threads over a real iceoryx2 topic: a
//! publisher at a steady 20 Hz, a subscriber in `Runtime::run_paced`. Once
//! the pacer has the rate it polls around each arrival and takes the
//! samples there; every sample is still handed on, in order; with a share
//! of 0 it never polls.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::time::{Duration, Instant};

use ipc_types::{RangeEvent, Stage, topics};
use runtime::{Flow, PaceStats, Paced, Pacer, Runtime};

const SAMPLES: u32 = 40;

/// Send SAMPLES at 20 Hz to a paced subscriber with `share`; what it got and its pacer's stats.
fn paced_run(name: &str, share: f64) -> (Vec<u32>, PaceStats) {
    let instance = format!("{name}-{}", std::process::id());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let receiver = {
        let instance = instance.clone();
        std::thread::spawn(move || {
            let rt = Runtime::new_named(&instance, "sub", Stage::Binner).unwrap();
            let sub = rt.subscriber::<RangeEvent>(topics::RANGES).unwrap();
            ready_tx.send(()).unwrap();
            let mut pacer = Pacer::new(share);
            let ready = || sub.has_samples();
            let pace = Some(Paced { pacer: &mut pacer, ready: &ready });
            let mut got = Vec::new();
            rt.run_paced(&[sub.listener()], Duration::from_millis(100), pace, || {
                sub.drain(|e| got.push(e.anchor_id));
                if sub.ended() { Flow::Stop } else { Flow::Continue }
            })
            .unwrap();
            (got, pacer.stats())
        })
    };
    ready_rx.recv().unwrap();
    let rt = Runtime::new_named(&instance, "pub", Stage::Ingest).unwrap();
    let mut publisher = rt.publisher::<RangeEvent>(topics::RANGES).unwrap();
    assert!(publisher.wait_for_subscribers(1, Duration::from_secs(5)));
    let period = Duration::from_millis(50);
    let start = Instant::now();
    for i in 0..SAMPLES {
        if let Some(ahead) = (period * i).checked_sub(start.elapsed()) {
            std::thread::sleep(ahead);
        }
        publisher.send_with(|e| e.anchor_id = i).unwrap();
    }
    publisher.send_end_of_stream(0).unwrap();
    receiver.join().unwrap()
}

#[test]
fn a_steady_input_is_polled_for_and_taken_there_and_nothing_is_lost() {
    // A generous share, so that a loaded test machine's jitter still fits in it.
    let (got, stats) = paced_run("rt-pace", 0.3);
    assert_eq!(got, (0..SAMPLES).collect::<Vec<_>>(), "every sample, in order");
    // The first MIN_INTERVALS + 1 arrivals teach the rate; windows follow
    // (fewer where a loaded machine's jitter closes some: at least a few).
    let after_learning = u64::from(SAMPLES) - runtime::pace::MIN_INTERVALS as u64 - 1;
    assert!((5..=after_learning).contains(&stats.windows), "{stats:?}");
    assert!(stats.caught * 2 >= stats.windows, "most windows catch their sample: {stats:?}");
    // Polling stays within the share of the time the windows span.
    let spanned_ns = stats.windows as f64 * 0.3 * 50e6;
    assert!((stats.polled_nanos as f64) <= spanned_ns * 1.2, "{stats:?}");
}

#[test]
fn a_share_of_zero_never_polls() {
    let (got, stats) = paced_run("rt-pace-off", 0.0);
    assert_eq!(got.len(), SAMPLES as usize);
    assert_eq!(stats, PaceStats::default());
}
