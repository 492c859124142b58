//! The network as a burn module, with its batch and streaming forms.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{relu, sigmoid, softplus, tanh};
use burn::tensor::{Device, Tensor};

use super::{CONTEXT_EPS, ProposedConfig, SCALE_M};

/// The network. Tensor names: `phi_in`, `phi_out` (encoder), `gru_input`,
/// `gru_state` (the GRU's input and state projections, gates z|r|n),
/// `rho`, `dec_in`, `dec_out`.
#[derive(Module, Debug)]
pub struct ProposedNet {
    phi_in: Linear,
    phi_out: Linear,
    gru_input: Linear,
    gru_state: Linear,
    rho: Linear,
    dec_in: Linear,
    dec_out: Linear,
    hidden: usize,
    same_step_feature: bool,
}

/// What the batch forward pass returns.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// Denoised ranges [B,T,N], metres, 0 where masked.
    pub d_hat: Tensor<3>,
    /// Predicted latents hh_t [B,T,N,H] (made from steps before t).
    pub h_pred: Tensor<4>,
    /// Local features h_t [B,T,N,H], the prediction targets.
    pub h_local: Tensor<4>,
}

/// Per-slot GRU state of the streaming form, [N,H].
#[derive(Debug, Clone)]
pub struct StreamState {
    state: Tensor<2>,
}

impl StreamState {
    /// Slot `slot`'s state vector (for inspection and tests).
    pub fn slot(&self, slot: usize) -> Vec<f32> {
        let [_, h] = self.state.dims();
        self.state.clone().narrow(0, slot, 1).reshape([h]).into_data().try_to_vec::<f32>().unwrap_or_default()
    }
}

impl ProposedNet {
    /// A freshly initialised network (burn's default initialisers; seed the device first).
    pub fn init(config: &ProposedConfig, device: &Device) -> Self {
        let h = config.hidden;
        let lin = |i, o| LinearConfig::new(i, o).init(device);
        Self {
            phi_in: lin(4, h),
            phi_out: lin(h, h),
            gru_input: lin(h, 3 * h),
            gru_state: lin(h, 3 * h),
            rho: lin(h, h),
            dec_in: lin(config.decoder_inputs(), config.decoder_hidden),
            dec_out: lin(config.decoder_hidden, 1),
            hidden: h,
            same_step_feature: config.same_step_feature,
        }
    }

    /// Local features h = phi([d m / S, m, p / S]) for any leading shape `[.., N]`.
    fn encode<const D: usize, const D1: usize>(
        &self,
        d_obs: Tensor<D>,
        mask: Tensor<D>,
        pose: Tensor<D1>,
    ) -> Tensor<D1> {
        let d = (d_obs * mask.clone()).div_scalar(SCALE_M).unsqueeze_dim::<D1>(D);
        let m = mask.unsqueeze_dim::<D1>(D);
        let features = Tensor::cat(vec![d, m, pose], D);
        self.phi_out.forward(relu(self.phi_in.forward(features)))
    }

    /// One GRU step: new state from the input projection `gx` [.., 3H] and the state [.., H].
    fn gru_step(&self, gx: Tensor<2>, state: Tensor<2>) -> Tensor<2> {
        let h = self.hidden;
        let gs = self.gru_state.forward(state.clone());
        let z = sigmoid(gx.clone().narrow(1, 0, h) + gs.clone().narrow(1, 0, h));
        let r = sigmoid(gx.clone().narrow(1, h, h) + gs.clone().narrow(1, h, h));
        let n = tanh(gx.narrow(1, 2 * h, h) + r * gs.narrow(1, 2 * h, h));
        (z.clone().neg().add_scalar(1.0)) * n + z * state
    }

    /// Context [.., 1, H] from predicted latents [.., N, H] and the mask [.., N].
    fn context<const D: usize, const D1: usize>(&self, h_pred: Tensor<D1>, mask: Tensor<D>) -> Tensor<D1> {
        let m = mask.unsqueeze_dim::<D1>(D);
        let sum = (h_pred * m.clone()).sum_dim(D - 1);
        let count = m.sum_dim(D - 1).add_scalar(CONTEXT_EPS);
        relu(self.rho.forward(sum / count))
    }

    /// Gated ranges from the decoder inputs.
    fn decode<const D: usize, const D1: usize>(
        &self,
        inputs: Tensor<D1>,
        d_obs: Tensor<D>,
        mask: Tensor<D>,
    ) -> Tensor<D> {
        let delta = self.dec_out.forward(relu(self.dec_in.forward(inputs))).squeeze_dim::<D>(D);
        softplus(d_obs + delta, 1.0) * mask
    }

    /// The whole network over a batch: pose [B,T,2], ranges and mask [B,T,N].
    pub fn forward(&self, pose: Tensor<3>, d_obs: Tensor<3>, mask: Tensor<3>) -> Outputs {
        let [b, t, n] = d_obs.dims();
        let h = self.hidden;
        let pose_n = pose.div_scalar(SCALE_M).unsqueeze_dim::<4>(2).repeat_dim(2, n);
        let h_local = self.encode::<3, 4>(d_obs.clone(), mask.clone(), pose_n.clone());
        // All steps' input projections in one matmul; streams as rows [B*N, T, 3H].
        let gx = self.gru_input.forward(h_local.clone()).permute([0, 2, 1, 3]).reshape([b * n, t, 3 * h]);
        let mut state = Tensor::<2>::zeros([b * n, h], &gx.device());
        let mut predicted = Vec::with_capacity(t);
        for step in 0..t {
            predicted.push(state.clone());
            let x = gx.clone().narrow(1, step, 1).reshape([b * n, 3 * h]);
            state = self.gru_step(x, state);
        }
        let h_pred = Tensor::stack::<3>(predicted, 1).reshape([b, n, t, h]).permute([0, 2, 1, 3]);
        let c = self.context::<3, 4>(h_pred.clone(), mask.clone()).repeat_dim(2, n);
        let mut parts = vec![h_pred.clone(), c, pose_n];
        if self.same_step_feature {
            parts.push(h_local.clone());
        }
        let d_hat = self.decode::<3, 4>(Tensor::cat(parts, 3), d_obs, mask);
        Outputs { d_hat, h_pred, h_local }
    }

    /// A fresh streaming state for `slots` slots.
    pub fn stream_state(&self, slots: usize, device: &Device) -> StreamState {
        StreamState { state: Tensor::zeros([slots, self.hidden], device) }
    }

    /// Forget one slot's history (its anchor left or a new one took the slot).
    pub fn reset_slot(&self, state: &mut StreamState, slot: usize) {
        let device = state.state.device();
        let [slots, h] = state.state.dims();
        let keep: Vec<f32> =
            (0..slots).flat_map(|s| std::iter::repeat_n(if s == slot { 0.0 } else { 1.0 }, h)).collect();
        let keep = Tensor::<2>::from_data(burn::tensor::TensorData::new(keep, [slots, h]), &device);
        state.state = state.state.clone() * keep;
    }

    /// One bin: pose [2], ranges and mask [N]; returns the denoised ranges [N]
    /// and advances the state. Equals the batch pass step by step.
    pub fn step(&self, state: &mut StreamState, pose: Tensor<1>, d_obs: Tensor<1>, mask: Tensor<1>) -> Tensor<1> {
        let [n] = d_obs.dims();
        let pose_n = pose.div_scalar(SCALE_M).unsqueeze_dim::<2>(0).repeat_dim(0, n);
        let h_local = self.encode::<1, 2>(d_obs.clone(), mask.clone(), pose_n.clone());
        let h_pred = state.state.clone();
        let c = self.context::<1, 2>(h_pred.clone(), mask.clone()).repeat_dim(0, n);
        let mut parts = vec![h_pred, c, pose_n];
        if self.same_step_feature {
            parts.push(h_local.clone());
        }
        let out = self.decode::<1, 2>(Tensor::cat(parts, 1), d_obs, mask);
        state.state = self.gru_step(self.gru_input.forward(h_local), state.state.clone());
        out
    }
}
