//! A batch of training episodes as anchor-stream rows, with anchor dropout.

use burn::tensor::{Device, Tensor};
use denoisers::proposed::{Streams, TrainConfig};
use formats::dataset::Dataset;
use ndarray::Axis;

/// Inputs and targets of a set of episodes, as anchor-stream rows.
pub(super) struct Batch {
    pub(super) streams: Streams,
    pub(super) d_obs: Tensor<2>,
    pub(super) d_gt: Tensor<2>,
    pub(super) sup_weight: Tensor<2>,
    /// Sums that normalise the losses: observed samples, supervision
    /// weight, and observed samples after the first step.
    pub(super) sums: Sums,
}

/// Normalisers of the losses, summed over every part of a batch so that the
/// parts' gradients add up to the whole batch's.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Sums {
    pub(super) observed: f64,
    pub(super) supervised: f64,
    pub(super) predicted: f64,
}

impl std::ops::Add for Sums {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            observed: self.observed + o.observed,
            supervised: self.supervised + o.supervised,
            predicted: self.predicted + o.predicted,
        }
    }
}

/// Anchor dropout: zero the whole mask column of each slot it removes from
/// `mask`'s episodes (dataset indices `episodes`) in the epoch `salt`.
pub(super) fn drop_anchors(mask: &mut ndarray::Array3<f32>, episodes: &[usize], cfg: &TrainConfig, salt: u64) {
    use rand::RngExt;
    if cfg.anchor_dropout <= 0.0 {
        return;
    }
    for (mut episode, &e) in mask.outer_iter_mut().zip(episodes) {
        // Stream 0 is the weights' and batch order's; epoch `salt` >= 1 and
        // episode `e` own stream `salt << 32 | e`.
        let mut rng = formats::rng_for(cfg.seed, (salt << 32) | e as u64);
        for mut slot in episode.axis_iter_mut(Axis(1)) {
            if rng.random::<f32>() < cfg.anchor_dropout {
                slot.fill(0.0);
            }
        }
    }
}

pub(super) fn batch(data: &Dataset, episodes: &[usize], cfg: &TrainConfig, salt: u64, device: &Device) -> Batch {
    let pick = |a: &ndarray::Array3<f32>| a.select(Axis(0), episodes);
    let mut mask = data.mask.select(Axis(0), episodes).mapv(f32::from);
    drop_anchors(&mut mask, episodes, cfg, salt);
    let nlos = data.nlos.select(Axis(0), episodes).mapv(f32::from);
    let sup = &mask * &nlos.mapv(|n| (1.0 - n) + cfg.alpha * n);
    let sums = Sums {
        observed: mask.iter().map(|&m| f64::from(m)).sum(),
        supervised: sup.iter().map(|&w| f64::from(w)).sum(),
        predicted: mask.slice(ndarray::s![.., 1.., ..]).iter().map(|&m| f64::from(m)).sum(),
    };
    let d_obs = pick(&data.d_obs);
    let pose = cfg.model.pose_encoding.encode_episodes(pick(&data.pose).view());
    let streams = Streams::new(pose.view(), d_obs.view(), mask.view(), cfg.model.range_step, device);
    Batch {
        d_obs: streams.gather(d_obs.view()),
        d_gt: streams.gather(pick(&data.d_gt).view()),
        sup_weight: streams.gather(sup.view()),
        streams,
        sums,
    }
}
