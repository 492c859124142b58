//! Stress perturbations of a test split (paper section 5.3), all seeded.
//!
//! * **Anchor dropout** at rate `r`: in each episode `round(r * N)` of its `N`
//!   real anchors (chosen uniformly) are removed for the whole episode, as if
//!   those cones had no radio: mask, range, truth and slot are cleared, so the
//!   dataset stays valid and metrics cover the anchors that remain.
//! * **Permutation**: one random re-indexing of all slots, applied to every
//!   episode for its whole length (episode-consistent); truth moves with the
//!   inputs, so the figures stay comparable.
//! * **Pose noise** of standard deviation `sigma` metres per axis and step,
//!   added to the pose the *denoiser* sees only; truth is untouched.

use formats::dataset::Dataset;
use formats::rng_for;
use rand::RngExt;
use rand::seq::SliceRandom;
use rand_distr::StandardNormal;

/// Streams of the stress RNGs, apart from the simulator's.
const DROPOUT_STREAM: u64 = 3 << 60;
const PERMUTATION_STREAM: u64 = 5 << 60;
const POSE_NOISE_STREAM: u64 = 7 << 60;

/// `data` with a share `rate` of each episode's anchors removed.
pub fn dropout(data: &Dataset, rate: f64, seed: u64) -> Dataset {
    let mut out = data.clone();
    let (episodes, steps, slots) = data.d_obs.dim();
    for e in 0..episodes {
        let mut real: Vec<usize> = (0..slots).filter(|&s| data.slot_valid[[e, s]] == 1).collect();
        let drop = (rate * real.len() as f64).round() as usize;
        real.shuffle(&mut rng_for(seed, DROPOUT_STREAM + e as u64));
        for &s in &real[..drop.min(real.len())] {
            out.slot_valid[[e, s]] = 0;
            out.anchors[[e, s, 0]] = 0.0;
            out.anchors[[e, s, 1]] = 0.0;
            for t in 0..steps {
                for a in [&mut out.mask, &mut out.nlos, &mut out.burst] {
                    a[[e, t, s]] = 0;
                }
                out.d_obs[[e, t, s]] = 0.0;
                out.d_gt[[e, t, s]] = 0.0;
            }
        }
        out.n_anchors[e] = (real.len() - drop.min(real.len())) as u8;
    }
    out
}

/// The `k`-th seeded re-indexing of `slots` slots: slot `s` of the result
/// holds what slot `perm[s]` held.
pub fn permutation(slots: usize, seed: u64, k: u64) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..slots).collect();
    perm.shuffle(&mut rng_for(seed, PERMUTATION_STREAM + k));
    perm
}

/// `data` with Gaussian noise of `sigma_m` per axis added to every pose.
pub fn pose_noise(data: &Dataset, sigma_m: f64, seed: u64) -> Dataset {
    let mut out = data.clone();
    if sigma_m > 0.0 {
        let mut rng = rng_for(seed, POSE_NOISE_STREAM);
        for v in out.pose.iter_mut() {
            *v += (sigma_m * rng.sample::<f64, _>(StandardNormal)) as f32;
        }
    }
    out
}

/// `data` with each episode's scene (poses and anchors) turned by `turn_deg`
/// counter-clockwise about its first pose and then moved by `shift_m`: a rigid
/// motion, so every range (observed and true) is the same, only where the
/// site is and which way it faces differ.
pub fn moved(data: &Dataset, turn_deg: f64, shift_m: [f64; 2]) -> Dataset {
    let mut out = data.clone();
    let (s, c) = turn_deg.to_radians().sin_cos();
    let (episodes, steps, slots) = data.d_obs.dim();
    if steps == 0 {
        return out;
    }
    for e in 0..episodes {
        let first = [f64::from(data.pose[[e, 0, 0]]), f64::from(data.pose[[e, 0, 1]])];
        let place = |x: f32, y: f32| {
            let (x, y) = (f64::from(x) - first[0], f64::from(y) - first[1]);
            [(c * x - s * y + first[0] + shift_m[0]) as f32, (s * x + c * y + first[1] + shift_m[1]) as f32]
        };
        for t in 0..steps {
            let p = place(data.pose[[e, t, 0]], data.pose[[e, t, 1]]);
            out.pose[[e, t, 0]] = p[0];
            out.pose[[e, t, 1]] = p[1];
        }
        for k in (0..slots).filter(|&k| data.slot_valid[[e, k]] == 1) {
            let a = place(data.anchors[[e, k, 0]], data.anchors[[e, k, 1]]);
            out.anchors[[e, k, 0]] = a[0];
            out.anchors[[e, k, 1]] = a[1];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_moved_scene_keeps_every_range() {
        let data = crate::testing::challenging(2, 12);
        let m = moved(&data, 90.0, [300.0, 400.0]);
        m.validate(Path::new("moved")).expect("valid");
        assert_eq!((&m.d_obs, &m.d_gt, &m.mask), (&data.d_obs, &data.d_gt, &data.mask));
        for ((e, t, k), &v) in
            data.slot_valid.indexed_iter().flat_map(|((e, k), v)| (0..5).map(move |t| ((e, t, k), v)))
        {
            if v == 0 {
                continue;
            }
            let d = |d: &Dataset| {
                f64::from(d.pose[[e, t, 0]] - d.anchors[[e, k, 0]])
                    .hypot(f64::from(d.pose[[e, t, 1]] - d.anchors[[e, k, 1]]))
            };
            assert!((d(&m) - d(&data)).abs() < 1e-3, "episode {e} step {t} slot {k}");
        }
        // The first pose moved by the shift alone; the rest turned about it.
        let first = [m.pose[[0, 0, 0]] - data.pose[[0, 0, 0]], m.pose[[0, 0, 1]] - data.pose[[0, 0, 1]]];
        assert!((first[0] - 300.0).abs() < 1e-3 && (first[1] - 400.0).abs() < 1e-3, "{first:?}");
    }

    #[test]
    fn dropout_removes_whole_anchors_and_stays_valid() {
        let data = crate::testing::challenging(2, 12);
        let half = dropout(&data, 0.5, 1);
        half.validate(Path::new("dropout")).expect("valid");
        for e in 0..12 {
            let n = usize::from(data.n_anchors[e]);
            assert_eq!(usize::from(half.n_anchors[e]), n - (0.5 * n as f64).round() as usize);
        }
        assert_eq!(dropout(&data, 0.5, 1), half, "seeded");
        assert_eq!(dropout(&data, 0.0, 1), data);
    }

    #[test]
    fn permutations_are_seeded_and_differ() {
        let a = permutation(12, 3, 0);
        assert_eq!(a, permutation(12, 3, 0));
        assert_ne!(a, permutation(12, 3, 1));
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..12).collect::<Vec<_>>());
    }

    #[test]
    fn pose_noise_touches_only_the_pose() {
        let data = crate::testing::challenging(2, 12);
        let noisy = pose_noise(&data, 0.5, 4);
        assert_eq!(noisy.d_gt, data.d_gt);
        let diff: Vec<f32> = noisy.pose.iter().zip(data.pose.iter()).map(|(a, b)| a - b).collect();
        let sd = (diff.iter().map(|d| f64::from(*d).powi(2)).sum::<f64>() / diff.len() as f64).sqrt();
        assert!((sd - 0.5).abs() < 0.02, "sd {sd}");
    }
}
