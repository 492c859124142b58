//! Validation after every epoch: range MSE and polygon IoU.

use burn::tensor::Device;
use denoisers::proposed::{Diagnostics, PoseEncoding, Pretext, TrainConfig};
use formats::dataset::Dataset;

use super::TrainError;
use crate::nets::ProposedNet;

/// Denoised ranges [E,T,N] of a whole split, 16 episodes at a time, the pose
/// entering as `encoding` gives it.
pub fn denoise_split(
    net: &ProposedNet,
    encoding: PoseEncoding,
    data: &Dataset,
    device: &Device,
) -> ndarray::Array3<f32> {
    let shape = data.shape();
    let mut out = ndarray::Array3::zeros((shape.episodes, shape.steps, shape.slots));
    let mask = data.mask.mapv(f32::from);
    let calibrated = data.calibrated.mapv(f32::from);
    let episodes: Vec<usize> = (0..shape.episodes).collect();
    for chunk in episodes.chunks(16) {
        let range = chunk[0]..chunk[0] + chunk.len();
        let pose = encoding.encode_episodes(data.pose.slice(ndarray::s![range.clone(), .., ..]));
        let part = net
            .denoise(
                pose.view(),
                data.d_obs.slice(ndarray::s![range.clone(), .., ..]),
                mask.slice(ndarray::s![range.clone(), .., ..]),
                Some(calibrated.slice(ndarray::s![range.clone(), ..])),
                device,
            )
            .0;
        out.slice_mut(ndarray::s![range, .., ..]).assign(&part);
    }
    out
}

/// Range MSE of `d_hat` against `d_gt` over observed samples, m^2 (0 for none).
fn range_mse(data: &Dataset, d_hat: &ndarray::Array3<f32>) -> f64 {
    formats::stats::masked_mse(d_hat, &data.d_gt, &data.mask).unwrap_or(0.0)
}

/// Validation range MSE of `net` against `d_gt` over observed samples, m^2.
pub fn validation_mse(net: &ProposedNet, encoding: PoseEncoding, data: &Dataset, device: &Device) -> f64 {
    range_mse(data, &denoise_split(net, encoding, data, device))
}

/// Validation range MSE (m^2) and polygon IoU: the denoised ranges through
/// the shared cone solver with the simulator's NLOS weights, as the
/// evaluation maps them.
pub fn validate(
    net: &ProposedNet,
    encoding: PoseEncoding,
    data: &Dataset,
    device: &Device,
) -> Result<(f64, Option<f64>), TrainError> {
    let d_hat = denoise_split(net, encoding, data, device);
    let iou = mapper::split::map_split(data, &d_hat, true)?.summary().iou_mean;
    Ok((range_mse(data, &d_hat), iou.is_finite().then_some(iou)))
}

/// Stage 1's terms on `data` (every episode, 16 at a time, no anchor
/// dropout): `L_pred`, both pretexts' Huber losses, and the spread of the
/// local features, so that a history shows whether pretraining learns.
pub fn diagnose(net: &ProposedNet, cfg: &TrainConfig, data: &Dataset, device: &Device) -> Diagnostics {
    use super::batch::batch;
    use super::loss::{huber, prediction_loss, pretext_loss};
    let cfg = TrainConfig { anchor_dropout: 0.0, ..*cfg };
    // The forecast loss is measured at the trained horizon, or the default one.
    let forecast_cfg = match cfg.pretext {
        Pretext::Forecast { .. } => cfg,
        Pretext::Reconstruct => TrainConfig { pretext: Pretext::FORECAST, ..cfg },
    };
    let h = cfg.model.hidden;
    let (mut pred, mut reconstruct, mut forecast) = (0.0f64, 0.0f64, 0.0f64);
    let (mut sums, mut count) = (super::batch::Sums::default(), 0.0f64);
    let (mut sum, mut sum_sq) = (vec![0.0f64; h], vec![0.0f64; h]);
    let scalar = |x: burn::tensor::Tensor<1>| f64::from(x.into_scalar::<f32>());
    let episodes: Vec<usize> = (0..data.shape().episodes).collect();
    for chunk in episodes.chunks(16) {
        // The forecast's base at the horizon it is measured at; every other input is the same.
        let b = batch(data, chunk, &forecast_cfg, 0, device);
        if b.streams.rows.is_empty() {
            continue;
        }
        let out = net.forward(&b.streams);
        let mask = b.streams.mask();
        pred += scalar(prediction_loss(&out, mask.clone(), 1.0));
        reconstruct += scalar(huber(out.d_hat.clone(), b.d_obs.clone(), mask.clone(), cfg.huber_delta_m, 1.0));
        forecast += scalar(pretext_loss(net, &out, &b, &forecast_cfg));
        sums = sums + b.sums;
        // Per-dimension sums over the observed samples, for one spread over the whole split.
        let [t, r, _] = out.h_local.dims();
        let m = mask.reshape([t * r, 1]);
        let x = out.h_local.reshape([t * r, h]);
        let first = (x.clone() * m.clone()).sum_dim(0).into_data().try_to_vec::<f32>().unwrap_or_default();
        let second = (x.powf_scalar(2.0) * m).sum_dim(0).into_data().try_to_vec::<f32>().unwrap_or_default();
        for (d, (a, q)) in first.iter().zip(&second).enumerate() {
            sum[d] += f64::from(*a);
            sum_sq[d] += f64::from(*q);
        }
        count += b.sums.observed;
    }
    let n = count.max(1.0);
    let stds: Vec<f64> = sum.iter().zip(&sum_sq).map(|(a, q)| (q / n - (a / n).powi(2)).max(0.0).sqrt()).collect();
    Diagnostics {
        l_pred: pred / sums.predicted.max(1.0),
        l_reconstruct: reconstruct / sums.observed.max(1.0),
        l_forecast: forecast / sums.forecast.max(1.0),
        feature_std: stds.iter().sum::<f64>() / h.max(1) as f64,
        live_dims: stds.iter().filter(|&&s| s > 0.01).count() as f64 / h.max(1) as f64,
    }
}
