//! Range-level metrics of a method's output on a split (paper section 4.4).
//!
//! Every figure is over observed samples (`mask == 1`) and is
//! measurement-weighted unless it says otherwise.
//!
//! **Burst segments** are maximal runs of steps in which one slot's `burst`
//! label is 1. A segment's *max error* is the largest `|d_hat - d_gt|` over its
//! observed steps (segments with no observed step are skipped). Its
//! *recovery duration* is the number of steps after the segment's last step
//! until the first observed step whose `|error|` is at most
//! [`RECOVERY_TOLERANCE_M`]; 0 when the very next step is already within it.
//! A segment that never recovers before the episode ends counts the steps
//! left (and is counted as censored).

use formats::dataset::Dataset;
use ndarray::Array3;
use serde::Serialize;
use sim_feeder::stats::ErrorStats;

/// Error below which a stream counts as recovered after a burst, metres.
pub const RECOVERY_TOLERANCE_M: f32 = 0.5;

/// Burst-segment figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BurstMetrics {
    /// Segments with at least one observed step.
    pub segments: u64,
    /// Mean of the per-segment max error, m.
    pub max_error_mean_m: f64,
    /// 95th percentile of the per-segment max error, m.
    pub max_error_p95_m: f64,
    /// 95th percentile of the recovery duration, steps.
    pub recovery_p95_steps: f64,
    /// Segments that had not recovered when their episode ended.
    pub recovery_censored: u64,
}

/// Range figures of one method on one split.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RangeMetrics {
    /// Every observed sample.
    pub overall: ErrorStats,
    /// LOS samples.
    pub los: ErrorStats,
    /// NLOS samples.
    pub nlos: ErrorStats,
    /// Burst segments.
    pub burst: BurstMetrics,
    /// Per-episode measurement-weighted MSE (NaN-free; 0 for an episode with no observation).
    #[serde(skip)]
    pub episode_mse: Vec<f64>,
}

/// Nearest-rank percentile of unsorted values (0 for none).
pub fn percentile(values: &mut [f64], p: f64) -> f64 {
    values.sort_unstable_by(f64::total_cmp);
    formats::stats::percentile_sorted(values, p).unwrap_or(0.0)
}

/// Overall MSE of `d_hat` over observed samples of `data` (0 for none).
pub fn overall_mse(data: &Dataset, d_hat: &Array3<f32>) -> f64 {
    formats::stats::masked_mse(d_hat, &data.d_gt, &data.mask).unwrap_or(0.0)
}

/// Every range figure of `d_hat` ([E,T,N], the method's output) on `data`.
pub fn range_metrics(data: &Dataset, d_hat: &Array3<f32>) -> RangeMetrics {
    let (mut all, mut los, mut nlos) = (Vec::new(), Vec::new(), Vec::new());
    let mut episode_mse = Vec::with_capacity(data.shape().episodes);
    for (e, ((hat, gt), mask)) in d_hat.outer_iter().zip(data.d_gt.outer_iter()).zip(data.mask.outer_iter()).enumerate()
    {
        let (mut sum, mut n) = (0.0f64, 0u64);
        for ((idx, &m), (&h, &g)) in mask.indexed_iter().zip(hat.iter().zip(gt.iter())) {
            if m == 0 {
                continue;
            }
            let err = h - g;
            sum += f64::from(err).powi(2);
            n += 1;
            all.push(err);
            if data.nlos[[e, idx.0, idx.1]] == 1 { nlos.push(err) } else { los.push(err) }
        }
        episode_mse.push(if n == 0 { 0.0 } else { sum / n as f64 });
    }
    RangeMetrics {
        overall: ErrorStats::of(&mut all),
        los: ErrorStats::of(&mut los),
        nlos: ErrorStats::of(&mut nlos),
        burst: burst_metrics(data, d_hat),
        episode_mse,
    }
}

fn burst_metrics(data: &Dataset, d_hat: &Array3<f32>) -> BurstMetrics {
    let (episodes, steps, slots) = d_hat.dim();
    let mut max_errors = Vec::new();
    let mut recoveries = Vec::new();
    let mut censored = 0;
    for e in 0..episodes {
        for s in 0..slots {
            let err = |t: usize| (data.mask[[e, t, s]] == 1).then(|| (d_hat[[e, t, s]] - data.d_gt[[e, t, s]]).abs());
            let mut t = 0;
            while t < steps {
                if data.burst[[e, t, s]] == 0 {
                    t += 1;
                    continue;
                }
                let start = t;
                while t < steps && data.burst[[e, t, s]] == 1 {
                    t += 1;
                }
                let Some(max) = (start..t).filter_map(err).reduce(f32::max) else { continue };
                max_errors.push(f64::from(max));
                match (t..steps).find(|&k| err(k).is_some_and(|v| v <= RECOVERY_TOLERANCE_M)) {
                    Some(k) => recoveries.push((k - t) as f64),
                    None => {
                        recoveries.push((steps - t) as f64);
                        censored += 1;
                    }
                }
            }
        }
    }
    let mean = if max_errors.is_empty() { 0.0 } else { max_errors.iter().sum::<f64>() / max_errors.len() as f64 };
    BurstMetrics {
        segments: max_errors.len() as u64,
        max_error_mean_m: mean,
        max_error_p95_m: percentile(&mut max_errors, 0.95),
        recovery_p95_steps: percentile(&mut recoveries, 0.95),
        recovery_censored: censored,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One slot, ten steps; a burst over steps 2..=4 with errors 1, 3, 2; then
    /// errors 0.8, 0.6, 0.2 (recovered 2 steps after the burst).
    fn case() -> (Dataset, Array3<f32>) {
        let mut d = Dataset::zeros(1, 10, 1);
        d.slot_valid[[0, 0]] = 1;
        d.n_anchors[0] = 1;
        let errors = [0.1, 0.1, 1.0, 3.0, 2.0, 0.8, 0.6, 0.2, 0.1, 0.1];
        let mut hat = Array3::zeros((1, 10, 1));
        for (t, e) in errors.iter().enumerate() {
            d.mask[[0, t, 0]] = 1;
            d.d_gt[[0, t, 0]] = 10.0;
            d.d_obs[[0, t, 0]] = 10.0 + e;
            hat[[0, t, 0]] = 10.0 + e;
            d.burst[[0, t, 0]] = u8::from((2..=4).contains(&t));
            d.nlos[[0, t, 0]] = u8::from((2..=4).contains(&t));
        }
        (d, hat)
    }

    #[test]
    fn burst_max_and_recovery_by_hand() {
        let (d, hat) = case();
        let m = range_metrics(&d, &hat);
        assert_eq!(m.burst.segments, 1);
        assert!((m.burst.max_error_mean_m - 3.0).abs() < 1e-6);
        assert_eq!(m.burst.recovery_p95_steps, 2.0, "steps 5 and 6 are above 0.5 m, step 7 is not");
        assert_eq!(m.burst.recovery_censored, 0);
        assert!((m.nlos.mse_m2 - (1.0 + 9.0 + 4.0) / 3.0).abs() < 1e-6);
        assert_eq!(m.overall.samples, 10);
    }

    #[test]
    fn an_unrecovered_burst_is_censored() {
        let (d, mut hat) = case();
        for t in 5..10 {
            hat[[0, t, 0]] = 12.0;
        }
        let m = range_metrics(&d, &hat);
        assert_eq!(m.burst.recovery_censored, 1);
        assert_eq!(m.burst.recovery_p95_steps, 5.0);
    }

    #[test]
    fn percentile_by_nearest_rank() {
        let mut v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&mut v, 0.95), 19.0);
        assert_eq!(percentile(&mut v, 0.5), 10.0);
    }
}
