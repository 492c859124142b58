//! Episode-level statistics: bootstrap confidence intervals, Spearman
//! rank correlation, and the mean and spread over training seeds.

use formats::rng_for;
use rand::RngExt;
use serde::Serialize;

use crate::range_metrics::percentile;

const BOOTSTRAP_STREAM: u64 = 9 << 60;

/// Mean of per-episode values with a bootstrap 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// Mean over episodes.
    pub mean: f64,
    /// 2.5th percentile of the resampled means.
    pub lo: f64,
    /// 97.5th percentile of the resampled means.
    pub hi: f64,
    /// Resamples drawn.
    pub resamples: usize,
}

impl Interval {
    /// `+m [+lo, +hi]` with four decimals: a gain or a difference.
    pub fn signed(&self) -> String {
        format!("{:+.4} [{:+.4}, {:+.4}]", self.mean, self.lo, self.hi)
    }
}

/// Mean and sample standard deviation (0 for fewer than two values).
pub fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n.max(1.0);
    let sd = if values.len() < 2 {
        0.0
    } else {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    (mean, sd)
}

/// Episode bootstrap of the mean of `values` (`resamples` resamples with replacement, seeded).
pub fn bootstrap_mean(values: &[f64], resamples: usize, seed: u64) -> Interval {
    let n = values.len();
    let mean = if n == 0 { 0.0 } else { values.iter().sum::<f64>() / n as f64 };
    if n == 0 {
        return Interval { mean, lo: 0.0, hi: 0.0, resamples };
    }
    let mut rng = rng_for(seed, BOOTSTRAP_STREAM);
    let mut means: Vec<f64> =
        (0..resamples).map(|_| (0..n).map(|_| values[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    let lo = percentile(&mut means, 0.025);
    let hi = percentile(&mut means, 0.975);
    Interval { mean, lo, hi, resamples }
}

/// Paired episode bootstrap of the mean of `a - b` over the episodes where
/// both figures exist (`None`: a degenerate map, say), with the pair count.
/// Resampling the episodes' differences, not each side on its own, removes
/// what the episodes share (how hard each layout is): the interval is that
/// of the gain, far narrower than either side's.
pub fn paired_difference(a: &[Option<f64>], b: &[Option<f64>], resamples: usize, seed: u64) -> (Interval, usize) {
    let diffs: Vec<f64> = a.iter().zip(b).filter_map(|(x, y)| Some((*x)? - (*y)?)).collect();
    (bootstrap_mean(&diffs, resamples, seed), diffs.len())
}

/// Average ranks (ties share their mean rank), 1-based.
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            out[k] = rank;
        }
        i = j + 1;
    }
    out
}

/// Spearman's rank correlation of paired values; `None` with fewer than 3
/// pairs or a constant side.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 3 {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_by_hand() {
        assert_eq!(spearman(&[1.0, 2.0, 3.0, 4.0], &[10.0, 20.0, 30.0, 400.0]), Some(1.0));
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]), Some(-1.0));
        // x = 1..5, y = [2, 1, 4, 3, 5]: d = [1,1,1,1,0], rho = 1 - 6*4/(5*24) = 0.8.
        let rho = spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 1.0, 4.0, 3.0, 5.0]).expect("rho");
        assert!((rho - 0.8).abs() < 1e-12);
        assert_eq!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        assert_eq!(ranks(&[5.0, 1.0, 5.0]), vec![2.5, 1.0, 2.5]);
    }

    #[test]
    fn bootstrap_brackets_the_mean_and_is_seeded() {
        let v: Vec<f64> = (0..200).map(|k| f64::from(k % 17)).collect();
        let ci = bootstrap_mean(&v, 1000, 3);
        assert!(ci.lo < ci.mean && ci.mean < ci.hi);
        assert_eq!(ci, bootstrap_mean(&v, 1000, 3));
        // Standard error of the mean is about sd / sqrt(n) = 4.9 / 14.1 = 0.35; the 95 % half-width about 0.68.
        assert!((ci.hi - ci.lo) > 1.0 && (ci.hi - ci.lo) < 1.8, "{ci:?}");
    }

    #[test]
    fn paired_difference_removes_the_shared_part() {
        // Each episode's two figures share a large per-episode term and
        // differ by 0.01 +- 0.005: unpaired, the sides' intervals overlap
        // widely; paired, the gain's interval excludes zero.
        let base: Vec<f64> = (0..100).map(|k| f64::from(k % 10) / 10.0).collect();
        let a: Vec<Option<f64>> =
            base.iter().enumerate().map(|(k, v)| Some(v + 0.01 + 0.005 * f64::from(k as u8 % 3) - 0.005)).collect();
        let mut b: Vec<Option<f64>> = base.iter().map(|v| Some(*v)).collect();
        b[5] = None;
        let (gain, pairs) = paired_difference(&a, &b, 1000, 4);
        assert_eq!(pairs, 99, "the episode without a figure is left out");
        assert!(gain.lo > 0.0 && (gain.mean - 0.01).abs() < 1e-3, "{gain:?}");
        let side = bootstrap_mean(&base, 1000, 4);
        assert!(side.hi - side.lo > 10.0 * (gain.hi - gain.lo), "{side:?} against {gain:?}");
        assert_eq!(paired_difference(&a, &b, 1000, 4), (gain, pairs));
    }
}
