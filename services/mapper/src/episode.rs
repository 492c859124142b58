//! One episode at a time, in the dataset's array layout: localise every
//! valid slot, and build the evaluation's map weights.

use ndarray::{Array2, ArrayView1, ArrayView2, ArrayView3, Zip};

use crate::options::SolverOptions;
use crate::solver::{self, AnchorOutcome, LocaliseError, RangeObservation};

/// Weight of an observation flagged NLOS by the simulator's oracle, relative
/// to a LOS one (paper section 4.4: `w = m[(1 - n) + alpha n]`, alpha = 0.2).
/// A simulation-only diagnostic; field data has no label and uses `w = m`.
pub const SIM_NLOS_WEIGHT: f32 = 0.2;

/// The evaluation's map weight of one observation: 0 where masked, else 1,
/// or [`SIM_NLOS_WEIGHT`] where the oracle NLOS indicator is given and set.
/// Any non-zero byte counts as set, like the dataset's u8 masks.
pub fn map_weight(mask: u8, nlos: Option<u8>) -> f32 {
    match (mask, nlos) {
        (0, _) => 0.0,
        (_, Some(n)) if n != 0 => SIM_NLOS_WEIGHT,
        _ => 1.0,
    }
}

/// [`map_weight`] over an episode's mask `[T,N]` and optional oracle NLOS `[T,N]`.
pub fn map_weights(mask: ArrayView2<u8>, nlos: Option<ArrayView2<u8>>) -> Result<Array2<f32>, EpisodeError> {
    match nlos {
        None => Ok(mask.mapv(|m| map_weight(m, None))),
        Some(n) if n.dim() == mask.dim() => Ok(Zip::from(&mask).and(&n).map_collect(|&m, &n| map_weight(m, Some(n)))),
        Some(n) => Err(EpisodeError::Shape { array: "nlos", expected: mask.dim().into(), found: n.dim().into() }),
    }
}

/// Localises every valid slot of one episode by the batch solver.
///
/// `pose_m` is the tag position `[T,2]` (east, north), `range_m` the denoised
/// ranges `[T,N]`, `weight` the map weights `[T,N]` (see [`map_weights`]) and
/// `slot_valid` `[N]` marks real anchors (non-zero), `height_m` `[N]` is the
/// tag antenna's height above each slot's anchor antenna (0: planar ranges;
/// the solve is of the slant range). Element types may be f32
/// (the dataset's) or f64; the solve is in f64. Returns one entry per slot:
/// `None` for invalid slots, else that slot's outcome. Each range is solved
/// against the tag where it was measured: `range_pose_m` `[T,N,2]` where
/// given (a dataset at the measured target, see
/// `formats::dataset::Dataset::range_pose`), else `pose_m`.
pub fn localise_episode<F>(
    pose_m: ArrayView2<F>,
    range_pose_m: Option<ArrayView3<F>>,
    range_m: ArrayView2<F>,
    weight: ArrayView2<F>,
    slot_valid: ArrayView1<u8>,
    height_m: ArrayView1<F>,
    options: &SolverOptions,
) -> Result<Vec<Option<AnchorOutcome>>, EpisodeError>
where
    F: Copy + Into<f64>,
{
    let (steps, slots) = range_m.dim();
    if pose_m.dim() != (steps, 2) {
        return Err(EpisodeError::Shape { array: "pose_m", expected: [steps, 2], found: pose_m.dim().into() });
    }
    if let Some(p) = range_pose_m
        && p.dim() != (steps, slots, 2)
    {
        let (t, n, _) = p.dim();
        return Err(EpisodeError::Shape { array: "range_pose_m", expected: [steps, slots], found: [t, n] });
    }
    if weight.dim() != (steps, slots) {
        return Err(EpisodeError::Shape { array: "weight", expected: [steps, slots], found: weight.dim().into() });
    }
    if slot_valid.len() != slots {
        return Err(EpisodeError::Shape { array: "slot_valid", expected: [slots, 1], found: [slot_valid.len(), 1] });
    }
    if height_m.len() != slots {
        return Err(EpisodeError::Shape { array: "height_m", expected: [slots, 1], found: [height_m.len(), 1] });
    }
    // One buffer reused across slots; index t of it is time step t.
    let mut observations = Vec::with_capacity(steps);
    let mut outcomes = Vec::with_capacity(slots);
    for (slot, &valid) in slot_valid.iter().enumerate() {
        if valid == 0 {
            outcomes.push(None);
            continue;
        }
        observations.clear();
        let height: f64 = height_m[slot].into();
        let tag_m = |t: usize| match range_pose_m {
            Some(p) => [p[[t, slot, 0]].into(), p[[t, slot, 1]].into()],
            None => [pose_m[[t, 0]].into(), pose_m[[t, 1]].into()],
        };
        observations.extend((0..steps).map(|t| RangeObservation {
            tag_m: tag_m(t),
            range_m: range_m[[t, slot]].into(),
            height_m: height,
            weight: weight[[t, slot]].into(),
        }));
        let outcome =
            solver::localise_anchor(&observations, options).map_err(|source| EpisodeError::Slot { slot, source })?;
        outcomes.push(Some(outcome));
    }
    Ok(outcomes)
}

/// An episode whose arrays cannot be solved.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EpisodeError {
    /// An array's shape does not match the others (`[T,2]` pose, `[T,N]` ranges
    /// and weights, `[N]` slot_valid, `[N,2]` true anchors; 1-D shapes are
    /// reported as [len, 1]).
    #[error("{array} has shape {found:?}, expected {expected:?}")]
    Shape {
        /// Which argument.
        array: &'static str,
        /// The shape the other arguments imply.
        expected: [usize; 2],
        /// The shape it has.
        found: [usize; 2],
    },
    /// A valid slot has an invalid observation (e.g. a NaN range with positive weight).
    #[error("slot {slot}: {source}")]
    Slot {
        /// The slot.
        slot: usize,
        /// What was wrong; its index is the time step.
        #[source]
        source: LocaliseError,
    },
    /// A valid slot's true anchor position is NaN or infinite.
    #[error("slot {slot}: true anchor position is not finite")]
    NonFiniteTruth {
        /// The slot.
        slot: usize,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, array};

    #[test]
    fn map_weight_follows_the_paper() {
        assert_eq!(map_weight(0, None), 0.0);
        assert_eq!(map_weight(0, Some(1)), 0.0);
        assert_eq!(map_weight(1, None), 1.0);
        assert_eq!(map_weight(1, Some(0)), 1.0);
        assert_eq!(map_weight(1, Some(1)), SIM_NLOS_WEIGHT);
        let w = map_weights(array![[1, 0], [1, 1]].view(), Some(array![[1, 1], [0, 0]].view())).unwrap();
        assert_eq!(w, array![[0.2, 0.0], [1.0, 1.0]]);
        assert!(matches!(
            map_weights(array![[1, 0]].view(), Some(array![[1], [1]].view())),
            Err(EpisodeError::Shape { array: "nlos", .. })
        ));
    }

    struct Episode {
        pose: Array2<f32>,
        range: Array2<f32>,
        weight: Array2<f32>,
        valid: Array1<u8>,
        anchors: [[f64; 2]; 3],
    }

    /// T = 60 steps on a curve, three slots of which the middle one is
    /// padding; slot 2's antenna is 1.5 m below the tag's (slant ranges).
    fn episode() -> Episode {
        let anchors = [[10.0, 5.0], [0.0, 0.0], [-8.0, 14.0]];
        let steps = 60;
        let pose = Array2::from_shape_fn((steps, 2), |(t, k)| {
            let s = t as f32 / steps as f32;
            if k == 0 { -20.0 + 40.0 * s } else { 6.0 * (2.0 * s).sin() }
        });
        let range = Array2::from_shape_fn((steps, 3), |(t, i)| {
            let (dx, dy) = (f64::from(pose[[t, 0]]) - anchors[i][0], f64::from(pose[[t, 1]]) - anchors[i][1]);
            if i == 1 { f32::NAN } else { dx.hypot(dy).hypot(HEIGHTS[i].into()) as f32 }
        });
        let mask = Array2::from_shape_fn((steps, 3), |(t, i)| u8::from(i != 1 && t % 5 != 0));
        let weight = map_weights(mask.view(), None).unwrap();
        Episode { pose, range, weight, valid: array![1, 0, 1], anchors }
    }

    const HEIGHTS: [f32; 3] = [0.0, 0.0, 1.5];

    #[test]
    fn valid_slots_are_localised_and_padding_is_skipped() {
        let Episode { pose, range, weight, valid, anchors } = episode();
        let heights = Array1::from(HEIGHTS.to_vec());
        let opts = SolverOptions::default();
        let out = localise_episode(pose.view(), None, range.view(), weight.view(), valid.view(), heights.view(), &opts);
        let out = out.unwrap();
        assert_eq!(out.len(), 3);
        assert!(out[1].is_none());
        for i in [0, 2] {
            let p = out[i].and_then(|o| o.position_m()).unwrap();
            // f32 ranges: exact to f32 rounding only.
            assert!((p[0] - anchors[i][0]).hypot(p[1] - anchors[i][1]) < 1e-3, "slot {i}: {p:?}");
        }
    }

    #[test]
    fn shape_mismatch_and_bad_data_are_typed_errors() {
        let Episode { pose, mut range, weight, valid, .. } = episode();
        let opts = SolverOptions::default();
        let heights = Array1::from(HEIGHTS.to_vec());
        let short = pose.slice(ndarray::s![..10, ..]);
        assert!(matches!(
            localise_episode(short, None, range.view(), weight.view(), valid.view(), heights.view(), &opts),
            Err(EpisodeError::Shape { array: "pose_m", expected: [60, 2], found: [10, 2] })
        ));
        range[[7, 2]] = f32::NAN;
        assert!(matches!(
            localise_episode(pose.view(), None, range.view(), weight.view(), valid.view(), heights.view(), &opts),
            Err(EpisodeError::Slot { slot: 2, source: LocaliseError::NonFiniteObservation { index: 7, .. } })
        ));
    }
}
