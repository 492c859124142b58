//! Scalar series gathered between flushes and sent to the recording as
//! columns: one chunk per entity, instead of one row per value through
//! Rerun's batcher.
//!
//! A row costs the batcher about half a KiB while it waits (its row id,
//! its timelines, its components), and a four-hour route logs some six
//! million scalars (each anchor's raw, denoised, sigma and residual every
//! bin, the heading every fix). Rows made the recorder's memory rise and
//! fall by megabytes with the anchors in range, and the heap kept each
//! high-water mark. Here a value waits as 40 bytes in a buffer allocated
//! once.

use std::time::{Duration, Instant};

use rerun::{EntityPath, RecordingStream, RecordingStreamError, Scalars, TimeColumn};

/// Most values that wait; a full buffer is sent whatever the bin.
pub const SERIES_CAPACITY: usize = 16_384;

/// One value waiting, with its place in the order it was logged.
#[derive(Debug, Clone)]
struct Pending {
    /// [`EntityPath::hash64`] of `entity`, to group by without comparing paths.
    key: u64,
    seq: u32,
    entity: EntityPath,
    t_nanos: i64,
    value: f64,
}

/// Scalars on one timeline, waiting to be sent as columns.
#[derive(Debug)]
pub struct SeriesBuffer {
    timeline: &'static str,
    pending: Vec<Pending>,
    /// At most this long between sends (the recorder's batching tick), so
    /// that a live viewer sees the series as it sees everything else.
    tick: Duration,
    last_sent: Instant,
}

impl SeriesBuffer {
    /// An empty buffer for `timeline`, sent at least every `tick`.
    pub fn new(timeline: &'static str, tick: Duration) -> Self {
        Self { timeline, pending: Vec::with_capacity(SERIES_CAPACITY), tick, last_sent: Instant::now() }
    }

    /// Sent at least every `tick` from now on.
    pub fn set_tick(&mut self, tick: Duration) {
        self.tick = tick;
    }

    /// Values waiting.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// Whether none wait.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// `value` of `entity` at `t_nanos` on the timeline; sends what waits
    /// first where the buffer is full.
    pub fn push(
        &mut self,
        stream: &RecordingStream,
        entity: &EntityPath,
        t_nanos: i64,
        value: f64,
    ) -> Result<(), RecordingStreamError> {
        if self.pending.len() >= SERIES_CAPACITY {
            self.send(stream)?;
        }
        let seq = u32::try_from(self.pending.len()).unwrap_or(u32::MAX);
        self.pending.push(Pending { key: entity.hash64(), seq, entity: entity.clone(), t_nanos, value });
        Ok(())
    }

    /// Whether the tick has passed since the last send.
    pub fn due(&self) -> bool {
        !self.pending.is_empty() && self.last_sent.elapsed() >= self.tick
    }

    /// Everything waiting into `stream`: per entity, one chunk of its
    /// values in the order they were logged.
    pub fn send(&mut self, stream: &RecordingStream) -> Result<(), RecordingStreamError> {
        self.last_sent = Instant::now();
        if self.pending.is_empty() {
            return Ok(());
        }
        self.pending.sort_unstable_by_key(|p| (p.key, p.seq));
        let result = self.pending.chunk_by(|a, b| a.key == b.key && a.entity == b.entity).try_for_each(|run| {
            let times = TimeColumn::new_duration_nanos(self.timeline, run.iter().map(|p| p.t_nanos));
            let values = Scalars::new(run.iter().map(|p| p.value)).columns_of_unit_batches()?;
            stream.send_columns(run[0].entity.clone(), [times], values)
        });
        self.pending.clear();
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_buffer_sends_before_it_takes_more() {
        let (stream, storage) = rerun::RecordingStreamBuilder::new("series-test").memory().unwrap();
        // What the recording says of itself first (its properties).
        stream.flush_blocking().unwrap();
        drop(storage.take());
        let mut series = SeriesBuffer::new("t", Duration::from_secs(3600));
        let [a, b] = [EntityPath::from("a"), EntityPath::from("b")];
        for k in 0..SERIES_CAPACITY as i64 {
            series.push(&stream, if k % 2 == 0 { &a } else { &b }, k, k as f64).unwrap();
        }
        assert_eq!(series.len(), SERIES_CAPACITY);
        assert!(!series.due(), "an hour's tick is not due");
        series.push(&stream, &a, 1 << 40, 0.5).unwrap();
        assert_eq!(series.len(), 1, "the full buffer went first");
        series.send(&stream).unwrap();
        assert!(series.is_empty());
        stream.flush_blocking().unwrap();
        // Two chunks (one per entity), then one: every value, none twice.
        let chunks: Vec<_> = storage
            .take()
            .into_iter()
            .filter_map(|m| match m {
                rerun::log::LogMsg::ArrowMsg(_, arrow) => Some(arrow),
                _ => None,
            })
            .collect();
        let rows: usize = chunks.iter().map(|c| c.batch.num_rows()).sum();
        assert_eq!((chunks.len(), rows), (3, SERIES_CAPACITY + 1));
    }
}
