//! The one masked MSE and the one percentile of conemap, and the median,
//! median absolute deviation and standard deviation built on them.

/// Sum and count of squared errors over the observed entries of an episode
/// or a dataset; the mean is `None` for an empty set, and each caller says
/// what an empty set means to it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SquaredError {
    /// Sum of squared errors, m^2.
    pub sum_m2: f64,
    /// Entries summed.
    pub count: u64,
}

impl SquaredError {
    /// Add `(estimate - truth)^2` for every entry whose mask is 1.
    pub fn add_masked<'a>(
        &mut self,
        estimate: impl IntoIterator<Item = &'a f32>,
        truth: impl IntoIterator<Item = &'a f32>,
        mask: impl IntoIterator<Item = &'a u8>,
    ) {
        for ((e, t), m) in estimate.into_iter().zip(truth).zip(mask) {
            if *m == 1 {
                self.sum_m2 += f64::from(e - t).powi(2);
                self.count += 1;
            }
        }
    }

    /// Add another accumulator.
    pub fn merge(&mut self, other: SquaredError) {
        self.sum_m2 += other.sum_m2;
        self.count += other.count;
    }

    /// Mean squared error, m^2; `None` when nothing was observed.
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_m2 / self.count as f64)
    }
}

/// Masked MSE of `estimate` against `truth`, m^2: the mean of the squared
/// error over entries with `mask == 1`; `None` when there are none.
pub fn masked_mse<'a>(
    estimate: impl IntoIterator<Item = &'a f32>,
    truth: impl IntoIterator<Item = &'a f32>,
    mask: impl IntoIterator<Item = &'a u8>,
) -> Option<f64> {
    let mut acc = SquaredError::default();
    acc.add_masked(estimate, truth, mask);
    acc.mean()
}

/// Nearest-rank percentile (`p` in [0, 1]) of values sorted ascending;
/// `None` for an empty slice.
pub fn percentile_sorted<T: Copy>(sorted: &[T], p: f64) -> Option<T> {
    let n = sorted.len();
    (n > 0).then(|| sorted[((p * n as f64).ceil() as usize).clamp(1, n) - 1])
}

/// Nearest-rank median of `values` (any order); NaN for none.
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    percentile_sorted(&v, 0.5).unwrap_or(f64::NAN)
}

/// Median absolute deviation from the [`median`] (unscaled); NaN for none.
pub fn mad(values: &[f64]) -> f64 {
    let m = median(values);
    median(&values.iter().map(|x| (x - m).abs()).collect::<Vec<_>>())
}

/// Sample standard deviation (`n - 1`); 0 for fewer than two values.
pub fn sample_sd(values: &[f64]) -> f64 {
    if values.len() < 2 {
        return 0.0;
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (values.len() - 1) as f64).sqrt()
}

/// The mean of `points` and the unit direction of their major axis
/// (either sign), in closed form for a 2x2 scatter; `None` for no points
/// or points that all coincide.
pub fn principal_axis(points: &[[f64; 2]]) -> Option<([f64; 2], [f64; 2])> {
    if points.is_empty() {
        return None;
    }
    let n = points.len() as f64;
    let centre = [points.iter().map(|t| t[0]).sum::<f64>() / n, points.iter().map(|t| t[1]).sum::<f64>() / n];
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for t in points {
        let (dx, dy) = (t[0] - centre[0], t[1] - centre[1]);
        (sxx, sxy, syy) = (sxx + dx * dx, sxy + dx * dy, syy + dy * dy);
    }
    if sxx + syy <= 0.0 {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some((centre, [angle.cos(), angle.sin()]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_entries_only() {
        let (e, t, m) = ([1.0f32, 5.0, 3.0], [0.0f32, 0.0, 0.0], [1u8, 0, 1]);
        assert_eq!(masked_mse(&e, &t, &m), Some(5.0));
        assert_eq!(masked_mse(&e, &t, &[0u8, 0, 0]), None);
    }

    #[test]
    fn median_mad_and_sd() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(mad(&[1.0, 2.0, 3.0, 4.0, 100.0]), 1.0);
        assert!(median(&[]).is_nan());
        assert!((sample_sd(&[1.0, 3.0]) - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(sample_sd(&[5.0]), 0.0);
    }

    #[test]
    fn percentile_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile_sorted(&v, 0.5), Some(50.0));
        assert_eq!(percentile_sorted(&v, 0.99), Some(99.0));
        assert_eq!(percentile_sorted(&v, 0.0), Some(1.0));
        assert_eq!(percentile_sorted(&v, 1.0), Some(100.0));
        assert_eq!(percentile_sorted::<f64>(&[], 0.5), None);
    }

    #[test]
    fn the_principal_axis_runs_along_the_points() {
        let line: Vec<[f64; 2]> = (0..10).map(|k| [1.0 + 2.0 * k as f64, 3.0 + k as f64]).collect();
        let (centre, axis) = super::principal_axis(&line).unwrap();
        assert!((centre[0] - 10.0).abs() < 1e-12 && (centre[1] - 7.5).abs() < 1e-12);
        let cross = axis[0] * 1.0 - axis[1] * 2.0;
        assert!(cross.abs() < 1e-12 && (axis[0].hypot(axis[1]) - 1.0).abs() < 1e-12, "{axis:?}");
        assert_eq!(super::principal_axis(&[[1.0, 1.0]; 3]), None);
        assert_eq!(super::principal_axis(&[]), None);
    }
}
