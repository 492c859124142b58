//! The two stages' losses (section 3.2): weighted Huber and the latent
//! prediction term.

use burn::tensor::Tensor;
use denoisers::proposed::{Pretext, TrainConfig};

use super::batch::{Batch, Sums};
use crate::nets::{Outputs, ProposedNet};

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

/// Per feature dimension, the standard deviation of the local features
/// [T,R,H] over the samples `mask` [T,R] keeps: [H].
pub(super) fn feature_std(h_local: Tensor<3>, mask: Tensor<2>) -> Tensor<1> {
    let [t, r, h] = h_local.dims();
    let x = h_local.reshape([t * r, h]);
    let m = mask.reshape([t * r, 1]);
    let n = m.clone().sum().add_scalar(1e-6).unsqueeze_dim::<2>(1);
    let mean = (x.clone() * m.clone()).sum_dim(0) / n.clone();
    let var = ((x - mean).powf_scalar(2.0) * m).sum_dim(0) / n;
    var.add_scalar(1e-4).sqrt().reshape([h])
}

/// The Gaussian negative log-likelihood of the ranges' errors under their
/// predicted log-variances `s` [T,R]: `0.5 (e^-s r^2 + s)` over the observed
/// samples, divided by `norm`. The error `r = d_hat - d_gt` is held fixed, so
/// this term teaches the variance output and leaves the ranges to the Huber loss.
pub(super) fn variance_nll(d_hat: Tensor<2>, s: Tensor<2>, d_gt: Tensor<2>, mask: Tensor<2>, norm: f64) -> Tensor<1> {
    let r2 = (d_hat.detach() - d_gt).powf_scalar(2.0);
    let per = (s.clone().neg().exp() * r2 + s).mul_scalar(0.5);
    (per * mask).sum().div_scalar(norm.max(1e-6) as f32)
}

/// VICReg's variance term: the mean over dimensions of `max(0, 1 - std)`.
pub(super) fn variance_loss(out: &Outputs, mask: Tensor<2>) -> Tensor<1> {
    (feature_std(out.h_local.clone(), mask).neg().add_scalar(1.0)).clamp_min(0.0).mean()
}

/// Stage 1's pretext loss (Huber, summed; see [`Pretext`]) and the sum that normalises it.
pub(super) fn pretext_loss(net: &ProposedNet, out: &Outputs, b: &Batch, cfg: &TrainConfig) -> Tensor<1> {
    // The batch carries the forecast's inputs exactly when `cfg` asks for that pretext.
    match &b.forecast {
        None => huber(out.d_hat.clone(), b.d_obs.clone(), b.streams.mask(), cfg.huber_delta_m, 1.0),
        Some(f) => {
            let forecast = net.forecast(out, &b.streams, f.base.clone(), f.mask.clone(), f.steps);
            let n = forecast.dims()[0];
            let from = b.d_obs.dims()[0] - n;
            let target = b.d_obs.clone().narrow(0, from, n);
            huber(forecast, target, f.mask.clone().narrow(0, from, n), cfg.huber_delta_m, 1.0)
        }
    }
}

/// The training loss of `stage` on one part of a batch, normalised by the
/// whole batch's sums (the variance term by this part's share of the
/// batch's observed samples, so that the parts' terms add up to a mean).
pub(super) fn part_loss(net: &ProposedNet, b: &Batch, stage: u8, cfg: &TrainConfig, sums: Sums) -> Tensor<1> {
    let mask = b.streams.mask();
    let out = net.forward(&b.streams);
    let pred = prediction_loss(&out, mask.clone(), sums.predicted);
    if stage == 1 {
        let norm = match cfg.pretext {
            Pretext::Reconstruct => sums.observed,
            Pretext::Forecast { .. } => sums.forecast,
        };
        let obs = pretext_loss(net, &out, b, cfg).div_scalar(norm.max(1e-6) as f32);
        let mut loss = pred + obs.mul_scalar(cfg.lambda_obs);
        if cfg.lambda_var > 0.0 {
            let share = b.sums.observed / sums.observed.max(1e-6);
            loss = loss + variance_loss(&out, mask).mul_scalar(cfg.lambda_var * share as f32);
        }
        loss
    } else {
        let nll = out.log_var.clone().map(|s| variance_nll(out.d_hat.clone(), s, b.d_gt.clone(), mask, sums.observed));
        let loss = huber(out.d_hat, b.d_gt.clone(), b.sup_weight.clone(), cfg.huber_delta_m, sums.supervised)
            + pred.mul_scalar(cfg.lambda_pred);
        match nll {
            Some(nll) => loss + nll,
            None => loss,
        }
    }
}
