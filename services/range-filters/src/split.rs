//! Whole dataset splits as denoisers see them: one episode's input, every
//! episode with its truth (for tuning), and a method's output over a split
//! laid out like the dataset.

use formats::dataset::Dataset;
use ndarray::{Array2, Array3, Axis, s};

use crate::kalman::Labelled;
use crate::{Denoiser, EpisodeInput};

/// Episode `e` of a dataset; `oracle` passes the NLOS indicator (simulation).
pub fn episode(data: &Dataset, e: usize, oracle: bool) -> EpisodeInput<'_> {
    EpisodeInput {
        pose: data.pose.index_axis(Axis(0), e),
        d_obs: data.d_obs.index_axis(Axis(0), e),
        mask: data.mask.index_axis(Axis(0), e),
        slot_valid: data.slot_valid.index_axis(Axis(0), e),
        nlos: oracle.then(|| data.nlos.slice(s![e, .., ..])),
        calibrated: Some(data.calibrated.index_axis(Axis(0), e)),
    }
}

/// Every episode with its truth.
pub fn labelled(data: &Dataset, oracle: bool) -> Vec<Labelled<'_>> {
    (0..data.shape().episodes)
        .map(|e| Labelled { input: episode(data, e, oracle), d_gt: data.d_gt.index_axis(Axis(0), e) })
        .collect()
}

/// Per-episode outputs [T,N] laid out like the dataset: [E,T,N].
pub fn stack(outputs: Vec<Array2<f32>>, steps: usize, slots: usize) -> Array3<f32> {
    let mut out = Array3::zeros((outputs.len(), steps, slots));
    for (mut dst, src) in out.axis_iter_mut(Axis(0)).zip(outputs) {
        dst.assign(&src);
    }
    out
}

/// `method`'s output on every episode of `data`, [E,T,N].
pub fn denoise_split(method: &dyn Denoiser, data: &Dataset, oracle: bool) -> Array3<f32> {
    let shape = data.shape();
    let outputs = (0..shape.episodes).map(|e| method.denoise(&episode(data, e, oracle))).collect();
    stack(outputs, shape.steps, shape.slots)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Raw;

    #[test]
    fn a_split_keeps_its_episodes_in_place_and_the_oracle_only_when_asked() {
        let mut data = Dataset::zeros(2, 3, 2);
        data.slot_valid[[1, 0]] = 1;
        data.mask[[1, 2, 0]] = 1;
        data.d_obs[[1, 2, 0]] = 7.5;
        data.nlos[[1, 2, 0]] = 1;
        let out = denoise_split(&Raw, &data, false);
        assert_eq!(out.dim(), (2, 3, 2));
        assert_eq!(out[[1, 2, 0]], 7.5);
        assert_eq!(out.iter().filter(|v| **v != 0.0).count(), 1);
        assert!(episode(&data, 1, false).nlos.is_none());
        assert_eq!(episode(&data, 1, true).nlos.map(|n| n[[2, 0]]), Some(1));
        assert_eq!(labelled(&data, true).len(), 2);
    }
}
