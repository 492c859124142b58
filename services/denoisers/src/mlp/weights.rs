//! The trained network as plain `f32` arrays, for inference.
//!
//! burn's module types are `Send` but not `Sync`, and a burn forward pass
//! allocates tensors; the denoiser trait wants `Sync` and the live path wants
//! no allocation per bin. So a trained network is copied out of burn into
//! these arrays, and batch and streaming inference share one row kernel:
//! the same arithmetic in the same order, hence the same bits.

use super::ModelSpec;

/// One linear layer: `out = bias + x * weight`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    /// `[inputs, outputs]`, row-major (burn's `Linear` layout).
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

fn relu(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.max(0.0));
}
