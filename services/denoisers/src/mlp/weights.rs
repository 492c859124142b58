//! The trained network as plain `f32` arrays: inference and the weight file.
//!
//! The denoiser trait wants `Sync` and the live path wants no allocation per
//! bin, and the product links no training engine. So training copies its
//! network (a burn module, `training::nets::MlpNet`) out into these arrays,
//! and batch and streaming inference share one row kernel: the same
//! arithmetic in the same order, hence the same bits.

use std::path::Path;

use super::ModelSpec;
use crate::weights_file::{Tensor, WeightFile, WeightsError};

/// One linear layer: `out = bias + x * weight`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    /// `[inputs, outputs]`, row-major (the weight file's layout, and burn's `Linear`'s).
    pub weight: Vec<f32>,
    /// `[outputs]`.
    pub bias: Vec<f32>,
}

impl Dense {
    /// `out = bias + x * weight`, accumulated over inputs in order (one
    /// vectorisable axpy per input).
    fn apply(&self, x: &[f32], out: &mut [f32]) {
        debug_assert_eq!(x.len(), self.inputs);
        debug_assert_eq!(out.len(), self.outputs);
        out.copy_from_slice(&self.bias);
        for (xi, row) in x.iter().zip(self.weight.chunks_exact(self.outputs)) {
            for (o, w) in out.iter_mut().zip(row) {
                *o += xi * w;
            }
        }
    }
}

/// Every layer of a trained network, input side first; all but the last are
/// followed by ReLU.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    pub spec: ModelSpec,
    pub layers: Vec<Dense>,
}

/// Preallocated activations for one row at a time.
#[derive(Debug, Clone)]
pub struct Scratch {
    pub input: Vec<f32>,
    ping: Vec<f32>,
    pong: Vec<f32>,
    pub residual: Vec<f32>,
}

impl Weights {
    pub fn scratch(&self) -> Scratch {
        let widest = self.layers.iter().map(|l| l.outputs).max().unwrap_or(0);
        Scratch {
            input: vec![0.0; self.spec.inputs()],
            ping: vec![0.0; widest],
            pong: vec![0.0; widest],
            residual: vec![0.0; self.spec.slots],
        }
    }

    /// Run `scratch.input` through the network into `scratch.residual`.
    pub fn forward_row(&self, scratch: &mut Scratch) {
        let Scratch { input, ping, pong, residual } = scratch;
        let Some((last, hidden)) = self.layers.split_last() else { return };
        let Some((first, middle)) = hidden.split_first() else {
            last.apply(input, residual);
            return;
        };
        first.apply(input, &mut ping[..first.outputs]);
        relu(&mut ping[..first.outputs]);
        let mut width = first.outputs;
        for layer in middle {
            layer.apply(&ping[..width], &mut pong[..layer.outputs]);
            relu(&mut pong[..layer.outputs]);
            std::mem::swap(ping, pong);
            width = layer.outputs;
        }
        last.apply(&ping[..width], residual);
    }
}

impl Weights {
    /// Each layer's name in the weight file: `hidden.{i}`, the last `head`
    /// (the names burn gave the training module's fields).
    fn names(layers: usize) -> impl Iterator<Item = String> {
        (0..layers).map(move |i| if i + 1 == layers { "head".to_owned() } else { format!("hidden.{i}") })
    }

    /// Write the weight file: per layer `{name}.weight` `[in, out]` and `{name}.bias` `[out]`.
    pub fn save(&self, path: &Path, method: &str) -> Result<(), WeightsError> {
        let tensors: Vec<(String, Tensor)> = Self::names(self.layers.len())
            .zip(&self.layers)
            .flat_map(|(name, d)| {
                [
                    (format!("{name}.weight"), Tensor { shape: vec![d.inputs, d.outputs], values: d.weight.clone() }),
                    (format!("{name}.bias"), Tensor { shape: vec![d.outputs], values: d.bias.clone() }),
                ]
            })
            .collect();
        crate::weights_file::write(path, method, &tensors)
    }

    /// Read the weight file of a network of `spec`: every tensor must be
    /// there with the shapes `spec` implies, and no other.
    pub fn load(spec: &ModelSpec, path: &Path) -> Result<Self, WeightsError> {
        let mut file = WeightFile::read(path)?;
        let dims = spec.layer_dims();
        let mut layers = Vec::with_capacity(dims.len());
        for (name, (inputs, outputs)) in Self::names(dims.len()).zip(dims) {
            let weight = file.take(&format!("{name}.weight"), &[inputs, outputs])?;
            let bias = file.take(&format!("{name}.bias"), &[outputs])?;
            layers.push(Dense { inputs, outputs, weight, bias });
        }
        file.finish()?;
        Ok(Self { spec: *spec, layers })
    }
}

fn relu(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.max(0.0));
}
