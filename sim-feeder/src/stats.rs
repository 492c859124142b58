//! Calibration statistics of a dataset split: how much of it is NLOS, and how
//! wrong the raw ranges are, overall, on LOS and on NLOS samples.
//!
//! Every figure is over *observed* samples (`mask == 1`, which implies a real
//! anchor); errors are `d_obs - d_gt`.

use serde::Serialize;

use formats::dataset::Dataset;

/// Error figures over one subset of samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Samples in the subset.
    pub samples: u64,
    /// Mean squared error, m^2.
    pub mse_m2: f64,
    /// Mean absolute error, m.
    pub mae_m: f64,
    /// Median |error|, m.
    pub p50_m: f64,
    /// 90th percentile of |error|, m.
    pub p90_m: f64,
    /// 95th percentile of |error|, m.
    pub p95_m: f64,
    /// 99th percentile of |error|, m.
    pub p99_m: f64,
}

impl ErrorStats {
    /// Figures of a set of signed errors (NaN-free); all zero when empty.
    pub fn of(errors: &mut [f32]) -> Self {
        let n = errors.len();
        if n == 0 {
            return Self { samples: 0, mse_m2: 0.0, mae_m: 0.0, p50_m: 0.0, p90_m: 0.0, p95_m: 0.0, p99_m: 0.0 };
        }
        let (mut sq, mut abs) = (0.0f64, 0.0f64);
        for e in errors.iter_mut() {
            let v = f64::from(*e);
            sq += v * v;
            abs += v.abs();
            *e = e.abs();
        }
        errors.sort_unstable_by(f32::total_cmp);
        let pct = |p: f64| formats::stats::percentile_sorted(errors, p).map_or(0.0, f64::from);
        Self {
            samples: n as u64,
            mse_m2: sq / n as f64,
            mae_m: abs / n as f64,
            p50_m: pct(0.50),
            p90_m: pct(0.90),
            p95_m: pct(0.95),
            p99_m: pct(0.99),
        }
    }
}

/// Statistics of one split.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitStats {
    /// Episodes.
    pub episodes: usize,
    /// Mean real anchors per episode.
    pub mean_anchors: f64,
    /// Share of real-anchor samples that were observed.
    pub coverage: f64,
    /// Share of observed samples labelled NLOS.
    pub nlos_share: f64,
    /// Share of observed samples inside a burst segment.
    pub burst_share: f64,
    /// Raw error over every observed sample.
    pub overall: ErrorStats,
    /// Raw error over LOS samples.
    pub los: ErrorStats,
    /// Raw error over NLOS samples.
    pub nlos: ErrorStats,
}

/// Compute the statistics of a split.
pub fn compute(data: &Dataset) -> SplitStats {
    let (mut all, mut los, mut nlos) = (Vec::new(), Vec::new(), Vec::new());
    let mut bursts = 0u64;
    for ((idx, &m), &obs) in data.mask.indexed_iter().zip(data.d_obs.iter()) {
        if m == 0 {
            continue;
        }
        let err = obs - data.d_gt[idx];
        all.push(err);
        if data.nlos[idx] == 1 {
            nlos.push(err)
        } else {
            los.push(err)
        }
        bursts += u64::from(data.burst[idx]);
    }
    let shape = data.shape();
    let real: u64 = data.slot_valid.iter().map(|&v| u64::from(v)).sum::<u64>() * shape.steps as u64;
    let observed = all.len() as f64;
    let share = |k: f64| if observed > 0.0 { k / observed } else { 0.0 };
    SplitStats {
        episodes: shape.episodes,
        mean_anchors: data.n_anchors.iter().map(|&n| f64::from(n)).sum::<f64>() / shape.episodes.max(1) as f64,
        coverage: if real > 0 { observed / real as f64 } else { 0.0 },
        nlos_share: share(nlos.len() as f64),
        burst_share: share(bursts as f64),
        overall: ErrorStats::of(&mut all),
        los: ErrorStats::of(&mut los),
        nlos: ErrorStats::of(&mut nlos),
    }
}

/// The statistics as a Markdown block.
pub fn markdown(title: &str, s: &SplitStats) -> String {
    let mut out = format!(
        "### {title}\n\n{} episodes, {:.2} anchors on average, {:.1} % of real-anchor samples observed\n\n\
         NLOS share of observed samples: **{:.3}**; burst share: {:.3}\n\n\
         | raw input | samples | MSE (m^2) | MAE (m) | p50 (m) | p90 (m) | p95 (m) | p99 (m) |\n\
         |---|---|---|---|---|---|---|---|\n",
        s.episodes,
        s.mean_anchors,
        100.0 * s.coverage,
        s.nlos_share,
        s.burst_share
    );
    for (name, e) in [("overall", &s.overall), ("LOS", &s.los), ("NLOS", &s.nlos)] {
        out.push_str(&format!(
            "| {name} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            e.samples, e.mse_m2, e.mae_m, e.p50_m, e.p90_m, e.p95_m, e.p99_m
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_figures() {
        let mut errs: Vec<f32> = (1..=100).map(|k| if k % 2 == 0 { k as f32 } else { -(k as f32) }).collect();
        let s = ErrorStats::of(&mut errs);
        assert_eq!(s.samples, 100);
        assert!((s.mae_m - 50.5).abs() < 1e-9);
        assert!((s.mse_m2 - 3383.5).abs() < 1e-9, "sum k^2 / 100 = 338350 / 100");
        assert_eq!((s.p50_m, s.p90_m, s.p95_m, s.p99_m), (50.0, 90.0, 95.0, 99.0));
    }

    #[test]
    fn shares_count_observed_samples_only() {
        let mut data = Dataset::zeros(1, 4, 2);
        data.slot_valid[[0, 0]] = 1;
        data.n_anchors[0] = 1;
        for t in 0..4 {
            data.d_gt[[0, t, 0]] = 10.0;
        }
        // Observed at t=0,1,2; t=1 NLOS with +2 m; t=3 unobserved but labelled NLOS.
        for (t, obs, n) in [(0, 10.5, 0), (1, 12.0, 1), (2, 9.5, 0)] {
            data.mask[[0, t, 0]] = 1;
            data.d_obs[[0, t, 0]] = obs;
            data.nlos[[0, t, 0]] = n;
        }
        data.nlos[[0, 3, 0]] = 1;
        let s = compute(&data);
        assert!((s.nlos_share - 1.0 / 3.0).abs() < 1e-12);
        assert!((s.coverage - 0.75).abs() < 1e-12);
        assert!((s.los.mse_m2 - 0.25).abs() < 1e-12 && (s.nlos.mse_m2 - 4.0).abs() < 1e-12);
    }
}
