//! The WZDx feeds, written off the real-time path by a thread of their own,
//! checked against their official schemas at every write.

use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex};

use ipc_types::{MapState, cone_status};
use serde::Serialize;

use crate::{FeedError, MapperServiceError};

/// The WZDx cones of a map: localised (or last-fixed) cones only, not those
/// whose side of the path is not known yet.
pub fn feed_cones(state: &MapState) -> Vec<wzdx::Cone> {
    state
        .cones()
        .iter()
        .filter(|c| cone_status::published(c.status))
        .map(|c| wzdx::Cone {
            anchor_id: c.anchor_id,
            lat_deg: c.lat_lon_deg[0],
            lon_deg: c.lat_lon_deg[1],
            std_m: Some(wzdx::horizontal_sd_m([c.covariance_m2[0], c.covariance_m2[1], c.covariance_m2[3]])),
        })
        .collect()
}

/// Writes the feed off the real-time path: the loop hands over the newest
/// map and goes on; the writer takes whatever is newest when it is free.
/// The newest map not yet written, and whether the writer should stop.
type FeedSlot = Arc<(Mutex<(Option<(MapState, Arc<Vec<mapper::zones::MappedZone>>)>, bool)>, Condvar)>;

/// The work zone feed's file: `wzdx-workzones.geojson` beside the device feed at `device`.
pub fn work_zone_feed_path(device: &std::path::Path) -> PathBuf {
    device.with_file_name("wzdx-workzones.geojson")
}

/// Zones are made again every this many bins (a second), not every bin:
/// they change as cones are published, not with every range.
pub const ZONES_EVERY_BINS: u64 = 10;

/// When the feed writer first and last saw each zone's cones ranged.
#[derive(Debug, Default)]
struct ZoneClock {
    /// Per radio id: observations at the last write.
    observations: std::collections::BTreeMap<u32, u32>,
    /// Per radio id: when its observations last grew, Unix nanoseconds.
    ranged_at: std::collections::BTreeMap<u32, u64>,
    /// Per zone key: when it was first written.
    first_seen: std::collections::BTreeMap<u32, u64>,
}

impl ZoneClock {
    /// The WZDx zones of `zones` over `state` at `now`.
    fn zones(&mut self, state: &MapState, zones: &[mapper::zones::MappedZone], now: u64) -> Vec<wzdx::Zone> {
        for c in state.cones() {
            if self.observations.insert(c.anchor_id, c.observations) != Some(c.observations) {
                self.ranged_at.insert(c.anchor_id, now);
            }
        }
        let at: std::collections::BTreeMap<u32, [f64; 2]> = state
            .cones()
            .iter()
            .filter(|c| cone_status::published(c.status))
            .map(|c| (c.anchor_id, c.lat_lon_deg))
            .collect();
        zones
            .iter()
            .map(|z| {
                let first = *self.first_seen.entry(z.key_anchor_id).or_insert(now);
                let last = z.anchor_ids.iter().filter_map(|id| self.ranged_at.get(id)).copied().max().unwrap_or(now);
                wzdx::Zone {
                    key_anchor_id: z.key_anchor_id,
                    cones: z.anchor_ids.iter().filter_map(|id| at.get(id).map(|p| (*id, p[0], p[1]))).collect(),
                    direction: z.heading_deg.map_or(wzdx::Direction::Unknown, wzdx::Direction::from_heading_deg),
                    vehicle_impact: z.impact,
                    first_seen_unix_nanos: first,
                    last_seen_unix_nanos: last.max(first),
                }
            })
            .filter(|z| !z.cones.is_empty())
            .collect()
    }
}

/// The feeds are written at most this often (the newest map each time,
/// and the last one at the end): a feed that consumers poll every few
/// seconds gains nothing from more, and a drive replayed as fast as it
/// goes wrote, and checked against the schemas, 260 a second on a core the
/// pipeline needs.
const FEED_WRITE_EVERY: std::time::Duration = std::time::Duration::from_millis(100);

/// Wait out what is left of [`FEED_WRITE_EVERY`] since `last`, then mark now.
fn pace(last: &mut std::time::Instant) {
    if let Some(left) = FEED_WRITE_EVERY.checked_sub(last.elapsed()) {
        std::thread::sleep(left);
    }
    *last = std::time::Instant::now();
}

pub(crate) struct FeedWriter {
    slot: FeedSlot,
    thread: Option<std::thread::JoinHandle<Result<FeedsWritten, MapperServiceError>>>,
}

/// What the feed writer did.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct FeedsWritten {
    pub(crate) written: u64,
    /// Writes that failed (a full disk, a directory gone): each is logged,
    /// and the writer goes on with the next map.
    pub(crate) failed: u64,
    /// Feeds checked against the schemas before their write.
    pub(crate) validated: u64,
    /// Feeds that failed the schemas: not written, logged.
    pub(crate) invalid: u64,
}

/// The bundled official schemas of the device feed and of the work zone feed.
struct FeedSchemas {
    device: wzdx::Validator,
    work_zones: wzdx::Validator,
}

impl FeedSchemas {
    fn load() -> Result<Self, MapperServiceError> {
        Ok(Self { device: wzdx::Validator::new()?, work_zones: wzdx::Validator::work_zone_feed()? })
    }

    /// Both feeds against their schemas: what fails, named.
    fn check(&self, device: &impl Serialize, work_zones: &impl Serialize) -> Result<(), FeedError> {
        check_feed(&self.device, device, "device feed")?;
        check_feed(&self.work_zones, work_zones, "work zone feed")
    }
}

/// `feed` (the `what`) against `validator`'s schema.
fn check_feed(validator: &wzdx::Validator, feed: &impl Serialize, what: &'static str) -> Result<(), FeedError> {
    let value = serde_json::to_value(feed).map_err(|source| FeedError::Encode { what, source })?;
    validator.validate(&value).map_err(|errors| FeedError::Schema { what, errors })
}

impl FeedWriter {
    /// With `validate`, each feed is checked against the bundled schemas
    /// before it is written ([`MapperServiceConfig::validate_feeds`]).
    pub(crate) fn start(path: PathBuf, settings: wzdx::FeedSettings, validate: bool) -> Self {
        let slot: FeedSlot = Arc::new((Mutex::new((None, false)), Condvar::new()));
        let shared = Arc::clone(&slot);
        let thread = std::thread::spawn(move || -> Result<FeedsWritten, MapperServiceError> {
            let (lock, ready) = &*shared;
            let mut counts = FeedsWritten::default();
            let schemas = validate.then(FeedSchemas::load).transpose()?;
            let mut last_write = std::time::Instant::now();
            let zones_path = work_zone_feed_path(&path);
            let mut clock = ZoneClock::default();
            loop {
                let (state, done) = {
                    let mut guard =
                        lock.lock().map_err(|_| MapperServiceError::FeedWriter("found its lock poisoned"))?;
                    while guard.0.is_none() && !guard.1 {
                        guard =
                            ready.wait(guard).map_err(|_| MapperServiceError::FeedWriter("found its lock poisoned"))?;
                    }
                    (guard.0.take(), guard.1)
                };
                if let Some((state, zones)) = state {
                    let now = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map(|d| d.as_nanos() as u64)
                        .unwrap_or(0);
                    // Each cone names its zone's road event; the zones are their own feed.
                    let zones = clock.zones(&state, &zones, now);
                    let road_events: std::collections::BTreeMap<u32, String> = zones
                        .iter()
                        .flat_map(|z| {
                            let id = wzdx::road_event_id(&settings.data_source_id, z.key_anchor_id);
                            z.cones.iter().map(move |c| (c.0, id.clone()))
                        })
                        .collect();
                    let feed = wzdx::device_feed_in_zones(&settings, &feed_cones(&state), &road_events, now);
                    let zone_feed = wzdx::work_zone_feed(&settings, &zones, now);
                    if let Some(schemas) = &schemas {
                        if let Err(problem) = schemas.check(&feed, &zone_feed) {
                            counts.invalid += 1;
                            if runtime::worth_logging(counts.invalid) {
                                tracing::error!(%problem, invalid = counts.invalid, "WZDx feeds not written: the last valid ones stay");
                            }
                            if done {
                                return Ok(counts);
                            }
                            pace(&mut last_write);
                            continue;
                        }
                        counts.validated += 1;
                    }
                    let written =
                        wzdx::write_atomic(&path, &feed).and_then(|()| wzdx::write_atomic(&zones_path, &zone_feed));
                    match written {
                        Ok(()) => counts.written += 1,
                        Err(e) => {
                            counts.failed += 1;
                            // Every failure at first, then one in a hundred: a full disk must not flood the log.
                            if counts.failed <= 10 || counts.failed.is_multiple_of(100) {
                                tracing::error!(path = %path.display(), error = %e, failed = counts.failed, "WZDx feed not written; the next map will be tried");
                            }
                        }
                    }
                    if !done {
                        pace(&mut last_write);
                    }
                }
                if done {
                    return Ok(counts);
                }
            }
        });
        Self { slot, thread: Some(thread) }
    }

    pub(crate) fn offer(&self, state: &MapState, zones: &Arc<Vec<mapper::zones::MappedZone>>) {
        let (lock, ready) = &*self.slot;
        if let Ok(mut guard) = lock.lock() {
            guard.0 = Some((*state, Arc::clone(zones)));
            ready.notify_one();
        }
    }

    pub(crate) fn finish(mut self) -> Result<FeedsWritten, MapperServiceError> {
        let (lock, ready) = &*self.slot;
        if let Ok(mut guard) = lock.lock() {
            guard.1 = true;
            ready.notify_one();
        }
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(MapperServiceError::FeedWriter("panicked")),
            None => Ok(FeedsWritten::default()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MapperServiceConfig;

    #[test]
    fn every_feed_is_checked_against_the_schemas_and_one_that_fails_is_not_written() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-feed-schemas-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let feed = dir.join("wzdx.geojson");
        let mut state = MapState::default();
        state.cones[0] = ipc_types::ConeEstimate {
            anchor_id: 7,
            status: cone_status::LOCALISED,
            lat_lon_deg: [52.1, 4.3],
            covariance_m2: [0.01, 0.0, 0.0, 0.01],
            ..ipc_types::ConeEstimate::default()
        };
        state.n_cones = 1;
        let offer_and_wait = |writer: &FeedWriter, state: &MapState| {
            writer.offer(state, &Arc::new(Vec::new()));
            while writer.slot.0.lock().map(|g| g.0.is_some()).unwrap_or(false) {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        };
        let writer = FeedWriter::start(feed.clone(), MapperServiceConfig::default().feed, true);
        offer_and_wait(&writer, &state);
        // No latitude (a fix gone wrong upstream): the schema refuses the
        // feed (JSON has no NaN: null), and the file keeps the last good one.
        let mut bad = state;
        bad.cones[0].lat_lon_deg = [f64::NAN, 4.3];
        offer_and_wait(&writer, &bad);
        let good = std::fs::read(&feed)?;
        let counts = writer.finish()?;
        assert_eq!((counts.validated, counts.invalid, counts.written), (1, 1, 1), "{counts:?}");
        let written: serde_json::Value = serde_json::from_slice(&good)?;
        assert!(written.to_string().contains("52.1"), "the valid feed stays");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn a_failed_feed_write_is_counted_and_the_writer_goes_on() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-feed-writer-{}", std::process::id()));
        let feed = dir.join("wzdx.geojson");
        // The feed's path is a directory with a file in it: no rename can replace it.
        std::fs::create_dir_all(feed.join("in-the-way"))?;
        let writer = FeedWriter::start(feed.clone(), MapperServiceConfig::default().feed, true);
        for _ in 0..2 {
            writer.offer(&MapState::default(), &Arc::new(Vec::new()));
            // Wait until the writer has taken the map (it takes the newest when free).
            while writer.slot.0.lock().map(|g| g.0.is_some()).unwrap_or(false) {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        }
        let counts = writer.finish()?;
        assert_eq!((counts.failed, counts.written), (2, 0), "the first failure did not stop the writer: {counts:?}");
        std::fs::remove_dir_all(&feed)?;
        let writer = FeedWriter::start(feed.clone(), MapperServiceConfig::default().feed, true);
        writer.offer(&MapState::default(), &Arc::new(Vec::new()));
        assert_eq!(writer.finish()?.written, 1);
        assert!(feed.is_file());
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
