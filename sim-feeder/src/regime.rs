//! Episodes of the `challenging` and `clean` regimes (paper section 4.2).
//!
//! Each anchor layout draws `N ~ UnifInt[min, max]` anchors uniformly in the
//! square and one calibration offset per anchor, and is driven through by
//! `trajectories_per_layout` episodes. Each episode's tag starts at (0,0)
//! with a random heading and speed and follows a bounded random walk in speed
//! and heading, turned back at the edges of the square. Real anchors take the
//! first slots (right padding, as in the paper).
//!
//! Randomness: ChaCha8 seeded once, with stream `2 l` for layout `l` and
//! `2 e + 1` for episode `e`, so any episode can be regenerated alone and the
//! result does not depend on generation order.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::noise::{AnchorNoise, bearing_rad, in_view};
use crate::preset::{EpisodePreset, RandomWalk};
use formats::dataset::Dataset;
use formats::range::planar_range;
use formats::rng_for;

/// One anchor layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Anchor positions, `[east, north]` metres, rounded to f32 as stored.
    pub anchors: Vec<[f32; 2]>,
    /// Per-anchor calibration offsets, metres.
    pub offsets_m: Vec<f64>,
}

/// Layout `index` of a preset and seed.
pub fn layout(preset: &EpisodePreset, seed: u64, index: u64) -> Layout {
    let mut rng = rng_for(seed, 2 * index);
    let d = &preset.dataset;
    let n = rng.random_range(d.min_anchors..=d.max_anchors) as usize;
    let half = d.area_m / 2.0;
    let anchors =
        (0..n).map(|_| [rng.random_range(-half..=half) as f32, rng.random_range(-half..=half) as f32]).collect();
    let offsets_m = (0..n).map(|_| preset.noise.bias.offset_sd_m * rng.sample::<f64, _>(StandardNormal)).collect();
    Layout { anchors, offsets_m }
}

/// Tag positions and headings of one bounded random walk from (0,0).
fn random_walk(
    walk: &RandomWalk,
    half_side_m: f64,
    steps: usize,
    dt_s: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<([f64; 2], f64)> {
    let mut p = [0.0f64, 0.0];
    let mut heading = rng.random_range(0.0..std::f64::consts::TAU);
    let mut speed = rng.random_range(walk.speed_min_mps..=walk.speed_max_mps);
    // Drawn only when some episodes are straight, so that presets without it keep their streams.
    let straight = walk.straight_share > 0.0 && rng.random_bool(walk.straight_share);
    let heading_sd = if straight { 0.0 } else { walk.heading_sd_rad_per_sqrt_s };
    let mut out = Vec::with_capacity(steps);
    for _ in 0..steps {
        out.push((p, heading));
        let mut next = [p[0] + speed * dt_s * heading.sin(), p[1] + speed * dt_s * heading.cos()];
        // Bounded: turn back at the edges of the square (mirror the heading).
        if next[0].abs() > half_side_m {
            heading = -heading;
            next[0] = p[0];
        }
        if next[1].abs() > half_side_m {
            heading = std::f64::consts::PI - heading;
            next[1] = p[1];
        }
        p = next;
        let z_speed: f64 = rng.sample(StandardNormal);
        let z_heading: f64 = rng.sample(StandardNormal);
        speed = (speed + walk.speed_sd_mps_per_sqrt_s * dt_s.sqrt() * z_speed)
            .clamp(walk.speed_min_mps, walk.speed_max_mps);
        heading = (heading + heading_sd * dt_s.sqrt() * z_heading).rem_euclid(std::f64::consts::TAU);
    }
    out
}

/// Generate `episodes` episodes of a regime into one dataset (before the
/// split), calling `progress` after each episode.
pub fn generate(preset: &EpisodePreset, seed: u64, episodes: usize, mut progress: impl FnMut()) -> Dataset {
    let d = &preset.dataset;
    let (steps, slots) = (d.steps as usize, d.n_max as usize);
    let dt_s = 1.0 / d.rate_hz;
    let mut data = Dataset::zeros(episodes, steps, slots);
    let mut current: Option<(u64, Layout)> = None;
    for e in 0..episodes {
        let layout_id = e as u64 / d.trajectories_per_layout;
        let layout = match &current {
            Some((id, l)) if *id == layout_id => l.clone(),
            _ => {
                let l = layout(preset, seed, layout_id);
                current = Some((layout_id, l.clone()));
                l
            }
        };
        let mut rng = rng_for(seed, 2 * e as u64 + 1);
        let path = random_walk(&preset.trajectory, d.area_m / 2.0, steps, dt_s, &mut rng);
        let mut noise: Vec<AnchorNoise> =
            layout.offsets_m.iter().map(|offset| AnchorNoise::new(&preset.noise, *offset, &mut rng)).collect();

        data.layout[e] = layout_id as u32;
        data.episode[e] = e as u32;
        data.n_anchors[e] = layout.anchors.len() as u8;
        for (s, a) in layout.anchors.iter().enumerate() {
            data.slot_valid[[e, s]] = 1;
            data.anchors[[e, s, 0]] = a[0];
            data.anchors[[e, s, 1]] = a[1];
        }
        for (t, (p, heading)) in path.iter().enumerate() {
            let pose = [p[0] as f32, p[1] as f32];
            data.pose[[e, t, 0]] = pose[0];
            data.pose[[e, t, 1]] = pose[1];
            for (s, (a, process)) in layout.anchors.iter().zip(noise.iter_mut()).enumerate() {
                let d_gt = planar_range(pose, *a);
                let view = in_view(
                    *heading,
                    bearing_rad(*p, [f64::from(a[0]), f64::from(a[1])]),
                    preset.noise.fov.half_angle_deg,
                );
                let draw = process.step(&preset.noise, &mut rng, dt_s, f64::from(d_gt), view);
                data.d_gt[[e, t, s]] = d_gt;
                data.nlos[[e, t, s]] = u8::from(draw.nlos);
                data.burst[[e, t, s]] = u8::from(draw.burst);
                if let Some(r) = draw.range_m {
                    data.mask[[e, t, s]] = 1;
                    data.d_obs[[e, t, s]] = r as f32;
                }
            }
        }
        progress();
    }
    data
}

/// `episodes` episodes of a built-in regime in one dataset: small data for
/// tests and examples.
pub fn builtin_sample(
    regime: crate::preset::Regime,
    seed: u64,
    episodes: usize,
) -> Result<Dataset, crate::preset::PresetError> {
    Ok(generate(&EpisodePreset::builtin(regime)?, seed, episodes, || {}))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Regime;
    use std::path::Path;

    fn challenging() -> EpisodePreset {
        EpisodePreset::builtin(Regime::Challenging).expect("preset")
    }

    #[test]
    fn episodes_follow_the_format() {
        let preset = challenging();
        let data = generate(&preset, 11, 24, || {});
        data.validate(Path::new("generated")).expect("valid dataset");
        for e in 0..24 {
            let n = usize::from(data.n_anchors[e]);
            assert!((4..=12).contains(&n));
            assert!((0..n).all(|s| data.slot_valid[[e, s]] == 1), "real anchors right-padded");
            assert_eq!(data.pose[[e, 0, 0]], 0.0);
            assert_eq!(data.pose[[e, 0, 1]], 0.0);
            for t in 0..data.shape().steps {
                let p = [data.pose[[e, t, 0]], data.pose[[e, t, 1]]];
                assert!(p[0].abs() <= 30.0 && p[1].abs() <= 30.0, "stays in the square");
                for s in 0..n {
                    let a = [data.anchors[[e, s, 0]], data.anchors[[e, s, 1]]];
                    assert_eq!(data.d_gt[[e, t, s]], planar_range(p, a));
                }
            }
        }
        // Layouts are shared by four consecutive episodes.
        assert_eq!(data.layout.to_vec()[..8], [0, 0, 0, 0, 1, 1, 1, 1]);
        assert_eq!(data.anchors.index_axis(ndarray::Axis(0), 0), data.anchors.index_axis(ndarray::Axis(0), 3));
        assert_ne!(data.pose.index_axis(ndarray::Axis(0), 0), data.pose.index_axis(ndarray::Axis(0), 1));
    }

    #[test]
    fn the_tag_moves_within_the_speed_bounds() {
        let preset = challenging();
        let data = generate(&preset, 5, 8, || {});
        let dt = 1.0 / preset.dataset.rate_hz as f32;
        for e in 0..8 {
            for t in 1..data.shape().steps {
                let step = planar_range(
                    [data.pose[[e, t, 0]], data.pose[[e, t, 1]]],
                    [data.pose[[e, t - 1, 0]], data.pose[[e, t - 1, 1]]],
                );
                assert!(step <= preset.trajectory.speed_max_mps as f32 * dt * 1.001 + 1e-5, "step {step}");
            }
        }
    }

    #[test]
    fn an_episode_does_not_depend_on_how_many_are_generated() {
        let preset = challenging();
        let few = generate(&preset, 3, 5, || {});
        let more = generate(&preset, 3, 9, || {});
        assert_eq!(few, more.select(&[0, 1, 2, 3, 4]));
    }
}
