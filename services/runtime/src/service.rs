//! The service skeleton: the one lifecycle every pipeline service runs,
//! with each stage supplying only its step, as a copper-rs task supplies
//! `process` and a dora node `run(node, events)`.
//!
//! [`Service::run`] does, in order:
//!
//! 1. wait until each output topic has the subscribers it was created with
//!    ([`Service::publisher`]), or fail naming the topic
//!    ([`RuntimeError::NoSubscribers`]);
//! 2. start sampling resident memory (set-up is done) and [`Task::start`];
//! 3. call [`Task::step`] on every wake-up ([`Task::wake`]) until it says
//!    stop (its inputs ended) or SIGINT/SIGTERM arrives;
//! 4. [`Task::flush`], then send the end of stream on every output;
//! 5. leave the inputs (their publishers linger until every subscriber has
//!    gone), then [`Task::finish`];
//! 6. wait for every output's subscribers to leave after the end of stream;
//! 7. build the [`ServiceReport`] from the topics' counters, the
//!    [`Metrics`] and the memory samples, and write it where configured.
//!
//! A failed step, flush or finish ends the service with that error at
//! once: no end of stream, no report.

use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use ipc_types::topics::Topic;
use ipc_types::{Payload, Stage};

use crate::error::RuntimeError;
use crate::metrics::Metrics;
use crate::node::{Exit, Flow, Paced, Runtime};
use crate::report::{RssSampler, ServiceReport, TopicInStats, TopicOutStats, resident_kib};
use crate::topic::{Publisher, Subscriber};

/// How long a service waits for its outputs' subscribers before giving up.
pub const SUBSCRIBER_WAIT: Duration = Duration::from_secs(30);

/// How long a service lingers after its end of stream for its subscribers to leave.
pub const DRAIN_WAIT: Duration = Duration::from_secs(60);

/// How often a service connects subscribers that joined since (and hands
/// them its topics' history): a stage restarted mid-run gets what it missed
/// within this, even from a topic that is quiet.
pub const CONNECT_EVERY: Duration = Duration::from_millis(100);

/// How often a task woken by its inputs is woken anyway, for its timeouts.
pub const INPUT_TICK: Duration = Duration::from_millis(100);

/// When [`Task::step`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// When a sample arrives on an input, and at least every [`INPUT_TICK`].
    OnInput,
    /// Every period, whatever arrives: a consumer off the real-time path,
    /// which batches its work between the stages' hops.
    Every(Duration),
    /// Again as soon as it returns: a source that paces itself (it blocks
    /// on its device or sleeps with [`crate::sleep_unless_signalled`]).
    /// A step that stops while a signal is pending was cut short by it.
    Continuously,
}

/// One stage's work inside the skeleton.
pub trait Task {
    /// The topics read: a [`Subscriber`], a pair or triple of them, `()`,
    /// or a struct of the stage's that lists its own.
    type Inputs: Inputs;
    /// The topics written, as the inputs.
    type Outputs: Outputs;
    /// What ends the task: the stage's own error, which the runtime's
    /// failures ([`RuntimeError`]) convert into, so that a service's `run`
    /// returns one typed error whatever failed.
    type Error: std::error::Error + From<RuntimeError> + Send + Sync + 'static;

    /// The latency histograms the task records into, made before the
    /// first step so that recording allocates nothing.
    fn latency(&self) -> &'static [&'static str] {
        &[]
    }

    /// When to step.
    fn wake(&self) -> Wake {
        Wake::OnInput
    }

    /// Once the outputs' subscribers are there, just before the first
    /// step: where a task takes its start time (the wait may be long).
    fn start(&mut self) {}

    /// Take what has arrived on `inputs` and send what is due on
    /// `outputs`; [`Flow::Stop`] once the inputs have ended (a source: once
    /// it has).
    fn step(
        &mut self,
        inputs: &Self::Inputs,
        outputs: &mut Self::Outputs,
        metrics: &mut Metrics,
    ) -> Result<Flow, Self::Error>;

    /// After the last step (`exit` says why it was the last), before the
    /// end of stream: send what the task still holds. Returns the sensor
    /// time the end of stream carries.
    fn flush(&mut self, _exit: Exit, _outputs: &mut Self::Outputs, _metrics: &mut Metrics) -> Result<u64, Self::Error> {
        Ok(0)
    }

    /// After the end of stream went out and the inputs were left: write
    /// what the task leaves behind and set its counters.
    fn finish(&mut self, _metrics: &mut Metrics) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// One topic read, as the skeleton sees it.
pub trait InputPort {
    /// Its event port, which the loop sleeps on.
    fn listener(&self) -> &Listener<ipc::Service>;
    /// What it received and missed.
    fn stats(&self) -> TopicInStats;
    /// Whether a publisher is there, or the topic has ended (nothing more to wait for).
    fn upstream_present(&self) -> bool;
    /// Sensor time of the latest sample received, ns (0: none yet).
    fn last_t_sensor_nanos(&self) -> u64;
    /// Whether a sample is waiting.
    fn has_samples(&self) -> bool;
}

/// One topic written, as the skeleton sees it.
pub trait OutputPort {
    /// The topic.
    fn topic(&self) -> &'static str;
    /// Wait for the subscribers it was created with.
    fn await_subscribers(&self, timeout: Duration) -> Result<(), RuntimeError>;
    /// Send the end-of-stream marker.
    fn send_end_of_stream(&mut self, t_sensor_nanos: u64) -> Result<(), RuntimeError>;
    /// One look while lingering after the end of stream: whether every subscriber has gone.
    fn drain_step(&mut self) -> bool;
    /// What it sent and discarded.
    fn stats(&self) -> TopicOutStats;
    /// Connect subscribers that joined since the last send, delivering the
    /// topic's history to them now rather than at the next send (a topic
    /// can be quiet for a while: no ranges while the site is out of reach).
    fn connect_new_subscribers(&mut self);
    /// Sensor time of the latest sample sent, ns (0: none yet).
    fn last_t_sensor_nanos(&self) -> u64;
}

impl<T: Payload> InputPort for Subscriber<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        Subscriber::listener(self)
    }
    fn stats(&self) -> TopicInStats {
        Subscriber::stats(self)
    }
    fn upstream_present(&self) -> bool {
        self.ended() || self.has_publisher()
    }
    fn last_t_sensor_nanos(&self) -> u64 {
        Subscriber::last_t_sensor_nanos(self)
    }
    fn has_samples(&self) -> bool {
        Subscriber::has_samples(self)
    }
}

impl<T: Payload> OutputPort for Publisher<T> {
    fn topic(&self) -> &'static str {
        Publisher::topic(self)
    }
    fn await_subscribers(&self, timeout: Duration) -> Result<(), RuntimeError> {
        Publisher::await_subscribers(self, timeout)
    }
    fn send_end_of_stream(&mut self, t_sensor_nanos: u64) -> Result<(), RuntimeError> {
        Publisher::send_end_of_stream(self, t_sensor_nanos)
    }
    fn drain_step(&mut self) -> bool {
        Publisher::drain_step(self)
    }
    fn stats(&self) -> TopicOutStats {
        Publisher::stats(self)
    }
    fn connect_new_subscribers(&mut self) {
        Publisher::connect_new_subscribers(self);
    }
    fn last_t_sensor_nanos(&self) -> u64 {
        Publisher::last_t_sensor_nanos(self)
    }
}

/// A task's inputs.
pub trait Inputs {
    /// Every topic read, upstream first (the report's order).
    fn ports(&self) -> Vec<&dyn InputPort>;
}

/// A task's outputs.
pub trait Outputs {
    /// Every topic written, in the order their ends of stream go out.
    fn ports(&mut self) -> Vec<&mut dyn OutputPort>;
}

impl Inputs for () {
    fn ports(&self) -> Vec<&dyn InputPort> {
        Vec::new()
    }
}

impl Outputs for () {
    fn ports(&mut self) -> Vec<&mut dyn OutputPort> {
        Vec::new()
    }
}

impl<T: Payload> Inputs for Subscriber<T> {
    fn ports(&self) -> Vec<&dyn InputPort> {
        vec![self]
    }
}

impl<T: Payload> Outputs for Publisher<T> {
    fn ports(&mut self) -> Vec<&mut dyn OutputPort> {
        vec![self]
    }
}

macro_rules! tuple_ports {
    ($($port:ident . $i:tt),+) => {
        impl<$($port: InputPort),+> Inputs for ($($port,)+) {
            fn ports(&self) -> Vec<&dyn InputPort> {
                vec![$(&self.$i),+]
            }
        }

        impl<$($port: OutputPort),+> Outputs for ($($port,)+) {
            fn ports(&mut self) -> Vec<&mut dyn OutputPort> {
                vec![$(&mut self.$i),+]
            }
        }
    };
}

tuple_ports!(A.0, B.1);
tuple_ports!(A.0, B.1, C.2);

/// The task of [`Service::run_step`].
struct StepFn<I, O, F> {
    latency: &'static [&'static str],
    step: F,
    ports: PhantomData<fn(&I, &mut O)>,
}

impl<I, O, E, F> Task for StepFn<I, O, F>
where
    I: Inputs,
    O: Outputs,
    E: std::error::Error + From<RuntimeError> + Send + Sync + 'static,
    F: FnMut(&I, &mut O, &mut Metrics) -> Result<Flow, E>,
{
    type Inputs = I;
    type Outputs = O;
    type Error = E;

    fn latency(&self) -> &'static [&'static str] {
        self.latency
    }

    fn step(&mut self, inputs: &I, outputs: &mut O, metrics: &mut Metrics) -> Result<Flow, E> {
        (self.step)(inputs, outputs, metrics)
    }
}

/// A service: its node, the name it reports under and where.
#[derive(Debug)]
pub struct Service {
    rt: Runtime,
    name: String,
    report: Option<PathBuf>,
    upstream_timeout: Option<Duration>,
}

/// How long a stage waits with no publisher on any of its inputs before it
/// ends (a launcher that stopped restarting its upstream, an operator who
/// stopped it): [`Service::set_upstream_timeout`].
pub const DEFAULT_UPSTREAM_TIMEOUT: Duration = Duration::from_secs(60);

impl Service {
    /// The node `<instance>-<name>` (see [`Runtime::new_named`]); the
    /// report, named `name`, goes to `report` if given.
    pub fn new(name: &str, stage: Stage, instance: &str, report: Option<&Path>) -> Result<Self, RuntimeError> {
        Ok(Self {
            rt: Runtime::new_named(instance, name, stage)?,
            name: name.to_string(),
            report: report.map(Path::to_path_buf),
            upstream_timeout: Some(DEFAULT_UPSTREAM_TIMEOUT),
        })
    }

    /// End the stage (exit `upstream_gone`, end of stream sent downstream)
    /// once none of its inputs has had a publisher for `timeout`
    /// (`None`: wait for ever).
    pub fn set_upstream_timeout(&mut self, timeout: Option<Duration>) {
        self.upstream_timeout = timeout;
    }

    /// Subscribe to `topic`.
    pub fn subscriber<T: Payload>(&self, topic: Topic) -> Result<Subscriber<T>, RuntimeError> {
        self.rt.subscriber(topic)
    }

    /// Subscribe to `topic` with its history (see [`Runtime::subscriber_with_history`]).
    pub fn subscriber_with_history<T: Payload>(&self, topic: Topic) -> Result<Subscriber<T>, RuntimeError> {
        self.rt.subscriber_with_history(topic)
    }

    /// Subscribe to `topic` as an observer (see [`Runtime::observer`]).
    pub fn observer<T: Payload>(&self, topic: Topic) -> Result<Subscriber<T>, RuntimeError> {
        self.rt.observer(topic)
    }

    /// Publish on `topic`, once `wait_for_subscribers` have subscribed.
    pub fn publisher<T: Payload>(
        &self,
        topic: Topic,
        wait_for_subscribers: usize,
    ) -> Result<Publisher<T>, RuntimeError> {
        Ok(self.rt.publisher(topic)?.awaiting(wait_for_subscribers))
    }

    /// Run `task` over `inputs` and `outputs` from the first wait to the
    /// written report (see the module docs).
    pub fn run<T: Task>(
        self,
        inputs: T::Inputs,
        mut outputs: T::Outputs,
        task: &mut T,
    ) -> Result<ServiceReport, T::Error> {
        for out in outputs.ports() {
            out.await_subscribers(SUBSCRIBER_WAIT)?;
        }
        let mut metrics = Metrics::new(task.latency());
        let mut rss = RssSampler::start();
        task.start();
        let exit = self.step_until_done(&inputs, &mut outputs, task, &mut metrics, &mut rss)?;

        let end_t_sensor_nanos = task.flush(exit, &mut outputs, &mut metrics)?;
        for out in outputs.ports() {
            out.send_end_of_stream(end_t_sensor_nanos)?;
        }
        let input_stats: Vec<TopicInStats> = inputs.ports().iter().map(|i| i.stats()).collect();
        for s in input_stats.iter().filter(|s| exit == Exit::Finished && !s.ended) {
            tracing::warn!(topic = s.topic, "the service finished but this topic's end of stream never came");
        }
        // Before finishing, which may be slow (files, a recording's flush).
        drop(inputs);
        task.finish(&mut metrics)?;
        // Every topic at once: an observer leaves them together, once each has ended.
        let lingering = std::time::Instant::now();
        loop {
            let mut ports = outputs.ports();
            let mut left = true;
            for out in ports.iter_mut() {
                left &= out.drain_step();
            }
            if left {
                break;
            }
            if lingering.elapsed() > DRAIN_WAIT || crate::topic::iceoryx2_signal_received() {
                for out in ports.iter_mut() {
                    if !out.drain_step() {
                        tracing::warn!(topic = out.topic(), "a subscriber did not leave after the end of stream");
                    }
                }
                break;
            }
            drop(ports);
            std::thread::sleep(Duration::from_millis(5));
        }

        let crate::metrics::Counted { counters, rejected, ignored, latency } = metrics.into_report();
        let report = ServiceReport {
            service: self.name.clone(),
            exit: exit.as_str().to_string(),
            inputs: input_stats,
            outputs: outputs.ports().iter().map(|o| o.stats()).collect(),
            rejected,
            ignored,
            counters,
            latency,
            rss_start_kib: rss.start_kib(),
            rss_end_kib: resident_kib(),
            rss_samples: rss.samples(),
        };
        if let Some(path) = &self.report {
            report.write(path).map_err(|source| RuntimeError::Report { path: path.clone(), source })?;
        }
        Ok(report)
    }

    /// [`Self::run`] for a task that is only its step: woken on input,
    /// nothing to flush (the end of stream carries sensor time 0) or finish;
    /// `latency` names its histograms.
    pub fn run_step<I: Inputs, O: Outputs, E: std::error::Error + From<RuntimeError> + Send + Sync + 'static>(
        self,
        inputs: I,
        outputs: O,
        latency: &'static [&'static str],
        step: impl FnMut(&I, &mut O, &mut Metrics) -> Result<Flow, E>,
    ) -> Result<ServiceReport, E> {
        self.run(inputs, outputs, &mut StepFn { latency, step, ports: PhantomData })
    }

    /// Step `task` until it stops or a signal arrives.
    fn step_until_done<T: Task>(
        &self,
        inputs: &T::Inputs,
        outputs: &mut T::Outputs,
        task: &mut T,
        metrics: &mut Metrics,
        rss: &mut RssSampler,
    ) -> Result<Exit, T::Error> {
        let wake = task.wake();
        let ports = inputs.ports();
        let timeout = self.upstream_timeout.filter(|_| !ports.is_empty());
        let mut orphaned_since: Option<Instant> = None;
        let mut last_check = Instant::now();
        let mut last_connect = Instant::now();
        let upstream_gone = std::cell::Cell::new(false);
        let mut step = || {
            // The data's own clock: how far into the drive this sample is.
            let from_inputs = ports.iter().map(|p| p.last_t_sensor_nanos()).max();
            let from_outputs = outputs.ports().iter().map(|p| p.last_t_sensor_nanos()).max();
            let t_sensor_nanos = from_inputs.into_iter().chain(from_outputs).max().unwrap_or(0);
            if rss.due(t_sensor_nanos) {
                rss.sample(t_sensor_nanos);
            }
            if last_connect.elapsed() >= CONNECT_EVERY {
                last_connect = Instant::now();
                for port in outputs.ports() {
                    port.connect_new_subscribers();
                }
            }
            if let Some(timeout) = timeout
                && last_check.elapsed() >= Duration::from_millis(100)
            {
                last_check = Instant::now();
                if ports.iter().any(|p| p.upstream_present()) {
                    orphaned_since = None;
                } else if orphaned_since.get_or_insert_with(Instant::now).elapsed() >= timeout {
                    tracing::warn!(?timeout, "no publisher on any input for the upstream timeout: ending");
                    upstream_gone.set(true);
                    return Ok(Flow::Stop);
                }
            }
            task.step(inputs, outputs, metrics)
        };
        let (listeners, tick): (Vec<&Listener<ipc::Service>>, Duration) = match wake {
            Wake::OnInput => (inputs.ports().into_iter().map(|i| i.listener()).collect(), INPUT_TICK),
            Wake::Every(period) => (Vec::new(), period),
            Wake::Continuously => loop {
                if self.rt.shutdown_requested() {
                    return Ok(Exit::Signal);
                }
                if step()? == Flow::Stop {
                    return Ok(if self.rt.shutdown_requested() { Exit::Signal } else { Exit::Finished });
                }
            },
        };
        // The main input (the first) is anticipated when it comes at a steady rate.
        let paced = wake == Wake::OnInput && !ports.is_empty();
        let mut pacer = crate::Pacer::new(if paced { crate::pace::spin_share_from_env() } else { 0.0 });
        let main_ready = || ports.first().is_some_and(|p| p.has_samples());
        let pace = pacer.enabled().then_some(Paced { pacer: &mut pacer, ready: &main_ready });
        let mut failure = None;
        let exit = self.rt.run_paced(&listeners, tick, pace, || match step() {
            Ok(flow) => flow,
            Err(e) => {
                failure = Some(e);
                Flow::Stop
            }
        })?;
        if pacer.enabled() {
            let stats = pacer.stats();
            metrics.set("pace_windows", stats.windows);
            metrics.set("pace_caught", stats.caught);
            metrics.set("pace_polled_us", stats.polled_nanos / 1_000);
        }
        let exit = if upstream_gone.get() && exit == Exit::Finished { Exit::UpstreamGone } else { exit };
        failure.map_or(Ok(exit), Err)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use std::error::Error;

    use ipc_types::{RangeEvent, topics};

    use super::*;

    #[test]
    fn subscribers_that_do_not_come_are_an_error_naming_the_topic() {
        let instance = format!("rt-lonely-{}", std::process::id());
        let service = Service::new("lonely", Stage::Ingest, &instance, None).unwrap();
        let out = service.publisher::<RangeEvent>(topics::RANGES, 1).unwrap();
        let err = out.await_subscribers(Duration::from_millis(50)).unwrap_err();
        assert!(matches!(err, RuntimeError::NoSubscribers { wanted: 1, found: 0, .. }), "{err:?}");
        assert!(err.to_string().contains(topics::RANGES.name), "{err}");
        // None wanted: no wait at all.
        service.publisher::<RangeEvent>(topics::POSES, 0).unwrap().await_subscribers(Duration::ZERO).unwrap();
    }

    #[test]
    fn iceoryx2_errors_are_kept_as_the_source() {
        let err = Service::new(&"x".repeat(10_000), Stage::Ingest, "rt-long", None).unwrap_err();
        assert!(matches!(err, RuntimeError::NodeName { .. }), "{err:?}");
        let source = err.source().map(|s| s.to_string()).unwrap_or_default();
        assert!(source.contains("SemanticStringError"), "{source}");
    }
}
