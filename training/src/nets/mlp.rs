//! The MLP baselines as a burn module, for training; inference and the weight
//! file run on the plain arrays ([`denoisers::mlp::Weights`]).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use denoisers::mlp::{Dense, MlpError, ModelSpec, SCALE_M, Weights};

/// Hidden layers (each followed by ReLU) and the residual head; their names
/// (`hidden.{i}`, `head`) are the weight file's.
#[derive(Module, Debug)]
pub struct MlpNet {
    pub hidden: Vec<Linear>,
    pub head: Linear,
}

fn linear(dense: &Dense, device: &Device) -> Linear {
    let weight = Param::from_data(TensorData::new(dense.weight.clone(), [dense.inputs, dense.outputs]), device);
    let bias = Param::from_data(TensorData::new(dense.bias.clone(), [dense.outputs]), device);
    Linear { weight, bias: Some(bias) }
}

impl MlpNet {
    /// Hidden layers drawn from U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (burn's
    /// own default, but drawn from our seeded generator so that a seed gives
    /// the same model whatever else uses burn's global generator); the head
    /// starts at zero, so the untrained model outputs 0 on every slot.
    pub fn init(spec: &ModelSpec, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        let dims = spec.layer_dims();
        let mut layers: Vec<Dense> = dims
            .iter()
            .map(|&(inputs, outputs)| {
                let bound = 1.0 / (inputs as f32).sqrt();
                let mut draw = |len: usize| (0..len).map(|_| rng.random_range(-bound..bound)).collect::<Vec<f32>>();
                let weight = draw(inputs * outputs);
                let bias = draw(outputs);
                Dense { inputs, outputs, weight, bias }
            })
            .collect();
        if let Some(head) = layers.last_mut() {
            head.weight.fill(0.0);
            head.bias.fill(0.0);
        }
        Self::from_weights(&Weights { spec: *spec, layers }, device)
    }

    /// A module holding `weights`, on `device`.
    pub fn from_weights(weights: &Weights, device: &Device) -> Self {
        let mut layers: Vec<Linear> = weights.layers.iter().map(|d| linear(d, device)).collect();
        let head = layers.pop().unwrap_or_else(|| linear(&Dense::default(), device));
        Self { hidden: layers, head }
    }

    /// Residuals `[B, N]` for encoded rows `[B, inputs]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.hidden.iter().fold(x, |x, layer| relu(layer.forward(x)));
        self.head.forward(x)
    }

    /// Gated ranges `m * 50 m * r`, metres.
    pub fn ranges(&self, x: Tensor<2>, mask: Tensor<2>) -> Tensor<2> {
        self.forward(x).mul_scalar(SCALE_M) * mask
    }

    /// Copy the parameters out into plain arrays.
    pub fn to_weights(&self, spec: &ModelSpec) -> Result<Weights, MlpError> {
        let read = |tensor: Tensor<1>, name: String| {
            tensor
                .into_data()
                .try_into_vec_as::<f32>()
                .map_err(|source| MlpError::Readback { tensor: name, source: Box::new(source) })
        };
        let dense = |layer: &Linear, name: &str| -> Result<Dense, MlpError> {
            let weight = layer.weight.val();
            let [inputs, outputs] = weight.dims();
            let bias = match &layer.bias {
                Some(b) => read(b.val(), format!("{name}.bias"))?,
                None => vec![0.0; outputs],
            };
            let weight = read(weight.reshape([inputs * outputs]), format!("{name}.weight"))?;
            Ok(Dense { inputs, outputs, weight, bias })
        };
        let mut layers = Vec::with_capacity(self.hidden.len() + 1);
        for (i, layer) in self.hidden.iter().enumerate() {
            layers.push(dense(layer, &format!("hidden.{i}"))?);
        }
        layers.push(dense(&self.head, "head")?);
        Ok(Weights { spec: *spec, layers })
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use denoisers::mlp::MlpConfig;

    use super::*;

    fn spec(with_pose: bool) -> ModelSpec {
        ModelSpec { slots: 5, config: MlpConfig { with_pose, hidden: 16, layers: 2, ..MlpConfig::default() } }
    }

    /// Random weights everywhere, the head included (a fresh model's head is zero).
    fn random_weights(spec: &ModelSpec, seed: u64) -> Weights {
        let mut rng = formats::rng_for(seed, 0);
        let layers = spec
            .layer_dims()
            .into_iter()
            .map(|(inputs, outputs)| Dense {
                inputs,
                outputs,
                weight: (0..inputs * outputs).map(|_| rng.random_range(-0.5..0.5)).collect(),
                bias: (0..outputs).map(|_| rng.random_range(-0.5..0.5)).collect(),
            })
            .collect();
        Weights { spec: *spec, layers }
    }

    #[test]
    fn weights_survive_a_trip_through_burn() {
        let spec = spec(true);
        let weights = random_weights(&spec, 3);
        let net = MlpNet::from_weights(&weights, &Device::flex());
        assert_eq!(net.to_weights(&spec).unwrap(), weights);
    }

    #[test]
    fn a_fresh_model_outputs_zero() {
        let spec = spec(false);
        let net = MlpNet::init(&spec, &mut formats::rng_for(1, 0), &Device::flex());
        let weights = net.to_weights(&spec).unwrap();
        let mut scratch = weights.scratch();
        let (d_obs, mask) = ([3.0, 0.0, 7.5, 1.0, 0.0], [1, 0, 1, 1, 0]);
        denoisers::mlp::encode_step(&spec, [1.0, 2.0], &d_obs, &mask, &mut scratch.input);
        weights.forward_row(&mut scratch);
        let mut out = [9.0; 5];
        denoisers::mlp::decode_step(&scratch.residual, &mask, &mut out);
        assert_eq!(out, [0.0; 5]);
    }

    #[test]
    fn burn_and_the_plain_row_kernel_agree() {
        for with_pose in [false, true] {
            let spec = spec(with_pose);
            let weights = random_weights(&spec, 5);
            let device = Device::flex();
            let net = MlpNet::from_weights(&weights, &device);
            let mut rng = ChaCha8Rng::seed_from_u64(8);
            let rows = 7;
            let mut x = vec![0.0f32; rows * spec.inputs()];
            let mut d_obs = vec![0.0f32; rows * spec.slots];
            let mut mask = vec![0u8; rows * spec.slots];
            for r in 0..rows {
                let cells = r * spec.slots..(r + 1) * spec.slots;
                for (d, m) in d_obs[cells.clone()].iter_mut().zip(&mut mask[cells.clone()]) {
                    if rng.random_range(0.0..1.0) < 0.7 {
                        *m = 1;
                        *d = rng.random_range(0.0..60.0);
                    }
                }
                let pose = [rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0)];
                denoisers::mlp::encode_step(
                    &spec,
                    pose,
                    &d_obs[cells.clone()],
                    &mask[cells],
                    &mut x[r * spec.inputs()..(r + 1) * spec.inputs()],
                );
            }
            let tensor = |v: Vec<f32>, w: usize| Tensor::<2>::from_data(TensorData::new(v, [rows, w]), &device);
            let mask_f: Vec<f32> = mask.iter().map(|m| f32::from(*m)).collect();
            let burn_out = net
                .ranges(tensor(x.clone(), spec.inputs()), tensor(mask_f, spec.slots))
                .into_data()
                .try_into_vec_as::<f32>()
                .unwrap();
            let mut scratch = weights.scratch();
            for r in 0..rows {
                let cells = r * spec.slots..(r + 1) * spec.slots;
                scratch.input.copy_from_slice(&x[r * spec.inputs()..(r + 1) * spec.inputs()]);
                weights.forward_row(&mut scratch);
                let mut out = vec![0.0f32; spec.slots];
                denoisers::mlp::decode_step(&scratch.residual, &mask[cells.clone()], &mut out);
                for (a, b) in out.iter().zip(&burn_out[cells]) {
                    assert!((a - b).abs() < 1e-3, "plain {a} vs burn {b}");
                }
            }
        }
    }
}
