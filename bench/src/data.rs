//! Datasets as denoisers see them.

use formats::dataset::Dataset;
use ndarray::{Axis, s};
use range_filters::EpisodeInput;
use range_filters::kalman::Labelled;

/// Episode `e` of a dataset; `oracle` passes the NLOS indicator (simulation).
pub fn episode(data: &Dataset, e: usize, oracle: bool) -> EpisodeInput<'_> {
    EpisodeInput {
        pose: data.pose.index_axis(Axis(0), e),
        d_obs: data.d_obs.index_axis(Axis(0), e),
        mask: data.mask.index_axis(Axis(0), e),
        slot_valid: data.slot_valid.index_axis(Axis(0), e),
        nlos: oracle.then(|| data.nlos.slice(s![e, .., ..])),
    }
}

/// Every episode with its truth.
pub fn labelled(data: &Dataset, oracle: bool) -> Vec<Labelled<'_>> {
    (0..data.shape().episodes)
        .map(|e| Labelled { input: episode(data, e, oracle), d_gt: data.d_gt.index_axis(Axis(0), e) })
        .collect()
}
