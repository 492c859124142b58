//! A batch of training episodes as anchor-stream rows, with anchor dropout.

use crate::nets::Streams;
use burn::tensor::{Device, Tensor};
use denoisers::proposed::{Pretext, TrainConfig};
use formats::dataset::Dataset;
use ndarray::Axis;

/// Inputs and targets of a set of episodes, as anchor-stream rows.
pub(super) struct Batch {
    pub(super) streams: Streams,
    pub(super) d_obs: Tensor<2>,
    pub(super) d_gt: Tensor<2>,
    pub(super) sup_weight: Tensor<2>,
    /// The forecast pretext's inputs, with that pretext only.
    pub(super) forecast: Option<Forecast>,
    /// Sums that normalise the losses: observed samples, supervision
    /// weight, and observed samples after the first step.
    pub(super) sums: Sums,
}

/// What the forecast pretext needs of a batch.
pub(super) struct Forecast {
    /// The pretext's horizon, in steps.
    pub(super) steps: usize,
    /// Each row's last range observed at least the horizon before (0 where none).
    pub(super) base: Tensor<2>,
    /// 1 where a sample is observed and has such a range: what the pretext predicts.
    pub(super) mask: Tensor<2>,
}

/// Normalisers of the losses, summed over every part of a batch so that the
/// parts' gradients add up to the whole batch's.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Sums {
    pub(super) observed: f64,
    pub(super) supervised: f64,
    pub(super) predicted: f64,
    pub(super) forecast: f64,
}

impl std::ops::Add for Sums {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            observed: self.observed + o.observed,
            supervised: self.supervised + o.supervised,
            predicted: self.predicted + o.predicted,
            forecast: self.forecast + o.forecast,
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

/// For each sample, its stream's last range observed at least `horizon`
/// steps before [B,T,N] (0 where none), and the mask of the observed samples
/// that have one.
fn earlier_ranges(
    d_obs: &ndarray::Array3<f32>,
    mask: &ndarray::Array3<f32>,
    horizon: usize,
) -> (ndarray::Array3<f32>, ndarray::Array3<f32>) {
    let (mut base, mut has) = (ndarray::Array3::zeros(d_obs.raw_dim()), ndarray::Array3::zeros(d_obs.raw_dim()));
    let (b, t, n) = d_obs.dim();
    let horizon = horizon.max(1);
    for e in 0..b {
        for s in 0..n {
            let mut last: Option<f32> = None;
            for k in horizon..t {
                let source = k - horizon;
                if mask[[e, source, s]] > 0.0 {
                    last = Some(d_obs[[e, source, s]]);
                }
                if let Some(value) = last {
                    base[[e, k, s]] = value;
                    has[[e, k, s]] = mask[[e, k, s]];
                }
            }
        }
    }
    (base, has)
}

pub(super) fn batch(data: &Dataset, episodes: &[usize], cfg: &TrainConfig, salt: u64, device: &Device) -> Batch {
    let pick = |a: &ndarray::Array3<f32>| a.select(Axis(0), episodes);
    let mut mask = data.mask.select(Axis(0), episodes).mapv(f32::from);
    drop_anchors(&mut mask, episodes, cfg, salt);
    let nlos = data.nlos.select(Axis(0), episodes).mapv(f32::from);
    let sup = &mask * &nlos.mapv(|n| (1.0 - n) + cfg.alpha * n);
    let mut sums = Sums {
        observed: mask.iter().map(|&m| f64::from(m)).sum(),
        supervised: sup.iter().map(|&w| f64::from(w)).sum(),
        predicted: mask.slice(ndarray::s![.., 1.., ..]).iter().map(|&m| f64::from(m)).sum(),
        forecast: 0.0,
    };
    let d_obs = pick(&data.d_obs);
    let earlier = match cfg.pretext {
        Pretext::Forecast { steps } => {
            let (base, has) = earlier_ranges(&d_obs, &mask, steps);
            sums.forecast = has.iter().map(|&m| f64::from(m)).sum();
            Some((steps, base, has))
        }
        Pretext::Reconstruct => None,
    };
    let pose = cfg.model.pose_encoding.encode_episodes(pick(&data.pose).view());
    let calibrated = cfg.model.calibration_input.then(|| data.calibrated.select(Axis(0), episodes).mapv(f32::from));
    let streams = Streams::new(
        pose.view(),
        d_obs.view(),
        mask.view(),
        cfg.model.range_step,
        calibrated.as_ref().map(|c| c.view()),
        device,
    );
    Batch {
        d_obs: streams.gather(d_obs.view()),
        d_gt: streams.gather(pick(&data.d_gt).view()),
        sup_weight: streams.gather(sup.view()),
        forecast: earlier.map(|(steps, base, has)| Forecast {
            steps,
            base: streams.gather(base.view()),
            mask: streams.gather(has.view()),
        }),
        streams,
        sums,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_base_is_the_last_range_observed_a_horizon_before() {
        // One episode, six steps, two slots; slot 1 observed at steps 1 and 3 only.
        let d = ndarray::Array3::from_shape_fn((1, 6, 2), |(_, k, s)| (10 * s + k) as f32);
        let mut mask = ndarray::Array3::ones((1, 6, 2));
        for k in [0, 2, 4, 5] {
            mask[[0, k, 1]] = 0.0;
        }
        let (base, has) = earlier_ranges(&d, &mask, 1);
        assert_eq!(base.slice(ndarray::s![0, .., 0]).to_vec(), [0.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(has.slice(ndarray::s![0, .., 0]).to_vec(), [0.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(base.slice(ndarray::s![0, .., 1]).to_vec(), [0.0, 0.0, 11.0, 11.0, 13.0, 13.0]);
        assert_eq!(has.slice(ndarray::s![0, .., 1]).to_vec(), [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let (base, has) = earlier_ranges(&d, &mask, 2);
        assert_eq!(base.slice(ndarray::s![0, .., 0]).to_vec(), [0.0, 0.0, 0.0, 1.0, 2.0, 3.0]);
        assert_eq!(has.slice(ndarray::s![0, .., 0]).to_vec(), [0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        // Slot 1 at step 3: its last range two or more steps before is step 1's.
        assert_eq!(base.slice(ndarray::s![0, .., 1]).to_vec(), [0.0, 0.0, 0.0, 11.0, 11.0, 13.0]);
        assert_eq!(has.slice(ndarray::s![0, .., 1]).to_vec(), [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
    }
}
