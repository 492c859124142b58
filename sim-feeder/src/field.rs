//! The `field` regime: the paper's four-cone trapezoid site beside a road,
//! driven past lap after lap at road speed.
//!
//! Unlike the episode regimes, this emits what the hardware emits: raw range
//! events from each anchor on its own clock (nominal rate with a per-anchor
//! spread, timing jitter, dropouts, a maximum range) and GNSS-antenna fixes
//! as latitude, longitude and heading. Ranges are 3D slant ranges between the
//! tag's and the anchors' heights, as a real radio measures them. The binner
//! library turns the stream into dataset episodes, exactly as the live
//! pipeline will.
//!
//! The vehicle drives a stadium loop: the near straight runs east along
//! north = 0 past the site (which stands north of it), a half-circle turn to
//! the south, the far straight back west, and a turn north again. The GNSS
//! antenna follows the centre line; the tag sits on the lever arm.

use binner::{Binner, BinnerConfig, BinnerCounters, Labels, PoseSample, RangeSample};
use formats::LocalFrame;
use formats::N_MAX_ANCHORS;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::noise::{AnchorNoise, bearing_rad, in_view};
use crate::preset::FieldPreset;
use formats::dataset::Dataset;
use formats::eventlog::Event;
use formats::range::{planar_m, planar_range, slant_m};
use formats::rng_for;

pub(crate) mod stream;
pub use stream::{FieldStream, stream};

const NANOS_PER_S: f64 = 1e9;
/// Step of the internal speed random walk, seconds.
const TRACK_DT_S: f64 = 0.01;

/// True anchor positions `(id, [east, north])` in the local frame.
pub fn anchor_positions(preset: &FieldPreset) -> Vec<(u32, [f64; 2])> {
    let s = &preset.site;
    let c = s.along_road_m;
    let (near, far) = (s.lane_offset_m, s.lane_offset_m + s.height_m);
    let corners = [
        [c - s.long_base_m / 2.0, near],
        [c + s.long_base_m / 2.0, near],
        [c + s.short_base_m / 2.0, far],
        [c - s.short_base_m / 2.0, far],
    ];
    s.anchor_ids.iter().copied().zip(corners).collect()
}

/// Antenna position and navigation heading at arc length `s_m` along the loop.
fn on_loop(preset: &FieldPreset, s_m: f64) -> ([f64; 2], f64) {
    use std::f64::consts::{FRAC_PI_2, PI, TAU};
    let (len, r) = (preset.drive.straight_m, preset.drive.turn_radius_m);
    let s = s_m.rem_euclid(2.0 * len + TAU * r);
    if s < len {
        ([s, 0.0], FRAC_PI_2)
    } else if s < len + PI * r {
        let th = (s - len) / r;
        ([len + r * th.sin(), -r + r * th.cos()], FRAC_PI_2 + th)
    } else if s < 2.0 * len + PI * r {
        ([len - (s - len - PI * r), -2.0 * r], 3.0 * FRAC_PI_2)
    } else {
        let th = (s - 2.0 * len - PI * r) / r;
        ([-r * th.sin(), -r - r * th.cos()], (3.0 * FRAC_PI_2 + th).rem_euclid(TAU))
    }
}

/// The speed random walk behind a drive: arc length at each
/// [`TRACK_DT_S`] step, drawn from the drive's generator.
struct TrackWalk {
    speed: f64,
    s: f64,
}

impl TrackWalk {
    fn start(preset: &FieldPreset, rng: &mut ChaCha8Rng) -> Self {
        let d = &preset.drive;
        Self { speed: rng.random_range(d.speed_min_mps..=d.speed_max_mps), s: 0.0 }
    }

    /// The arc length at this step; then one step on.
    fn step(&mut self, preset: &FieldPreset, rng: &mut ChaCha8Rng) -> f64 {
        let d = &preset.drive;
        let here = self.s;
        self.s += self.speed * TRACK_DT_S;
        let z: f64 = rng.sample(StandardNormal);
        self.speed =
            (self.speed + d.speed_sd_mps_per_sqrt_s * TRACK_DT_S.sqrt() * z).clamp(d.speed_min_mps, d.speed_max_mps);
        here
    }
}

/// Steps of the arc-length table for a drive of `duration_s`.
fn track_steps(duration_s: f64) -> usize {
    (duration_s / TRACK_DT_S).ceil() as usize + 2
}

/// Arc length against time: a bounded random walk in speed.
struct Track {
    arc_m: Vec<f64>,
}

impl Track {
    fn drive(preset: &FieldPreset, duration_s: f64, rng: &mut ChaCha8Rng) -> Self {
        let steps = track_steps(duration_s);
        let mut walk = TrackWalk::start(preset, rng);
        Self { arc_m: (0..steps).map(|_| walk.step(preset, rng)).collect() }
    }

    fn arc_at(&self, t_s: f64) -> f64 {
        let k = ((t_s / TRACK_DT_S).floor() as usize).min(self.arc_m.len() - 2);
        let f = t_s / TRACK_DT_S - k as f64;
        self.arc_m[k] + f * (self.arc_m[k + 1] - self.arc_m[k])
    }
}

/// Simulate `duration_s` seconds of driving: the log's events, header records
/// (origin, true anchors) first, then fixes and ranges in time order.
pub fn simulate(preset: &FieldPreset, seed: u64, duration_s: f64) -> Vec<Event> {
    let mut rng = rng_for(seed, 0);
    let track = Track::drive(preset, duration_s, &mut rng);
    emit(&field_scene(preset), &mut rng, seed, duration_s, |t_s| on_loop(preset, track.arc_at(t_s)))
}

/// The built-in site as the radios and the pose unit see it.
fn field_scene(preset: &FieldPreset) -> Scene {
    let dz = preset.site.tag_height_m - preset.site.anchor_height_m;
    Scene {
        frame: LocalFrame::new(preset.site.origin_lat_deg, preset.site.origin_lon_deg),
        anchors: anchor_positions(preset).into_iter().map(|(id, p)| (id, p, dz)).collect(),
        radios: Vec::new(),
        lever_arm: preset.lever_arm,
        radio: preset.radio,
        pose: preset.pose,
        noise: preset.noise,
    }
}

/// A drive's header records: the frame's origin, then each true anchor.
/// The times of the timed events (poses, ranges) of `events`, in order.
#[cfg(test)]
pub(crate) fn event_times(events: &[Event]) -> Vec<u64> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Pose { t_nanos, .. } | Event::Range { t_nanos, .. } => Some(*t_nanos),
            _ => None,
        })
        .collect()
}

fn header(scene: &Scene) -> Vec<Event> {
    let frame = scene.frame;
    let mut header = vec![Event::Origin { lat_deg: frame.origin_lat_deg(), lon_deg: frame.origin_lon_deg() }];
    for (id, p, _) in &scene.anchors {
        let [lat_deg, lon_deg] = frame.to_geodetic(*p);
        header.push(Event::Anchor { anchor_id: *id, lat_deg, lon_deg });
    }
    header
}

/// What the radios and the pose unit see of a drive, apart from the path.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    pub(crate) frame: LocalFrame,
    /// `(radio id, [east, north], tag height above the anchor's antenna)`.
    pub(crate) anchors: Vec<(u32, [f64; 2], f64)>,
    /// Each anchor's radio error `(bias at zero range m, scale)`, in the
    /// order of `anchors` (empty: the noise model's, if any).
    pub(crate) radios: Vec<(f64, f64)>,
    pub(crate) lever_arm: formats::LeverArm,
    pub(crate) radio: crate::preset::Radio,
    pub(crate) pose: crate::preset::PoseOutput,
    pub(crate) noise: crate::preset::NoiseModel,
}

/// The events of a drive whose GNSS antenna is at `antenna_at(t)` (position,
/// navigation heading): pose fixes drawn from `rng` (after the path's own
/// draws), each anchor's ranges from its own generator `rng_for(seed, 1 + i)`.
pub(crate) fn emit(
    scene: &Scene,
    rng: &mut ChaCha8Rng,
    seed: u64,
    duration_s: f64,
    antenna_at: impl Fn(f64) -> ([f64; 2], f64),
) -> Vec<Event> {
    let frame = scene.frame;
    let tag_at = |t_s: f64| {
        let (antenna, heading) = antenna_at(t_s);
        (scene.lever_arm.tag_from_antenna(antenna, heading), heading)
    };

    let mut header = header(scene);

    let mut timed: Vec<(u64, u8, u32, Event)> = Vec::new();
    let p = &scene.pose;
    let fixes = (duration_s * p.rate_hz).floor() as u64;
    for k in 0..fixes {
        let t_nanos = (k as f64 * NANOS_PER_S / p.rate_hz).round() as u64;
        let ((..), pose) = stream::noisy_fix(p, &frame, t_nanos, antenna_at(t_nanos as f64 / NANOS_PER_S), rng);
        timed.push((t_nanos, 0, 0, pose));
    }

    let radio = &scene.radio;
    let noise_model = &scene.noise;
    for (i, (id, anchor, dz)) in scene.anchors.iter().enumerate() {
        let mut rng = rng_for(seed, 1 + i as u64);
        let offset = noise_model.bias.offset_sd_m * rng.sample::<f64, _>(StandardNormal);
        let mut noise = AnchorNoise::new(noise_model, offset, &mut rng);
        if let Some(&(bias_m, scale)) = scene.radios.get(i) {
            noise.add_radio_error(bias_m, scale);
        }
        let mut clock = stream::RangeClock::draw(radio, &mut rng);
        // Jitter never reorders one anchor's events or crosses the drive's ends.
        while let Some(t_s) = clock.tick(radio.jitter_sd_s, duration_s, &mut rng) {
            let (tag, heading) = tag_at(t_s);
            let horizontal = planar_m(tag, *anchor);
            if horizontal > radio.max_range_m {
                continue;
            }
            let dt_s = clock.ranged(t_s);
            let slant = slant_m(horizontal, *dz);
            let view = in_view(heading, bearing_rad(tag, *anchor), noise_model.fov.half_angle_deg);
            let draw = noise.step(noise_model, &mut rng, dt_s, slant, view);
            if let Some(range) = draw.range_m {
                let t_nanos = (t_s * NANOS_PER_S).round() as u64;
                let labels = Some((draw.nlos, draw.burst));
                timed.push((t_nanos, 1, *id, Event::Range { t_nanos, anchor_id: *id, range_m: range as f32, labels }));
            }
        }
    }
    timed.sort_by_key(|(t, kind, id, _)| (*t, *kind, *id));
    header.extend(timed.into_iter().map(|(.., e)| e));
    header
}

/// The event log cannot be made into episodes.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FieldError {
    /// No `origin` record before the first fix.
    #[error("the event log has no `origin` record before its first pose")]
    NoOrigin,
    /// A slot's anchor has no `anchor` record, so its true position is unknown.
    #[error("anchor {anchor_id} ranged but the log gives no true position for it")]
    UnknownAnchor {
        /// Radio id.
        anchor_id: u32,
    },
}

/// Binned field data.
#[derive(Debug, Clone)]
pub struct FieldBins {
    /// All full episodes, in time order.
    pub dataset: Dataset,
    /// What the binner took and refused.
    pub counters: BinnerCounters,
    /// Windows left out because a bin in them had no pose.
    pub windows_without_pose: usize,
}

/// Summary of a binned field run for `meta.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FieldSummary {
    /// Binner counters.
    pub counters: BinnerCounters,
    /// Windows left out for a missing pose.
    pub windows_without_pose: usize,
    /// True anchors, local frame.
    pub anchors_local_m: Vec<(u32, [f64; 2])>,
}

/// Bin an event log with the binner library and cut it into episodes of
/// `binning.episode_bins` bins; every anchor's antenna is at the preset's
/// height, so the true ranges are slant ranges over the same height, taken
/// at `target`.
pub fn bin_events(
    preset: &FieldPreset,
    target: formats::RangeTarget,
    events: &[Event],
) -> Result<FieldBins, FieldError> {
    let dz = preset.site.tag_height_m - preset.site.anchor_height_m;
    bin_drive(&preset.binning, preset.lever_arm, &|_| dz, target, events)
}

/// [`bin_events`] for any drive: `binning` and `lever_arm` as the vehicle
/// had them, `height_m(anchor id)` the tag's antenna height above that
/// anchor's (the true range `d_gt` is the slant range over it, and the
/// dataset's `height` array holds it). `target` says where `d_gt` is taken
/// for a slot that holds a range: at the bin's close, or where the tag was
/// when that range was measured ([`formats::RangeTarget`]); slots without
/// one take it at the close.
pub fn bin_drive(
    binning: &crate::preset::FieldBinning,
    lever_arm: formats::LeverArm,
    height_m: &dyn Fn(u32) -> f64,
    target: formats::RangeTarget,
    events: &[Event],
) -> Result<FieldBins, FieldError> {
    let config = BinnerConfig {
        bin_width_nanos: (binning.bin_s * NANOS_PER_S).round() as u64,
        slots: N_MAX_ANCHORS,
        lever_arm,
        allowed_lateness_nanos: 0,
        max_pose_gap_nanos: (binning.max_pose_gap_s * NANOS_PER_S).round() as u64,
    };
    let mut binner = Binner::new(config);
    let mut frame = None;
    let mut truth: Vec<(u32, [f64; 2])> = Vec::new();
    let mut bins = Vec::new();
    for event in events {
        match *event {
            Event::Origin { lat_deg, lon_deg } => frame = Some(LocalFrame::new(lat_deg, lon_deg)),
            Event::Anchor { anchor_id, lat_deg, lon_deg } => {
                let f = frame.ok_or(FieldError::NoOrigin)?;
                truth.push((anchor_id, f.to_local(lat_deg, lon_deg)));
            }
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m } => {
                let f = frame.ok_or(FieldError::NoOrigin)?;
                let [east_m, north_m] = f.to_local(lat_deg, lon_deg);
                // Refusals are counted by the binner and reported in meta.json.
                let _ = binner.push_pose(PoseSample {
                    t_nanos,
                    east_m,
                    north_m,
                    heading_rad: heading_deg.to_radians(),
                    sigma_m: sigma_m.unwrap_or(0.0),
                });
            }
            Event::Range { t_nanos, anchor_id, range_m, labels } => {
                let (nlos, burst) = labels.unwrap_or((false, false));
                let _ = binner.push_range(RangeSample { t_nanos, anchor_id, range_m, labels: Labels { nlos, burst } });
            }
        }
        bins.extend(std::iter::from_fn(|| binner.pop_ready()));
    }
    bins.extend(std::iter::from_fn(|| binner.pop_flush()));

    let per = binning.episode_bins as usize;
    let windows: Vec<&[binner::Bin]> = bins.chunks_exact(per).collect();
    let full: Vec<&[binner::Bin]> = windows.iter().copied().filter(|w| w.iter().all(|b| b.pose.is_some())).collect();
    let mut data = Dataset::zeros(full.len(), per, N_MAX_ANCHORS);
    if target == formats::RangeTarget::Measured {
        data.range_pose = Some(ndarray::Array4::zeros((full.len(), per, N_MAX_ANCHORS, 2)));
    }
    for (e, window) in full.iter().enumerate() {
        data.episode[e] = e as u32;
        let Some(last) = window.last() else { continue };
        let mut anchors = [None; N_MAX_ANCHORS];
        let mut heights = [0.0f64; N_MAX_ANCHORS];
        for (slot, owner) in last.owners.iter().enumerate() {
            let Some(id) = owner else { continue };
            let Some((_, p)) = truth.iter().find(|(a, _)| a == id) else {
                return Err(FieldError::UnknownAnchor { anchor_id: *id });
            };
            let a = [p[0] as f32, p[1] as f32];
            anchors[slot] = Some(a);
            heights[slot] = height_m(*id);
            data.height[[e, slot]] = heights[slot] as f32;
            data.slot_valid[[e, slot]] = 1;
            data.anchors[[e, slot, 0]] = a[0];
            data.anchors[[e, slot, 1]] = a[1];
        }
        data.n_anchors[e] = anchors.iter().flatten().count() as u8;
        for (t, bin) in window.iter().enumerate() {
            let Some(pose) = bin.pose else { continue };
            let p = [pose.tag_m[0] as f32, pose.tag_m[1] as f32];
            data.pose[[e, t, 0]] = p[0];
            data.pose[[e, t, 1]] = p[1];
            if let Some(range_pose) = data.range_pose.as_mut() {
                // The bin's pose on the slots without a range (padded ones too).
                range_pose.slice_mut(ndarray::s![e, t, .., 0]).fill(p[0]);
                range_pose.slice_mut(ndarray::s![e, t, .., 1]).fill(p[1]);
            }
            for (slot, anchor) in anchors.iter().enumerate() {
                let Some(a) = anchor else { continue };
                let at = match (target, bin.slots[slot], bin.range_tag_m[slot]) {
                    (formats::RangeTarget::Measured, Some(_), Some(m)) => [m[0] as f32, m[1] as f32],
                    _ => p,
                };
                data.d_gt[[e, t, slot]] = slant_m(f64::from(planar_range(at, *a)), heights[slot]) as f32;
                if let Some(range_pose) = data.range_pose.as_mut() {
                    range_pose[[e, t, slot, 0]] = at[0];
                    range_pose[[e, t, slot, 1]] = at[1];
                }
                if let Some(r) = bin.slots[slot] {
                    data.mask[[e, t, slot]] = 1;
                    data.d_obs[[e, t, slot]] = r.range_m;
                    data.nlos[[e, t, slot]] = u8::from(r.labels.nlos);
                    data.burst[[e, t, slot]] = u8::from(r.labels.burst);
                }
            }
        }
    }
    Ok(FieldBins { dataset: data, counters: *binner.counters(), windows_without_pose: windows.len() - full.len() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use formats::eventlog::{parse_text, to_text};
    use std::path::Path;

    fn field() -> FieldPreset {
        FieldPreset::builtin().expect("preset")
    }

    #[test]
    fn the_loop_is_continuous() {
        let preset = field();
        let lap = 2.0 * preset.drive.straight_m + std::f64::consts::TAU * preset.drive.turn_radius_m;
        let mut prev = on_loop(&preset, 0.0);
        for k in 1..=20_000 {
            let here = on_loop(&preset, lap * k as f64 / 20_000.0);
            let step = planar_m(prev.0, here.0);
            assert!(step < lap / 20_000.0 * 1.01, "jump of {step} m at step {k}");
            // Heading points along the motion.
            let motion = bearing_rad(prev.0, here.0);
            assert!(formats::frame::angle_diff_rad(motion, here.1).abs() < 0.01, "heading off at step {k}");
            prev = here;
        }
    }

    #[test]
    fn the_site_is_the_papers_trapezoid() {
        let a = anchor_positions(&field());
        let side = |i: usize, j: usize| planar_m(a[i].1, a[j].1);
        assert!((side(0, 1) - 8.07).abs() < 1e-9);
        assert!((side(2, 3) - 2.69).abs() < 1e-9);
        assert!((a[3].1[1] - a[0].1[1] - 5.13).abs() < 1e-9);
    }

    #[test]
    fn events_are_time_ordered_and_ranges_are_slant_ranges() {
        let preset = field();
        let events = simulate(&preset, 4, 30.0);
        let times = event_times(&events);
        assert!(times.windows(2).all(|w| w[0] <= w[1]));
        let ranges = events.iter().filter(|e| matches!(e, Event::Range { .. })).count();
        // The site is within radio range for roughly a third of each lap.
        assert!(ranges > 200, "only {ranges} ranges in 30 s");
        // No range closer than the tag's height above the anchors.
        assert!(events.iter().all(|e| match e {
            Event::Range { range_m, labels: Some((false, false)), .. } => f64::from(*range_m) > 0.5,
            _ => true,
        }));
    }

    #[test]
    fn binned_episodes_follow_the_format_and_see_the_site() {
        let preset = field();
        let text = to_text(&simulate(&preset, 9, 120.0));
        let events = parse_text(&text).expect("own log parses");
        let bins = bin_events(&preset, formats::RangeTarget::Close, &events).expect("bins");
        let data = &bins.dataset;
        data.validate(Path::new("field")).expect("valid");
        assert!(data.shape().episodes >= 10, "{:?}", data.shape());
        assert_eq!(bins.counters.ranges_rejected_late, 0);
        assert_eq!(bins.counters.ranges_binned, bins.counters.ranges_accepted);
        // Passing the site, all four anchors are seen within a bin or two.
        let observed = data.mask.sum_axis(ndarray::Axis(1));
        assert!(observed.iter().any(|&c| c > 30), "an episode with plenty of ranges to one anchor");
        assert!(data.n_anchors.iter().any(|&n| n == 4));
        // Observed ranges are close to truth where the sample is clean.
        let mut errs = Vec::new();
        for ((idx, &m), &n) in data.mask.indexed_iter().zip(data.nlos.iter()) {
            if m == 1 && n == 0 && data.burst[idx] == 0 {
                errs.push((data.d_obs[idx] - data.d_gt[idx]).abs());
            }
        }
        errs.sort_by(f32::total_cmp);
        let median = errs[errs.len() / 2];
        assert!(median < 1.0, "median clean error {median} m");
    }
}
