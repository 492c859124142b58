//! The two stages' losses (section 3.2): weighted Huber and the latent
//! prediction term.

use burn::tensor::Tensor;
use denoisers::proposed::{Outputs, ProposedNet, TrainConfig};

use super::batch::{Batch, Sums};

/// Weighted Huber loss, summed and divided by `norm`.
pub(super) fn huber(pred: Tensor<2>, target: Tensor<2>, weight: Tensor<2>, delta: f32, norm: f64) -> Tensor<1> {
    let r = (pred - target).abs();
    let q = r.clone().clamp_max(delta);
    let per = q.clone().powf_scalar(2.0).mul_scalar(0.5) + (r - q).mul_scalar(delta);
    (per * weight).sum().div_scalar(norm.max(1e-6) as f32)
}

/// Masked squared error of the predicted latents against the stop-gradient
/// local features, summed and divided by `norm` samples times H.
pub(super) fn prediction_loss(out: &Outputs, mask: Tensor<2>, norm: f64) -> Tensor<1> {
    let [t, _, h] = out.h_pred.dims();
    let predicted = out.h_pred.clone().narrow(0, 1, t - 1);
    let target = out.h_local.clone().detach().narrow(0, 1, t - 1);
    let m = mask.narrow(0, 1, t - 1).unsqueeze_dim::<3>(2);
    ((predicted - target).powf_scalar(2.0) * m).sum().div_scalar((norm * h as f64).max(1e-6) as f32)
}

/// The training loss of `stage` on one part of a batch, normalised by the
/// whole batch's sums.
pub(super) fn part_loss(net: &ProposedNet, b: &Batch, stage: u8, cfg: &TrainConfig, sums: Sums) -> Tensor<1> {
    let mask = b.streams.mask();
    let out = net.forward(&b.streams);
    let pred = prediction_loss(&out, mask.clone(), sums.predicted);
    if stage == 1 {
        pred + huber(out.d_hat, b.d_obs.clone(), mask, cfg.huber_delta_m, sums.observed).mul_scalar(cfg.lambda_obs)
    } else {
        huber(out.d_hat, b.d_gt.clone(), b.sup_weight.clone(), cfg.huber_delta_m, sums.supervised)
            + pred.mul_scalar(cfg.lambda_pred)
    }
}
