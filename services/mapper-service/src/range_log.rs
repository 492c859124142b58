//! The ranges a run's mapper was given, one CSV row per range, so that an
//! evaluation can score them against the slant reference where the cones'
//! true places are known (`conemap run --record-ranges`, `conemap
//! eval-drives`).
//!
//! Each row holds the range the mapper solved (the denoiser's output, or
//! the raw range where the method passes them through) with the tag
//! position it was solved against, and the raw range with the tag position
//! where it was measured, both east/north metres in the row's frame.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ipc_types::{DenoisedBin, MAX_SLOTS};
use serde::{Deserialize, Serialize};

use crate::MapperServiceError;

/// One range of one bin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeRecord {
    /// Bin index.
    pub bin: u64,
    /// Sensor time of the bin's close, nanoseconds.
    pub t_sensor_ns: u64,
    /// The anchor's radio id.
    pub anchor_id: u32,
    /// The frame's origin, WGS84 degrees.
    pub origin_lat_deg: f64,
    /// The frame's origin, WGS84 degrees.
    pub origin_lon_deg: f64,
    /// Where the tag was for `range_m`, east metres.
    pub tag_east_m: f64,
    /// Where the tag was for `range_m`, north metres.
    pub tag_north_m: f64,
    /// The range the mapper was given (denoised, or raw where passed through), metres.
    pub range_m: f64,
    /// Where the tag was when the raw range was measured, east metres.
    pub raw_tag_east_m: f64,
    /// Where the tag was when the raw range was measured, north metres.
    pub raw_tag_north_m: f64,
    /// The raw range, metres.
    pub raw_m: f64,
}

/// The records of one bin: every owned slot holding a range, where the bin has a pose.
pub fn records(bin: &DenoisedBin) -> impl Iterator<Item = RangeRecord> + '_ {
    let b = &bin.bin;
    (0..MAX_SLOTS).filter(move |&s| b.has_pose == 1 && b.owned[s] == 1 && b.mask[s] == 1).map(move |s| {
        let tag = bin.denoised_tag_m(s);
        RangeRecord {
            bin: b.index,
            t_sensor_ns: b.header.t_sensor_nanos,
            anchor_id: b.anchor_id[s],
            origin_lat_deg: b.origin.lat_deg,
            origin_lon_deg: b.origin.lon_deg,
            tag_east_m: tag[0],
            tag_north_m: tag[1],
            range_m: f64::from(bin.denoised_m[s]),
            raw_tag_east_m: b.range_tag_m[s][0],
            raw_tag_north_m: b.range_tag_m[s][1],
            raw_m: f64::from(b.range_m[s]),
        }
    })
}

/// The record file being written.
#[derive(Debug)]
pub struct RangeLog {
    path: PathBuf,
    writer: Option<csv::Writer<BufWriter<File>>>,
    written: u64,
    lost: u64,
}

impl RangeLog {
    /// Create (or truncate) the file at `path`.
    pub fn create(path: &Path) -> Result<Self, MapperServiceError> {
        let file = File::create(path).map_err(formats::IoError::at("creating", path))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(csv::Writer::from_writer(BufWriter::new(file))),
            written: 0,
            lost: 0,
        })
    }

    /// Append `bin`'s records. A failed write stops the record (the map goes
    /// on): it is logged once and every record from then on counted as lost.
    pub fn record(&mut self, bin: &DenoisedBin) {
        for r in records(bin) {
            let Some(w) = &mut self.writer else {
                self.lost += 1;
                continue;
            };
            match w.serialize(r) {
                Ok(()) => self.written += 1,
                Err(e) => {
                    tracing::error!(path = %self.path.display(), error = %e, "range record failed; no more ranges are recorded");
                    self.writer = None;
                    self.lost += 1;
                }
            }
        }
    }

    /// Flush; `(records written, records lost)`.
    pub fn finish(mut self) -> Result<(u64, u64), MapperServiceError> {
        if let Some(w) = &mut self.writer {
            w.flush().map_err(formats::IoError::at("flushing", &self.path))?;
        }
        Ok((self.written, self.lost))
    }
}

/// Read a record file back; a bad row is an error naming its line.
pub fn read(path: &Path) -> Result<Vec<RangeRecord>, MapperServiceError> {
    let not_a_record = |source| MapperServiceError::RangeRecord { path: path.into(), source };
    let mut reader = csv::Reader::from_path(path).map_err(not_a_record)?;
    reader.deserialize().map(|row| row.map_err(not_a_record)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bin() -> DenoisedBin {
        let mut bin = DenoisedBin::default();
        let b = &mut bin.bin;
        b.index = 4;
        b.header.t_sensor_nanos = 400_000_000;
        b.has_pose = 1;
        b.origin = ipc_types::FrameOrigin { lat_deg: 48.1, lon_deg: 11.5 };
        b.tag_m = [3.0, 4.0];
        for (s, id) in [(0, 17), (2, 18), (5, 19)] {
            b.owned[s] = 1;
            b.anchor_id[s] = id;
            b.range_tag_m[s] = [2.5, 4.0];
            b.range_m[s] = 10.0 + s as f32;
            bin.denoised_m[s] = 9.5 + s as f32;
        }
        b.mask[0] = 1;
        b.mask[2] = 1;
        bin
    }

    #[test]
    fn records_hold_the_masked_owned_slots_against_the_right_tag() {
        let mut denoised = bin();
        let rows: Vec<_> = records(&denoised).collect();
        assert_eq!(rows.iter().map(|r| r.anchor_id).collect::<Vec<_>>(), [17, 18], "slot 5 is owned but masked");
        assert_eq!((rows[1].tag_east_m, rows[1].range_m, rows[1].raw_m), (3.0, 11.5, 12.0));
        assert_eq!((rows[1].raw_tag_east_m, rows[1].origin_lat_deg), (2.5, 48.1));
        denoised.passthrough = 1;
        assert_eq!(records(&denoised).next().map(|r| r.tag_east_m), Some(2.5), "raw ranges go with their own tag");
        denoised.bin.has_pose = 0;
        assert_eq!(records(&denoised).count(), 0);
    }

    #[test]
    fn a_record_file_reads_back_and_a_bad_row_is_named() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("conemap-range-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("ranges.csv");
        let mut log = RangeLog::create(&path)?;
        log.record(&bin());
        log.record(&bin());
        assert_eq!(log.finish()?, (4, 0));
        let back = read(&path)?;
        assert_eq!(back, [records(&bin()).collect::<Vec<_>>(), records(&bin()).collect()].concat());
        let text = std::fs::read_to_string(&path)?;
        std::fs::write(&path, text.replacen("17,", "x,", 1))?;
        let e = formats::Chain(&read(&path).expect_err("a bad anchor id")).to_string();
        assert!(e.contains("ranges.csv") && e.contains("line"), "{e}");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
