//! A topic's two ends: a publisher that stamps, sends and wakes, and a
//! subscriber that drains, checks sequence numbers and counts.

use std::cell::Cell;
use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use ipc_types::topics::Topic;
use ipc_types::{Header, Payload, Stage};

use crate::clock::mono_nanos;
use crate::error::RuntimeError;
use crate::report::{TopicInStats, TopicOutStats};
use crate::seq::{SeqEvent, SeqTracker};

type Port<T> = PubSubFactory<ipc::Service, T, ()>;

/// Open (or create) `topic`'s pub/sub service with the buffer settings of `ipc_types::topics`.
pub(crate) fn open_service<T: Payload>(
    node: &Node<ipc::Service>,
    instance: &str,
    topic: Topic,
) -> Result<Port<T>, RuntimeError> {
    let name = topic.service_name(instance);
    let service_name: ServiceName =
        name.as_str().try_into().map_err(|source| RuntimeError::ServiceName { name: name.clone(), source })?;
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        // Never overwrite silently: a full buffer makes the publisher wait (bounded, see below).
        .enable_safe_overflow(false)
        .subscriber_max_buffer_size(topic.subscriber_buffer)
        .max_subscribers(topic.max_subscribers)
        .max_publishers(topic.max_publishers)
        .max_nodes(topic.max_subscribers + topic.max_publishers + 2)
        .history_size(topic.history)
        .open_or_create()
        .map_err(|source| RuntimeError::PubSubService { name, source })
}

pub(crate) fn open_event(
    node: &Node<ipc::Service>,
    instance: &str,
    topic: Topic,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, RuntimeError> {
    let name = topic.service_name(instance);
    let service_name: ServiceName =
        name.as_str().try_into().map_err(|source| RuntimeError::ServiceName { name: name.clone(), source })?;
    node.service_builder(&service_name)
        .event()
        .max_listeners(topic.max_subscribers)
        .max_notifiers(topic.max_publishers)
        .max_nodes(topic.max_subscribers + topic.max_publishers + 2)
        .open_or_create()
        .map_err(|source| RuntimeError::EventService { name, source })
}

/// How long a publisher gives new subscribers to open their connections:
/// over two ticks of the runtime loop, which receives on every tick.
pub const CONNECT_GRACE: Duration = Duration::from_millis(300);

/// What a subscriber is to its topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    /// The next stage: on the real-time path, waited for.
    Stage,
    /// The next stage, handed the topic's history when it connects (a stage
    /// started again mid-run takes what was sent while it was down).
    ResumingStage,
    /// An observer (see [`Subscriber::observer`]).
    Observer,
}

/// The port name of an observer's subscriber (see [`Subscriber::observer`]).
pub const OBSERVER_PORT: &str = "observer";

/// How often a publisher re-reads which of its subscribers are observers,
/// at most (and whenever their number changes).
const OBSERVER_REFRESH: Duration = Duration::from_millis(250);

/// Receivers that recently made this publisher wait its full limit: later
/// samples for them are discarded at once, so one dead or hung subscriber
/// slows the pipeline by one wait, not one wait per sample. Observers (the
/// visualiser) are never waited for: a full observer buffer loses the
/// sample for that observer at once, counted apart.
#[derive(Debug, Default)]
struct Backpressure {
    timed_out_at: Mutex<HashMap<u128, Instant>>,
    /// Subscriber port ids of the observers, as last read.
    observers: Mutex<HashSet<u128>>,
    discarded: AtomicU64,
    observer_discarded: AtomicU64,
    waits: AtomicU64,
}

impl Backpressure {
    fn decide(&self, info: &BackpressureInfo, limit: Duration) -> BackpressureAction {
        if self.observers.lock().is_ok_and(|o| o.contains(&info.receiver_port_id)) {
            self.observer_discarded.fetch_add(1, Ordering::Relaxed);
            return BackpressureAction::DiscardData;
        }
        let now = Instant::now();
        let Ok(mut timed_out) = self.timed_out_at.lock() else {
            self.discarded.fetch_add(1, Ordering::Relaxed);
            return BackpressureAction::DiscardData;
        };
        if let Some(at) = timed_out.get(&info.receiver_port_id) {
            if now.duration_since(*at) < limit {
                self.discarded.fetch_add(1, Ordering::Relaxed);
                return BackpressureAction::DiscardData;
            }
            timed_out.remove(&info.receiver_port_id);
        }
        if info.retries == 0 {
            self.waits.fetch_add(1, Ordering::Relaxed);
        }
        if info.elapsed_time < limit {
            // Give the subscriber's process the core rather than spinning.
            std::thread::yield_now();
            BackpressureAction::Retry
        } else {
            timed_out.insert(info.receiver_port_id, now);
            self.discarded.fetch_add(1, Ordering::Relaxed);
            BackpressureAction::DiscardData
        }
    }
}

/// The publishing end of a topic.
pub struct Publisher<T: Payload> {
    topic: Topic,
    service: Port<T>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    backpressure: Arc<Backpressure>,
    stage: Stage,
    seq: u64,
    send_errors: u64,
    /// Failed attempts to connect new subscribers between sends.
    connect_failures: u64,
    /// Subscribers a service skeleton waits for before its first send.
    awaited: usize,
    /// The subscriber count and the time the observers were last read.
    observers_read: Option<(usize, Instant)>,
    /// The end of stream sent: its sensor time, and the discards counted
    /// when it (or its last repeat) went out.
    end_sent: Option<(u64, u64)>,
    /// End-of-stream markers sent again, each after one was discarded for
    /// an observer or a subscriber (markers, not data: left out of `sent`),
    /// and the last when.
    end_repeats: u64,
    /// End-of-stream markers discarded, for observers and for subscribers
    /// (left out of the discards reported: they are no data).
    end_discards: (u64, u64),
    end_repeated_at: Option<Instant>,
    /// Sensor time of the last sample sent, ns (0: none yet).
    last_t_sensor_nanos: u64,
}

/// The environment variable that sets how long a publisher of this
/// process waits for a full subscriber before it discards, ms, over every
/// topic's own [`Topic::max_block_ms`]. The launcher sets it for a run that
/// is not real time (`--speed 0`, a fast replay): nothing there is late,
/// so a stage waits out a slow one (the recording's file rotating, which
/// held the visualiser for over a second and made the ingest discard poses
/// one four-hour route in three) instead of dropping what it holds up.
pub const MAX_BLOCK_ENV: &str = "CONEMAP_MAX_BLOCK_MS";

/// [`Topic::max_block_ms`], or what [`MAX_BLOCK_ENV`] says.
fn max_block_ms(topic: Topic) -> u64 {
    static FROM_ENV: std::sync::OnceLock<Option<u64>> = std::sync::OnceLock::new();
    let from_env = FROM_ENV.get_or_init(|| {
        let value = std::env::var(MAX_BLOCK_ENV).ok()?;
        match value.trim().parse::<u64>() {
            Ok(ms) => Some(ms),
            Err(error) => {
                tracing::warn!(%value, %error, "{MAX_BLOCK_ENV} is no whole number of milliseconds: each topic's own limit holds");
                None
            }
        }
    });
    from_env.unwrap_or(topic.max_block_ms)
}

/// How often an end of stream discarded (for an observer, or a subscriber
/// that had timed out) is sent again
/// while the publisher waits for its subscribers to leave.
const END_REPEAT: Duration = Duration::from_millis(100);

impl<T: Payload> std::fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher").field("topic", &self.topic.name).field("seq", &self.seq).finish()
    }
}

impl<T: Payload> Publisher<T> {
    pub(crate) fn new(
        node: &Node<ipc::Service>,
        instance: &str,
        topic: Topic,
        stage: Stage,
    ) -> Result<Self, RuntimeError> {
        let service = open_service::<T>(node, instance, topic)?;
        let backpressure = Arc::new(Backpressure::default());
        let handler_state = Arc::clone(&backpressure);
        let limit = Duration::from_millis(max_block_ms(topic));
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(2)
            .set_backpressure_handler(move |info: &BackpressureInfo| handler_state.decide(info, limit))
            .create()
            .map_err(|source| RuntimeError::Publisher { topic: topic.name, source })?;
        let notifier = open_event(node, instance, topic)?
            .notifier_builder()
            .create()
            .map_err(|source| RuntimeError::Notifier { topic: topic.name, source })?;
        Ok(Self {
            topic,
            service,
            publisher,
            notifier,
            backpressure,
            stage,
            seq: 0,
            send_errors: 0,
            connect_failures: 0,
            awaited: 0,
            observers_read: None,
            end_sent: None,
            end_repeats: 0,
            end_discards: (0, 0),
            end_repeated_at: None,
            last_t_sensor_nanos: 0,
        })
    }

    /// Sensor time of the latest sample sent, ns (0: none yet).
    pub fn last_t_sensor_nanos(&self) -> u64 {
        self.last_t_sensor_nanos
    }

    /// The topic.
    pub fn topic(&self) -> &'static str {
        self.topic.name
    }

    /// Wait for `n` subscribers in [`Self::await_subscribers`] (a service
    /// skeleton's wait before its first send).
    pub(crate) fn awaiting(mut self, n: usize) -> Self {
        self.awaited = n;
        self
    }

    /// [`Self::wait_for_subscribers`] for the number the skeleton was told,
    /// as an error naming the topic when they do not come.
    pub(crate) fn await_subscribers(&self, timeout: Duration) -> Result<(), RuntimeError> {
        if self.wait_for_subscribers(self.awaited, timeout) {
            return Ok(());
        }
        Err(RuntimeError::NoSubscribers {
            topic: self.topic.name,
            wanted: self.awaited,
            found: self.subscribers(),
            waited_s: timeout.as_secs(),
        })
    }

    /// Connect subscribers that joined since the last send (see
    /// [`crate::OutputPort::connect_new_subscribers`]); a failure is logged
    /// (the next send tries again).
    pub fn connect_new_subscribers(&mut self) {
        if let Err(e) = self.publisher.update_connections() {
            self.connect_failures += 1;
            if !crate::worth_logging(self.connect_failures) {
                return;
            }
            tracing::warn!(topic = self.topic.name, error = ?e, "a new subscriber could not be connected");
        }
    }

    /// Subscribers connected to the topic now.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Wait until at least `n` subscribers exist and have opened their end
    /// of the connection, so that nothing sent is missed by a stage still
    /// starting; false on timeout or signal.
    ///
    /// iceoryx2 counts a connection as live only once the subscriber has
    /// opened it (its next receive, which every [`crate::Runtime::run`]
    /// loop makes at least every tick); until then a full buffer is not
    /// waited on but silently skipped. So the connections are created here,
    /// and the subscribers given [`CONNECT_GRACE`] to open them.
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> bool {
        let start = Instant::now();
        while self.subscribers() < n {
            if start.elapsed() > timeout || iceoryx2_signal_received() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if n > 0 {
            if let Err(e) = self.publisher.update_connections() {
                tracing::warn!(topic = self.topic.name, error = ?e, "not every connection could be made");
            }
            std::thread::sleep(CONNECT_GRACE);
        }
        true
    }

    /// Loan a sample, let `fill` write it in place (it starts as the
    /// default), stamp its header (sequence number, this stage's send time)
    /// and send it; then wake the subscribers.
    pub fn send_with(&mut self, fill: impl FnOnce(&mut T)) -> Result<(), RuntimeError> {
        self.read_observers();
        let mut sample = match self.publisher.loan() {
            Ok(s) => s,
            Err(source) => {
                self.send_errors += 1;
                return Err(RuntimeError::Loan { topic: self.topic.name, seq: self.seq, source });
            }
        };
        let payload = sample.payload_mut();
        fill(payload);
        let header: &mut Header = payload.header_mut();
        header.seq = self.seq;
        header.stamp_mut(self.stage).sent_mono_nanos = mono_nanos();
        self.last_t_sensor_nanos = self.last_t_sensor_nanos.max(header.t_sensor_nanos);
        let seq = self.seq;
        self.seq += 1;
        if let Err(source) = sample.send() {
            self.send_errors += 1;
            return Err(RuntimeError::Send { topic: self.topic.name, seq, source });
        }
        // A notification to a listener that is gone is not a lost sample.
        let _ = self.notifier.notify();
        Ok(())
    }

    /// Re-read which subscribers are observers when their number changed or
    /// [`OBSERVER_REFRESH`] has passed (a few microseconds: at most
    /// `max_subscribers` entries in shared memory).
    fn read_observers(&mut self) {
        let n = self.subscribers();
        let now = Instant::now();
        if self.observers_read.is_some_and(|(seen, at)| seen == n && now.duration_since(at) < OBSERVER_REFRESH) {
            return;
        }
        self.observers_read = Some((n, now));
        let mut ids = HashSet::new();
        self.service.dynamic_config().list_subscribers(|details| {
            if details.subscriber_name.as_str() == OBSERVER_PORT {
                ids.insert(details.subscriber_id.value());
            }
            CallbackProgression::Continue
        });
        if let Ok(mut observers) = self.backpressure.observers.lock() {
            *observers = ids;
        }
    }

    /// Send a copy of `value` (header stamped as in [`Self::send_with`]).
    pub fn send(&mut self, value: &T) -> Result<(), RuntimeError> {
        self.send_with(|p| *p = *value)
    }

    /// Send the end-of-stream marker.
    pub fn send_end_of_stream(&mut self, t_sensor_nanos: u64) -> Result<(), RuntimeError> {
        // Counted before it goes: a marker discarded for anyone (an observer
        // behind, a subscriber that timed out) shows as one more.
        let (observers, subscribers) = self.discard_counts();
        let sent = self.send_with(|p| {
            let h = p.header_mut();
            h.flags = Header::END_OF_STREAM;
            h.t_sensor_nanos = t_sensor_nanos;
        });
        let (observers_after, subscribers_after) = self.discard_counts();
        self.end_discards.0 += observers_after - observers;
        self.end_discards.1 += subscribers_after - subscribers;
        self.end_sent = Some((t_sensor_nanos, observers + subscribers));
        sent
    }

    /// Linger until every subscriber has gone ([`Self::drain_step`] until it
    /// says so); false on timeout or signal.
    pub fn wait_for_drain(&mut self, timeout: Duration) -> bool {
        let start = Instant::now();
        while !self.drain_step() {
            if start.elapsed() > timeout || iceoryx2_signal_received() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    /// One look while lingering after the end of stream, so that no sample
    /// dies with this publisher: whether every subscriber has gone (each
    /// leaves after it has read the end of stream). A subscriber started again meanwhile is handed
    /// the history (the end of stream in it). An observer whose full buffer
    /// lost the end of stream (stopped, or far behind, as it went out), or
    /// a subscriber it was discarded for (it had timed out just before), is
    /// sent it again every [`END_REPEAT`] until it has room: it ends, and
    /// says what it missed, instead of waiting forever. A service lingering
    /// on several topics steps them all in turn (an observer leaves them
    /// together, once each has ended).
    pub fn drain_step(&mut self) -> bool {
        if self.subscribers() == 0 {
            return true;
        }
        let _ = self.publisher.update_connections();
        if let Some((t, seen)) = self.end_sent
            && self.discards() > seen
            && self.end_repeated_at.is_none_or(|at| at.elapsed() >= END_REPEAT)
        {
            self.end_repeats += 1;
            let _ = self.send_end_of_stream(t);
            self.end_repeated_at = Some(Instant::now());
        }
        false
    }

    /// Samples discarded so far, for observers and for subscribers.
    fn discard_counts(&self) -> (u64, u64) {
        (
            self.backpressure.observer_discarded.load(Ordering::Relaxed),
            self.backpressure.discarded.load(Ordering::Relaxed),
        )
    }

    /// Samples discarded so far, for observers and subscribers together.
    fn discards(&self) -> u64 {
        let (observers, subscribers) = self.discard_counts();
        observers + subscribers
    }

    /// What this publisher sent and discarded.
    pub fn stats(&self) -> TopicOutStats {
        TopicOutStats {
            topic: self.topic.name.to_string(),
            sent: self.seq - self.end_repeats,
            send_errors: self.send_errors,
            discarded: self.backpressure.discarded.load(Ordering::Relaxed).saturating_sub(self.end_discards.1),
            observer_discarded: self
                .backpressure
                .observer_discarded
                .load(Ordering::Relaxed)
                .saturating_sub(self.end_discards.0),
            backpressure_waits: self.backpressure.waits.load(Ordering::Relaxed),
        }
    }
}

/// SIGINT or SIGTERM arrived (iceoryx2's node installed the handlers; its posix layer keeps the flag).
pub(crate) fn iceoryx2_signal_received() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// The subscribing end of a topic.
pub struct Subscriber<T: Payload> {
    topic: Topic,
    /// The topic's service, to ask how many publishers it has.
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    stage: Stage,
    /// An observer's subscriber ([`Self::observer`]).
    observer: bool,
    // Cells: `drain` takes `&self`, so a loop can hold the listener borrowed
    // for its WaitSet while its callback drains.
    seq: Cell<SeqTracker>,
    ended: Cell<bool>,
    receive_errors: Cell<u64>,
    /// Sensor time of the latest sample received, ns (0: none yet).
    last_t_sensor_nanos: Cell<u64>,
}

impl<T: Payload> std::fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscriber").field("topic", &self.topic.name).field("seq", &self.seq).finish()
    }
}

impl<T: Payload> Subscriber<T> {
    pub(crate) fn new(
        node: &Node<ipc::Service>,
        instance: &str,
        topic: Topic,
        stage: Stage,
        role: Role,
    ) -> Result<Self, RuntimeError> {
        let history = if role == Role::ResumingStage { topic.history } else { 0 };
        let service = open_service::<T>(node, instance, topic)?;
        let mut builder = service.subscriber_builder().buffer_size(topic.subscriber_buffer).history_request(history);
        let observer = role == Role::Observer;
        if observer {
            let name = PortName::new(OBSERVER_PORT)
                .map_err(|source| RuntimeError::PortName { name: OBSERVER_PORT.to_string(), source })?;
            builder = builder.name(&name);
        }
        let subscriber = builder.create().map_err(|source| RuntimeError::Subscriber { topic: topic.name, source })?;
        let listener = open_event(node, instance, topic)?
            .listener_builder()
            .create()
            .map_err(|source| RuntimeError::Listener { topic: topic.name, source })?;
        Ok(Self {
            topic,
            service,
            subscriber,
            listener,
            stage,
            observer,
            seq: Cell::new(SeqTracker::default()),
            ended: Cell::new(false),
            receive_errors: Cell::new(0),
            last_t_sensor_nanos: Cell::new(0),
        })
    }

    /// Sensor time of the latest sample received, ns (0: none yet).
    pub fn last_t_sensor_nanos(&self) -> u64 {
        self.last_t_sensor_nanos.get()
    }

    /// The event port the WaitSet sleeps on.
    pub fn listener(&self) -> &iceoryx2::port::listener::Listener<ipc::Service> {
        &self.listener
    }

    /// Whether a sample is waiting (a look at shared memory, no system
    /// call: what [`crate::Runtime::run_paced`] polls).
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// The topic.
    pub fn topic(&self) -> &'static str {
        self.topic.name
    }

    /// Whether the end-of-stream marker has arrived.
    pub fn ended(&self) -> bool {
        self.ended.get()
    }

    /// Whether any publisher is connected to the topic (a dead one counts
    /// until iceoryx2 cleans it up, which every node's housekeeping does
    /// within a second).
    pub fn has_publisher(&self) -> bool {
        self.service.dynamic_config().number_of_publishers() > 0
    }

    /// Take every sample waiting, in order: check its sequence number (a
    /// gap is counted and logged with the numbers lost), stamp this stage's
    /// receive time into a copy and hand it to `on_sample`. The end-of-stream
    /// marker is not handed on; [`Self::ended`] turns true. Returns how many
    /// samples were handed on.
    pub fn drain(&self, mut on_sample: impl FnMut(&T)) -> usize {
        let Ok(handed) = self.try_drain(|sample| {
            on_sample(sample);
            Ok::<(), std::convert::Infallible>(())
        });
        handed
    }

    /// As [`Self::drain`], stopping at the first sample that `on_sample`
    /// fails on (what is still waiting stays for the next drain).
    pub fn try_drain<E>(&self, mut on_sample: impl FnMut(&T) -> Result<(), E>) -> Result<usize, E> {
        // Consume the wake-ups first: a sample sent after this is still taken below or by the next wake.
        let _ = self.listener.try_wait(|_| {});
        let mut handed = 0;
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    self.receive_errors.set(self.receive_errors.get() + 1);
                    tracing::warn!(topic = self.topic.name, error = ?e, "receive failed");
                    break;
                }
            };
            let mut value = *sample.payload();
            drop(sample);
            let header = value.header_mut();
            // An end of stream sent again for an observer that lost the first
            // (the publisher repeats it to every subscriber still there): once is enough.
            if header.is_end_of_stream() && self.ended.get() {
                continue;
            }
            header.stamp_mut(self.stage).received_mono_nanos = mono_nanos();
            let mut seq = self.seq.get();
            let event = seq.observe(header.seq);
            self.seq.set(seq);
            match event {
                SeqEvent::InOrder => {}
                SeqEvent::Gap { first_lost, lost } => tracing::error!(
                    topic = self.topic.name,
                    first_lost,
                    last_lost = first_lost + lost - 1,
                    lost,
                    "samples lost"
                ),
                SeqEvent::Restart { last } => {
                    tracing::warn!(topic = self.topic.name, last, "publisher restarted");
                    self.ended.set(false);
                }
                SeqEvent::Stale { last } => {
                    tracing::error!(topic = self.topic.name, seq = header.seq, last, "stale sequence number")
                }
            }
            if header.is_end_of_stream() {
                self.ended.set(true);
                continue;
            }
            self.last_t_sensor_nanos.set(self.last_t_sensor_nanos.get().max(header.t_sensor_nanos));
            on_sample(&value)?;
            handed += 1;
        }
        Ok(handed)
    }

    /// What this subscriber received and missed.
    pub fn stats(&self) -> TopicInStats {
        let seq = self.seq.get();
        TopicInStats {
            topic: self.topic.name.to_string(),
            received: seq.received,
            lost: seq.lost,
            gaps: seq.gaps,
            publisher_restarts: seq.restarts,
            stale: seq.stale,
            receive_errors: self.receive_errors.get(),
            ended: self.ended.get(),
            observer: self.observer,
        }
    }
}
