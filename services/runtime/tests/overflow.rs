//! Nothing is dropped silently: a subscriber that stops reading makes the
//! publisher wait (bounded), then the samples it could not take are
//! discarded, counted on the publisher's side and seen as a sequence gap,
//! with the numbers lost, on the subscriber's.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use ipc_types::{RangeEvent, Stage, topics};
use runtime::{Runtime, TopicInStats};

const TICK: u8 = 0;
const PAUSE: u8 = 1;
const COLLECT: u8 = 2;

/// A subscribing service on `instance`: its loop receives every tick while
/// `phase` is TICK, nothing while PAUSE, and collects the anchor ids while
/// COLLECT, until `done` says so (or 30 s); what it collected and its stats.
fn subscribe(
    instance: &str,
    phase: &AtomicU8,
    ready: mpsc::Sender<()>,
    done: impl Fn(&[u32], &runtime::Subscriber<RangeEvent>) -> bool,
) -> (Vec<u32>, TopicInStats) {
    let rt = Runtime::new_named(instance, "sub", Stage::Binner).unwrap();
    let sub = rt.subscriber::<RangeEvent>(topics::RANGES).unwrap();
    ready.send(()).unwrap();
    let mut got = Vec::new();
    let start = Instant::now();
    while !done(&got, &sub) && start.elapsed() < Duration::from_secs(30) {
        match phase.load(Ordering::SeqCst) {
            TICK => {
                sub.drain(|_| {});
            }
            COLLECT => {
                sub.drain(|e| got.push(e.anchor_id));
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    (got, sub.stats())
}

type Collected = (Vec<u32>, TopicInStats);

/// A test's instance, the subscriber's buffer, the phase (TICK) and the
/// channels the subscribing thread says it is ready and done on.
#[allow(clippy::type_complexity)]
fn setup(
    name: &str,
) -> (String, u64, AtomicU8, (mpsc::Sender<()>, mpsc::Receiver<()>), (mpsc::Sender<Collected>, mpsc::Receiver<Collected>))
{
    let instance = format!("{name}-{}", std::process::id());
    (instance, topics::RANGES.subscriber_buffer as u64, AtomicU8::new(TICK), mpsc::channel(), mpsc::channel())
}

/// Once the subscriber is `ready`: `rt`'s publisher, the subscriber paused,
/// and `n` samples sent (anchor ids 0 to n - 1); how long the sending took.
fn pause_and_send(
    rt: &Runtime,
    ready: &mpsc::Receiver<()>,
    phase: &AtomicU8,
    n: u64,
) -> (runtime::Publisher<RangeEvent>, Duration) {
    ready.recv().unwrap();
    let mut publisher = rt.publisher::<RangeEvent>(topics::RANGES).unwrap();
    assert!(publisher.wait_for_subscribers(1, Duration::from_secs(5)));
    phase.store(PAUSE, Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(20));
    let start = Instant::now();
    for i in 0..n {
        publisher.send_with(|e| e.anchor_id = i as u32).unwrap();
    }
    (publisher, start.elapsed())
}

#[test]
fn a_full_buffer_is_waited_on_then_counted_as_a_gap() {
    let (instance, capacity, phase, (ready_tx, ready_rx), (done_tx, done_rx)) = setup("rt-overflow");
    let extra = 100;
    std::thread::scope(|scope| {
        // The subscribing service: its loop receives every tick, except while paused.
        scope.spawn(|| {
            let done = |got: &[u32], _: &runtime::Subscriber<RangeEvent>| got.len() as u64 > capacity;
            done_tx.send(subscribe(&instance, &phase, ready_tx, done)).unwrap();
        });
        let rt = Runtime::new_named(&instance, "pub", Stage::Ingest).unwrap();
        let (mut publisher, waited) = pause_and_send(&rt, &ready_rx, &phase, capacity + extra);
        // It waited for room once (the full limit), then discarded without waiting again.
        let limit = Duration::from_millis(topics::RANGES.max_block_ms);
        assert!(waited >= limit && waited < 3 * limit, "{waited:?}");
        let stats = publisher.stats();
        assert_eq!(stats.sent, capacity + extra);
        assert_eq!(stats.discarded, extra, "{stats:?}");
        assert_eq!(stats.backpressure_waits, 1, "{stats:?}");

        // The subscriber catches up; after the cool-down delivery resumes.
        phase.store(COLLECT, Ordering::SeqCst);
        std::thread::sleep(limit + Duration::from_millis(50));
        publisher.send_with(|e| e.anchor_id = 999_999).unwrap();
        let (got, s) = done_rx.recv_timeout(Duration::from_secs(30)).unwrap();
        assert_eq!(got.len() as u64, capacity + 1);
        assert_eq!(got[..capacity as usize], (0..capacity as u32).collect::<Vec<_>>()[..]);
        assert_eq!(got.last(), Some(&999_999));
        assert_eq!(s.lost, extra, "{s:?}");
        assert_eq!(s.gaps, 1);
    });
}

#[test]
fn an_end_of_stream_discarded_for_a_subscriber_that_timed_out_is_sent_again() {
    let (instance, capacity, phase, (ready_tx, ready_rx), (done_tx, done_rx)) = setup("rt-eos-again");
    let extra = 20;
    std::thread::scope(|scope| {
        scope.spawn(|| {
            // Leaves (drops its port) once it has read the end.
            let ended = |_: &[u32], sub: &runtime::Subscriber<RangeEvent>| sub.ended();
            done_tx.send(subscribe(&instance, &phase, ready_tx, ended)).unwrap();
        });
        // A full buffer, more that time out, then the end: discarded too.
        let rt = Runtime::new_named(&instance, "pub", Stage::Ingest).unwrap();
        let (mut publisher, _) = pause_and_send(&rt, &ready_rx, &phase, capacity + extra);
        publisher.send_end_of_stream(5).unwrap();
        phase.store(COLLECT, Ordering::SeqCst);
        let drained = publisher.wait_for_drain(Duration::from_secs(20));
        assert!(drained, "the subscriber never got the end of stream: {:?}", publisher.stats());
        let (got, s) = done_rx.recv_timeout(Duration::from_secs(30)).unwrap();
        assert!(s.ended, "{s:?}");
        assert_eq!(got.len() as u64, capacity, "what it had room for: {s:?}");
        let stats = publisher.stats();
        assert_eq!((stats.sent, stats.discarded), (capacity + extra + 1, extra), "markers are no data: {stats:?}");
    });
}

#[test]
fn end_of_stream_and_stamps_cross_the_topic() {
    let instance = format!("rt-eos-{}", std::process::id());
    let rt = Runtime::new_named(&instance, "both", Stage::Binner).unwrap();
    let sub = rt.subscriber::<RangeEvent>(topics::RANGES).unwrap();
    let mut publisher = rt.publisher::<RangeEvent>(topics::RANGES).unwrap();
    publisher.send_with(|e| e.range_m = 2.5).unwrap();
    publisher.send_end_of_stream(10).unwrap();
    let mut got = Vec::new();
    sub.drain(|e| got.push(*e));
    assert_eq!(got.len(), 1, "the marker is not handed on");
    assert!(sub.ended());
    let h = got[0].header;
    assert_eq!(h.seq, 0);
    let sent = h.stamp(Stage::Binner).sent_mono_nanos;
    let received = h.stamp(Stage::Binner).received_mono_nanos;
    assert!(sent > 0 && received >= sent, "{h:?}");
}

#[test]
fn an_observer_that_stops_reading_is_never_waited_for_and_what_it_missed_is_counted() {
    let instance = format!("rt-observer-{}", std::process::id());
    let capacity = topics::RANGES.subscriber_buffer as u64;
    let extra = 100;
    let rt = Runtime::new_named(&instance, "all", Stage::Binner).unwrap();
    let stage = rt.subscriber::<RangeEvent>(topics::RANGES).unwrap();
    let observer = rt.observer::<RangeEvent>(topics::RANGES).unwrap();
    let mut publisher = rt.publisher::<RangeEvent>(topics::RANGES).unwrap();
    // One sample through, so that both subscribers have opened their connections.
    publisher.send_with(|e| e.anchor_id = 0).unwrap();
    assert_eq!(stage.drain(|_| {}), 1);
    assert_eq!(observer.drain(|_| {}), 1);

    let start = Instant::now();
    let mut to_stage = 0;
    for i in 1..=capacity + extra {
        publisher.send_with(|e| e.anchor_id = i as u32).unwrap();
        to_stage += stage.drain(|_| {});
    }
    let took = start.elapsed();
    let stats = publisher.stats();
    assert_eq!(to_stage as u64, capacity + extra, "the stage got every sample");
    assert_eq!((stats.discarded, stats.backpressure_waits), (0, 0), "{stats:?}");
    assert_eq!(stats.observer_discarded, extra, "{stats:?}");
    assert!(took < Duration::from_millis(topics::RANGES.max_block_ms), "no wait for the observer: {took:?}");

    // The observer reads again: the samples it had room for, then the gap.
    let mut seen = Vec::new();
    observer.drain(|e| seen.push(e.anchor_id));
    assert_eq!(seen, (1..=capacity as u32).collect::<Vec<_>>());
    publisher.send_with(|e| e.anchor_id = 7777).unwrap();
    observer.drain(|e| seen.push(e.anchor_id));
    assert_eq!(seen.last(), Some(&7777));
    let s = observer.stats();
    assert!(s.observer);
    assert_eq!((s.lost, s.gaps), (extra, 1), "{s:?}");
}

#[test]
fn a_stage_started_again_is_handed_the_history_it_missed() {
    let instance = format!("rt-history-{}", std::process::id());
    let history = topics::DENOISED.history as u64;
    let rt = Runtime::new_named(&instance, "all", Stage::Mapper).unwrap();
    let mut publisher = rt.publisher::<ipc_types::DenoisedBin>(topics::DENOISED).unwrap();
    let first = rt.subscriber::<ipc_types::DenoisedBin>(topics::DENOISED).unwrap();
    publisher.send_with(|b| b.bin.index = 0).unwrap();
    assert_eq!(first.drain(|_| {}), 1);
    for i in 1..history + 40 {
        publisher.send_with(|b| b.bin.index = i).unwrap();
    }
    drop(first);
    // A plain subscriber joins with nothing; one asking for history is handed the newest.
    let plain = rt.subscriber::<ipc_types::DenoisedBin>(topics::DENOISED).unwrap();
    let resumed = rt.subscriber_with_history::<ipc_types::DenoisedBin>(topics::DENOISED).unwrap();
    publisher.send_with(|b| b.bin.index = history + 40).unwrap();
    publisher.send_with(|b| b.bin.index = history + 41).unwrap();
    let mut got = Vec::new();
    resumed.drain(|b| got.push(b.bin.index));
    // The `history` samples sent before it joined (40 ..= history + 39), then the new ones.
    assert_eq!(got, (40..=history + 41).collect::<Vec<_>>());
    let mut plain_got = Vec::new();
    plain.drain(|b| plain_got.push(b.bin.index));
    assert_eq!(plain_got, vec![history + 40, history + 41]);
}
