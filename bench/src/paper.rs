//! The paper's own figures (section 5), to print beside ours.

/// One method's figures in the paper, where it reports them.
#[derive(Debug, Clone, Copy, Default)]
pub struct PaperRow {
    /// MSE LOS, NLOS, overall (m^2).
    pub mse: Option<[f64; 3]>,
    /// Tail p95, p99, burst max mean, burst max p95 (m), recovery p95 (steps).
    pub tail_burst: Option<[f64; 5]>,
    /// MSE at dropout 0.0, 0.1, 0.3, 0.5 and the permutation mean.
    pub stress: Option<[f64; 5]>,
    /// Episode-weighted MSE and its 95 % interval.
    pub bootstrap: Option<[f64; 3]>,
    /// Anchor Error_w (m), IoU, IoU std over permutations.
    pub downstream: Option<[f64; 3]>,
}

/// The paper's figures for `method` in `regime` (`challenging` or `clean`).
pub fn row(regime: &str, method: &str) -> PaperRow {
    match (regime, method) {
        ("challenging", "kalman") => PaperRow {
            mse: Some([1.6736, 4.7976, 4.1165]),
            tail_burst: Some([4.140, 5.695, 3.576, 6.847, 20.0]),
            stress: Some([4.128, 4.117, 4.143, 4.182, 4.128]),
            bootstrap: Some([4.173, 4.039, 4.306]),
            downstream: Some([33.16, 0.264, 0.0]),
        },
        ("challenging", "mlp") => PaperRow {
            mse: Some([1.3002, 3.4651, 2.9931]),
            tail_burst: Some([3.453, 5.339, 3.075, 6.114, 10.0]),
            stress: Some([3.002, 34.942, 96.539, 193.575, 149.909]),
            bootstrap: Some([3.133, 2.957, 3.304]),
            downstream: Some([32.07, 0.221, 0.007]),
        },
        ("challenging", "posemlp") => PaperRow {
            mse: Some([0.7834, 2.6400, 2.2352]),
            tail_burst: Some([2.893, 5.095, 2.229, 5.366, 6.0]),
            stress: Some([2.242, 32.633, 127.643, 299.089, 189.840]),
            bootstrap: Some([2.471, 2.218, 2.745]),
            downstream: Some([27.83, 0.218, 0.006]),
        },
        ("challenging", "posekalman") => PaperRow {
            mse: Some([0.5636, 2.0814, 1.7505]),
            tail_burst: Some([2.480, 3.205, 1.288, 3.185, 41.0]),
            stress: Some([1.743, 1.742, 1.723, 1.797, 1.743]),
            bootstrap: Some([1.760, 1.650, 1.867]),
            downstream: Some([35.05, 0.268, 0.0]),
        },
        ("challenging", "proposed") => PaperRow {
            mse: Some([0.5285, 0.7075, 0.6686]),
            tail_burst: Some([1.644, 2.302, 1.152, 2.574, 17.0]),
            stress: Some([0.669, 0.664, 0.687, 0.705, 0.669]),
            bootstrap: Some([0.665, 0.627, 0.702]),
            downstream: Some([29.25, 0.313, 0.001]),
        },
        ("clean", "kalman") => PaperRow {
            mse: Some([0.0360, 0.0340, 0.0353]),
            bootstrap: Some([0.0349, 0.0336, 0.0362]),
            ..PaperRow::default()
        },
        ("clean", "mlp") => PaperRow {
            mse: Some([0.2493, 0.3207, 0.2755]),
            bootstrap: Some([0.276, 0.260, 0.292]),
            ..PaperRow::default()
        },
        ("clean", "posemlp") => PaperRow {
            mse: Some([0.0653, 0.1416, 0.0933]),
            bootstrap: Some([0.0916, 0.0845, 0.0989]),
            ..PaperRow::default()
        },
        ("clean", "posekalman") => PaperRow {
            mse: Some([0.0313, 0.5179, 0.2097]),
            bootstrap: Some([0.191, 0.152, 0.230]),
            ..PaperRow::default()
        },
        ("clean", "proposed") => PaperRow {
            mse: Some([0.1042, 0.1247, 0.1117]),
            bootstrap: Some([0.111, 0.107, 0.115]),
            ..PaperRow::default()
        },
        _ => PaperRow::default(),
    }
}
