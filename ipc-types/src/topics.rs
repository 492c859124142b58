//! Every topic of the pipeline: its name and its buffers, in one place.
//!
//! A topic is an iceoryx2 publish/subscribe service with an event service of
//! the same name beside it (the publisher notifies after each send, so
//! subscribers sleep in a WaitSet instead of polling). Names are
//! `<instance>/<topic>`: the instance lets several pipelines, or parallel
//! tests, share one machine. The launcher names one per run; a service
//! started on its own takes `--instance` or `$CONEMAP_INSTANCE`
//! ([`default_instance`]) and refuses to start without one, so that two
//! pipelines on a host never cross by sharing a default.
//!
//! Buffers are sized for the worst burst at the fastest replay (`--speed 50`
//! of a field drive: about 4,000 raw events and 500 bins a second), with room
//! for a subscriber that stalls for a quarter of a second. When a buffer is
//! full the publisher waits up to [`Topic::max_block_ms`] for room and then
//! discards the sample for that subscriber, who sees the gap in the sequence
//! numbers; both ends count and log it.

/// The environment variable that names the pipeline instance of a service
/// started without `--instance`.
pub const INSTANCE_ENV: &str = "CONEMAP_INSTANCE";

/// The instance of a service whose config names none: `$CONEMAP_INSTANCE`,
/// else empty (which the runtime refuses, naming both ways to give one).
pub fn default_instance() -> String {
    std::env::var(INSTANCE_ENV).unwrap_or_default()
}

/// The longest instance name (iceoryx2 names hold the instance and a topic
/// or stage name).
pub const MAX_INSTANCE_LEN: usize = 64;

/// What is wrong with `name` as a pipeline instance: empty, longer than
/// [`MAX_INSTANCE_LEN`], or holding anything but ASCII letters, digits,
/// `_`, `-` and `.` (not first).
pub fn check_instance(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err(format!(
            "no pipeline instance: give --instance NAME (or `instance` in the config, or ${INSTANCE_ENV}); every pipeline on a host needs its own"
        ));
    }
    if name.len() > MAX_INSTANCE_LEN {
        return Err(format!("pipeline instance `{name}` is longer than {MAX_INSTANCE_LEN} bytes"));
    }
    let ok = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    if !name.chars().all(ok) || name.starts_with(['.', '-']) {
        return Err(format!(
            "pipeline instance `{}`: use ASCII letters, digits, `_`, `-` and `.` (not first)",
            name.escape_debug()
        ));
    }
    Ok(())
}

/// One topic's name and buffer settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// The name under the instance.
    pub name: &'static str,
    /// Samples each subscriber's buffer holds.
    pub subscriber_buffer: usize,
    /// Most subscribers (the next stage, the visualiser, tools and tests).
    pub max_subscribers: usize,
    /// Most publishers (2: a restarted publisher may meet its dead predecessor
    /// before iceoryx2 has cleaned it up).
    pub max_publishers: usize,
    /// How long a publisher waits for room in a full subscriber buffer before
    /// it discards the sample for that subscriber.
    pub max_block_ms: u64,
    /// Samples the publisher keeps for a subscriber that asks for them when
    /// it connects (a stage started again mid-run).
    pub history: usize,
}

const fn topic(name: &'static str, subscriber_buffer: usize) -> Topic {
    Topic { name, subscriber_buffer, max_subscribers: 8, max_publishers: 2, max_block_ms: 1000, history: 0 }
}

/// Raw ranges from ingest ([`crate::RangeEvent`]). The last 2048 are kept
/// for a binner started again (17 s of twelve anchors at 10 Hz, 6 s of four
/// at 8x): it bins what was sent while it was down.
pub const RANGES: Topic = Topic { history: 2048, ..topic("ingest/ranges", 4096) };
/// Raw poses from ingest ([`crate::PoseEvent`]), the last 512 kept likewise.
pub const POSES: Topic = Topic { history: 512, ..topic("ingest/poses", 1024) };
/// True anchor positions from a simulator or a survey ([`crate::AnchorTruth`]).
/// A source announces them all at once at its start (a four-hour route's
/// 180 cones): the buffer holds 256, as many as the visualiser keeps truth
/// for, so that an observer (a recording in real time) that has not read
/// yet misses none of them.
pub const TRUTH: Topic = topic("ingest/truth", 256);
/// Aligned bins from the binner ([`crate::AlignedBin`]), the last 256 kept
/// for a denoiser started again.
pub const BINS: Topic = Topic { history: 256, ..topic("binner/bins", 512) };
/// Denoised bins from the denoiser ([`crate::DenoisedBin`]).
/// The last 256 are kept for a mapper started again (25 s of bins in real
/// time, 6 s at 4x): it takes what was sent while it was down.
pub const DENOISED: Topic = Topic { history: 256, ..topic("denoiser/bins", 512) };
/// Map states from the mapper ([`crate::MapState`]).
pub const MAP: Topic = topic("mapper/map", 512);

/// Every topic, upstream first.
pub const ALL: [Topic; 6] = [RANGES, POSES, TRUTH, BINS, DENOISED, MAP];

// Checked when the crate compiles: 0.1 s bins at 50x real time are 500 bins/s,
// a quarter second of them must fit, and no later stage may buffer less.
const _: () = assert!(4 * BINS.subscriber_buffer >= 500);
const _: () = assert!(DENOISED.subscriber_buffer >= BINS.subscriber_buffer);
const _: () = assert!(MAP.subscriber_buffer >= BINS.subscriber_buffer);
const _: () = assert!(DENOISED.history <= DENOISED.subscriber_buffer);
const _: () = assert!(RANGES.history <= RANGES.subscriber_buffer && POSES.history <= POSES.subscriber_buffer);
const _: () = assert!(BINS.history <= BINS.subscriber_buffer);

impl Topic {
    /// The iceoryx2 service name of this topic in `instance`.
    pub fn service_name(&self, instance: &str) -> String {
        format!("{instance}/{}", self.name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_distinct_and_prefixed() {
        let mut names: Vec<String> = ALL.iter().map(|t| t.service_name("x")).collect();
        assert!(names.iter().all(|n| n.starts_with("x/")));
        names.sort();
        names.dedup();
        assert_eq!(names.len(), ALL.len());
    }

    #[test]
    fn an_instance_must_be_named_and_plain() {
        use super::check_instance;
        assert!(check_instance("conemap-4711").is_ok());
        assert!(check_instance("a.b_c").is_ok());
        let err = check_instance("").err().unwrap_or_default();
        assert!(err.contains("--instance") && err.contains("CONEMAP_INSTANCE"), "{err}");
        for bad in ["a/b", "-a", ".a", "a b", "é", &"x".repeat(65)] {
            assert!(check_instance(bad).is_err(), "{bad:?} accepted");
        }
    }
}
