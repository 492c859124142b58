//! A service's iceoryx2 node and its event-driven loop.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::topics::Topic;
use ipc_types::{Payload, Stage};

use crate::clock::mono_nanos;
use crate::error::RuntimeError;
use crate::pace::{Pacer, Window};
use crate::topic::{Publisher, Role, Subscriber, iceoryx2_signal_received};

/// What the loop's callback wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep waiting for data.
    Continue,
    /// Leave the loop.
    Stop,
}

/// The grain of a WaitSet's timeout (epoll's milliseconds).
const TIMEOUT_GRAIN_NANOS: u64 = 1_000_000;

/// What [`Runtime::run_paced`] anticipates: the pacer that predicts the
/// main input's arrivals and the check that a sample of it is waiting
/// (cheap: a look at shared memory, no system call).
pub struct Paced<'a> {
    /// Predicts the next arrival and counts the polling.
    pub pacer: &'a mut Pacer,
    /// Whether the main input has a sample waiting.
    pub ready: &'a dyn Fn() -> bool,
}

impl std::fmt::Debug for Paced<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Paced").field("pacer", &self.pacer).finish_non_exhaustive()
    }
}

impl Paced<'_> {
    /// Inside `window` and nothing there yet: poll until the sample comes
    /// or the window closes. `timed_out`: the wait ended on its timeout, at
    /// most [`TIMEOUT_GRAIN_NANOS`] early, and sleeps until the window opens.
    fn poll(&mut self, window: Window, timed_out: bool) {
        let mut start = mono_nanos();
        if timed_out
            && start < window.from_nanos
            && window.from_nanos - start <= 2 * TIMEOUT_GRAIN_NANOS
            && !(self.ready)()
        {
            std::thread::sleep(Duration::from_nanos(window.from_nanos - start));
            start = mono_nanos();
        }
        if !(window.from_nanos..window.until_nanos).contains(&start) || (self.ready)() {
            return;
        }
        let caught = loop {
            if (self.ready)() {
                break true;
            }
            if mono_nanos() >= window.until_nanos {
                break false;
            }
            std::hint::spin_loop();
        };
        self.pacer.polled(caught, mono_nanos() - start);
    }
}

/// Why a loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// The callback said stop (its input ended).
    Finished,
    /// SIGINT or SIGTERM.
    Signal,
    /// No publisher on any input for the upstream timeout.
    UpstreamGone,
}

impl Exit {
    /// As the report says it: `finished` or `signal`.
    pub fn as_str(self) -> &'static str {
        match self {
            Exit::Finished => "finished",
            Exit::Signal => "signal",
            Exit::UpstreamGone => "upstream_gone",
        }
    }
}

/// Sleep for `duration` unless SIGINT or SIGTERM arrives first (then
/// [`Flow::Stop`]). The handlers are those of the process's [`Runtime`]:
/// without one, a signal ends the process as usual.
pub fn sleep_unless_signalled(duration: Duration) -> Flow {
    let deadline = std::time::Instant::now() + duration;
    loop {
        if iceoryx2_signal_received() {
            return Flow::Stop;
        }
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return Flow::Continue;
        }
        // An interrupted sleep is not a stop: SIGCONT after SIGSTOP (a
        // debugger, a cgroup freeze, Ctrl-Z and fg) interrupts it without
        // any handler. Only the termination flag ends the sleep early.
        let _ = iceoryx2_bb_posix::clock::nanosleep(left);
    }
}

/// One service's place in a pipeline: its iceoryx2 node and the instance
/// whose topics it joins.
pub struct Runtime {
    node: Node<ipc::Service>,
    instance: String,
    stage: Stage,
    /// Runs until the runtime is dropped.
    _housekeeping: Housekeeping,
}

/// Dead nodes' resources are cleaned by a thread of its own: a cleanup
/// scans iceoryx2's node directory, which takes long enough to delay a bin
/// that arrives meanwhile, and on the service's own thread it ran at a
/// fixed phase to the bins, so the same service was delayed every time.
struct Housekeeping {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// The iceoryx2 config of every node: its files under a directory of this
/// user's own (`/tmp/iceoryx2-<uid>/`), so that pipelines of different
/// users never share one (iceoryx2's default, `/tmp/iceoryx2/`, is made
/// mode 0750 by whoever comes first: after a root run, no normal user's
/// node could start). A config in code: no file to ship, no warning about
/// a missing one.
pub fn ipc_config() -> Config {
    let mut config = Config::default();
    let uid = rustix::process::getuid().as_raw();
    match iceoryx2::prelude::Path::new(format!("/tmp/iceoryx2-{uid}/").as_bytes()) {
        Ok(root) => config.global.set_root_path(&root),
        Err(e) => tracing::warn!(error = ?e, "iceoryx2 keeps its default root directory"),
    }
    config
}

impl Housekeeping {
    /// How often dead nodes are looked for.
    const EVERY: Duration = Duration::from_millis(500);

    fn start(name: String) -> Self {
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let flag = std::sync::Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let Ok(node_name) = NodeName::new(&format!("{name}-housekeeping")) else { return };
            let node = match NodeBuilder::new()
                .name(&node_name)
                .config(&ipc_config())
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
            {
                Ok(n) => n,
                Err(e) => {
                    tracing::warn!(error = ?e, "no housekeeping node: dead peers' resources wait for the next start");
                    return;
                }
            };
            let mut slept = Duration::ZERO;
            while !flag.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
                slept += Duration::from_millis(20);
                if slept >= Self::EVERY {
                    slept = Duration::ZERO;
                    let cleaned = node.try_cleanup_dead_nodes();
                    if cleaned.cleanups > 0 {
                        tracing::warn!(cleaned = cleaned.cleanups, "a peer died: removed its resources");
                    }
                }
            }
        });
        Self { stop, thread: Some(thread) }
    }
}

impl Drop for Housekeeping {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl std::fmt::Debug for Runtime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runtime").field("instance", &self.instance).field("stage", &self.stage).finish()
    }
}

/// How often a loop with no traffic wakes anyway: to receive (which opens
/// new publishers' connections), and to let the callback run its timeouts.
const HOUSEKEEPING: Duration = Duration::from_millis(100);

impl Runtime {
    /// Create the node `<instance>-<stage>` (SIGINT and SIGTERM are caught
    /// and end [`Self::run`]). Resources of dead nodes are cleaned first, so
    /// a service restarted after a crash rejoins.
    pub fn new(instance: &str, stage: Stage) -> Result<Self, RuntimeError> {
        Self::new_named(instance, stage.name(), stage)
    }

    /// As [`Self::new`], for a node that is not one of the pipeline's stages
    /// (the visualiser, a bench): `name` labels the node, `stage` says
    /// which stamps its subscribers fill in their copies.
    pub fn new_named(instance: &str, name: &str, stage: Stage) -> Result<Self, RuntimeError> {
        ipc_types::topics::check_instance(instance).map_err(RuntimeError::Instance)?;
        let name = format!("{instance}-{name}");
        let node_name: NodeName =
            name.as_str().try_into().map_err(|source| RuntimeError::NodeName { name: name.clone(), source })?;
        let config = ipc_config();
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|source| RuntimeError::Node { name: name.clone(), source })?;
        let cleaned = node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            tracing::info!(cleaned = cleaned.cleanups, "removed the resources of dead nodes");
        }
        Ok(Self { node, instance: instance.to_string(), stage, _housekeeping: Housekeeping::start(name) })
    }

    /// The pipeline instance.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// Publish on `topic`.
    pub fn publisher<T: Payload>(&self, topic: Topic) -> Result<Publisher<T>, RuntimeError> {
        Publisher::new(&self.node, &self.instance, topic, self.stage)
    }

    /// Subscribe to `topic`.
    pub fn subscriber<T: Payload>(&self, topic: Topic) -> Result<Subscriber<T>, RuntimeError> {
        Subscriber::new(&self.node, &self.instance, topic, self.stage, Role::Stage)
    }

    /// Subscribe to `topic` as the next stage, handed the topic's history
    /// ([`Topic::history`]) when it connects: a stage started again mid-run
    /// takes what was sent while it was down (and must skip what it had).
    pub fn subscriber_with_history<T: Payload>(&self, topic: Topic) -> Result<Subscriber<T>, RuntimeError> {
        Subscriber::new(&self.node, &self.instance, topic, self.stage, Role::ResumingStage)
    }

    /// Subscribe to `topic` as an observer: off the real-time path, never
    /// waited for. Where its buffer is full, the publisher discards the
    /// sample for it at once (both ends count it).
    pub fn observer<T: Payload>(&self, topic: Topic) -> Result<Subscriber<T>, RuntimeError> {
        Subscriber::new(&self.node, &self.instance, topic, self.stage, Role::Observer)
    }

    /// Whether SIGINT or SIGTERM has arrived.
    pub fn shutdown_requested(&self) -> bool {
        iceoryx2_signal_received()
    }

    /// Sleep for `duration` unless a signal arrives first (then [`Flow::Stop`]).
    pub fn sleep(&self, duration: Duration) -> Flow {
        sleep_unless_signalled(duration)
    }

    /// Sleep in a WaitSet until one of `listeners` is notified (or
    /// `tick` passes), then call `on_wake`; repeat until it says stop or a
    /// signal arrives. Dead nodes' resources are cleaned up meanwhile by the
    /// runtime's housekeeping thread, so a crashed peer does not hold buffers.
    pub fn run(
        &self,
        listeners: &[&Listener<ipc::Service>],
        tick: Duration,
        on_wake: impl FnMut() -> Flow,
    ) -> Result<Exit, RuntimeError> {
        self.run_paced(listeners, tick, None, on_wake)
    }

    /// As [`Self::run`], awake and polling `pace.ready` in the windows its
    /// pacer predicts for the main input's next sample (see [`crate::pace`]),
    /// so that a sample due then is taken microseconds after it is sent
    /// rather than after a wake-up through the kernel. A window that passes
    /// without the sample leaves the wait to the WaitSet, as in [`Self::run`].
    pub fn run_paced(
        &self,
        listeners: &[&Listener<ipc::Service>],
        tick: Duration,
        mut pace: Option<Paced<'_>>,
        mut on_wake: impl FnMut() -> Flow,
    ) -> Result<Exit, RuntimeError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|source| RuntimeError::WaitSetCreate { source })?;
        let mut guards = Vec::with_capacity(listeners.len());
        for listener in listeners {
            guards
                .push(waitset.attach_notification(*listener).map_err(|source| RuntimeError::WaitSetAttach { source })?);
        }
        let _tick =
            waitset.attach_interval(tick.min(HOUSEKEEPING)).map_err(|source| RuntimeError::WaitSetAttach { source })?;
        // Anything sent before the WaitSet existed.
        if on_wake() == Flow::Stop {
            return Ok(Exit::Finished);
        }
        loop {
            let window = pace.as_ref().and_then(|p| p.pacer.window());
            let now = mono_nanos();
            let mut woken = false;
            let on_event = |_| {
                woken = true;
                CallbackProgression::Continue
            };
            let result = match window {
                // The WaitSet's timeout is whole milliseconds, rounded up:
                // ask for one less, and sleep the rest in `poll`.
                Some(w) if w.until_nanos > now => waitset.wait_and_process_once_with_timeout(
                    on_event,
                    Duration::from_nanos(w.from_nanos.saturating_sub(now).saturating_sub(TIMEOUT_GRAIN_NANOS)),
                ),
                _ => waitset.wait_and_process_once(on_event),
            }
            .map_err(|source| RuntimeError::WaitSet { source })?;
            match result {
                WaitSetRunResult::TerminationRequest => return Ok(Exit::Signal),
                // Any other signal interrupts the wait too: SIGCONT after a
                // SIGSTOP, SIGWINCH, a profiler's. Only SIGINT and SIGTERM
                // (the flag their handlers set) end the loop.
                WaitSetRunResult::Interrupt if iceoryx2_signal_received() => return Ok(Exit::Signal),
                WaitSetRunResult::Interrupt | WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {}
            }
            if let Some(p) = pace.as_mut() {
                if let Some(w) = window {
                    p.poll(w, !woken);
                }
                if (p.ready)() {
                    p.pacer.arrived(mono_nanos());
                }
            }
            if on_wake() == Flow::Stop {
                return Ok(Exit::Finished);
            }
        }
    }
}
