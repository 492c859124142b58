//! The dataset: one `.npz` file per split, readable by `numpy.load` alone.
//!
//! Arrays (E episodes, T steps, N slots, N <= 12):
//!
//! | name | dtype | shape | meaning |
//! |---|---|---|---|
//! | `pose` | f32 | [E,T,2] | tag position (east, north) in metres |
//! | `d_obs` | f32 | [E,T,N] | observed range, 0 where `mask` is 0 |
//! | `mask` | u8 | [E,T,N] | 1 where a range was observed |
//! | `d_gt` | f32 | [E,T,N] | true range on valid slots, 0 elsewhere: the slant range `sqrt(|pose - anchor|^2 + height^2)` |
//! | `nlos` | u8 | [E,T,N] | 1 where the sample is NLOS-affected |
//! | `burst` | u8 | [E,T,N] | 1 inside an NLOS or outage burst segment |
//! | `anchors` | f32 | [E,N,2] | anchor positions, 0 on padded slots |
//! | `slot_valid` | u8 | [E,N] | 1 where the slot holds a real anchor |
//! | `n_anchors` | u8 | [E] | real anchors in the episode |
//! | `layout` | u32 | [E] | anchor-layout id (layouts are shared by several episodes) |
//! | `episode` | u32 | [E] | episode id within the whole generated set |
//! | `height` | f32 | [E,N] | tag antenna height above the slot's anchor antenna, m; 0 where planar and on padded slots (absent in older files: all 0) |
//! | `calibrated` | u8 | [E,N] | 1 where the slot's ranges were corrected by a range calibration (its radio's own fit or the calibration's prior) before the denoiser saw them (absent in older files: all 0) |
//! | `range_pose` | f32 | [E,T,N,2] | optional: the tag position where each slot's range was measured (and `d_gt` taken), where that is not `pose` (sites datasets at the measured target); absent: every range at `pose` |
//!
//! Real anchors need not sit in the first slots: everything that reads a
//! dataset goes by `slot_valid` and `mask`. [`Dataset::read_npz`] checks all of
//! the above and names the array and index of the first violation.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::N_MAX_ANCHORS;
use ndarray::{Array1, Array2, Array3, Array4, ArrayBase, Axis, Data, Dimension};
use ndarray_npy::{NpzReader, NpzWriter, ReadNpzError, WriteNpzError};
use rand::seq::SliceRandom;
use serde::Serialize;

/// One split of a dataset, all arrays in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Tag position [E,T,2].
    pub pose: Array3<f32>,
    /// Observed ranges [E,T,N].
    pub d_obs: Array3<f32>,
    /// Observation mask [E,T,N].
    pub mask: Array3<u8>,
    /// True ranges [E,T,N].
    pub d_gt: Array3<f32>,
    /// NLOS indicator [E,T,N].
    pub nlos: Array3<u8>,
    /// Burst-segment indicator [E,T,N].
    pub burst: Array3<u8>,
    /// Anchor positions [E,N,2].
    pub anchors: Array3<f32>,
    /// Real-anchor slots [E,N].
    pub slot_valid: Array2<u8>,
    /// Real anchors per episode [E].
    pub n_anchors: Array1<u8>,
    /// Layout id [E].
    pub layout: Array1<u32>,
    /// Episode id [E].
    pub episode: Array1<u32>,
    /// Height of the tag's antenna above each slot's anchor antenna [E,N], m:
    /// `d_gt` is the slant range `sqrt(planar^2 + height^2)`; 0 where the
    /// geometry is planar (the episode regimes) and on padded slots. Files
    /// written before it existed read as all zero.
    pub height: Array2<f32>,
    /// 1 where the slot's ranges were corrected by a range calibration
    /// before the denoiser saw them [E,N] (files written before it existed
    /// read as all 0: as measured).
    pub calibrated: Array2<u8>,
    /// Where each slot's range was measured, the tag position [E,T,N,2],
    /// where that is not `pose`: a dataset whose `d_gt` is the range at the
    /// measurement ([`crate::RangeTarget::Measured`]) has it, so that a map
    /// is solved where each range was taken. `None`: every range at `pose`.
    pub range_pose: Option<Array4<f32>>,
}

/// A dataset file could not be written or read, or breaks the format.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// Opening or creating the file failed.
    #[error("cannot open {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Writing the npz archive failed.
    #[error("{path}: cannot write array `{array}`")]
    Write {
        /// The file.
        path: PathBuf,
        /// The array being written.
        array: &'static str,
        /// The writer's error.
        source: WriteNpzError,
    },
    /// An array is missing, or not of the expected dtype or rank.
    #[error("{path}: cannot read array `{array}`")]
    Read {
        /// The file.
        path: PathBuf,
        /// The array.
        array: &'static str,
        /// The reader's error.
        source: ReadNpzError,
    },
    /// An array's shape disagrees with the others.
    #[error("{path}: array `{array}` has shape {found:?}, expected {expected}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// The array.
        array: &'static str,
        /// Its shape.
        found: Vec<usize>,
        /// What the other arrays imply.
        expected: String,
    },
    /// An array's header declares more data than its archive entry holds
    /// (a truncated or forged file): refused before anything is allocated.
    #[error("{path}: array `{array}` declares {declared} bytes, its entry holds {present}")]
    Declared {
        /// The file.
        path: PathBuf,
        /// The entry.
        array: String,
        /// What its npy header (shape and dtype) says.
        declared: u64,
        /// What the archive holds for it.
        present: u64,
    },
    /// More slots than the pipeline's fixed capacity.
    #[error("{path}: {slots} anchor slots, more than the {N_MAX_ANCHORS} conemap supports")]
    TooManySlots {
        /// The file.
        path: PathBuf,
        /// Slots in the file.
        slots: usize,
    },
    /// A value breaks the format (NaN, negative range, a flag other than 0/1,
    /// a range where the mask is 0, a mask on a padded slot...).
    #[error("{path}: array `{array}` at {index:?}: {problem}")]
    Value {
        /// The file.
        path: PathBuf,
        /// The array.
        array: &'static str,
        /// Index of the first offending element.
        index: Vec<usize>,
        /// What is wrong with it.
        problem: String,
    },
}

/// Shape of one split, for `meta.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Shape {
    /// Episodes.
    pub episodes: usize,
    /// Steps per episode.
    pub steps: usize,
    /// Anchor slots.
    pub slots: usize,
}

/// Episode indices of the 70/15/15 split.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Split {
    /// 70 %.
    pub train: Vec<usize>,
    /// 15 %.
    pub val: Vec<usize>,
    /// The rest (about 15 %).
    pub test: Vec<usize>,
}

/// The seeded episode-level 70/15/15 split of `episodes` episodes; each part
/// keeps episodes in increasing order.
pub fn split_episodes(episodes: usize, seed: u64) -> Split {
    let mut order: Vec<usize> = (0..episodes).collect();
    order.shuffle(&mut crate::rng::rng_for(seed, SPLIT_STREAM));
    let n_train = (episodes * 70).div_ceil(100);
    let n_val = (episodes * 15).div_ceil(100).min(episodes - n_train);
    let take = |range: std::ops::Range<usize>| {
        let mut part = order[range].to_vec();
        part.sort_unstable();
        part
    };
    Split { train: take(0..n_train), val: take(n_train..n_train + n_val), test: take(n_train + n_val..episodes) }
}

/// ChaCha stream reserved for the split (layouts and episodes use small ids).
const SPLIT_STREAM: u64 = 1 << 62;

/// Every array name, in the order written.
pub const ARRAY_NAMES: [&str; 13] = [
    "pose",
    "d_obs",
    "mask",
    "d_gt",
    "nlos",
    "burst",
    "anchors",
    "slot_valid",
    "n_anchors",
    "layout",
    "episode",
    "height",
    "calibrated",
];

impl Dataset {
    /// All-zero arrays for `episodes` x `steps` x `slots`.
    pub fn zeros(episodes: usize, steps: usize, slots: usize) -> Self {
        Self {
            pose: Array3::zeros((episodes, steps, 2)),
            d_obs: Array3::zeros((episodes, steps, slots)),
            mask: Array3::zeros((episodes, steps, slots)),
            d_gt: Array3::zeros((episodes, steps, slots)),
            nlos: Array3::zeros((episodes, steps, slots)),
            burst: Array3::zeros((episodes, steps, slots)),
            anchors: Array3::zeros((episodes, slots, 2)),
            slot_valid: Array2::zeros((episodes, slots)),
            n_anchors: Array1::zeros(episodes),
            layout: Array1::zeros(episodes),
            episode: Array1::zeros(episodes),
            height: Array2::zeros((episodes, slots)),
            calibrated: Array2::zeros((episodes, slots)),
            range_pose: None,
        }
    }

    /// The tag position where the range of episode `e`, step `t`, slot `s`
    /// was measured: `range_pose` where the dataset has it, else `pose`.
    pub fn range_pose_at(&self, e: usize, t: usize, s: usize) -> [f32; 2] {
        match &self.range_pose {
            Some(p) => [p[[e, t, s, 0]], p[[e, t, s, 1]]],
            None => [self.pose[[e, t, 0]], self.pose[[e, t, 1]]],
        }
    }

    /// `range_pose`, or `pose` broadcast to every slot where it is absent.
    fn range_pose_or_pose(&self) -> Array4<f32> {
        self.range_pose.clone().unwrap_or_else(|| {
            let Shape { episodes, steps, slots } = self.shape();
            Array4::from_shape_fn((episodes, steps, slots, 2), |(e, t, _, k)| self.pose[[e, t, k]])
        })
    }

    /// Episodes, steps and slots.
    pub fn shape(&self) -> Shape {
        let (episodes, steps, slots) = self.d_obs.dim();
        Shape { episodes, steps, slots }
    }

    /// The episodes at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> Self {
        Self {
            pose: self.pose.select(Axis(0), indices),
            d_obs: self.d_obs.select(Axis(0), indices),
            mask: self.mask.select(Axis(0), indices),
            d_gt: self.d_gt.select(Axis(0), indices),
            nlos: self.nlos.select(Axis(0), indices),
            burst: self.burst.select(Axis(0), indices),
            anchors: self.anchors.select(Axis(0), indices),
            slot_valid: self.slot_valid.select(Axis(0), indices),
            n_anchors: self.n_anchors.select(Axis(0), indices),
            layout: self.layout.select(Axis(0), indices),
            episode: self.episode.select(Axis(0), indices),
            height: self.height.select(Axis(0), indices),
            calibrated: self.calibrated.select(Axis(0), indices),
            range_pose: self.range_pose.as_ref().map(|p| p.select(Axis(0), indices)),
        }
    }

    /// The episodes of `parts` one after another (all with the same steps and
    /// slots; `None` if they differ). No parts gives no episodes.
    pub fn concat(parts: &[Dataset]) -> Option<Self> {
        let Some(first) = parts.first() else { return Some(Self::zeros(0, 0, 0)) };
        let Shape { steps, slots, .. } = first.shape();
        if parts.iter().any(|p| p.shape().steps != steps || p.shape().slots != slots) {
            return None;
        }
        macro_rules! cat {
            ($field:ident) => {{
                let views: Vec<_> = parts.iter().map(|p| p.$field.view()).collect();
                ndarray::concatenate(Axis(0), &views).ok()?
            }};
        }
        Some(Self {
            pose: cat!(pose),
            d_obs: cat!(d_obs),
            mask: cat!(mask),
            d_gt: cat!(d_gt),
            nlos: cat!(nlos),
            burst: cat!(burst),
            anchors: cat!(anchors),
            slot_valid: cat!(slot_valid),
            n_anchors: cat!(n_anchors),
            layout: cat!(layout),
            episode: cat!(episode),
            height: cat!(height),
            calibrated: cat!(calibrated),
            range_pose: if parts.iter().any(|p| p.range_pose.is_some()) {
                let whole: Vec<Array4<f32>> = parts.iter().map(Self::range_pose_or_pose).collect();
                let views: Vec<_> = whole.iter().map(|p| p.view()).collect();
                Some(ndarray::concatenate(Axis(0), &views).ok()?)
            } else {
                None
            },
        })
    }

    /// The same episodes with slot `s` of the result taken from slot `perm[s]`
    /// (an episode-consistent re-indexing of the anchors).
    pub fn permute_slots(&self, perm: &[usize]) -> Self {
        Self {
            d_obs: self.d_obs.select(Axis(2), perm),
            mask: self.mask.select(Axis(2), perm),
            d_gt: self.d_gt.select(Axis(2), perm),
            nlos: self.nlos.select(Axis(2), perm),
            burst: self.burst.select(Axis(2), perm),
            anchors: self.anchors.select(Axis(1), perm),
            slot_valid: self.slot_valid.select(Axis(1), perm),
            height: self.height.select(Axis(1), perm),
            calibrated: self.calibrated.select(Axis(1), perm),
            range_pose: self.range_pose.as_ref().map(|p| p.select(Axis(2), perm)),
            ..self.clone()
        }
    }

    /// Write the split as an uncompressed npz, byte-for-byte reproducible (no timestamps).
    pub fn write_npz(&self, path: &Path) -> Result<(), DatasetError> {
        let mut npz = npz_writer(path)?;
        let err = |array| move |source| DatasetError::Write { path: path.into(), array, source };
        npz.add_array("pose", &self.pose).map_err(err("pose"))?;
        npz.add_array("d_obs", &self.d_obs).map_err(err("d_obs"))?;
        npz.add_array("mask", &self.mask).map_err(err("mask"))?;
        npz.add_array("d_gt", &self.d_gt).map_err(err("d_gt"))?;
        npz.add_array("nlos", &self.nlos).map_err(err("nlos"))?;
        npz.add_array("burst", &self.burst).map_err(err("burst"))?;
        npz.add_array("anchors", &self.anchors).map_err(err("anchors"))?;
        npz.add_array("slot_valid", &self.slot_valid).map_err(err("slot_valid"))?;
        npz.add_array("n_anchors", &self.n_anchors).map_err(err("n_anchors"))?;
        npz.add_array("layout", &self.layout).map_err(err("layout"))?;
        npz.add_array("episode", &self.episode).map_err(err("episode"))?;
        npz.add_array("height", &self.height).map_err(err("height"))?;
        npz.add_array("calibrated", &self.calibrated).map_err(err("calibrated"))?;
        if let Some(p) = &self.range_pose {
            npz.add_array("range_pose", p).map_err(err("range_pose"))?;
        }
        npz.finish().map_err(err("(archive end)"))?;
        Ok(())
    }

    /// Read a split and check it against the format.
    pub fn read_npz(path: &Path) -> Result<Self, DatasetError> {
        check_declared_sizes(path)?;
        let file = File::open(path).map_err(|source| DatasetError::Io { path: path.into(), source })?;
        let mut npz = NpzReader::new(file).map_err(|source| DatasetError::Read {
            path: path.into(),
            array: "(archive)",
            source,
        })?;
        macro_rules! read {
            ($name:literal) => {
                npz.by_name($name).map_err(|source| DatasetError::Read { path: path.into(), array: $name, source })?
            };
        }
        let names =
            npz.names().map_err(|source| DatasetError::Read { path: path.into(), array: "(archive)", source })?;
        let has = |name: &str| names.iter().any(|n| n == name || n.strip_suffix(".npy") == Some(name));
        let (has_height, has_calibrated, has_range_pose) = (has("height"), has("calibrated"), has("range_pose"));
        let slots_of = |d: &Array3<f32>| (d.dim().0, d.dim().2);
        let d_obs: Array3<f32> = read!("d_obs");
        let height = if has_height { read!("height") } else { Array2::zeros(slots_of(&d_obs)) };
        let calibrated = if has_calibrated { read!("calibrated") } else { Array2::zeros(slots_of(&d_obs)) };
        let dataset = Self {
            pose: read!("pose"),
            d_obs,
            mask: read!("mask"),
            d_gt: read!("d_gt"),
            nlos: read!("nlos"),
            burst: read!("burst"),
            anchors: read!("anchors"),
            slot_valid: read!("slot_valid"),
            n_anchors: read!("n_anchors"),
            layout: read!("layout"),
            episode: read!("episode"),
            height,
            calibrated,
            range_pose: if has_range_pose { Some(read!("range_pose")) } else { None },
        };
        dataset.validate(path)?;
        Ok(dataset)
    }

    /// Check shapes and values; `path` only names the data in errors.
    pub fn validate(&self, path: &Path) -> Result<(), DatasetError> {
        let Shape { episodes: e, steps: t, slots: n } = self.shape();
        let shape_err = |array, found: &[usize], expected: String| DatasetError::Shape {
            path: path.into(),
            array,
            found: found.to_vec(),
            expected,
        };
        let etn = format!("[{e}, {t}, {n}] like d_obs");
        for (name, shape) in [
            ("mask", self.mask.shape()),
            ("d_gt", self.d_gt.shape()),
            ("nlos", self.nlos.shape()),
            ("burst", self.burst.shape()),
        ] {
            if shape != [e, t, n] {
                return Err(shape_err(name, shape, etn));
            }
        }
        let expected: [(&'static str, &[usize], Vec<usize>); 8] = [
            ("pose", self.pose.shape(), vec![e, t, 2]),
            ("anchors", self.anchors.shape(), vec![e, n, 2]),
            ("slot_valid", self.slot_valid.shape(), vec![e, n]),
            ("n_anchors", self.n_anchors.shape(), vec![e]),
            ("layout", self.layout.shape(), vec![e]),
            ("episode", self.episode.shape(), vec![e]),
            ("height", self.height.shape(), vec![e, n]),
            ("calibrated", self.calibrated.shape(), vec![e, n]),
        ];
        for (name, found, want) in expected {
            if found != want.as_slice() {
                return Err(shape_err(name, found, format!("{want:?} from d_obs {:?}", [e, t, n])));
            }
        }
        if let Some(p) = &self.range_pose
            && p.shape() != [e, t, n, 2]
        {
            return Err(shape_err("range_pose", p.shape(), format!("[{e}, {t}, {n}, 2] from d_obs")));
        }
        if n > N_MAX_ANCHORS {
            return Err(DatasetError::TooManySlots { path: path.into(), slots: n });
        }
        let bad = |array, index: Vec<usize>, problem: String| DatasetError::Value {
            path: path.into(),
            array,
            index,
            problem,
        };
        first_where(&self.pose, |v| !v.is_finite()).map_or(Ok(()), |i| Err(bad("pose", i, "not finite".into())))?;
        first_where(&self.anchors, |v| !v.is_finite())
            .map_or(Ok(()), |i| Err(bad("anchors", i, "not finite".into())))?;
        first_where(&self.height, |v| !v.is_finite()).map_or(Ok(()), |i| Err(bad("height", i, "not finite".into())))?;
        if let Some(p) = &self.range_pose {
            first_where(p, |v| !v.is_finite()).map_or(Ok(()), |i| Err(bad("range_pose", i, "not finite".into())))?;
        }
        for (name, a) in [("mask", &self.mask), ("nlos", &self.nlos), ("burst", &self.burst)] {
            if let Some(i) = first_where(a, |v| *v > 1) {
                return Err(bad(name, i.clone(), format!("flag {} is not 0 or 1", a[[i[0], i[1], i[2]]])));
            }
        }
        for (name, a) in [("slot_valid", &self.slot_valid), ("calibrated", &self.calibrated)] {
            if let Some(i) = first_where(a, |v| *v > 1) {
                return Err(bad(name, i, "flag is not 0 or 1".into()));
            }
        }
        for ep in 0..e {
            let valid: Vec<bool> = (0..n).map(|s| self.slot_valid[[ep, s]] == 1).collect();
            let count = valid.iter().filter(|v| **v).count();
            if usize::from(self.n_anchors[ep]) != count {
                return Err(bad(
                    "n_anchors",
                    vec![ep],
                    format!("{} but slot_valid marks {count} slots", self.n_anchors[ep]),
                ));
            }
            for (s, &is_valid) in valid.iter().enumerate() {
                if !is_valid && (self.anchors[[ep, s, 0]] != 0.0 || self.anchors[[ep, s, 1]] != 0.0) {
                    return Err(bad("anchors", vec![ep, s], "padded slot with a non-zero position".into()));
                }
                if !is_valid && self.height[[ep, s]] != 0.0 {
                    return Err(bad("height", vec![ep, s], "padded slot with a non-zero height".into()));
                }
                if !is_valid && self.calibrated[[ep, s]] != 0 {
                    return Err(bad("calibrated", vec![ep, s], "padded slot marked calibrated".into()));
                }
            }
            for step in 0..t {
                for (s, &is_valid) in valid.iter().enumerate() {
                    let at = [ep, step, s];
                    let (obs, gt, m) = (self.d_obs[at], self.d_gt[at], self.mask[at]);
                    let problem = if !obs.is_finite() || obs < 0.0 {
                        Some(("d_obs", format!("{obs} is not a finite non-negative range")))
                    } else if !gt.is_finite() || gt < 0.0 {
                        Some(("d_gt", format!("{gt} is not a finite non-negative range")))
                    } else if m == 0 && obs != 0.0 {
                        Some(("d_obs", format!("{obs} where mask is 0 (must be 0)")))
                    } else if !is_valid && (m != 0 || gt != 0.0) {
                        Some(("mask", "padded slot (slot_valid 0) with a mask or true range".into()))
                    } else {
                        None
                    };
                    if let Some((array, text)) = problem {
                        return Err(bad(array, at.to_vec(), text));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Index of the first element matching `pred`, in row-major order.
fn first_where<S, D, A>(a: &ArrayBase<S, D>, pred: impl Fn(&A) -> bool) -> Option<Vec<usize>>
where
    S: Data<Elem = A>,
    D: Dimension,
{
    let mut flat = a.iter().position(pred)?;
    let mut index = vec![0; a.ndim()];
    for (axis, len) in a.shape().iter().enumerate().rev() {
        index[axis] = flat % len;
        flat /= len;
    }
    Some(index)
}

/// An uncompressed npz writer whose bytes depend only on what is written
/// (fixed timestamps and permissions), for every npz conemap writes.
pub fn npz_writer(path: &Path) -> Result<NpzWriter<BufWriter<File>>, DatasetError> {
    let file = File::create(path).map_err(|source| DatasetError::Io { path: path.into(), source })?;
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .last_modified_time(zip::DateTime::default())
        .unix_permissions(0o644);
    Ok(NpzWriter::new_with_options(BufWriter::new(file), options))
}

/// Every array of the npz at `path` holds the bytes its npy header (shape
/// and dtype) declares, and every entry's size fits in the file: a reader
/// allocates what the header says before reading, and a 200-byte file that
/// declares a 52 TB array must be an error, not an abort. (The archives are
/// stored, not compressed: the workspace's zip has no deflate.)
fn check_declared_sizes(path: &Path) -> Result<(), DatasetError> {
    use std::io::Read;
    let io = |source| DatasetError::Io { path: path.into(), source };
    let file = File::open(path).map_err(io)?;
    let file_len = file.metadata().map_err(io)?.len();
    let mut archive = zip::ZipArchive::new(file).map_err(|e| io(std::io::Error::other(e)))?;
    for k in 0..archive.len() {
        let mut entry = archive.by_index(k).map_err(|e| io(std::io::Error::other(e)))?;
        let name = entry.name().map_or_else(|_| format!("entry {k}"), |n| n.into_owned());
        let present = entry.size();
        let declared_err =
            |declared| DatasetError::Declared { path: path.into(), array: name.clone(), declared, present };
        if entry.compressed_size() > file_len || present > entry.compressed_size().saturating_mul(1100) + 4096 {
            return Err(declared_err(present));
        }
        // The npy preamble: magic (6), version (2), header length (2 or 4).
        let mut pre = [0u8; 12];
        entry.read_exact(&mut pre[..10]).map_err(io)?;
        let (header_len, offset) = if pre[6] == 1 {
            (u64::from(u16::from_le_bytes([pre[8], pre[9]])), 10)
        } else {
            entry.read_exact(&mut pre[10..12]).map_err(io)?;
            (u64::from(u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]])), 12)
        };
        if offset + header_len > present {
            return Err(declared_err(offset + header_len));
        }
        let mut header = vec![0u8; header_len as usize];
        entry.read_exact(&mut header).map_err(io)?;
        let header = String::from_utf8_lossy(&header);
        let field = |key: &str| header.split(key).nth(1).map(str::to_string);
        // 'descr': '<f4' -> 4 bytes an item; 'shape': (a, b, c).
        let item: u64 = field("'descr':")
            .and_then(|d| d.split('\'').nth(1).map(|d| d.trim_start_matches(['<', '>', '|', '=']).to_string()))
            .and_then(|d| d.get(1..).and_then(|n| n.parse().ok()))
            .unwrap_or(1);
        let shape = field("'shape':").and_then(|s| s.split(['(', ')']).nth(1).map(str::to_string)).unwrap_or_default();
        let mut elements: u64 = 1;
        for dim in shape.split(',').map(str::trim).filter(|d| !d.is_empty()) {
            let dim: u64 = dim.parse().unwrap_or(u64::MAX);
            elements = elements.saturating_mul(dim);
        }
        let declared = (offset + header_len).saturating_add(elements.saturating_mul(item));
        if declared > present {
            return Err(declared_err(declared));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("conemap-dataset-{}-{name}", std::process::id()))
    }

    #[test]
    fn split_is_70_15_15_and_disjoint() {
        let s = split_episodes(1440, 7);
        assert_eq!((s.train.len(), s.val.len(), s.test.len()), (1008, 216, 216));
        let mut all: Vec<usize> = s.train.iter().chain(&s.val).chain(&s.test).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..1440).collect::<Vec<_>>());
        assert_ne!(split_episodes(1440, 8), s, "the split depends on the seed");
        let tiny = split_episodes(3, 1);
        assert_eq!(tiny.train.len() + tiny.val.len() + tiny.test.len(), 3);
    }

    #[test]
    fn an_array_declaring_more_than_the_file_holds_is_refused_before_allocating() {
        let path = temp("forged.npz");
        let mut npz = NpzWriter::new(File::create(&path).expect("create"));
        npz.add_array("d_obs", &Array3::<f32>::zeros((1, 2, 2))).expect("add");
        npz.finish().expect("finish");
        // The header says 1e9 x 1e6 x 12 floats (48 PB); the entry holds 16 bytes.
        let bytes = std::fs::read(&path).expect("read");
        let key = b"'shape': ";
        let at = bytes.windows(key.len()).position(|w| w == key).expect("the npy header") + key.len();
        // The header's end (a newline); its padding leaves room for a longer shape.
        let end = at + bytes[at..].iter().position(|b| *b == b'\n').expect("the header's end");
        let to = b"(1000000000, 1000000, 12), }";
        let mut forged = bytes.clone();
        forged[at..at + to.len()].copy_from_slice(to);
        forged[at + to.len()..end].fill(b' ');
        std::fs::write(&path, forged).expect("write");
        let err = Dataset::read_npz(&path).expect_err("forged").to_string();
        assert!(err.contains("d_obs") && err.contains("declares"), "{err}");
        std::fs::remove_file(path).expect("cleanup");
    }

    #[test]
    fn a_missing_array_is_named() {
        let path = temp("partial.npz");
        let file = File::create(&path).expect("create");
        let mut npz = NpzWriter::new(file);
        npz.add_array("pose", &Array3::<f32>::zeros((1, 2, 2))).expect("add");
        npz.finish().expect("finish");
        let err = Dataset::read_npz(&path).expect_err("missing arrays").to_string();
        assert!(err.contains("d_obs"), "{err}");
        std::fs::remove_file(path).expect("cleanup");
    }

    #[test]
    fn range_poses_round_trip_follow_selections_and_are_checked() {
        let path = temp("range-pose.npz");
        let mut d = Dataset::zeros(2, 3, 2);
        d.pose.iter_mut().enumerate().for_each(|(k, v)| *v = k as f32);
        let plain = d.clone();
        assert_eq!(plain.range_pose_at(1, 2, 1), [10.0, 11.0], "without range_pose: the bin's pose");
        let mut p = Array4::zeros((2, 3, 2, 2));
        p.iter_mut().enumerate().for_each(|(k, v)| *v = 100.0 + k as f32);
        d.range_pose = Some(p);
        d.write_npz(&path).expect("write");
        let back = Dataset::read_npz(&path).expect("read");
        assert_eq!(back, d);
        assert_eq!(back.range_pose_at(1, 2, 1), [122.0, 123.0]);
        assert_eq!(back.select(&[1]).range_pose_at(0, 2, 1), [122.0, 123.0]);
        assert_eq!(back.permute_slots(&[1, 0]).range_pose_at(1, 2, 0), [122.0, 123.0]);
        // Joined with a dataset without range poses, that one's are its bin poses.
        let both = Dataset::concat(&[plain.clone(), d.clone()]).expect("same shapes");
        assert_eq!(both.range_pose_at(1, 2, 1), [10.0, 11.0]);
        assert_eq!(both.range_pose_at(3, 2, 1), [122.0, 123.0]);
        assert_eq!(Dataset::concat(&[plain.clone(), plain]).expect("same").range_pose, None);
        let mut bad = d.clone();
        bad.range_pose.as_mut().expect("some")[[1, 0, 1, 1]] = f32::NAN;
        let err = bad.validate(&path).expect_err("NaN").to_string();
        assert!(err.contains("range_pose") && err.contains("[1, 0, 1, 1]"), "{err}");
        bad.range_pose = Some(Array4::zeros((2, 3, 1, 2)));
        let err = bad.validate(&path).expect_err("shape").to_string();
        assert!(err.contains("range_pose"), "{err}");
        std::fs::remove_file(path).expect("cleanup");
    }

    #[test]
    fn calibrated_flags_round_trip_are_checked_and_read_as_zero_from_older_files() {
        let path = temp("calibrated.npz");
        let mut d = Dataset::zeros(2, 3, 2);
        d.slot_valid.fill(1);
        d.n_anchors.fill(2);
        d.calibrated[[1, 0]] = 1;
        d.write_npz(&path).expect("write");
        let back = Dataset::read_npz(&path).expect("read");
        assert_eq!(back.calibrated, d.calibrated);
        assert_eq!(back.permute_slots(&[1, 0]).calibrated[[1, 1]], 1);
        let mut bad = d.clone();
        bad.calibrated[[0, 1]] = 2;
        let err = bad.validate(&path).expect_err("a flag of 2").to_string();
        assert!(err.contains("calibrated") && err.contains("[0, 1]"), "{err}");
        let mut padded = d.clone();
        padded.slot_valid[[1, 0]] = 0;
        padded.n_anchors[1] = 1;
        let err = padded.validate(&path).expect_err("a padded calibrated slot").to_string();
        assert!(err.contains("calibrated") && err.contains("padded"), "{err}");
        // A file written before the array existed: every slot as measured.
        let file = File::create(&path).expect("create");
        let mut npz = NpzWriter::new(file);
        for name in ARRAY_NAMES.iter().filter(|n| **n != "calibrated") {
            match *name {
                "pose" => npz.add_array(*name, &d.pose),
                "d_obs" => npz.add_array(*name, &d.d_obs),
                "d_gt" => npz.add_array(*name, &d.d_gt),
                "mask" => npz.add_array(*name, &d.mask),
                "nlos" => npz.add_array(*name, &d.nlos),
                "burst" => npz.add_array(*name, &d.burst),
                "anchors" => npz.add_array(*name, &d.anchors),
                "slot_valid" => npz.add_array(*name, &d.slot_valid),
                "n_anchors" => npz.add_array(*name, &d.n_anchors),
                "layout" => npz.add_array(*name, &d.layout),
                "episode" => npz.add_array(*name, &d.episode),
                _ => npz.add_array(*name, &d.height),
            }
            .expect("add");
        }
        npz.finish().expect("finish");
        let old = Dataset::read_npz(&path).expect("an older file");
        assert!(old.calibrated.iter().all(|v| *v == 0));
        std::fs::remove_file(path).expect("cleanup");
    }
}
