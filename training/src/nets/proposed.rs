//! The paper's network as a burn module: its batch forward pass, for
//! training and validation. Inference runs the packed streaming kernel on the
//! exported weights ([`denoisers::proposed::StreamNet`]).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::{relu, sigmoid, softplus, tanh};
use burn::tensor::{Device, Tensor, TensorData};
use ndarray::{Array2, Array3, ArrayView2, ArrayView3};

use denoisers::proposed::{CONTEXT_EPS, Layer, ProposedConfig, ProposedWeights, SCALE_M, range_step};

/// A batch of episodes as anchor streams, time-major. Only the (episode,
/// slot) pairs with at least one observed bin become rows: a never-observed
/// slot outputs 0 and adds nothing to any context, so leaving it out changes
/// no result and saves its GRU work (about a third of the slots).
#[derive(Debug, Clone)]
pub struct Streams {
    /// Episodes in the batch (B).
    pub episodes: usize,
    /// Steps (T).
    pub steps: usize,
    /// Slots per episode (N).
    pub slots: usize,
    /// (episode, slot) of every row.
    pub rows: Vec<(usize, usize)>,
    /// Encoder inputs `[d m / S, m, p / S (, range step) (, calibrated)]`, [T,R,4 to 6].
    features: Tensor<3>,
    /// Encoder inputs per row and step: 4, and one each for the range step and the calibrated flag.
    inputs: usize,
    /// Observed ranges [T,R], metres.
    d_obs: Tensor<2>,
    /// Mask [T,R].
    mask: Tensor<2>,
    /// Pose / S [T,R,2].
    pose: Tensor<3>,
    /// `member[t, b, r] = 1` where row r belongs to episode b, [T,B,R].
    member: Tensor<3>,
    /// Its transpose [T,R,B].
    spread: Tensor<3>,
}

impl Streams {
    /// Rows of pose [B,T,2], ranges and mask [B,T,N], with the range step
    /// feature where `with_range_step` (see [`denoisers::proposed::range_step`]) and the
    /// calibrated flag [B,N] where `calibrated` is given.
    pub fn new(
        pose: ArrayView3<f32>,
        d_obs: ArrayView3<f32>,
        mask: ArrayView3<f32>,
        with_range_step: bool,
        calibrated: Option<ArrayView2<f32>>,
        device: &Device,
    ) -> Self {
        let (b, t, n) = d_obs.dim();
        let rows: Vec<(usize, usize)> = (0..b)
            .flat_map(|e| (0..n).map(move |s| (e, s)))
            .filter(|&(e, s)| (0..t).any(|k| mask[[e, k, s]] > 0.0))
            .collect();
        let r = rows.len();
        let inputs = 4 + usize::from(with_range_step) + usize::from(calibrated.is_some());
        let (mut features, mut d, mut m, mut p) =
            (Vec::with_capacity(t * r * inputs), Vec::with_capacity(t * r), Vec::with_capacity(t * r), Vec::new());
        p.reserve(t * r * 2);
        // Each row's last observed range, for the range step.
        let mut previous: Vec<Option<f32>> = vec![None; r];
        for k in 0..t {
            for (&(e, s), previous) in rows.iter().zip(&mut previous) {
                let (obs, valid) = (d_obs[[e, k, s]], mask[[e, k, s]]);
                let (px, py) = (pose[[e, k, 0]] / SCALE_M, pose[[e, k, 1]] / SCALE_M);
                features.extend([obs * valid / SCALE_M, valid, px, py]);
                if with_range_step {
                    let observed = valid > 0.0;
                    features.push(if observed { range_step(obs, *previous) } else { 0.0 });
                    if observed {
                        *previous = Some(obs);
                    }
                }
                if let Some(c) = &calibrated {
                    features.push(c[[e, s]]);
                }
                d.push(obs);
                m.push(valid);
                p.extend([px, py]);
            }
        }
        let mut member = vec![0.0f32; t * b * r];
        let mut spread = vec![0.0f32; t * r * b];
        for k in 0..t {
            for (i, &(e, _)) in rows.iter().enumerate() {
                member[(k * b + e) * r + i] = 1.0;
                spread[(k * r + i) * b + e] = 1.0;
            }
        }
        Self {
            episodes: b,
            steps: t,
            slots: n,
            features: tensor(features, [t, r, inputs], device),
            inputs,
            d_obs: tensor(d, [t, r], device),
            mask: tensor(m, [t, r], device),
            pose: tensor(p, [t, r, 2], device),
            member: tensor(member, [t, b, r], device),
            spread: tensor(spread, [t, r, b], device),
            rows,
        }
    }

    /// Values [B,T,N] (targets, weights) as rows [T,R].
    pub fn gather(&self, values: ArrayView3<f32>) -> Tensor<2> {
        let (t, r) = (self.steps, self.rows.len());
        let v: Vec<f32> = (0..t).flat_map(|k| self.rows.iter().map(move |&(e, s)| values[[e, k, s]])).collect();
        tensor(v, [t, r], &self.d_obs.device())
    }

    /// Mask [T,R].
    pub fn mask(&self) -> Tensor<2> {
        self.mask.clone()
    }

    /// Row values [T*R] back to [B,T,N], 0 in the slots without a row.
    pub fn scatter(&self, values: &[f32]) -> Array3<f32> {
        let mut out = Array3::zeros((self.episodes, self.steps, self.slots));
        let r = self.rows.len();
        for k in 0..self.steps {
            for (i, &(e, s)) in self.rows.iter().enumerate() {
                out[[e, k, s]] = values.get(k * r + i).copied().unwrap_or(0.0);
            }
        }
        out
    }
}

fn tensor<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// The network; its layers are those of [`denoisers::proposed::LAYER_NAMES`], by the same names.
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
    range_step: bool,
    uncertainty: bool,
    calibration_input: bool,
}

/// What the batch forward pass returns.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// Denoised ranges [T,R], metres, 0 where masked.
    pub d_hat: Tensor<2>,
    /// Predicted latents hh_t [T,R,H] (made from steps before t).
    pub h_pred: Tensor<3>,
    /// Local features h_t [T,R,H], the prediction targets.
    pub h_local: Tensor<3>,
    /// Log-variance of each denoised range [T,R] (log m^2, 0 where masked),
    /// where the network has the uncertainty output.
    pub log_var: Option<Tensor<2>>,
}

impl ProposedNet {
    /// A network of `config` holding `weights`, on `device`.
    pub fn from_weights(weights: &ProposedWeights, config: &ProposedConfig, device: &Device) -> Self {
        let [phi_in, phi_out, gru_input, gru_state, rho, dec_in, dec_out] = weights.layers.each_ref().map(|l| Linear {
            weight: Param::from_tensor(tensor(l.weight.clone(), [l.inputs, l.outputs], device)),
            bias: l.bias.as_ref().map(|b| Param::from_tensor(tensor(b.clone(), [l.outputs], device))),
        });
        Self {
            phi_in,
            phi_out,
            gru_input,
            gru_state,
            rho,
            dec_in,
            dec_out,
            hidden: config.hidden,
            same_step_feature: config.same_step_feature,
            range_step: config.range_step,
            uncertainty: config.uncertainty,
            calibration_input: config.calibration_input,
        }
    }

    /// A network whose weights are drawn from `seed` ([`ProposedWeights::seeded`]):
    /// the same bytes on every run, whatever other threads do with the
    /// device's global generator.
    pub fn seeded(config: &ProposedConfig, device: &Device, seed: u64) -> Self {
        Self::from_weights(&ProposedWeights::seeded(config, seed), config, device)
    }

    /// The weights as plain arrays, layer by layer ([`denoisers::proposed::LAYER_NAMES`]): what
    /// the model directory and the streaming kernel hold.
    pub fn export(&self) -> ProposedWeights {
        let layers = self.layers().map(|l| {
            let [i, o] = l.weight.val().dims();
            let w = l.weight.val().into_data().try_to_vec::<f32>().unwrap_or_default();
            let b = l.bias.as_ref().map(|b| b.val().into_data().try_to_vec::<f32>().unwrap_or_default());
            Layer { inputs: i, outputs: o, weight: w, bias: b }
        });
        ProposedWeights { layers }
    }

    /// Every layer, input side first.
    fn layers(&self) -> [&Linear; 7] {
        [&self.phi_in, &self.phi_out, &self.gru_input, &self.gru_state, &self.rho, &self.dec_in, &self.dec_out]
    }

    /// Whether the decoder sees the same-step local feature.
    pub fn same_step_feature(&self) -> bool {
        self.same_step_feature
    }

    /// Every parameter's id with its rank (weights 2, biases 1).
    pub fn param_ids(&self) -> Vec<(burn::module::ParamId, usize)> {
        self.layers()
            .into_iter()
            .flat_map(|l| std::iter::once((l.weight.id, 2)).chain(l.bias.as_ref().map(|b| (b.id, 1))))
            .collect()
    }

    /// Whether the decoder also outputs each range's log-variance.
    pub fn uncertainty(&self) -> bool {
        self.uncertainty
    }

    /// Whether the encoder sees the range step.
    pub fn range_step(&self) -> bool {
        self.range_step
    }

    /// Whether the encoder sees each slot's calibrated flag.
    pub fn calibration_input(&self) -> bool {
        self.calibration_input
    }

    /// The calibrated flags [B,N] the encoder sees: `calibrated` (all 0,
    /// as measured, where not given) if it has the input, else none.
    pub fn calibrated_input(
        &self,
        calibrated: Option<ArrayView2<f32>>,
        episodes: usize,
        slots: usize,
    ) -> Option<Array2<f32>> {
        self.calibration_input.then(|| calibrated.map_or_else(|| Array2::zeros((episodes, slots)), |c| c.to_owned()))
    }

    /// Local features h = phi([d m / S, m, p / S (, step)]) from prepared features [.., 4 or 5].
    fn encode<const D: usize>(&self, features: Tensor<D>) -> Tensor<D> {
        self.phi_out.forward(relu(self.phi_in.forward(features)))
    }

    /// One GRU step: new state from the input projection `gx` [.., 3H]
    /// (gates z|r|n, with every gate's bias) and the state [.., H]:
    /// `z, r = sigmoid(gx + W h)`, `n = tanh(gx_n + r W_n h)`,
    /// `h' = (1 - z) n + z h`, written as `n + z (h - n)` (fewer tensor ops).
    fn gru_step(&self, gx: Tensor<2>, state: Tensor<2>) -> Tensor<2> {
        let h = self.hidden;
        let gs = self.gru_state.forward(state.clone());
        let zr = sigmoid(gx.clone().narrow(1, 0, 2 * h) + gs.clone().narrow(1, 0, 2 * h));
        let (z, r) = (zr.clone().narrow(1, 0, h), zr.narrow(1, h, h));
        let n = tanh(gx.narrow(1, 2 * h, h) + r * gs.narrow(1, 2 * h, h));
        n.clone() + z * (state - n)
    }

    /// Context [T,R,H] of every row from the predicted latents [T,R,H]: the
    /// masked mean over the rows of the same episode, through rho.
    fn context(&self, h_pred: Tensor<3>, s: &Streams) -> Tensor<3> {
        let m = s.mask.clone().unsqueeze_dim::<3>(2);
        let sum = s.member.clone().matmul(h_pred * m.clone());
        let count = s.member.clone().matmul(m).add_scalar(CONTEXT_EPS);
        s.spread.clone().matmul(relu(self.rho.forward(sum / count)))
    }

    /// Gated ranges from the decoder inputs, and their gated log-variances
    /// where the network has that output.
    fn decode<const D: usize, const D1: usize>(
        &self,
        inputs: Tensor<D1>,
        d_obs: Tensor<D>,
        mask: Tensor<D>,
    ) -> (Tensor<D>, Option<Tensor<D>>) {
        let out = self.dec_out.forward(relu(self.dec_in.forward(inputs)));
        let delta = out.clone().narrow(D, 0, 1).squeeze_dim::<D>(D);
        let log_var = self.uncertainty.then(|| out.narrow(D, 1, 1).squeeze_dim::<D>(D) * mask.clone());
        (softplus(d_obs + delta, 1.0) * mask, log_var)
    }

    /// The whole network over a batch of anchor streams (time-major rows, see
    /// [`Streams`]). The encoder and the GRU input projection run step by step
    /// on the untracked inputs: one matmul over all steps would then be sliced
    /// per step, and each slice's backward allocates and zero-fills a tensor of
    /// the full length (measured by `bench-train`: 5x slower at T = 250).
    pub fn forward(&self, s: &Streams) -> Outputs {
        let (t, r, h) = (s.steps, s.rows.len(), self.hidden);
        let device = s.d_obs.device();
        let mut state = Tensor::<2>::zeros([r, h], &device);
        let mut predicted = Vec::with_capacity(t);
        let mut local = Vec::with_capacity(t);
        for step in 0..t {
            let h_t = self.encode(s.features.clone().narrow(0, step, 1).reshape([r, s.inputs]));
            predicted.push(state.clone());
            state = self.gru_step(self.gru_input.forward(h_t.clone()), state);
            local.push(h_t);
        }
        let h_local = Tensor::stack::<3>(local, 0);
        let h_pred = Tensor::stack::<3>(predicted, 0);
        let c = self.context(h_pred.clone(), s);
        let mut parts = vec![h_pred.clone(), c, s.pose.clone()];
        if self.same_step_feature {
            parts.push(h_local.clone());
        }
        let (d_hat, log_var) = self.decode::<2, 3>(Tensor::cat(parts, 2), s.d_obs.clone(), s.mask.clone());
        Outputs { d_hat, h_pred, h_local, log_var }
    }

    /// The forecast pretext's ranges [T-k,R] for steps k.. (see
    /// [`denoisers::proposed::Pretext::Forecast`], `k = horizon`, at least 1):
    /// at step t the decoder sees the latent that has consumed the steps up
    /// to t-k, its set context, and the pose at t, and is residual on
    /// `d_base[t]` (the row's last range observed at or before t-k); the
    /// same-step feature, if any, is zeroed. 0 where `mask` [T,R] is.
    pub fn forecast(
        &self,
        out: &Outputs,
        s: &Streams,
        d_base: Tensor<2>,
        mask: Tensor<2>,
        horizon: usize,
    ) -> Tensor<2> {
        let [t, _, _] = out.h_pred.dims();
        let k = horizon.clamp(1, t.saturating_sub(1).max(1));
        let n = t - k;
        // h_pred[j] has consumed the steps before j: j = t-k+1 has consumed t-k.
        let latent = out.h_pred.clone().narrow(0, 1, n);
        let c = self.context(out.h_pred.clone(), s).narrow(0, 1, n);
        let mut parts = vec![latent.clone(), c, s.pose.clone().narrow(0, k, n)];
        if self.same_step_feature {
            parts.push(latent.zeros_like());
        }
        self.decode::<2, 3>(Tensor::cat(parts, 2), d_base.narrow(0, k, n), mask.narrow(0, k, n)).0
    }

    /// Denoised ranges [B,T,N] of a batch: pose [B,T,2], ranges and mask
    /// [B,T,N], and each slot's calibrated flag [B,N] (`None`: as measured);
    /// with each range's log-variance [B,T,N] (log m^2, 0 where masked)
    /// where the network has the uncertainty output.
    pub fn denoise(
        &self,
        pose: ArrayView3<f32>,
        d_obs: ArrayView3<f32>,
        mask: ArrayView3<f32>,
        calibrated: Option<ArrayView2<f32>>,
        device: &Device,
    ) -> (Array3<f32>, Option<Array3<f32>>) {
        let (b, _, n) = d_obs.dim();
        let calibrated = self.calibrated_input(calibrated, b, n);
        let streams = Streams::new(pose, d_obs, mask, self.range_step, calibrated.as_ref().map(|c| c.view()), device);
        if streams.rows.is_empty() {
            return (Array3::zeros(d_obs.dim()), self.uncertainty.then(|| Array3::zeros(d_obs.dim())));
        }
        let out = self.forward(&streams);
        let scatter = |t: Tensor<2>| streams.scatter(&t.into_data().try_to_vec::<f32>().unwrap_or_default());
        (scatter(out.d_hat), out.log_var.map(scatter))
    }
}
