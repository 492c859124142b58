//! Randomised work zones: each drive draws its own site, vehicle, radios and
//! noise from a layout id, so that a model can be trained on some layouts
//! and judged on others it has never seen.
//!
//! A site is one of six families (lane-closure taper, shoulder taper, lane
//! shift, rectangle, trapezoid, scattered), 4 to 12 cones 1 to 20 m apart,
//! each cone's antenna 0 to 2 m above the ground; the tag 0.5 to 2.5 m up on
//! a random lever arm; passes in both directions at 0.5 to 30 m/s, straight
//! or curved, at random lateral offsets, some with a stop; the whole scene
//! at a random place and orientation relative to the first fix. Radios have
//! their own rates, range limits and losses; the noise runs from near-clean
//! (a few centimetres, as good LOS ranges are) to bursty.
//!
//! Every radio also has a systematic error of its own, as real ones do
//! ([`SiteRadio`]): a bias and a scale error drawn from a distribution
//! ([`RadioDraw`]) that covers what `sim-feeder fit-radio` found in the LIAS
//! recordings, and a calibration's estimate of them, off by what a
//! calibration drive leaves. Half the drives are calibrated
//! ([`SiteDrive::calibrated`]): their ranges reach the denoiser corrected by
//! that estimate. The radios come from their own stream of the layout id, so
//! that a site's geometry is what it was before radios had errors.
//!
//! Layout ids from [`TEST_LAYOUTS_FROM`] up are the held-out test layouts:
//! nothing that trains may draw them ([`is_test_layout`]). No site is the
//! paper's trapezoid: a trapezoid within 20 % of its sides is redrawn.

use formats::eventlog::Event;
use formats::{LeverArm, LocalFrame, rng_for};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::field::{Scene, emit};
use crate::preset::FieldPreset;

/// Layout ids from here up are held out from training. Two ranges:
/// validation, `TEST_LAYOUTS_FROM..FINAL_TEST_LAYOUTS_FROM`, where every
/// choice of model, threshold or loss is made, and the final test range
/// from [`FINAL_TEST_LAYOUTS_FROM`], scored for reports and never used to
/// choose.
pub const TEST_LAYOUTS_FROM: u64 = 1_000_000;

/// Layout ids from here up are the final test range: scored for reports,
/// never used for a choice.
pub const FINAL_TEST_LAYOUTS_FROM: u64 = 2_000_000;

/// The seed one drive is simulated with under the run's `seed`: every
/// site gets noise streams of its own.
pub fn site_seed(seed: u64, layout_id: u64) -> u64 {
    seed.rotate_left(32) ^ layout_id
}

/// The distance a radio's bias is drawn at, metres: the LIAS fit's
/// (`presets/radio-lias.toml`, `scale_about_m`), where bias and scale are
/// least correlated.
pub const RADIO_BIAS_ABOUT_M: f64 = 4.22;

/// Whether `layout_id` is a held-out test layout.
pub fn is_test_layout(layout_id: u64) -> bool {
    layout_id >= TEST_LAYOUTS_FROM
}

/// Drives of noise severity below this are near-clean (30 % of them): ranges
/// good to a few centimetres, as good real LOS ranges are.
pub const NEAR_CLEAN_SEVERITY: f64 = 0.1;

/// Step of the vehicle's kinematics, seconds.
const DT_S: f64 = 0.01;
/// Longest drive, seconds.
const MAX_DRIVE_S: f64 = 900.0;
/// Lateral acceleration the vehicle turns with at most, m/s^2.
const MAX_LATERAL_MPS2: f64 = 3.0;
/// Speed in turnarounds at most, m/s.
const TURN_SPEED_MPS: f64 = 8.0;

/// The kinds of work zone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// Cones tapering across a lane, then along its closed length.
    LaneClosureTaper,
    /// A shorter taper across the shoulder.
    ShoulderTaper,
    /// A line of cones that shifts sideways half way.
    LaneShift,
    /// Cones around a rectangle.
    Rectangle,
    /// Four cones on a trapezoid (never the paper's).
    Trapezoid,
    /// Cones scattered over an area beside the road.
    Scattered,
}

/// Every family, in report order.
pub const FAMILIES: [Family; 6] = [
    Family::LaneClosureTaper,
    Family::ShoulderTaper,
    Family::LaneShift,
    Family::Rectangle,
    Family::Trapezoid,
    Family::Scattered,
];

impl Family {
    /// The name used in reports and files.
    pub fn name(self) -> &'static str {
        match self {
            Self::LaneClosureTaper => "lane-closure-taper",
            Self::ShoulderTaper => "shoulder-taper",
            Self::LaneShift => "lane-shift",
            Self::Rectangle => "rectangle",
            Self::Trapezoid => "trapezoid",
            Self::Scattered => "scattered",
        }
    }
}

/// One cone of a site.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SiteCone {
    /// Radio id.
    pub anchor_id: u32,
    /// [east, north] in the drive's local frame, metres.
    pub position_m: [f64; 2],
    /// Antenna height above the ground, metres.
    pub height_m: f64,
    /// Its radio's systematic error.
    pub radio: SiteRadio,
}

/// One radio's systematic error: it measures `scale * d + bias_m` (then
/// noise), and a calibration drive estimated `calibrated_scale` and
/// `calibrated_bias_m` (`conemap calibrate`'s convention, `d = (r - b) / s`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SiteRadio {
    /// Range scale (1 + the scale error).
    pub scale: f64,
    /// Error at zero range, metres.
    pub bias_m: f64,
    /// A calibration's estimate of `scale`.
    pub calibrated_scale: f64,
    /// A calibration's estimate of `bias_m`.
    pub calibrated_bias_m: f64,
    /// Whether a calibration drive fitted this radio (one in eight was not:
    /// a cone new to the fleet, corrected by the calibration's prior).
    pub fitted: bool,
}

/// The distribution a site's radios were drawn from: biases
/// `N(bias_mean_m, bias_sd_m)` at [`RADIO_BIAS_ABOUT_M`], scale errors
/// `N(scale_mean, scale_sd)`, and a calibration's errors `N(0,
/// residual_bias_sd_m)`, `N(0, residual_scale_sd)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RadioDraw {
    /// Mean bias, metres (0 to 0.35; LIAS: +0.18).
    pub bias_mean_m: f64,
    /// Spread of the biases, metres (0.02 to 0.12; LIAS: 0.063).
    pub bias_sd_m: f64,
    /// Mean scale error (-0.5 to +3 %; LIAS: +1.5 %).
    pub scale_mean: f64,
    /// Spread of the scale errors (0 to 2 %; LIAS: 1.2 %).
    pub scale_sd: f64,
    /// A calibration's bias error, metres (0.005 to 0.04: the LIAS fits of
    /// the two runs differ from the authors' by 0.032 m on average).
    pub residual_bias_sd_m: f64,
    /// A calibration's scale error (0.05 to 0.8 %: LIAS 0.83 % against the authors').
    pub residual_scale_sd: f64,
}

impl RadioDraw {
    fn draw(rng: &mut ChaCha8Rng) -> Self {
        Self {
            bias_mean_m: uniform(rng, 0.0, 0.35),
            bias_sd_m: uniform(rng, 0.02, 0.12),
            scale_mean: uniform(rng, -0.005, 0.03),
            scale_sd: uniform(rng, 0.0, 0.02),
            residual_bias_sd_m: uniform(rng, 0.005, 0.04),
            residual_scale_sd: uniform(rng, 0.0005, 0.008),
        }
    }

    /// One radio of this kind.
    fn radio(&self, rng: &mut ChaCha8Rng) -> SiteRadio {
        let normal = |rng: &mut ChaCha8Rng| -> f64 { rng.sample(rand_distr::StandardNormal) };
        let k = self.scale_mean + self.scale_sd * normal(rng);
        let at_about = self.bias_mean_m + self.bias_sd_m * normal(rng);
        // d + b + k (d - d0) = (1 + k) d + (b - k d0).
        let (scale, bias_m) = (1.0 + k, at_about - k * RADIO_BIAS_ABOUT_M);
        SiteRadio {
            scale,
            bias_m,
            calibrated_scale: scale + self.residual_scale_sd * normal(rng),
            calibrated_bias_m: bias_m + self.residual_bias_sd_m * normal(rng),
            fitted: rng.random_bool(7.0 / 8.0),
        }
    }
}

/// Where the vehicle heads next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Waypoint {
    at_m: [f64; 2],
    speed_mps: f64,
    /// Stop here this long first.
    stop_s: f64,
}

/// A drawn drive: the site, the vehicle, the radios and the noise.
#[derive(Debug, Clone, Serialize)]
pub struct SiteDrive {
    /// What it was drawn from.
    pub layout_id: u64,
    /// Its family.
    pub family: Family,
    /// The cones, in the local frame of `origin_lat_lon_deg`.
    pub cones: Vec<SiteCone>,
    /// Local frame origin, degrees.
    pub origin_lat_lon_deg: [f64; 2],
    /// The tag's antenna height above the ground, metres.
    pub tag_height_m: f64,
    /// The tag relative to the GNSS antenna.
    pub lever_arm: LeverArm,
    /// Noise severity in [0, 1]: 0 near-clean, 1 the preset's bursty field noise and more.
    pub severity: f64,
    /// What the radios' systematic errors were drawn from.
    pub radios: RadioDraw,
    /// Whether the drive's ranges are calibrated ([`Self::calibration`])
    /// before the denoiser in a dataset (half the drives).
    pub calibrated: bool,
    /// Passes and their speeds, m/s.
    pub pass_speeds_mps: Vec<f64>,
    /// Seconds of driving.
    pub duration_s: f64,
    #[serde(skip)]
    scene: Scene,
    #[serde(skip)]
    path: Vec<([f64; 2], f64)>,
    /// The cones in the site's own frame (x along its road, y away from
    /// the vehicle's passes), in the order of `cones`.
    #[serde(skip)]
    layout_m: Vec<[f64; 2]>,
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    rng.random_range(lo..=hi)
}

/// Cone positions of `family` in the site frame: x along the road, y to the
/// left of it, the road's centre line at y = 0, every cone at y >= 1.
fn layout(family: Family, rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
    let n = rng.random_range(4..=12usize);
    let spacing = uniform(rng, 1.0, 20.0).min(120.0 / n as f64);
    let line = |rng: &mut ChaCha8Rng, taper: usize, from_y: f64, to_y: f64| -> Vec<[f64; 2]> {
        let jitter = uniform(rng, 0.0, 0.2);
        (0..n)
            .map(|i| {
                let f = (i as f64 / taper.max(1) as f64).min(1.0);
                let y = from_y + f * (to_y - from_y);
                [i as f64 * spacing + jitter * uniform(rng, -1.0, 1.0), y + jitter * uniform(rng, -1.0, 1.0)]
            })
            .collect()
    };
    match family {
        Family::LaneClosureTaper => {
            let taper = rng.random_range(2..=n.min(6));
            let across = uniform(rng, 3.0, 3.7) + 1.2;
            line(rng, taper, 1.2, across)
        }
        Family::ShoulderTaper => {
            let taper = rng.random_range(2..=n.min(4));
            let (from, to) = (uniform(rng, 3.5, 4.5), uniform(rng, 1.0, 1.8));
            line(rng, taper, from, to)
        }
        Family::LaneShift => {
            let (a, b) = (uniform(rng, 1.0, 2.0), uniform(rng, 3.5, 5.5));
            let half = n / 2;
            let mut c = line(rng, 1, a, a);
            for (i, p) in c.iter_mut().enumerate().skip(half) {
                p[1] = if i == half { 0.5 * (a + b) } else { b };
            }
            c
        }
        Family::Rectangle => {
            let (w, h) = (uniform(rng, 3.0, 30.0), uniform(rng, 2.0, 10.0));
            let y0 = uniform(rng, 1.0, 6.0);
            let perimeter = 2.0 * (w + h);
            let k = n.clamp(4, 8);
            (0..k)
                .map(|i| {
                    let s = perimeter * i as f64 / k as f64;
                    if s < w {
                        [s, y0]
                    } else if s < w + h {
                        [w, y0 + s - w]
                    } else if s < 2.0 * w + h {
                        [w - (s - w - h), y0 + h]
                    } else {
                        [0.0, y0 + h - (s - 2.0 * w - h)]
                    }
                })
                .collect()
        }
        Family::Trapezoid => loop {
            let (long, short, h) = (uniform(rng, 4.0, 25.0), uniform(rng, 2.0, 15.0), uniform(rng, 2.0, 10.0));
            let near = |v: f64, paper: f64| (v / paper - 1.0).abs() < 0.2;
            if near(long, 8.07) && near(short, 2.69) && near(h, 5.13) {
                continue;
            }
            let y0 = uniform(rng, 1.0, 6.0);
            let c = long / 2.0;
            break vec![[0.0, y0], [long, y0], [c + short / 2.0, y0 + h], [c - short / 2.0, y0 + h]];
        },
        Family::Scattered => {
            let (w, h) = (uniform(rng, 10.0, 60.0), uniform(rng, 5.0, 20.0));
            let mut c: Vec<[f64; 2]> = Vec::with_capacity(n);
            for _ in 0..1000 {
                if c.len() == n {
                    break;
                }
                let p = [uniform(rng, 0.0, w), uniform(rng, 1.0, 1.0 + h)];
                if c.iter().all(|q| formats::range::planar_m(*q, p) >= 1.0) {
                    c.push(p);
                }
            }
            c
        }
    }
}

/// The noise of severity `u` in [0, 1], from the preset's field noise.
fn noise(base: &crate::preset::NoiseModel, u: f64, packet_loss: f64) -> crate::preset::NoiseModel {
    let mut m = *base;
    m.los.sigma_base_m = 0.02 + 0.06 * u;
    m.los.sigma_per_m = base.los.sigma_per_m * u;
    m.bias.offset_sd_m = 0.01 + (base.bias.offset_sd_m - 0.01).max(0.0) * u;
    m.bias.drift_sd_m_per_sqrt_s = base.bias.drift_sd_m_per_sqrt_s * u;
    m.outliers.prob = base.outliers.prob * u;
    m.nlos_burst.rate_hz = 1.5 * base.nlos_burst.rate_hz * u;
    m.outage_burst.rate_hz = base.outage_burst.rate_hz * u;
    m.fov.offset_m = base.fov.offset_m * u;
    m.fov.offset_sd_m = base.fov.offset_sd_m * u;
    m.packet_loss_prob = packet_loss;
    m
}

/// Draw the drive of `layout_id` (the same id always gives the same drive).
pub fn draw(layout_id: u64, base: &FieldPreset) -> SiteDrive {
    draw_with(layout_id, base, None, None)
}

/// What [`draw`] gives for `layout_id`, every pass driven at
/// `pass_speed_mps` instead of its drawn speed: the same site, radios,
/// vehicle and noise, and the passes laid out as for the drawn speeds
/// (the turns between them widen at speed), so that the same zone can be
/// mapped as a vehicle at road speed passes it.
pub fn draw_at_speed(layout_id: u64, pass_speed_mps: f64, base: &FieldPreset) -> SiteDrive {
    draw_with(layout_id, base, None, Some(pass_speed_mps))
}

/// A long lane closure: what [`draw`] gives for `layout_id` (its radios,
/// vehicle, noise and passes), but with `n_cones` cones `spacing_m` apart
/// (an eight-cone taper into the lane, then the closed length) and every
/// pass at `speed_mps`: more cones in range at once than a drawn site has.
pub fn draw_long_taper(
    layout_id: u64,
    n_cones: usize,
    spacing_m: f64,
    speed_mps: f64,
    base: &FieldPreset,
) -> SiteDrive {
    draw_with(layout_id, base, Some(LongTaper { n_cones, spacing_m, speed_mps }), None)
}

/// [`draw_long_taper`]'s overrides.
#[derive(Debug, Clone, Copy)]
struct LongTaper {
    n_cones: usize,
    spacing_m: f64,
    speed_mps: f64,
}

fn draw_with(layout_id: u64, base: &FieldPreset, long: Option<LongTaper>, pass_speed_mps: Option<f64>) -> SiteDrive {
    let mut rng = rng_for(layout_id, 0x5173);
    let drawn_family = FAMILIES[rng.random_range(0..FAMILIES.len())];
    let drawn_site = layout(drawn_family, &mut rng);
    let (family, site) = match long {
        None => (drawn_family, drawn_site),
        Some(l) => (
            Family::LaneClosureTaper,
            (0..l.n_cones).map(|i| [i as f64 * l.spacing_m, 1.0 + (i as f64 / 8.0).min(1.0) * 2.5]).collect(),
        ),
    };
    let length = site.iter().map(|p| p[0]).fold(0.0, f64::max);
    let centre = [length / 2.0, 0.0];

    let mut radio = base.radio;
    radio.rate_hz = uniform(&mut rng, 4.0, 20.0);
    radio.rate_spread = uniform(&mut rng, 0.0, 0.1);
    radio.max_range_m = uniform(&mut rng, 30.0, 100.0);
    let mut pose = base.pose;
    pose.position_sd_m = uniform(&mut rng, 0.01, 0.05);
    pose.heading_sd_deg = uniform(&mut rng, 0.1, 0.5);
    let severity = if rng.random_bool(0.3) {
        uniform(&mut rng, 0.0, NEAR_CLEAN_SEVERITY)
    } else {
        uniform(&mut rng, NEAR_CLEAN_SEVERITY, 1.0)
    };
    let packet_loss = uniform(&mut rng, 0.0, 0.1);
    let tag_height_m = uniform(&mut rng, 0.5, 2.5);
    let lever_arm = LeverArm { forward_m: uniform(&mut rng, -2.0, 3.0), right_m: uniform(&mut rng, -1.2, 1.2) };

    // Passes in the site frame: a line at a lateral offset, either way, maybe
    // bent, maybe with a stop by the site, then a turnaround.
    // Two to four passes, more (up to eight) while the drive is under 30 s.
    let passes = rng.random_range(2..=4usize);
    let mut waypoints = Vec::new();
    let mut pass_speeds_mps = Vec::with_capacity(passes);
    let mut estimate_s = 0.0;
    while pass_speeds_mps.len() < passes || (estimate_s < 30.0 && pass_speeds_mps.len() < 8) {
        let drawn_speed = (uniform(&mut rng, 0.5f64.ln(), 30.0f64.ln())).exp();
        let speed = long.map_or(drawn_speed, |l| l.speed_mps);
        // The path is laid out for the drawn speed; it is driven at the override.
        let driven = pass_speed_mps.unwrap_or(speed);
        pass_speeds_mps.push(driven);
        let reach = (radio.max_range_m * 0.8).min(speed * 20.0 + 15.0) + length / 2.0;
        let way = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let y = uniform(&mut rng, -6.0, 0.0);
        let bend = if rng.random_bool(0.5) { uniform(&mut rng, -6.0, 0.0) } else { 0.0 };
        let stop_s = if rng.random_bool(0.25) { uniform(&mut rng, 2.0, 10.0) } else { 0.0 };
        estimate_s += 2.0 * reach / speed + 10.0;
        let at = |f: f64, dy: f64| [centre[0] + way * f * reach, y + dy];
        waypoints.push(Waypoint { at_m: at(-1.0, 0.0), speed_mps: driven.min(TURN_SPEED_MPS), stop_s: 0.0 });
        waypoints.push(Waypoint { at_m: at(-0.5, bend * 0.5), speed_mps: driven, stop_s: 0.0 });
        waypoints.push(Waypoint { at_m: at(0.0, bend), speed_mps: driven, stop_s });
        waypoints.push(Waypoint { at_m: at(0.5, bend * 0.5), speed_mps: driven, stop_s: 0.0 });
        waypoints.push(Waypoint { at_m: at(1.0, 0.0), speed_mps: driven, stop_s: 0.0 });
    }
    let start =
        [waypoints[0].at_m[0] - 40.0 * (waypoints[1].at_m[0] - waypoints[0].at_m[0]).signum(), waypoints[0].at_m[1]];
    let path_site = drive_path(start, &waypoints, &mut rng);

    // The scene at a random place and orientation: the first fix at the
    // frame's origin (give or take), the road at any heading.
    let theta = uniform(&mut rng, 0.0, std::f64::consts::TAU);
    let shift = [uniform(&mut rng, -20.0, 20.0), uniform(&mut rng, -20.0, 20.0)];
    let (s, c) = theta.sin_cos();
    let place = |p: [f64; 2]| {
        let (x, y) = (p[0] - start[0], p[1] - start[1]);
        [c * x - s * y + shift[0], s * x + c * y + shift[1]]
    };
    // A site-frame direction (x along the road) turned into a navigation heading.
    let path: Vec<([f64; 2], f64)> =
        path_site.iter().map(|(p, h)| (place(*p), (h - theta).rem_euclid(std::f64::consts::TAU))).collect();
    let origin_lat_lon_deg = [uniform(&mut rng, -55.0, 55.0), uniform(&mut rng, -179.0, 179.0)];
    let mut ids: Vec<u32> = Vec::with_capacity(site.len());
    while ids.len() < site.len() {
        let id = rng.random_range(1..=0xFFFFu32);
        if !ids.contains(&id) {
            ids.push(id);
        }
    }
    let placed: Vec<([f64; 2], f64)> = site.iter().map(|p| (place(*p), uniform(&mut rng, 0.0, 2.0))).collect();
    // The radios from a stream of their own: the geometry above keeps its draws.
    let mut radio_rng = rng_for(layout_id, 0x5174);
    let radios = RadioDraw::draw(&mut radio_rng);
    let calibrated = radio_rng.random_bool(0.5);
    let cones: Vec<SiteCone> = placed
        .iter()
        .zip(&ids)
        .map(|(&(position_m, height_m), id)| SiteCone {
            anchor_id: *id,
            position_m,
            height_m,
            radio: radios.radio(&mut radio_rng),
        })
        .collect();
    let scene = Scene {
        frame: LocalFrame::new(origin_lat_lon_deg[0], origin_lat_lon_deg[1]),
        anchors: cones.iter().map(|c| (c.anchor_id, c.position_m, tag_height_m - c.height_m)).collect(),
        radios: cones.iter().map(|c| (c.radio.bias_m, c.radio.scale)).collect(),
        lever_arm,
        radio,
        pose,
        noise: noise(&base.noise, severity, packet_loss),
    };
    let duration_s = (path.len().saturating_sub(2)) as f64 * DT_S;
    SiteDrive {
        layout_id,
        family,
        cones,
        origin_lat_lon_deg,
        tag_height_m,
        lever_arm,
        severity,
        radios,
        calibrated,
        pass_speeds_mps,
        duration_s,
        scene,
        path,
        layout_m: site,
    }
}

/// The vehicle's GNSS antenna every [`DT_S`] from `start`, steering for each
/// waypoint in turn (heading rate bounded by the lateral acceleration, speed
/// by +2/-3 m/s^2), as (position, navigation heading) in the site frame,
/// where navigation heading 90 degrees is +x.
fn drive_path(start: [f64; 2], waypoints: &[Waypoint], rng: &mut ChaCha8Rng) -> Vec<([f64; 2], f64)> {
    let bearing = |from: [f64; 2], to: [f64; 2]| (to[0] - from[0]).atan2(to[1] - from[1]);
    let mut pos = start;
    let mut heading = bearing(start, waypoints[0].at_m);
    let mut speed = waypoints[0].speed_mps;
    let mut out = Vec::new();
    let mut next = 0;
    let mut stopped_s = 0.0;
    let mut on_it_s = 0.0;
    let wobble = uniform(rng, 0.0, 0.3);
    let mut t = 0.0;
    while next < waypoints.len() && t < MAX_DRIVE_S {
        out.push((pos, heading));
        let w = waypoints[next];
        let to = [w.at_m[0] - pos[0], w.at_m[1] - pos[1]];
        let distance = to[0].hypot(to[1]);
        let ahead = to[0] * heading.sin() + to[1] * heading.cos();
        // Reached, passed close by, or (circling it) given up on after 90 s.
        let reached = distance < (0.5 * speed).max(1.0) || (ahead < 0.0 && distance < 5.0) || on_it_s > 90.0;
        on_it_s += DT_S;
        let mut target = w.speed_mps * (1.0 + wobble * (0.2 * t).sin()).max(0.2);
        if reached && w.stop_s > stopped_s {
            target = 0.0;
            if speed == 0.0 {
                stopped_s += DT_S;
            }
        } else if reached {
            next += 1;
            stopped_s = 0.0;
            on_it_s = 0.0;
        }
        let error = formats::frame::angle_diff_rad(heading, bearing(pos, w.at_m));
        if error.abs() > 0.5 {
            // Slow for the turn, as a driver would (and so never circle a waypoint).
            target = target.min(TURN_SPEED_MPS * 0.5);
        }
        let accel = if target > speed { 2.0 } else { -3.0 };
        speed = if target > speed { (speed + accel * DT_S).min(target) } else { (speed + accel * DT_S).max(target) };
        let max_rate = (MAX_LATERAL_MPS2 / speed.max(0.1)).min(1.0);
        heading = (heading + (1.5 * error).clamp(-max_rate, max_rate) * DT_S).rem_euclid(std::f64::consts::TAU);
        pos = [pos[0] + speed * heading.sin() * DT_S, pos[1] + speed * heading.cos() * DT_S];
        t += DT_S;
    }
    out.push((pos, heading));
    out.push((pos, heading));
    out
}

impl SiteDrive {
    /// The cones in the site's own frame: x along its road, y away from the
    /// vehicle's passes (which run at y from -6 to 0), in the order of `cones`.
    pub fn layout_m(&self) -> &[[f64; 2]] {
        &self.layout_m
    }

    /// How the drive's radios range and how noisy they are.
    pub(crate) fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The drive's raw events under the run's `seed` (noise and radio
    /// timing, from [`site_seed`]: no two sites share a stream), header
    /// records (origin, true cones) first.
    pub fn simulate(&self, seed: u64) -> Vec<Event> {
        let seed = site_seed(seed, self.layout_id);
        let mut rng = rng_for(seed, 0);
        emit(&self.scene, &mut rng, seed, self.duration_s, |t_s| self.antenna_at(t_s))
    }

    /// The GNSS antenna's position and navigation heading `t_s` seconds in.
    fn antenna_at(&self, t_s: f64) -> ([f64; 2], f64) {
        let path = &self.path;
        let k = ((t_s / DT_S).floor().max(0.0) as usize).min(path.len() - 2);
        let f = (t_s / DT_S - k as f64).clamp(0.0, 1.0);
        let ((a, ha), (b, hb)) = (path[k], path[k + 1]);
        let h = ha + f * formats::frame::angle_diff_rad(ha, hb);
        ([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], h.rem_euclid(std::f64::consts::TAU))
    }

    /// The same drive with only the cones `ids` (the radios of the others
    /// off): the same vehicle, path and noise settings.
    pub fn only(mut self, ids: &[u32]) -> Self {
        // The radios go with the scene's anchors, in their order.
        let keep: Vec<bool> = self.scene.anchors.iter().map(|a| ids.contains(&a.0)).collect();
        let mut kept = keep.iter();
        self.scene.radios.retain(|_| kept.next().copied().unwrap_or(false));
        self.scene.anchors.retain(|a| ids.contains(&a.0));
        let mut kept = self.cones.iter().map(|c| ids.contains(&c.anchor_id)).collect::<Vec<_>>().into_iter();
        self.layout_m.retain(|_| kept.next().unwrap_or(false));
        self.cones.retain(|c| ids.contains(&c.anchor_id));
        self
    }

    /// The same drive with cones moved, as a crew moves them between
    /// passes: each `(radio id, [east, north] metres)` shifts that cone in
    /// the drive's frame. An id the site lacks is an error naming it.
    pub fn with_moved(mut self, moves: &[(u32, [f64; 2])]) -> Result<Self, String> {
        for (id, by) in moves {
            if !by.iter().all(|v| v.is_finite()) {
                return Err(format!("cone {id} moved by {by:?}: not a distance"));
            }
            let Some(i) = self.cones.iter().position(|c| c.anchor_id == *id) else {
                return Err(format!("layout {} has no cone with radio id {id}", self.layout_id));
            };
            let p = &mut self.cones[i].position_m;
            *p = [p[0] + by[0], p[1] + by[1]];
            self.scene.anchors[i].1 = *p;
        }
        Ok(self)
    }

    /// The true cones `(radio id, lat, lon)`, as the drive's header records give them.
    pub fn cones_geodetic(&self) -> Vec<(u32, f64, f64)> {
        self.cones
            .iter()
            .map(|c| {
                let [lat, lon] = self.scene.frame.to_geodetic(c.position_m);
                (c.anchor_id, lat, lon)
            })
            .collect()
    }

    /// What a calibration drive past these cones would have written
    /// (`conemap calibrate`): each radio's estimate, and a prior of the
    /// radio kind's typical error for radios without one.
    pub fn calibration(&self) -> calibration::Calibration {
        let r = &self.radios;
        let prior = calibration::file::Prior {
            bias_m: r.bias_mean_m - r.scale_mean * RADIO_BIAS_ABOUT_M,
            scale: 1.0 + r.scale_mean,
            bias_sd_m: r.bias_sd_m,
            scale_sd: r.scale_sd,
            anchors: self.cones.len() as u64,
        };
        let anchors = self
            .cones
            .iter()
            .filter(|c| c.radio.fitted)
            .map(|c| calibration::file::AnchorFit {
                id: c.anchor_id,
                bias_m: c.radio.calibrated_bias_m,
                scale: c.radio.calibrated_scale,
                bias_se_m: r.residual_bias_sd_m,
                scale_se: r.residual_scale_sd,
                ranges: 1000,
                residual_mad_m: 0.0,
            })
            .collect();
        calibration::Calibration::new(vec![format!("simulated site {}", self.layout_id)], Some(prior), anchors)
    }

    /// The drive's events as the denoiser sees them under `seed`: a
    /// calibrated drive's ranges corrected by [`Self::calibration`] (as
    /// `conemap run --calibration` corrects them), an uncalibrated one's as
    /// measured.
    pub fn simulate_as_seen(&self, seed: u64) -> Vec<Event> {
        let mut events = self.simulate(seed);
        if self.calibrated {
            let calibration = self.calibration();
            let mut corrector = calibration::Corrector::new(Some(&calibration));
            for e in &mut events {
                if let Event::Range { anchor_id, range_m, .. } = e {
                    *range_m = corrector.correct(*anchor_id, *range_m).0;
                }
            }
        }
        events
    }

    /// The same drive with radios that have no systematic error.
    pub fn without_radio_error(mut self) -> Self {
        for c in &mut self.cones {
            c.radio =
                SiteRadio { scale: 1.0, bias_m: 0.0, calibrated_scale: 1.0, calibrated_bias_m: 0.0, fitted: true };
        }
        self.scene.radios.clear();
        self
    }

    /// Height of the tag's antenna above each cone's, by radio id.
    pub fn height_differences_m(&self) -> Vec<(u32, f64)> {
        self.cones.iter().map(|c| (c.anchor_id, self.tag_height_m - c.height_m)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_moved_cone_is_where_the_drive_says_and_ranges_follow_it() {
        let drive = draw(TEST_LAYOUTS_FROM + 54, &base());
        let id = drive.cones[0].anchor_id;
        let before = drive.cones[0].position_m;
        let moved = drive.clone().with_moved(&[(id, [2.0, 0.0])]).expect("a cone of the site");
        assert_eq!(moved.cones[0].position_m, [before[0] + 2.0, before[1]]);
        assert_ne!(moved.simulate(3), drive.simulate(3), "its ranges change");
        assert!(drive.clone().with_moved(&[(0x1_0000, [1.0, 0.0])]).unwrap_err().contains("no cone"));
    }

    fn base() -> FieldPreset {
        FieldPreset::builtin().expect("preset")
    }

    #[test]
    fn a_layout_id_always_gives_the_same_drive_and_events() {
        let (a, b) = (draw(17, &base()), draw(17, &base()));
        assert_eq!(serde_json::to_string(&a).ok(), serde_json::to_string(&b).ok());
        assert_eq!(a.simulate(3), b.simulate(3));
        assert_ne!(a.simulate(3), a.simulate(4));
        assert_ne!(serde_json::to_string(&draw(18, &base())).ok(), serde_json::to_string(&a).ok());
    }

    #[test]
    fn drawn_sites_cover_every_family_within_their_bounds() {
        let mut seen = std::collections::BTreeSet::new();
        let mut near_clean = 0;
        for id in 0..120 {
            let d = draw(id, &base());
            seen.insert(d.family);
            near_clean += usize::from(d.severity < NEAR_CLEAN_SEVERITY);
            assert!((4..=12).contains(&d.cones.len()), "{id}: {} cones", d.cones.len());
            assert!(d.cones.iter().all(|c| (0.0..=2.0).contains(&c.height_m)));
            assert!((0.5..=2.5).contains(&d.tag_height_m));
            assert!(d.pass_speeds_mps.iter().all(|v| (0.5..=30.0).contains(v)));
            assert!(d.duration_s > 20.0 && d.duration_s <= MAX_DRIVE_S, "{id}: {} s", d.duration_s);
            for (i, a) in d.cones.iter().enumerate() {
                for b in &d.cones[i + 1..] {
                    assert!(
                        formats::range::planar_m(a.position_m, b.position_m) > 0.5,
                        "{id}: cones on top of each other"
                    );
                }
            }
        }
        assert_eq!(seen.len(), FAMILIES.len(), "{seen:?}");
        // About 30 % near-clean drives, the rest up to bursty.
        assert!((18..=54).contains(&near_clean), "{near_clean} of 120 near-clean");
    }

    #[test]
    fn a_site_at_another_speed_is_the_same_site_driven_faster() {
        for id in [3, 17, 40] {
            let (drawn, fast) = (draw(id, &base()), draw_at_speed(id, 25.0, &base()));
            assert_eq!(fast.cones, drawn.cones, "{id}: the same cones and radios");
            assert_eq!(
                (fast.lever_arm, fast.tag_height_m, fast.severity),
                (drawn.lever_arm, drawn.tag_height_m, drawn.severity)
            );
            assert_eq!(fast.pass_speeds_mps.len(), drawn.pass_speeds_mps.len(), "{id}: the same passes");
            assert!(fast.pass_speeds_mps.iter().all(|v| *v == 25.0));
            let top = fast.path.windows(2).map(|w| formats::range::planar_m(w[0].0, w[1].0) / DT_S).fold(0.0, f64::max);
            assert!(top > 20.0 && top <= 25.0 * 1.3 * 1.01, "{id}: top speed {top}");
        }
    }

    #[test]
    fn the_path_is_continuous_and_its_heading_follows_the_motion() {
        let d = draw(5, &base());
        for w in d.path.windows(2) {
            let step = formats::range::planar_m(w[0].0, w[1].0);
            assert!(step <= 30.0 * DT_S * 1.01, "jump of {step} m");
            if step > 1e-3 {
                let motion = (w[1].0[0] - w[0].0[0]).atan2(w[1].0[1] - w[0].0[1]);
                assert!(formats::frame::angle_diff_rad(motion, w[0].1).abs() < 0.05);
            }
        }
    }

    #[test]
    fn every_cone_is_ranged_and_ranges_are_slant_ranges() {
        let d = draw(3, &base());
        let events = d.simulate(1);
        let header: Vec<(u32, f64, f64)> = events
            .iter()
            .filter_map(|e| match *e {
                Event::Anchor { anchor_id, lat_deg, lon_deg } => Some((anchor_id, lat_deg, lon_deg)),
                _ => None,
            })
            .collect();
        assert_eq!(d.cones_geodetic(), header);
        for c in &d.cones {
            let n = events
                .iter()
                .filter(|e| matches!(e, Event::Range { anchor_id, .. } if *anchor_id == c.anchor_id))
                .count();
            assert!(n > 20, "cone {} ranged {n} times", c.anchor_id);
        }
        assert!(is_test_layout(TEST_LAYOUTS_FROM) && !is_test_layout(TEST_LAYOUTS_FROM - 1));
    }

    #[test]
    fn a_near_clean_drive_s_ranges_are_good_where_they_were_measured_not_at_the_close() {
        let (layout, d) = (0..100).map(|id| (id, draw(id, &base()))).find(|(_, d)| d.severity < 0.05).unwrap();
        // Without its radios' own errors (tested below): the noise alone.
        let d = d.without_radio_error();
        let heights: std::collections::BTreeMap<u32, f64> = d.height_differences_m().into_iter().collect();
        let events = d.simulate(1);
        let mae = |target| {
            let bins = crate::field::bin_drive(
                &base().binning,
                d.lever_arm,
                &|id| heights.get(&id).copied().unwrap_or(0.0),
                target,
                &events,
            )
            .unwrap();
            let data = bins.dataset;
            let (mut sum, mut n) = (0.0f64, 0usize);
            for ((m, o), g) in data.mask.iter().zip(&data.d_obs).zip(&data.d_gt) {
                if *m == 1 {
                    sum += f64::from((o - g).abs());
                    n += 1;
                }
            }
            sum / n as f64
        };
        let (close, measured) = (mae(formats::RangeTarget::Close), mae(formats::RangeTarget::Measured));
        // Good ranges are good to a few centimetres where they were measured;
        // at the close they are off by however far the tag moved since.
        assert!(measured < 0.06, "layout {layout}: {measured} m at the measurement");
        assert!(measured < close, "layout {layout}: {measured} m measured, {close} m at the close");
        // The measured dataset says where each range was measured: d_gt is the slant range from there.
        let bins = |target| {
            let h = |id: u32| heights.get(&id).copied().unwrap_or(0.0);
            crate::field::bin_drive(&base().binning, d.lever_arm, &h, target, &events).unwrap().dataset
        };
        assert_eq!(bins(formats::RangeTarget::Close).range_pose, None);
        let data = bins(formats::RangeTarget::Measured);
        let (mut checked, mut moved) = (0, 0);
        for ((e, t, s), m) in data.mask.indexed_iter() {
            if *m == 0 {
                continue;
            }
            let (at, pose) = (data.range_pose_at(e, t, s), [data.pose[[e, t, 0]], data.pose[[e, t, 1]]]);
            let planar = (at[0] - data.anchors[[e, s, 0]]).hypot(at[1] - data.anchors[[e, s, 1]]);
            let slant = planar.hypot(data.height[[e, s]]);
            assert!(
                (slant - data.d_gt[[e, t, s]]).abs() < 1e-3,
                "[{e}, {t}, {s}]: {slant} vs {}",
                data.d_gt[[e, t, s]]
            );
            checked += 1;
            moved += usize::from(at != pose);
        }
        assert!(checked > 100 && moved * 2 > checked, "{moved} of {checked} ranges measured off the bin's pose");
    }

    /// Each radio's `(true slant range, measured range)` pairs in `events`.
    fn ranges_against_truth(d: &SiteDrive, events: &[Event]) -> std::collections::BTreeMap<u32, (Vec<f64>, Vec<f64>)> {
        let dz: std::collections::BTreeMap<u32, f64> = d.height_differences_m().into_iter().collect();
        let mut pairs: std::collections::BTreeMap<u32, (Vec<f64>, Vec<f64>)> = Default::default();
        for e in events {
            let Event::Range { t_nanos, anchor_id, range_m, .. } = *e else { continue };
            let (antenna, heading) = d.antenna_at(t_nanos as f64 / 1e9);
            let tag = d.lever_arm.tag_from_antenna(antenna, heading);
            let cone = d.cones.iter().find(|c| c.anchor_id == anchor_id).expect("a cone of the site");
            let truth = formats::range::planar_m(tag, cone.position_m).hypot(dz[&anchor_id]);
            let p = pairs.entry(anchor_id).or_default();
            p.0.push(truth);
            p.1.push(f64::from(range_m));
        }
        pairs
    }

    #[test]
    fn radios_carry_the_error_they_were_drawn_with_and_the_draws_cover_the_lias_fit() {
        let draws: Vec<SiteDrive> = (0..200).map(|id| draw(id, &base())).collect();
        let span = |f: fn(&RadioDraw) -> f64| {
            draws
                .iter()
                .map(|d| f(&d.radios))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
        };
        // presets/radio-lias.toml: bias +0.182 m (sd 0.063), scale +1.47 % (sd 1.18 %).
        for (name, (lo, hi), fitted) in [
            ("bias mean", span(|r| r.bias_mean_m), 0.182),
            ("bias sd", span(|r| r.bias_sd_m), 0.063),
            ("scale mean", span(|r| r.scale_mean), 0.0147),
            ("scale sd", span(|r| r.scale_sd), 0.0118),
        ] {
            assert!(lo < 0.7 * fitted && hi > 1.3 * fitted, "{name}: drawn {lo}..{hi}, LIAS {fitted}");
        }
        let calibrated = draws.iter().filter(|d| d.calibrated).count();
        assert!((70..=130).contains(&calibrated), "{calibrated} of 200 calibrated");
        // The geometry is the layout's whatever its radios: the same as a
        // drive without them, and the radios' own stream gives the errors.
        assert_eq!(draws[3].cones[0].position_m, draw(3, &base()).without_radio_error().cones[0].position_m);

        // A near-clean drive's ranges against the truth: each radio's line is the one it was drawn with.
        let d = draws.iter().find(|d| d.severity < 0.05 && d.radios.scale_sd > 0.005).expect("a near-clean drive");
        let pairs = ranges_against_truth(d, &d.simulate(1));
        for c in &d.cones {
            let (x, y) = &pairs[&c.anchor_id];
            let fit = calibration::fit::huber_line(x, y, None);
            let (bias, scale) = (c.radio.bias_m, c.radio.scale);
            assert!(
                (fit.bias_m - bias).abs() < 0.04 && (fit.scale - scale).abs() < 0.004,
                "cone {}: fitted bias {} scale {}, drawn {bias} {scale}",
                c.anchor_id,
                fit.bias_m,
                fit.scale
            );
        }
    }

    #[test]
    fn a_calibrated_drive_is_seen_with_what_its_calibration_leaves() {
        let d = (0..200)
            .map(|id| draw(id, &base()))
            .find(|d| d.calibrated && d.severity < 0.05 && d.radios.bias_mean_m > 0.15)
            .expect("one");
        let calibration = d.calibration();
        calibration.check("simulated").expect("a valid calibration");
        let fitted = d.cones.iter().filter(|c| c.radio.fitted).count();
        assert_eq!(calibration.anchors.len(), fitted);
        let median_error = |events: &[Event]| {
            let pairs = ranges_against_truth(&d, events);
            let errors: Vec<f64> = pairs.values().flat_map(|(x, y)| x.iter().zip(y).map(|(t, r)| r - t)).collect();
            formats::stats::median(&errors)
        };
        let (measured, seen) = (median_error(&d.simulate(1)), median_error(&d.simulate_as_seen(1)));
        assert!(measured > 0.1, "measured ranges carry the radios' bias: {measured}");
        assert!(seen.abs() < 0.5 * measured, "the calibrated ranges: {seen} against {measured} as measured");
        // An uncalibrated drive is seen as measured.
        let u = (0..200).map(|id| draw(id, &base())).find(|d| !d.calibrated).expect("one");
        assert_eq!(u.simulate_as_seen(2), u.simulate(2));
        // Every site its own noise: the same run seed, different streams.
        assert_ne!(site_seed(1, 5), site_seed(1, 6));
        assert_ne!(site_seed(1, 5), site_seed(2, 5));
    }
}
