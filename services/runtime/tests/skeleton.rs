//! The service skeleton end to end over iceoryx2: a source task and a sink
//! step in two threads of their own instance, each waited for, ended by
//! the end of stream, drained and reported.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::sync::mpsc;
use std::time::Duration;

use ipc_types::{RangeEvent, Stage, topics};
use runtime::{Exit, Flow, Metrics, Publisher, RuntimeError, Service, ServiceReport, Task, Wake};

/// Generous: the machine may be busy building; a hang fails instead of blocking the suite.
const WATCHDOG: Duration = Duration::from_secs(120);

const EVENTS: u32 = 50;

/// Sends `EVENTS` ranges, one a step, refusing every tenth.
struct Source {
    next: u32,
    flushed: bool,
}

impl Task for Source {
    type Inputs = ();
    type Outputs = Publisher<RangeEvent>;
    type Error = RuntimeError;

    fn wake(&self) -> Wake {
        Wake::Continuously
    }

    fn step(&mut self, _: &(), out: &mut Self::Outputs, metrics: &mut Metrics) -> Result<Flow, RuntimeError> {
        if self.next == EVENTS {
            return Ok(Flow::Stop);
        }
        if self.next % 10 == 9 {
            metrics.reject("ninth");
        } else {
            let id = self.next;
            out.send_with(|e| e.anchor_id = id)?;
        }
        self.next += 1;
        Ok(Flow::Continue)
    }

    fn flush(&mut self, exit: Exit, _: &mut Self::Outputs, _: &mut Metrics) -> Result<u64, RuntimeError> {
        assert_eq!(exit, Exit::Finished);
        self.flushed = true;
        Ok(1234)
    }

    fn finish(&mut self, metrics: &mut Metrics) -> Result<(), RuntimeError> {
        metrics.set("steps", u64::from(self.next));
        Ok(())
    }
}

fn sink(instance: &str, report: &std::path::Path) -> Result<(ServiceReport, Vec<u32>), RuntimeError> {
    let service = Service::new("sink", Stage::Binner, instance, Some(report))?;
    let ranges = service.subscriber::<RangeEvent>(topics::RANGES)?;
    let mut got = Vec::new();
    let report = service.run_step(ranges, (), &["hop"], |ranges, _, metrics| {
        ranges.drain(|e| {
            got.push(e.anchor_id);
            let stamp = e.header.stamp(Stage::Binner);
            metrics
                .histogram("hop")
                .record_span(e.header.stamp(Stage::Ingest).sent_mono_nanos, stamp.received_mono_nanos);
        });
        Ok::<_, RuntimeError>(if ranges.ended() { Flow::Stop } else { Flow::Continue })
    })?;
    Ok((report, got))
}

#[test]
fn a_source_and_a_sink_run_the_whole_lifecycle() {
    let instance = format!("rt-skeleton-{}", std::process::id());
    let dir = std::env::temp_dir().join(&instance);
    std::fs::create_dir_all(&dir).unwrap();
    let (source_path, sink_path) = (dir.join("source.json"), dir.join("sink.json"));

    let (done_tx, done_rx) = mpsc::channel();
    let (sink_instance, sink_report) = (instance.clone(), sink_path.clone());
    std::thread::spawn(move || {
        let _ = done_tx.send(sink(&sink_instance, &sink_report).map_err(|e| formats::Chain(&e).to_string()));
    });

    let service = Service::new("source", Stage::Ingest, &instance, Some(&source_path)).unwrap();
    // Waits for the sink, so nothing sent is missed.
    let out = service.publisher::<RangeEvent>(topics::RANGES, 1).unwrap();
    let mut source = Source { next: 0, flushed: false };
    let sent = service.run((), out, &mut source).unwrap();
    assert!(source.flushed);

    let (received, got) = done_rx.recv_timeout(WATCHDOG).expect("the sink did not stop").unwrap();
    let expected: Vec<u32> = (0..EVENTS).filter(|i| i % 10 != 9).collect();
    assert_eq!(got, expected);

    assert_eq!((sent.service.as_str(), sent.exit.as_str()), ("source", "finished"));
    assert!(sent.inputs.is_empty());
    assert_eq!(sent.outputs.len(), 1);
    assert_eq!(sent.outputs[0].topic, topics::RANGES.name);
    assert_eq!(sent.outputs[0].sent, expected.len() as u64 + 1, "the end of stream is counted");
    assert_eq!(sent.rejected.get("ninth"), Some(&5));
    assert_eq!(sent.counters.get("steps"), Some(&u64::from(EVENTS)));
    assert!(sent.latency.is_empty());
    assert!(sent.rss_start_kib > 0 && sent.rss_end_kib > 0);

    assert_eq!((received.service.as_str(), received.exit.as_str()), ("sink", "finished"));
    assert!(received.outputs.is_empty());
    assert_eq!(received.inputs.len(), 1);
    assert!(received.inputs[0].ended);
    assert_eq!(received.inputs[0].received, expected.len() as u64 + 1);
    assert_eq!(received.lost_or_discarded(), 0);
    assert_eq!(received.latency["hop"].count, expected.len() as u64);

    // What was written reads back as the one report schema.
    for (path, report) in [(&source_path, &sent), (&sink_path, &received)] {
        let back: ServiceReport = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
        assert_eq!(&back, report);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failed_step_ends_the_service_with_its_error_and_no_report() {
    let instance = format!("rt-skeleton-fail-{}", std::process::id());
    let report = std::env::temp_dir().join(format!("{instance}.json"));
    let service = Service::new("failing", Stage::Binner, &instance, Some(&report)).unwrap();
    let err = service.run_step((), (), &[], |_, _, _| Err(DeviceGone::Gone)).unwrap_err();
    assert!(matches!(err, DeviceGone::Gone), "{err:?}");
    assert_eq!(err.to_string(), "the device is gone");
    assert!(!report.exists());
}

/// A stage's own error, as a service declares one: its failures and the runtime's.
#[derive(Debug, thiserror::Error)]
enum DeviceGone {
    #[error("the device is gone")]
    Gone,
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}
