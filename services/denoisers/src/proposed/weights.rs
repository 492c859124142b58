//! The network's weights as plain arrays: what a model directory's weight
//! file holds, what the streaming kernel packs, and what training starts from
//! and exports to.

use std::path::Path;

use super::ProposedConfig;
use super::stream::Layer;
use crate::weights_file::{Tensor, WeightFile, WeightsError};

/// The layers, input side first, as named in the weight file: the encoder
/// (`phi_in`, `phi_out`), the GRU's input and state projections (gates
/// z|r|n; the state projection has no bias, the input one carries every
/// gate's), the context's `rho`, and the decoder (`dec_in`, `dec_out`).
pub const LAYER_NAMES: [&str; 7] = ["phi_in", "phi_out", "gru_input", "gru_state", "rho", "dec_in", "dec_out"];

/// Index of `rho` in [`LAYER_NAMES`].
const RHO: usize = 4;

/// Every layer of the network, in the order of [`LAYER_NAMES`].
#[derive(Debug, Clone, PartialEq)]
pub struct ProposedWeights {
    /// The layers.
    pub layers: [Layer; 7],
}

impl ProposedWeights {
    /// (inputs, outputs, has a bias) of every layer of a network of `config`.
    pub fn shapes(config: &ProposedConfig) -> [(usize, usize, bool); 7] {
        let h = config.hidden;
        [
            (config.encoder_inputs(), h, true),
            (h, h, true),
            (h, 3 * h, true),
            (h, 3 * h, false),
            (h, h, true),
            (config.decoder_inputs(), config.decoder_hidden, true),
            (config.decoder_hidden, config.decoder_outputs(), true),
        ]
    }

    /// Weights and biases drawn from U(-1/sqrt(fan_in), 1/sqrt(fan_in)) by
    /// ChaCha8 seeded with `seed` (`formats::rng_for(seed, 0)`), layer by
    /// layer, each layer's weights then its biases (drawn for the bias-free
    /// state projection too, and not used): the same bytes on every run.
    pub fn seeded(config: &ProposedConfig, seed: u64) -> Self {
        use rand::RngExt;
        let mut rng = formats::rng_for(seed, 0);
        let layers = Self::shapes(config).map(|(inputs, outputs, has_bias)| {
            let bound = 1.0 / (inputs as f32).sqrt();
            let mut uniform = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-bound..bound)).collect() };
            let weight = uniform(inputs * outputs);
            let bias = uniform(outputs);
            Layer { inputs, outputs, weight, bias: has_bias.then_some(bias) }
        });
        Self { layers }
    }

    /// A copy with rho's weights and bias zeroed: the set context is then
    /// exactly 0 at every step (the runtime "w/o context" ablation).
    pub fn without_context(&self) -> Self {
        let mut out = self.clone();
        let rho = &mut out.layers[RHO];
        rho.weight.fill(0.0);
        if let Some(b) = &mut rho.bias {
            b.fill(0.0);
        }
        out
    }

    /// Write the weight file: per layer `{name}.weight` `[in, out]` and, where
    /// it has one, `{name}.bias` `[out]`.
    pub fn save(&self, path: &Path) -> Result<(), WeightsError> {
        let mut tensors = Vec::with_capacity(2 * LAYER_NAMES.len());
        for (name, l) in LAYER_NAMES.iter().zip(&self.layers) {
            tensors.push((
                format!("{name}.weight"),
                Tensor { shape: vec![l.inputs, l.outputs], values: l.weight.clone() },
            ));
            if let Some(b) = &l.bias {
                tensors.push((format!("{name}.bias"), Tensor { shape: vec![l.outputs], values: b.clone() }));
            }
        }
        crate::weights_file::write(path, "proposed", &tensors)
    }

    /// Read the weight file of a network of `config`: every tensor must be
    /// there with the shapes `config` implies, and no other.
    pub fn load(config: &ProposedConfig, path: &Path) -> Result<Self, WeightsError> {
        let mut file = WeightFile::read(path)?;
        let mut layers = Vec::with_capacity(LAYER_NAMES.len());
        for (name, (inputs, outputs, has_bias)) in LAYER_NAMES.iter().zip(Self::shapes(config)) {
            let weight = file.take(&format!("{name}.weight"), &[inputs, outputs])?;
            let bias = if has_bias { Some(file.take(&format!("{name}.bias"), &[outputs])?) } else { None };
            layers.push(Layer { inputs, outputs, weight, bias });
        }
        file.finish()?;
        let layers = layers.try_into().unwrap_or_else(|_| unreachable!("one layer per name"));
        Ok(Self { layers })
    }
}
