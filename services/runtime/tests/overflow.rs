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

#[test]
fn a_full_buffer_is_waited_on_then_counted_as_a_gap() {
    let instance = format!("rt-overflow-{}", std::process::id());
    let capacity = topics::RANGES.subscriber_buffer as u64;
    let extra = 100;
    let phase = AtomicU8::new(TICK);
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let (done_tx, done_rx) = mpsc::channel::<(Vec<u32>, TopicInStats)>();
    std::thread::scope(|scope| {
        // The subscribing service: its loop receives every tick, except while paused.
        scope.spawn(|| {
            let rt = Runtime::new_named(&instance, "sub", Stage::Binner).unwrap();
            let sub = rt.subscriber::<RangeEvent>(topics::RANGES).unwrap();
            ready_tx.send(()).unwrap();
            let mut got = Vec::new();
            let start = Instant::now();
            while got.len() as u64 <= capacity && start.elapsed() < Duration::from_secs(30) {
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
            done_tx.send((got, sub.stats())).unwrap();
        });
        ready_rx.recv().unwrap();
        let rt = Runtime::new_named(&instance, "pub", Stage::Ingest).unwrap();
        let mut publisher = rt.publisher::<RangeEvent>(topics::RANGES).unwrap();
        assert!(publisher.wait_for_subscribers(1, Duration::from_secs(5)));
        phase.store(PAUSE, Ordering::SeqCst);
        std::thread::sleep(Duration::from_millis(20));

        let start = Instant::now();
        for i in 0..capacity + extra {
            publisher.send_with(|e| e.anchor_id = i as u32).unwrap();
        }
        let waited = start.elapsed();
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
