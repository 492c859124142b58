//! The field drive made as it plays: the same events, in the same order,
//! as [`super::simulate`], without holding the drive in memory, so a drive
//! of days (a soak) costs what a drive of a minute does.
//!
//! Each source of events (the pose unit, each anchor's radio) is its own
//! sequence in time, as in the eager simulation; the stream keeps each
//! one's next event and hands out the earliest (ties as the eager sort
//! breaks them: time, then poses before ranges, then radio id). The path's
//! arc-length table is drawn step by step as the sources reach it, from a
//! copy of the drive's generator, and forgotten behind the earliest source.

use std::collections::VecDeque;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use formats::eventlog::Event;
use formats::range::{planar_m, slant_m};
use formats::rng_for;

use super::{NANOS_PER_S, Scene, TRACK_DT_S, TrackWalk, on_loop, track_steps};
use crate::noise::{AnchorNoise, bearing_rad, in_view};
use crate::preset::FieldPreset;

/// The arc-length table drawn as far as it is read.
struct LazyTrack {
    rng: ChaCha8Rng,
    walk: TrackWalk,
    /// Steps in the whole drive's table (the eager table's length).
    steps: usize,
    /// Index of `arc_m[0]` in the whole table.
    base: usize,
    arc_m: VecDeque<f64>,
}

impl LazyTrack {
    fn value(&mut self, preset: &FieldPreset, k: usize) -> f64 {
        while self.base + self.arc_m.len() <= k {
            let s = self.walk.step(preset, &mut self.rng);
            self.arc_m.push_back(s);
        }
        self.arc_m[k - self.base]
    }

    /// As `Track::arc_at`.
    fn arc_at(&mut self, preset: &FieldPreset, t_s: f64) -> f64 {
        let k = ((t_s / TRACK_DT_S).floor() as usize).min(self.steps - 2);
        let f = t_s / TRACK_DT_S - k as f64;
        let (a, b) = (self.value(preset, k), self.value(preset, k + 1));
        a + f * (b - a)
    }

    /// Forget the steps before the one that holds `t_s` (no source reads
    /// earlier than the last event handed out).
    fn forget_before(&mut self, t_s: f64) {
        let k = ((t_s / TRACK_DT_S).floor() as usize).min(self.steps - 2);
        while self.base < k && !self.arc_m.is_empty() {
            self.arc_m.pop_front();
            self.base += 1;
        }
    }
}

/// An event and its place in the merged order: time, poses (0) before
/// ranges (1), radio id.
pub(crate) type Keyed = ((u64, u8, u32), Event);

/// The index of the source whose next event comes first (the first on a
/// tie, as the eager stable sort), `None` when every source is done.
pub(crate) fn earliest(pending: &[Option<Keyed>]) -> Option<usize> {
    let mut first: Option<(usize, (u64, u8, u32))> = None;
    for (i, p) in pending.iter().enumerate() {
        if let Some((key, _)) = p
            && first.is_none_or(|(_, k)| *key < k)
        {
            first = Some((i, *key));
        }
    }
    first.map(|(i, _)| i)
}

/// When one radio ranges: every `period_s` from `phase_s`, each tick
/// jittered, never before its last range nor past the drive's end.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RangeClock {
    period_s: f64,
    phase_s: f64,
    j: u64,
    last_s: Option<f64>,
}

impl RangeClock {
    /// A radio of `radio`'s rate, its own spread of it and phase drawn from `rng`.
    pub(crate) fn draw(radio: &crate::preset::Radio, rng: &mut ChaCha8Rng) -> Self {
        let period_s = 1.0 / (radio.rate_hz * (1.0 + radio.rate_spread * rng.random_range(-1.0..=1.0)));
        let phase_s = rng.random_range(0.0..period_s);
        Self { period_s, phase_s, j: 0, last_s: None }
    }

    /// The next tick's time, seconds (its jitter drawn from `rng`); `None`
    /// past `duration_s`.
    pub(crate) fn tick(&mut self, jitter_sd_s: f64, duration_s: f64, rng: &mut ChaCha8Rng) -> Option<f64> {
        let nominal_s = self.phase_s + self.j as f64 * self.period_s;
        if nominal_s >= duration_s {
            return None;
        }
        self.j += 1;
        let jitter_s = jitter_sd_s * rng.sample::<f64, _>(StandardNormal);
        Some((nominal_s + jitter_s).clamp(self.last_s.map_or(0.0, |l| l + 1e-6), duration_s - 1e-6))
    }

    /// A range taken at `t_s`: the time since the last one (a period for the first).
    pub(crate) fn ranged(&mut self, t_s: f64) -> f64 {
        let dt_s = self.last_s.map_or(self.period_s, |l| t_s - l);
        self.last_s = Some(t_s);
        dt_s
    }

    /// Skip the ticks of the next `seconds`.
    pub(crate) fn skip(&mut self, seconds: f64) {
        self.j += (seconds / self.period_s).floor() as u64;
    }
}

/// When the pose unit's fixes come: `fixes` of them at `rate_hz` from 0.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FixClock {
    rate_hz: f64,
    fixes: u64,
    next: u64,
}

impl FixClock {
    /// The fixes of `duration_s` seconds at `rate_hz`.
    pub(crate) fn new(rate_hz: f64, duration_s: f64) -> Self {
        Self { rate_hz, fixes: (duration_s * rate_hz).floor() as u64, next: 0 }
    }

    /// The next fix's time, nanoseconds; `None` after the last.
    pub(crate) fn tick(&mut self) -> Option<u64> {
        (self.next < self.fixes).then(|| {
            self.next += 1;
            ((self.next - 1) as f64 * NANOS_PER_S / self.rate_hz).round() as u64
        })
    }
}

/// A set of event sources merged in time: the pose unit (source 0) and
/// radios (source `1 + i`), each with its next event pending.
pub(crate) trait Sources {
    /// The pose unit's next fix.
    fn fix(&mut self) -> Option<Keyed>;
    /// Radio `i`'s next range.
    fn range(&mut self, i: usize) -> Option<Keyed>;
    /// Each source's next event.
    fn pending(&mut self) -> &mut Vec<Option<Keyed>>;

    /// Every source's first event.
    fn prime(&mut self) {
        let n = self.pending().len();
        let first = self.fix();
        self.pending()[0] = first;
        for i in 1..n {
            let next = self.range(i - 1);
            self.pending()[i] = next;
        }
    }

    /// The earliest pending event, its source's next put in its place.
    fn next_merged(&mut self) -> Option<Keyed> {
        let i = earliest(self.pending())?;
        let taken = self.pending()[i].take()?;
        let next = if i == 0 { self.fix() } else { self.range(i - 1) };
        self.pending()[i] = next;
        Some(taken)
    }
}

/// The pose unit's fix at `t_nanos` of an antenna at `antenna` heading
/// `heading` (navigation radians), with the unit's noise drawn from `rng`.
pub(crate) fn noisy_fix(
    p: &crate::preset::PoseOutput,
    frame: &formats::LocalFrame,
    t_nanos: u64,
    (antenna, heading): ([f64; 2], f64),
    rng: &mut ChaCha8Rng,
) -> Keyed {
    let noisy = [
        antenna[0] + p.position_sd_m * rng.sample::<f64, _>(StandardNormal),
        antenna[1] + p.position_sd_m * rng.sample::<f64, _>(StandardNormal),
    ];
    let heading_deg =
        (heading.to_degrees() + p.heading_sd_deg * rng.sample::<f64, _>(StandardNormal)).rem_euclid(360.0);
    let [lat_deg, lon_deg] = frame.to_geodetic(noisy);
    ((t_nanos, 0, 0), Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m: None })
}

/// One anchor's radio, one range after another.
struct Radio {
    id: u32,
    anchor: [f64; 2],
    dz: f64,
    rng: ChaCha8Rng,
    noise: AnchorNoise,
    clock: RangeClock,
}

/// The field drive as an iterator of events; see the module's words.
pub struct FieldStream {
    preset: FieldPreset,
    scene: Scene,
    duration_s: f64,
    header: std::vec::IntoIter<Event>,
    track: LazyTrack,
    /// The pose unit's generator (after the path's draws) and next fix.
    pose_rng: ChaCha8Rng,
    clock: FixClock,
    radios: Vec<Radio>,
    /// Each source's next event with its sort key: `[0]` the pose unit,
    /// `[1 + i]` anchor `i`.
    pending: Vec<Option<Keyed>>,
}

impl std::fmt::Debug for FieldStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FieldStream").field("duration_s", &self.duration_s).finish_non_exhaustive()
    }
}

impl FieldStream {
    /// `duration_s` seconds of the built-in loop past `preset`'s site under `seed`.
    pub fn new(preset: &FieldPreset, seed: u64, duration_s: f64) -> Self {
        let mut rng = rng_for(seed, 0);
        // The path is drawn first from the drive's generator and the fixes
        // after it: walk a copy through the whole path to reach the fixes'
        // draws, keeping nothing, and draw the path again as it is read.
        let track_rng = rng.clone();
        let steps = track_steps(duration_s);
        let mut walk = TrackWalk::start(preset, &mut rng);
        for _ in 0..steps {
            walk.step(preset, &mut rng);
        }
        let mut track_rng_after_start = track_rng;
        let walk = TrackWalk::start(preset, &mut track_rng_after_start);
        let track = LazyTrack { rng: track_rng_after_start, walk, steps, base: 0, arc_m: VecDeque::new() };
        let scene = super::field_scene(preset);
        let header = super::header(&scene).into_iter();
        let radio = &scene.radio;
        let radios = scene
            .anchors
            .iter()
            .enumerate()
            .map(|(i, (id, anchor, dz))| {
                let mut rng = rng_for(seed, 1 + i as u64);
                let offset = scene.noise.bias.offset_sd_m * rng.sample::<f64, _>(StandardNormal);
                let noise = AnchorNoise::new(&scene.noise, offset, &mut rng);
                let clock = RangeClock::draw(radio, &mut rng);
                Radio { id: *id, anchor: *anchor, dz: *dz, rng, noise, clock }
            })
            .collect::<Vec<_>>();
        let mut stream = Self {
            preset: preset.clone(),
            duration_s,
            header,
            track,
            pose_rng: rng,
            clock: FixClock::new(scene.pose.rate_hz, duration_s),
            pending: vec![None; 1 + radios.len()],
            radios,
            scene,
        };
        stream.prime();
        stream
    }

    /// Where the tag is at `t_s`, and the heading.
    fn tag_at(&mut self, t_s: f64) -> ([f64; 2], f64) {
        let (antenna, heading) = on_loop(&self.preset, self.track.arc_at(&self.preset, t_s));
        (self.scene.lever_arm.tag_from_antenna(antenna, heading), heading)
    }
}

impl Sources for FieldStream {
    fn fix(&mut self) -> Option<Keyed> {
        let t_nanos = self.clock.tick()?;
        let at = on_loop(&self.preset, self.track.arc_at(&self.preset, t_nanos as f64 / NANOS_PER_S));
        Some(noisy_fix(&self.scene.pose, &self.scene.frame, t_nanos, at, &mut self.pose_rng))
    }

    fn pending(&mut self) -> &mut Vec<Option<Keyed>> {
        &mut self.pending
    }

    /// Anchor `i`'s next range (as the eager loop draws it).
    fn range(&mut self, i: usize) -> Option<Keyed> {
        let (duration_s, max_range_m, jitter_sd_s) =
            (self.duration_s, self.scene.radio.max_range_m, self.scene.radio.jitter_sd_s);
        loop {
            let r = &mut self.radios[i];
            let t_s = r.clock.tick(jitter_sd_s, duration_s, &mut r.rng)?;
            let (tag, heading) = self.tag_at(t_s);
            let r = &mut self.radios[i];
            let horizontal = planar_m(tag, r.anchor);
            if horizontal > max_range_m {
                continue;
            }
            let dt_s = r.clock.ranged(t_s);
            let slant = slant_m(horizontal, r.dz);
            let noise_model = &self.scene.noise;
            let view = in_view(heading, bearing_rad(tag, r.anchor), noise_model.fov.half_angle_deg);
            let draw = r.noise.step(noise_model, &mut r.rng, dt_s, slant, view);
            if let Some(range) = draw.range_m {
                let t_nanos = (t_s * NANOS_PER_S).round() as u64;
                let labels = Some((draw.nlos, draw.burst));
                let id = r.id;
                return Some((
                    (t_nanos, 1, id),
                    Event::Range { t_nanos, anchor_id: id, range_m: range as f32, labels },
                ));
            }
        }
    }
}

impl Iterator for FieldStream {
    type Item = Event;

    fn next(&mut self) -> Option<Event> {
        if let Some(e) = self.header.next() {
            return Some(e);
        }
        // The next event's source draws its own next, from the path as far
        // as that event's time at the earliest: nothing before it is read again.
        let i = earliest(&self.pending)?;
        if let Some(((t_nanos, ..), _)) = &self.pending[i] {
            self.track.forget_before(*t_nanos as f64 / NANOS_PER_S);
        }
        self.next_merged().map(|(_, e)| e)
    }
}

/// The same drive as [`super::simulate`], made as it is read.
pub fn stream(preset: &FieldPreset, seed: u64, duration_s: f64) -> FieldStream {
    FieldStream::new(preset, seed, duration_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stream_is_the_eager_drive_event_for_event() {
        let preset = FieldPreset::builtin().expect("preset");
        for (seed, duration_s) in [(1, 0.5), (7, 60.0), (3, 241.3)] {
            let eager = super::super::simulate(&preset, seed, duration_s);
            let streamed: Vec<Event> = stream(&preset, seed, duration_s).collect();
            assert_eq!(eager.len(), streamed.len(), "seed {seed}, {duration_s} s");
            assert!(eager == streamed, "seed {seed}, {duration_s} s: the events differ");
        }
    }

    #[test]
    fn the_stream_keeps_little_of_the_path() {
        let preset = FieldPreset::builtin().expect("preset");
        let mut s = stream(&preset, 2, 3600.0);
        let mut most = 0;
        for _ in 0..200_000 {
            if s.next().is_none() {
                break;
            }
            most = most.max(s.track.arc_m.len());
        }
        // A lap is about a minute: the table never holds much more than that.
        assert!(most < 20_000, "{most} steps held");
    }
}
