//! The streaming form on plain `f32` arrays: one bin at a time, per-slot GRU
//! state, no allocation per step after [`StreamNet::state`].
//!
//! The same arithmetic as training's batch pass (`training::nets::ProposedNet`),
//! so a stream equals the batch pass to rounding (tested there to 1e-5). The
//! weights ([`ProposedWeights`]) are packed once into column panels; the
//! small matrix products of a step (12 slots by H by 3H) are register-blocked
//! plain loops that the compiler vectorises, built also for AVX-512 and
//! AVX2+FMA and chosen at run time (`multiversion`). The decoder's first
//! layer is split: its inputs every slot shares (context, pose) go through
//! once per step, not once per slot.

use super::{CONTEXT_EPS, ProposedConfig, ProposedWeights, SCALE_M, range_step};

/// One linear layer, `out = x W + b`, W row-major `[inputs, outputs]` (the
/// layout of burn's `Linear` and of the weight file).
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Inputs.
    pub inputs: usize,
    /// Outputs.
    pub outputs: usize,
    /// `[inputs, outputs]`, row-major.
    pub weight: Vec<f32>,
    /// `[outputs]`, where the layer has a bias.
    pub bias: Option<Vec<f32>>,
}

/// Columns of one packed panel: two 16-lane (or four 8-lane) vectors.
const PANEL: usize = 32;
/// Rows of one register block: 6 rows by 32 columns of sums (12 AVX-512
/// registers) hide the fused multiply-add latency.
const BLOCK_ROWS: usize = 6;

/// A linear layer packed for [`accumulate`]: W cut into panels of
/// [`PANEL`] columns, each stored contiguously `[inputs, PANEL]` (the last
/// panel padded with zeros), so a step streams every weight once, in order.
#[derive(Debug, Clone, PartialEq)]
struct Packed {
    inputs: usize,
    outputs: usize,
    panels: Vec<f32>,
    bias: Vec<f32>,
}

impl Packed {
    /// Pack the input rows `rows` of `layer`, in the order given.
    fn new(layer: &Layer, rows: impl IntoIterator<Item = usize> + Clone) -> Self {
        let outputs = layer.outputs;
        let inputs = rows.clone().into_iter().count();
        let mut panels = Vec::with_capacity(outputs.div_ceil(PANEL) * inputs * PANEL);
        for j0 in (0..outputs).step_by(PANEL) {
            let width = PANEL.min(outputs - j0);
            for i in rows.clone() {
                let row = &layer.weight[i * outputs..(i + 1) * outputs];
                panels.extend_from_slice(&row[j0..j0 + width]);
                panels.extend(std::iter::repeat_n(0.0, PANEL - width));
            }
        }
        let bias = layer.bias.clone().unwrap_or_else(|| vec![0.0; outputs]);
        Self { inputs, outputs, panels, bias }
    }

    /// The whole layer.
    fn all(layer: &Layer) -> Self {
        Self::new(layer, 0..layer.inputs)
    }

    /// `out[rows, outputs] = x[rows, inputs] W + b`; `scratch` holds at
    /// least `rows * inputs` values.
    fn apply(&self, x: &[f32], rows: usize, scratch: &mut [f32], out: &mut [f32]) {
        self.apply_from(&self.bias, x, rows, scratch, out);
    }

    /// `out[rows, outputs] = x[rows, inputs] W + base`, `base` one row added to every row.
    fn apply_from(&self, base: &[f32], x: &[f32], rows: usize, scratch: &mut [f32], out: &mut [f32]) {
        let out = &mut out[..rows * self.outputs];
        out.chunks_exact_mut(self.outputs).for_each(|row| row.copy_from_slice(&base[..self.outputs]));
        let x = &x[..rows * self.inputs];
        let scratch = &mut scratch[..rows * self.inputs];
        accumulate(x, &self.panels, self.inputs, self.outputs, scratch, out);
    }
}

/// `out[r, :] += sum_i x[r, i] W[i, :]` over packed panels. The rows are cut
/// into blocks of up to [`BLOCK_ROWS`], each copied into `scratch` column by
/// column (`[inputs, rows of the block]`); then for each panel, each block's
/// sums stay in registers while the panel (in L1) streams past.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma", "aarch64+neon"))]
fn accumulate(x: &[f32], panels: &[f32], inputs: usize, outputs: usize, scratch: &mut [f32], out: &mut [f32]) {
    let rows = out.len() / outputs.max(1);
    if inputs == 0 {
        return;
    }
    for r0 in (0..rows).step_by(BLOCK_ROWS) {
        let r = BLOCK_ROWS.min(rows - r0);
        let block = &mut scratch[r0 * inputs..(r0 + r) * inputs];
        for (k, row) in x[r0 * inputs..(r0 + r) * inputs].chunks_exact(inputs).enumerate() {
            for (i, v) in row.iter().enumerate() {
                block[i * r + k] = *v;
            }
        }
    }
    for (p, panel) in panels.chunks_exact(inputs * PANEL).enumerate() {
        let j0 = p * PANEL;
        let width = PANEL.min(outputs - j0);
        for r0 in (0..rows).step_by(BLOCK_ROWS) {
            let r = BLOCK_ROWS.min(rows - r0);
            let xt = &scratch[r0 * inputs..(r0 + r) * inputs];
            let out = &mut out[r0 * outputs + j0..];
            match r {
                1 => block::<1>(xt, panel, outputs, width, out),
                2 => block::<2>(xt, panel, outputs, width, out),
                3 => block::<3>(xt, panel, outputs, width, out),
                4 => block::<4>(xt, panel, outputs, width, out),
                5 => block::<5>(xt, panel, outputs, width, out),
                _ => block::<BLOCK_ROWS>(xt, panel, outputs, width, out),
            }
        }
    }
}

/// One register block of [`accumulate`]: `R` rows of x, stored column by
/// column (`xt` is `[inputs, R]`), times one panel, added into the first
/// `width` columns of `R` rows of `out` (stride `outputs`). Inlined into
/// each of its target clones.
#[inline(always)]
fn block<const R: usize>(xt: &[f32], panel: &[f32], outputs: usize, width: usize, out: &mut [f32]) {
    let mut acc = [[0.0f32; PANEL]; R];
    let (xt, _) = xt.as_chunks::<R>();
    let (panel, _) = panel.as_chunks::<PANEL>();
    for (xc, w) in xt.iter().zip(panel) {
        for r in 0..R {
            for c in 0..PANEL {
                acc[r][c] = xc[r].mul_add(w[c], acc[r][c]);
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        for (o, a) in out[r * outputs..r * outputs + width].iter_mut().zip(a) {
            *o += a;
        }
    }
}

/// The trained network's weights for streaming inference (`Send + Sync`).
#[derive(Debug, Clone, PartialEq)]
pub struct StreamNet {
    hidden: usize,
    same_step_feature: bool,
    /// The encoder's fifth input is the range step.
    range_step: bool,
    /// The encoder's last input is the slot's calibrated flag.
    calibration_input: bool,
    phi_in: Packed,
    phi_out: Packed,
    gru_input: Packed,
    gru_state: Packed,
    rho: Packed,
    /// The decoder's first layer on what differs per slot: `[hh (, h)]`.
    dec_slot: Packed,
    /// The decoder's first layer on what every slot shares, `[c, p]`, with
    /// its bias: computed once per step, the base of every slot's row.
    dec_shared: Packed,
    dec_out: Packed,
}

/// Per-slot GRU state and the preallocated work space of one stream.
#[derive(Debug, Clone)]
pub struct StreamState {
    slots: usize,
    /// [N,H]
    state: Vec<f32>,
    /// Each slot's last observed range (for the range step), NaN before its first.
    last_range: Vec<f32>,
    /// Each slot's calibrated flag (1: its ranges were corrected by a range calibration).
    calibrated: Vec<f32>,
    features: Vec<f32>,
    hidden_a: Vec<f32>,
    local: Vec<f32>,
    gx: Vec<f32>,
    gs: Vec<f32>,
    pooled: Vec<f32>,
    /// `[c, p]`, then the decoder's shared row.
    shared_x: Vec<f32>,
    dec_base: Vec<f32>,
    dec_x: Vec<f32>,
    dec_h: Vec<f32>,
    /// The decoder's last layer per slot: the range correction (and the log-variance).
    delta: Vec<f32>,
    /// The last step's log-variance per slot (log m^2, 0 where masked);
    /// empty without the uncertainty output.
    log_var: Vec<f32>,
    /// The input rows of one layer, column by column, for [`accumulate`].
    scratch: Vec<f32>,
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

    /// The last step's log-variance of each slot's range (log m^2, 0 where
    /// masked), where the network has the uncertainty output.
    pub fn log_var(&self) -> Option<&[f32]> {
        (!self.log_var.is_empty()).then_some(&self.log_var[..])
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
    /// Pack the weights of a network of `config`.
    pub fn new(weights: &ProposedWeights, config: &ProposedConfig) -> Self {
        let [phi_in, phi_out, gru_input, gru_state, rho, dec_in, dec_out] = &weights.layers;
        let h = phi_in.outputs;
        // The decoder's inputs are [hh (H), c (H), p (2) (, h (H))].
        let same_step_feature = config.same_step_feature;
        let local_rows = if same_step_feature { 2 * h + 2..3 * h + 2 } else { 0..0 };
        // Both halves carry the bias; only the shared row's is used.
        let dec_shared = Packed::new(dec_in, h..2 * h + 2);
        Self {
            hidden: h,
            same_step_feature,
            range_step: config.range_step,
            calibration_input: config.calibration_input,
            phi_in: Packed::all(phi_in),
            phi_out: Packed::all(phi_out),
            gru_input: Packed::all(gru_input),
            gru_state: Packed::all(gru_state),
            rho: Packed::all(rho),
            dec_slot: Packed::new(dec_in, (0..h).chain(local_rows)),
            dec_shared,
            dec_out: Packed::all(dec_out),
        }
    }

    /// The most inputs of any layer.
    fn widest_input(&self) -> usize {
        [
            &self.phi_in,
            &self.phi_out,
            &self.gru_input,
            &self.gru_state,
            &self.rho,
            &self.dec_slot,
            &self.dec_shared,
            &self.dec_out,
        ]
        .iter()
        .map(|l| l.inputs)
        .max()
        .unwrap_or(0)
    }

    /// Hidden width H.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// A fresh stream of `slots` slots (all state zero).
    pub fn state(&self, slots: usize) -> StreamState {
        let (h, d) = (self.hidden, self.dec_slot.inputs);
        StreamState {
            slots,
            state: vec![0.0; slots * h],
            last_range: vec![f32::NAN; slots],
            calibrated: vec![0.0; slots],
            features: vec![0.0; slots * self.phi_in.inputs],
            hidden_a: vec![0.0; slots * h],
            local: vec![0.0; slots * h],
            gx: vec![0.0; slots * 3 * h],
            gs: vec![0.0; slots * 3 * h],
            pooled: vec![0.0; h],
            shared_x: vec![0.0; h + 2],
            dec_base: vec![0.0; self.dec_shared.outputs],
            dec_x: vec![0.0; slots * d],
            dec_h: vec![0.0; slots * self.dec_slot.outputs],
            delta: vec![0.0; slots * self.dec_out.outputs],
            log_var: vec![0.0; if self.dec_out.outputs > 1 { slots } else { 0 }],
            scratch: vec![0.0; slots.max(1) * self.widest_input()],
        }
    }

    /// Forget one slot's history (its anchor left, or a new one took the slot).
    pub fn reset_slot(&self, st: &mut StreamState, slot: usize) {
        let h = self.hidden;
        if let Some(s) = st.state.get_mut(slot * h..(slot + 1) * h) {
            s.fill(0.0);
        }
        if let Some(last) = st.last_range.get_mut(slot) {
            *last = f32::NAN;
        }
    }

    /// Say whether slot `slot`'s ranges were corrected by a range
    /// calibration (kept until changed; a network without the input ignores it).
    pub fn set_calibrated(&self, st: &mut StreamState, slot: usize, calibrated: bool) {
        if let Some(c) = st.calibrated.get_mut(slot) {
            *c = f32::from(u8::from(calibrated));
        }
    }

    /// One bin: `pose` in metres, `d_obs` and `mask` (0 or 1) per slot; writes
    /// the denoised range per slot into `out` (0 where masked) and advances
    /// the state. Slices longer than the stream's slots are cut to it.
    pub fn step(&self, st: &mut StreamState, pose: [f32; 2], d_obs: &[f32], mask: &[f32], out: &mut [f32]) {
        let n = st.slots.min(d_obs.len()).min(mask.len()).min(out.len());
        let h = self.hidden;
        let (px, py) = (pose[0] / SCALE_M, pose[1] / SCALE_M);
        let inputs = self.phi_in.inputs;
        for s in 0..n {
            let m = mask[s];
            let row = &mut st.features[s * inputs..(s + 1) * inputs];
            row[..4].copy_from_slice(&[d_obs[s] * m / SCALE_M, m, px, py]);
            // The encoder's fifth input, where it has one: the range step.
            if self.range_step {
                row[4] = 0.0;
                if m > 0.0 {
                    let last = st.last_range[s];
                    row[4] = range_step(d_obs[s], (!last.is_nan()).then_some(last));
                    st.last_range[s] = d_obs[s];
                }
            }
            // Then the calibrated flag, where it has one.
            if self.calibration_input {
                row[inputs - 1] = st.calibrated[s];
            }
        }
        // h = phi(features)
        self.phi_in.apply(&st.features, n, &mut st.scratch, &mut st.hidden_a);
        st.hidden_a[..n * h].iter_mut().for_each(|v| *v = v.max(0.0));
        self.phi_out.apply(&st.hidden_a, n, &mut st.scratch, &mut st.local);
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
        self.rho.apply(&st.pooled, 1, &mut st.scratch, &mut st.shared_x);
        st.shared_x[..h].iter_mut().for_each(|v| *v = v.max(0.0));
        st.shared_x[h] = px;
        st.shared_x[h + 1] = py;
        self.dec_shared.apply(&st.shared_x, 1, &mut st.scratch, &mut st.dec_base);
        // Decoder rows [hh (, h)] on top of the shared row.
        let d = self.dec_slot.inputs;
        for s in 0..n {
            let row = &mut st.dec_x[s * d..(s + 1) * d];
            row[..h].copy_from_slice(&st.state[s * h..(s + 1) * h]);
            if self.same_step_feature {
                row[h..2 * h].copy_from_slice(&st.local[s * h..(s + 1) * h]);
            }
        }
        self.dec_slot.apply_from(&st.dec_base, &st.dec_x, n, &mut st.scratch, &mut st.dec_h);
        st.dec_h[..n * self.dec_slot.outputs].iter_mut().for_each(|v| *v = v.max(0.0));
        self.dec_out.apply(&st.dec_h, n, &mut st.scratch, &mut st.delta);
        let o = self.dec_out.outputs;
        for s in 0..n {
            out[s] = if mask[s] > 0.0 { softplus(d_obs[s] + st.delta[s * o]) * mask[s] } else { 0.0 };
            if let Some(v) = st.log_var.get_mut(s) {
                *v = st.delta[s * o + 1] * mask[s];
            }
        }
        // The GRU consumes this step's local feature.
        self.gru_input.apply(&st.local, n, &mut st.scratch, &mut st.gx);
        self.gru_state.apply(&st.state, n, &mut st.scratch, &mut st.gs);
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

#[cfg(test)]
mod tests {
    use super::{Layer, Packed};

    /// `x W + b` by the definition, in f64.
    fn reference(layer: &Layer, x: &[f32], rows: usize) -> Vec<f64> {
        let (i_n, o_n) = (layer.inputs, layer.outputs);
        let mut out = vec![0.0f64; rows * o_n];
        for r in 0..rows {
            for o in 0..o_n {
                let b = layer.bias.as_ref().map_or(0.0, |b| f64::from(b[o]));
                out[r * o_n + o] =
                    b + (0..i_n).map(|i| f64::from(x[r * i_n + i]) * f64::from(layer.weight[i * o_n + o])).sum::<f64>();
            }
        }
        out
    }

    fn layer(inputs: usize, outputs: usize, bias: bool) -> Layer {
        let v = |k: usize| ((k * 2654435761) % 1000) as f32 / 500.0 - 1.0;
        Layer {
            inputs,
            outputs,
            weight: (0..inputs * outputs).map(v).collect(),
            bias: bias.then(|| (0..outputs).map(|k| v(k + 7)).collect()),
        }
    }

    #[test]
    fn the_packed_product_is_x_w_plus_b_for_every_edge_shape() {
        for (inputs, outputs) in [(1, 1), (4, 64), (5, 33), (17, 70), (64, 96), (256, 31)] {
            for rows in [1, 2, 5, 6, 7, 12, 13] {
                for bias in [false, true] {
                    let l = layer(inputs, outputs, bias);
                    let x: Vec<f32> = (0..rows * inputs).map(|k| (k % 13) as f32 / 6.0 - 1.0).collect();
                    let packed = Packed::all(&l);
                    let mut scratch = vec![0.0; rows * inputs];
                    // Guard values past the rows: they must stay untouched.
                    let mut out = vec![9.0f32; rows * outputs + 3];
                    packed.apply(&x, rows, &mut scratch, &mut out);
                    let want = reference(&l, &x, rows);
                    for (k, (o, w)) in out.iter().zip(&want).enumerate() {
                        let tol = 1e-5 * (inputs as f64).sqrt() * w.abs().max(1.0);
                        assert!((f64::from(*o) - w).abs() <= tol, "{inputs}x{outputs}, {rows} rows, [{k}]: {o} vs {w}");
                    }
                    assert_eq!(
                        &out[rows * outputs..],
                        &[9.0; 3],
                        "{inputs}x{outputs}, {rows} rows: wrote past the end"
                    );
                }
            }
        }
    }

    #[test]
    fn a_split_layer_adds_up_to_the_whole() {
        // Rows 0..3 per slot, rows 3..5 shared: (x_a W_a) + (x_b W_b + b) = [x_a, x_b] W + b.
        let l = layer(5, 40, true);
        let (slot, shared) = (Packed::new(&l, 0..3), Packed::new(&l, 3..5));
        let rows = 7;
        let xa: Vec<f32> = (0..rows * 3).map(|k| k as f32 / 10.0).collect();
        let xb = [0.3f32, -0.7];
        let (mut scratch, mut base, mut out) = (vec![0.0; rows * 5], vec![0.0; 40], vec![0.0; rows * 40]);
        shared.apply(&xb, 1, &mut scratch, &mut base);
        slot.apply_from(&base, &xa, rows, &mut scratch, &mut out);
        let whole: Vec<f32> = (0..rows).flat_map(|r| xa[r * 3..r * 3 + 3].iter().chain(&xb).copied()).collect();
        for (o, w) in out.iter().zip(reference(&l, &whole, rows)) {
            assert!((f64::from(*o) - w).abs() <= 1e-5 * w.abs().max(1.0), "{o} vs {w}");
        }
    }
}
