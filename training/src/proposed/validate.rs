//! Validation after every epoch: range MSE and polygon IoU.

use burn::tensor::Device;
use denoisers::proposed::{PoseEncoding, ProposedNet};
use formats::dataset::Dataset;

use super::TrainError;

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
    let episodes: Vec<usize> = (0..shape.episodes).collect();
    for chunk in episodes.chunks(16) {
        let range = chunk[0]..chunk[0] + chunk.len();
        let pose = encoding.encode_episodes(data.pose.slice(ndarray::s![range.clone(), .., ..]));
        let part = net.denoise(
            pose.view(),
            data.d_obs.slice(ndarray::s![range.clone(), .., ..]),
            mask.slice(ndarray::s![range.clone(), .., ..]),
            device,
        );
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
