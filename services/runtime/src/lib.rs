//! What every conemap service shares, so that no service repeats it:
//!
//! * [`Service`] and [`Task`]: the service skeleton. It owns the lifecycle
//!   every service runs (waiting for subscribers, memory sampling, the
//!   event-driven loop, end of stream, drain, the report); a stage supplies
//!   only its step. Each stage's config embeds [`config::CommonConfig`].
//! * [`Runtime`]: the iceoryx2 node of a service, its topics' publishers and
//!   subscribers, and the event-driven loop that sleeps in a WaitSet until
//!   data arrives (never busy-polling: that collapses when the two cores are
//!   shared) and ends on SIGINT/SIGTERM.
//! * [`Publisher`] and [`Subscriber`]: a topic's pub/sub port with its event
//!   port, sequence numbers stamped on send and checked on receipt, bounded
//!   back-pressure, and counters of everything sent, received, lost and
//!   discarded.
//! * [`SeqTracker`]: gap and restart detection from sequence numbers.
//! * [`Metrics`], [`LatencyHistogram`] and [`ServiceReport`]: what a service
//!   measured, written as JSON when it stops and read back by the launcher.
//! * [`RuntimeError`]: what can fail, with iceoryx2's error as the source.
//! * [`clock::mono_nanos`]: the host clock of the latency stamps.
//! * [`CpuLatencyLimit`]: a PM QoS limit on the CPUs' idle wake-up latency,
//!   held by the launcher while a pipeline runs.
//! * [`config`]: TOML service configs, flags and tracing set-up for the binaries.
//! * [`parent::stop_with_launcher`]: a launched service ends when its launcher does.

pub mod clock;
pub mod config;
pub mod cpu_latency;
mod error;
mod latency;
mod metrics;
mod node;
pub mod pace;
pub mod parent;
mod report;
pub mod rotate;
mod seq;
mod service;
mod topic;

pub use cpu_latency::CpuLatencyLimit;
pub use error::RuntimeError;
pub use latency::{LatencyHistogram, LatencySummary};
pub use metrics::{Metrics, worth_logging};
pub use node::{Exit, Flow, Paced, Runtime, sleep_unless_signalled};
pub use pace::{PaceStats, Pacer};
pub use report::{
    RssSample, RssSampler, ServiceReport, TopicInStats, TopicOutStats, resident_kib, rss_anon_first_and_last_hour_kib,
    rss_first_and_last_hour_kib, rss_median_first_and_last_hour_kib, vm_rss_kib,
};
pub use seq::{SeqEvent, SeqTracker};
pub use service::{
    DEFAULT_UPSTREAM_TIMEOUT, DRAIN_WAIT, INPUT_TICK, InputPort, Inputs, OutputPort, Outputs, SUBSCRIBER_WAIT, Service,
    Task, Wake,
};
pub use topic::{MAX_BLOCK_ENV, Publisher, Subscriber};
