//! The streaming form on plain `f32` arrays: one bin at a time, per-slot GRU
//! state, no allocation per step after [`StreamNet::state`].
//!
//! The same arithmetic as the batch pass ([`super::ProposedNet::forward`]),
//! so a stream equals the batch pass to rounding (tested to 1e-5). The
//! weights are copied out of burn once; the small matrix products of a step
//! (12 slots by H by 3H) are plain loops that the compiler vectorises, built
//! also for AVX2+FMA and chosen at run time (`multiversion`).

use super::{CONTEXT_EPS, ProposedNet, SCALE_M};

/// One linear layer, `out = x W + b`, W row-major `[inputs, outputs]`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Layer {
    pub inputs: usize,
    pub outputs: usize,
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
}

impl Layer {
    /// `out[rows, outputs] = x[rows, inputs] W + b`.
    fn apply(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        let out = &mut out[..rows * self.outputs];
        match &self.bias {
            Some(b) => out.chunks_exact_mut(self.outputs).for_each(|row| row.copy_from_slice(b)),
            None => out.fill(0.0),
        }
        accumulate(&x[..rows * self.inputs], &self.weight, self.inputs, self.outputs, out);
    }
}

/// Output rows and columns of one register block of [`accumulate`].
const BLOCK_ROWS: usize = 4;
const BLOCK_COLS: usize = 16;

/// `out[r, :] += sum_i x[r, i] W[i, :]`, in blocks of 4 rows by 16 columns
/// whose sums stay in registers while the inputs stream past; the edges of
/// other shapes take the plain loop.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma", "aarch64+neon"))]
fn accumulate(x: &[f32], weight: &[f32], inputs: usize, outputs: usize, out: &mut [f32]) {
    let rows = out.len() / outputs.max(1);
    let full_rows = rows - rows % BLOCK_ROWS;
    let full_cols = outputs - outputs % BLOCK_COLS;
    // Column strips outside, row blocks inside: a strip of W (inputs x 16)
    // stays in cache for every row block, so W comes from memory once per step.
    for j0 in (0..full_cols).step_by(BLOCK_COLS) {
        for r0 in (0..full_rows).step_by(BLOCK_ROWS) {
            let mut acc = [[0.0f32; BLOCK_COLS]; BLOCK_ROWS];
            for (i, row) in weight.chunks_exact(outputs).enumerate().take(inputs) {
                let w = &row[j0..j0 + BLOCK_COLS];
                for (r, a) in acc.iter_mut().enumerate() {
                    let xi = x[(r0 + r) * inputs + i];
                    for c in 0..BLOCK_COLS {
                        a[c] = xi.mul_add(w[c], a[c]);
                    }
                }
            }
            for (r, a) in acc.iter().enumerate() {
                let o = &mut out[(r0 + r) * outputs + j0..(r0 + r) * outputs + j0 + BLOCK_COLS];
                for c in 0..BLOCK_COLS {
                    o[c] += a[c];
                }
            }
        }
    }
    // Edges: the last rows (all columns), and the last columns of the blocked rows.
    for r in 0..rows {
        let first_col = if r < full_rows { full_cols } else { 0 };
        if first_col == outputs {
            continue;
        }
        let o = &mut out[r * outputs + first_col..(r + 1) * outputs];
        for (i, row) in weight.chunks_exact(outputs).enumerate().take(inputs) {
            let xi = x[r * inputs + i];
            for (o, w) in o.iter_mut().zip(&row[first_col..]) {
                *o = xi.mul_add(*w, *o);
            }
        }
    }
}

/// The trained network's weights for streaming inference (`Send + Sync`).
#[derive(Debug, Clone, PartialEq)]
pub struct StreamNet {
    hidden: usize,
    same_step_feature: bool,
    phi_in: Layer,
    phi_out: Layer,
    gru_input: Layer,
    gru_state: Layer,
    rho: Layer,
    dec_in: Layer,
    dec_out: Layer,
}

/// Per-slot GRU state and the preallocated work space of one stream.
#[derive(Debug, Clone)]
pub struct StreamState {
    slots: usize,
    /// [N,H]
    state: Vec<f32>,
    features: Vec<f32>,
    hidden_a: Vec<f32>,
    local: Vec<f32>,
    gx: Vec<f32>,
    gs: Vec<f32>,
    pooled: Vec<f32>,
    context: Vec<f32>,
    dec_x: Vec<f32>,
    dec_h: Vec<f32>,
    delta: Vec<f32>,
}

impl StreamState {
    /// Slot `slot`'s state vector (for inspection and tests).
    pub fn slot(&self, slot: usize) -> &[f32] {
        let hidden = self.state.len() / self.slots.max(1);
        self.state.get(slot * hidden..(slot + 1) * hidden).unwrap_or(&[])
    }

    /// Slots of this stream.
    pub fn slots(&self) -> usize {
        self.slots
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `tanh x = 1 - 2 / (e^(2x) + 1)`: one exponential (cheaper than libm's
/// tanhf), exact at both saturations.
fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
}

/// `ln(1 + e^x)` without overflow.
fn softplus(x: f32) -> f32 {
    if x > 20.0 { x } else { x.exp().ln_1p() }
}

impl StreamNet {
    /// Copy a trained network's weights.
    pub fn from_net(net: &ProposedNet) -> Self {
        let mut layers = net.export().into_iter();
        let mut next = || layers.next().unwrap_or(Layer { inputs: 0, outputs: 0, weight: Vec::new(), bias: None });
        let phi_in = next();
        Self {
            hidden: phi_in.outputs,
            same_step_feature: net.same_step_feature(),
            phi_in,
            phi_out: next(),
            gru_input: next(),
            gru_state: next(),
            rho: next(),
            dec_in: next(),
            dec_out: next(),
        }
    }

    /// Hidden width H.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// A fresh stream of `slots` slots (all state zero).
    pub fn state(&self, slots: usize) -> StreamState {
        let (h, d) = (self.hidden, self.dec_in.inputs);
        StreamState {
            slots,
            state: vec![0.0; slots * h],
            features: vec![0.0; slots * 4],
            hidden_a: vec![0.0; slots * h],
            local: vec![0.0; slots * h],
            gx: vec![0.0; slots * 3 * h],
            gs: vec![0.0; slots * 3 * h],
            pooled: vec![0.0; h],
            context: vec![0.0; h],
            dec_x: vec![0.0; slots * d],
            dec_h: vec![0.0; slots * self.dec_in.outputs],
            delta: vec![0.0; slots],
        }
    }

    /// Forget one slot's history (its anchor left, or a new one took the slot).
    pub fn reset_slot(&self, st: &mut StreamState, slot: usize) {
        let h = self.hidden;
        if let Some(s) = st.state.get_mut(slot * h..(slot + 1) * h) {
            s.fill(0.0);
        }
    }

    /// One bin: `pose` in metres, `d_obs` and `mask` (0 or 1) per slot; writes
    /// the denoised range per slot into `out` (0 where masked) and advances
    /// the state. Slices longer than the stream's slots are cut to it.
    pub fn step(&self, st: &mut StreamState, pose: [f32; 2], d_obs: &[f32], mask: &[f32], out: &mut [f32]) {
        let n = st.slots.min(d_obs.len()).min(mask.len()).min(out.len());
        let h = self.hidden;
        let (px, py) = (pose[0] / SCALE_M, pose[1] / SCALE_M);
        for s in 0..n {
            let m = mask[s];
            st.features[s * 4..s * 4 + 4].copy_from_slice(&[d_obs[s] * m / SCALE_M, m, px, py]);
        }
        // h = phi(features)
        self.phi_in.apply(&st.features, n, &mut st.hidden_a);
        st.hidden_a[..n * h].iter_mut().for_each(|v| *v = v.max(0.0));
        self.phi_out.apply(&st.hidden_a, n, &mut st.local);
        // c = relu(rho(masked mean of the predicted latents)), from the state before this step.
        st.pooled.fill(0.0);
        let mut count = 0.0f32;
        for (&m, row) in mask[..n].iter().zip(st.state.chunks_exact(h)) {
            count += m;
            for (p, v) in st.pooled.iter_mut().zip(row) {
                *p += v * m;
            }
        }
        let denominator = count + CONTEXT_EPS;
        st.pooled.iter_mut().for_each(|p| *p /= denominator);
        self.rho.apply(&st.pooled, 1, &mut st.context);
        st.context.iter_mut().for_each(|v| *v = v.max(0.0));
        // Decoder rows [hh, c, p (, h)].
        let d = self.dec_in.inputs;
        for s in 0..n {
            let row = &mut st.dec_x[s * d..(s + 1) * d];
            row[..h].copy_from_slice(&st.state[s * h..(s + 1) * h]);
            row[h..2 * h].copy_from_slice(&st.context);
            row[2 * h] = px;
            row[2 * h + 1] = py;
            if self.same_step_feature {
                row[2 * h + 2..3 * h + 2].copy_from_slice(&st.local[s * h..(s + 1) * h]);
            }
        }
        self.dec_in.apply(&st.dec_x, n, &mut st.dec_h);
        st.dec_h[..n * self.dec_in.outputs].iter_mut().for_each(|v| *v = v.max(0.0));
        self.dec_out.apply(&st.dec_h, n, &mut st.delta);
        for s in 0..n {
            out[s] = if mask[s] > 0.0 { softplus(d_obs[s] + st.delta[s]) * mask[s] } else { 0.0 };
        }
        // The GRU consumes this step's local feature.
        self.gru_input.apply(&st.local, n, &mut st.gx);
        self.gru_state.apply(&st.state, n, &mut st.gs);
        for s in 0..n {
            let (gx, gs) = (&st.gx[s * 3 * h..(s + 1) * 3 * h], &st.gs[s * 3 * h..(s + 1) * 3 * h]);
            let state = &mut st.state[s * h..(s + 1) * h];
            for j in 0..h {
                let z = sigmoid(gx[j] + gs[j]);
                let r = sigmoid(gx[h + j] + gs[h + j]);
                let cand = tanh(gx[2 * h + j] + r * gs[2 * h + j]);
                state[j] = cand + z * (state[j] - cand);
            }
        }
    }
}
