//! A day on the road: one drive of hours down a road past many held-out
//! work zones kilometres apart, out and back, made as it plays.
//!
//! The road is a chain of straights and gentle arcs (curvature at most
//! [`MAX_CURVATURE_PER_M`]). The vehicle drives its lane out at 15 to 30 m/s
//! (a random walk), turns at the far end onto the other lane, [`LANE_M`] to
//! its left, and drives back for the rest of the drive: a zone is passed
//! twice, once from each lane, unless the way back ends before it.
//!
//! Each zone is a held-out randomised site ([`crate::sites::draw`],
//! consecutive layout ids): its cones (the site's x along the road, its y
//! away from it) beside the road at a station of their own, right of the
//! outbound lane or left of the return lane, with the site's own radios
//! (rate, reach, systematic errors) and noise, but for one thing: a
//! radio's bias drift reverts to its offset over [`DRIFT_REVERSION_S`]
//! (the site's random walk over the minutes of a site drive, bounded over
//! the hours between a zone's two passes; a random walk would have moved
//! it by `0.42 * severity` m in two hours, farther than real radios' whole
//! bias). In a share of the zones the
//! crew moves one cone while the vehicle turns: the header records where
//! every cone is at the end of the drive, and [`Route::zones`] says which
//! cone moved and from where.
//!
//! The events are made as they are read ([`RouteStream`]): each source (the
//! pose unit, every cone's radio) is its own sequence in time, the earliest
//! handed out first (ties: poses before ranges, then radio id). A radio out
//! of reach skips ahead by the time the vehicle needs to come into reach, so
//! hours of driving past a few hundred cones cost seconds to make.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use formats::eventlog::Event;
use formats::range::{planar_m, slant_m};
use formats::{LeverArm, LocalFrame, rng_for};

use crate::field::stream::{FixClock, Keyed, RangeClock, Sources, noisy_fix};
use crate::noise::{AnchorNoise, bearing_rad, in_view};
use crate::preset::{FieldPreset, NoiseModel, PoseOutput, Radio};
use crate::sites::{self, TEST_LAYOUTS_FROM};

/// The sharpest bend of the road, 1/m (a 600 m radius: a rural highway).
pub const MAX_CURVATURE_PER_M: f64 = 1.0 / 600.0;
/// From the outbound lane's centre to the return lane's, metres.
pub const LANE_M: f64 = 3.6;
/// The vehicle's speed bounds, m/s.
pub const SPEED_MPS: (f64, f64) = (15.0, 30.0);
/// Speed through the turn at the far end, m/s.
const TURN_SPEED_MPS: f64 = 3.0;
/// The turn's duration: a half circle from one lane's centre to the other's.
const TURN_S: f64 = std::f64::consts::PI * LANE_M / 2.0 / TURN_SPEED_MPS;
/// No vehicle moves faster than this, m/s: how far a radio out of reach may skip.
const SKIP_SPEED_MPS: f64 = 45.0;
/// Nearest a zone sits to either end of the road, metres.
const END_MARGIN_M: f64 = 400.0;
/// A radio's bias drift reverts to its offset with this time constant on a
/// route, seconds ([`crate::preset::Bias::drift_reversion_s`]).
pub const DRIFT_REVERSION_S: f64 = 600.0;

/// How far a moved cone moves, metres.
pub const MOVE_M: f64 = 2.0;

const NANOS_PER_S: f64 = 1e9;

/// What to drive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RouteConfig {
    /// Work zones along the road.
    pub zones: usize,
    /// The first zone's layout id; zone `k` is layout `first_layout + k`
    /// (held-out ids only: from [`TEST_LAYOUTS_FROM`]).
    pub first_layout: u64,
    /// The whole drive, out and back, seconds.
    pub duration_s: f64,
    /// Share of the zones in which the crew moves one cone while the
    /// vehicle turns (0 to 1).
    pub moved_share: f64,
}

impl Default for RouteConfig {
    /// Four hours past 24 zones of the test range, a quarter with a cone moved.
    fn default() -> Self {
        Self {
            zones: 24,
            first_layout: sites::FINAL_TEST_LAYOUTS_FROM + 500,
            duration_s: 4.0 * 3600.0,
            moved_share: 0.25,
        }
    }
}

/// One cone of the route.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RouteCone {
    /// Radio id (unique over the route).
    pub anchor_id: u32,
    /// Where it is at the end of the drive, east/north metres in the route's frame.
    pub position_m: [f64; 2],
    /// Where it was before the crew moved it (the same where it did not move).
    pub first_position_m: [f64; 2],
    /// Antenna height above the road, metres.
    pub height_m: f64,
    /// Its radio's systematic error (the site's draw).
    pub radio: sites::SiteRadio,
}

/// One work zone of the route.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RouteZone {
    /// Its place in the route, from 0 (nearest the start).
    pub index: usize,
    /// The held-out layout it was drawn from.
    pub layout_id: u64,
    /// The layout's site family.
    pub family: String,
    /// Where along the road its middle is, metres from the start.
    pub station_m: f64,
    /// `right` of the outbound lane, or `left` of the return lane.
    pub side: &'static str,
    /// Its cones.
    pub cones: Vec<RouteCone>,
    /// How its radios range and how noisy they are.
    #[serde(skip)]
    radios: ZoneRadios,
    /// The radio id of the cone the crew moved while the vehicle turned.
    pub moved: Option<u32>,
}

/// A stretch of road of constant curvature.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    start_m: f64,
    at_m: [f64; 2],
    /// Direction at its start, radians anticlockwise from east.
    direction_rad: f64,
    curvature_per_m: f64,
}

/// The road's centreline of the outbound lane, by station.
#[derive(Debug, Clone, PartialEq)]
struct Road {
    segments: Vec<Segment>,
}

impl Road {
    /// A road at least `length_m` long from the frame's origin, heading `direction_rad`.
    fn draw(length_m: f64, direction_rad: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut segments = Vec::new();
        let (mut start_m, mut at_m, mut direction) = (0.0, [0.0, 0.0], direction_rad);
        while start_m <= length_m + 1.0 {
            let curvature_per_m =
                if rng.random_bool(0.4) { 0.0 } else { rng.random_range(-MAX_CURVATURE_PER_M..=MAX_CURVATURE_PER_M) };
            let length = rng.random_range(400.0..2500.0);
            let segment = Segment { start_m, at_m, direction_rad: direction, curvature_per_m };
            (at_m, direction) = segment.at(start_m + length);
            segments.push(segment);
            start_m += length;
        }
        Self { segments }
    }

    /// Position and direction (radians anticlockwise from east) at `station_m`.
    fn at(&self, station_m: f64) -> ([f64; 2], f64) {
        let k = self.segments.partition_point(|s| s.start_m <= station_m).saturating_sub(1);
        self.segments[k].at(station_m)
    }
}

impl Segment {
    fn at(&self, station_m: f64) -> ([f64; 2], f64) {
        let d = station_m - self.start_m;
        let (k, a) = (self.curvature_per_m, self.direction_rad);
        if k.abs() < 1e-12 {
            ([self.at_m[0] + d * a.cos(), self.at_m[1] + d * a.sin()], a)
        } else {
            let b = a + k * d;
            ([self.at_m[0] + (b.sin() - a.sin()) / k, self.at_m[1] - (b.cos() - a.cos()) / k], b)
        }
    }
}

/// One zone's radios: how they range and how noisy they are.
#[derive(Debug, Clone, PartialEq)]
struct ZoneRadios {
    radio: Radio,
    noise: NoiseModel,
}

/// The whole drive: road, zones, vehicle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Route {
    /// What was asked for.
    pub config: RouteConfig,
    /// The frame's origin, WGS84 degrees.
    pub origin_lat_lon_deg: [f64; 2],
    /// The tag's antenna height above the road, metres.
    pub tag_height_m: f64,
    /// Tag against the GNSS antenna.
    pub lever_arm: LeverArm,
    /// How far out the vehicle drives before it turns, metres.
    pub length_m: f64,
    /// When it turns, seconds from the start.
    pub turn_at_s: f64,
    /// The zones, nearest the start first.
    pub zones: Vec<RouteZone>,
    #[serde(skip)]
    road: Road,
    /// Distance driven at each whole second (the speed is constant within one).
    #[serde(skip)]
    driven_m: Vec<f64>,
    #[serde(skip)]
    pose: PoseOutput,
}

/// A route that cannot be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RouteError {
    /// A zone's layout id is a training id.
    #[error("layout {0} is a training layout: a route passes held-out layouts (from {TEST_LAYOUTS_FROM}) only")]
    TrainingLayout(u64),
    /// Too short a drive for its zones.
    #[error(
        "a {duration_s} s drive reaches {length_m:.0} m out: too short for {zones} zones {END_MARGIN_M} m from its ends"
    )]
    TooShort {
        /// Seconds asked for.
        duration_s: f64,
        /// How far out it reached.
        length_m: f64,
        /// Zones asked for.
        zones: usize,
    },
    /// A setting outside its range.
    #[error("{0}")]
    Setting(String),
    /// A zone asked for by layout that the route does not pass.
    #[error("the route passes layouts {first}..{} only, not {layout_id}", first + *zones as u64 - 1)]
    NoSuchZone {
        /// The layout asked for.
        layout_id: u64,
        /// The route's first layout.
        first: u64,
        /// Its zones.
        zones: usize,
    },
}

impl Route {
    /// The route of `config` over `base`'s vehicle and noise (every draw from
    /// the first layout id: the same config gives the same route).
    pub fn draw(config: &RouteConfig, base: &FieldPreset) -> Result<Self, RouteError> {
        if config.zones == 0 || !(config.duration_s.is_finite() && config.duration_s > 0.0) {
            return Err(RouteError::Setting(format!(
                "a route needs at least one zone and a positive duration, not {} zones over {} s",
                config.zones, config.duration_s
            )));
        }
        if !(0.0..=1.0).contains(&config.moved_share) {
            return Err(RouteError::Setting(format!("moved_share {} is not a share in 0..=1", config.moved_share)));
        }
        let last = config.first_layout + config.zones as u64 - 1;
        if let Some(id) = [config.first_layout, last].into_iter().find(|id| !sites::is_test_layout(*id)) {
            return Err(RouteError::TrainingLayout(id));
        }
        let mut rng = rng_for(config.first_layout, 0x2007E);
        // The crew's moves from a stream of their own: the share moved changes no zone's place.
        let mut move_rng = rng_for(config.first_layout, 0x0200_7E30);
        let turn_at_s = (config.duration_s - TURN_S).max(0.0) / 2.0;
        // The distance driven, a second at a time.
        let seconds = config.duration_s.ceil() as usize + 1;
        let mut driven_m = Vec::with_capacity(seconds + 1);
        let (mut d, mut v) = (0.0, rng.random_range(SPEED_MPS.0..SPEED_MPS.1));
        for _ in 0..=seconds {
            driven_m.push(d);
            d += v;
            v = (v + 0.3 * rng.sample::<f64, _>(StandardNormal)).clamp(SPEED_MPS.0, SPEED_MPS.1);
        }
        let length_m = interpolate(&driven_m, turn_at_s);
        if length_m < 2.0 * END_MARGIN_M + config.zones as f64 * 50.0 {
            return Err(RouteError::TooShort { duration_s: config.duration_s, length_m, zones: config.zones });
        }
        let road = Road::draw(length_m, rng.random_range(0.0..std::f64::consts::TAU), &mut rng);
        let tag_height_m = rng.random_range(0.5..2.5);
        let lever_arm = LeverArm { forward_m: rng.random_range(-2.0..3.0), right_m: rng.random_range(-1.2..1.2) };
        let mut pose = base.pose;
        pose.position_sd_m = rng.random_range(0.01..0.05);
        pose.heading_sd_deg = rng.random_range(0.1..0.5);
        let origin_lat_lon_deg = [rng.random_range(-55.0..55.0), rng.random_range(-179.0..179.0)];

        let usable = length_m - 2.0 * END_MARGIN_M;
        let mut used_ids = std::collections::BTreeSet::new();
        let mut zones = Vec::new();
        for index in 0..config.zones {
            let layout_id = config.first_layout + index as u64;
            let site = sites::draw(layout_id, base);
            let station_m =
                END_MARGIN_M + usable * (index as f64 + 0.5 + rng.random_range(-0.3..0.3)) / config.zones as f64;
            let right = rng.random_bool(0.7);
            let gap_m = rng.random_range(0.5..3.0);
            // The site frame: x along the road from its first cone, y away from the vehicle.
            let site_m = site.layout_m();
            let x0 = site_m.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
            let x1 = site_m.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
            let y0 = site_m.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
            let place = |p: [f64; 2]| {
                let along = station_m - 0.5 * (x1 - x0) + (p[0] - x0);
                let away = gap_m + (p[1] - y0);
                let lateral = if right { -away } else { LANE_M + away };
                let (at, direction) = road.at(along);
                [at[0] - lateral * direction.sin(), at[1] + lateral * direction.cos()]
            };
            let mut cones = Vec::with_capacity(site.cones.len());
            for (c, p) in site.cones.iter().zip(site_m) {
                let mut id = c.anchor_id;
                while used_ids.contains(&id) {
                    id = rng.random_range(1..=0xFFFFu32);
                }
                used_ids.insert(id);
                let at = place(*p);
                cones.push(RouteCone {
                    anchor_id: id,
                    position_m: at,
                    first_position_m: at,
                    height_m: c.height_m,
                    radio: c.radio,
                });
            }
            let moved = move_rng.random_bool(config.moved_share).then(|| {
                let k = move_rng.random_range(0..cones.len());
                let angle = move_rng.random_range(0.0..std::f64::consts::TAU);
                let c = &mut cones[k];
                c.position_m = [c.position_m[0] + MOVE_M * angle.cos(), c.position_m[1] + MOVE_M * angle.sin()];
                c.anchor_id
            });
            let scene = site.scene();
            let mut noise = scene.noise;
            noise.bias.drift_reversion_s = Some(DRIFT_REVERSION_S);
            zones.push(RouteZone {
                index,
                layout_id,
                family: site.family.name().into(),
                station_m,
                side: if right { "right" } else { "left" },
                cones,
                moved,
                radios: ZoneRadios { radio: scene.radio, noise },
            });
        }
        Ok(Self {
            config: *config,
            origin_lat_lon_deg,
            tag_height_m,
            lever_arm,
            length_m,
            turn_at_s,
            zones,
            road,
            driven_m,
            pose,
        })
    }

    /// The frame of every position.
    pub fn frame(&self) -> LocalFrame {
        LocalFrame::new(self.origin_lat_lon_deg[0], self.origin_lat_lon_deg[1])
    }

    /// Every cone of the route, zone by zone.
    pub fn cones(&self) -> impl Iterator<Item = &RouteCone> {
        self.zones.iter().flat_map(|z| &z.cones)
    }

    /// The cones whose radios range in the drive: every cone, or with
    /// `alone` that layout's zone's only ([`Self::stream_alone`]).
    pub fn cones_ranging(&self, alone: Option<u64>) -> impl Iterator<Item = &RouteCone> {
        self.zones.iter().filter(move |z| alone.is_none_or(|id| id == z.layout_id)).flat_map(|z| &z.cones)
    }

    /// The GNSS antenna's position and navigation heading (radians clockwise
    /// from north) `t_s` seconds in.
    pub fn antenna_at(&self, t_s: f64) -> ([f64; 2], f64) {
        let (at, direction) = if t_s < self.turn_at_s {
            self.road.at(interpolate(&self.driven_m, t_s))
        } else if t_s < self.turn_at_s + TURN_S {
            // A half circle to the left, from one lane's centre to the other's.
            let (end, direction) = self.road.at(self.length_m);
            let theta = std::f64::consts::PI * (t_s - self.turn_at_s) / TURN_S;
            let r = LANE_M / 2.0;
            let (forward, left) = ([direction.cos(), direction.sin()], [-direction.sin(), direction.cos()]);
            let (f, l) = (r * theta.sin(), r * (1.0 - theta.cos()));
            ([end[0] + f * forward[0] + l * left[0], end[1] + f * forward[1] + l * left[1]], direction + theta)
        } else {
            let back = interpolate(&self.driven_m, t_s) - interpolate(&self.driven_m, self.turn_at_s + TURN_S);
            let (at, direction) = self.road.at((self.length_m - back).max(0.0));
            let left = [-direction.sin(), direction.cos()];
            ([at[0] + LANE_M * left[0], at[1] + LANE_M * left[1]], direction + std::f64::consts::PI)
        };
        (at, (std::f64::consts::FRAC_PI_2 - direction).rem_euclid(std::f64::consts::TAU))
    }

    /// The heading of the outbound lane at `station_m` (metres along the
    /// road), degrees clockwise from north; the return lane's is opposite.
    pub fn heading_at_deg(&self, station_m: f64) -> f64 {
        let (_, direction) = self.road.at(station_m);
        (90.0 - direction.to_degrees()).rem_euclid(360.0)
    }

    /// The vehicle's speed on each pass that reaches `station_m` (metres
    /// along the road): out, then back if the way back gets there, m/s.
    pub fn pass_speeds_mps(&self, station_m: f64) -> Vec<f64> {
        let speed_at = |distance_m: f64| {
            let k = self.driven_m.partition_point(|&d| d <= distance_m);
            (1..self.driven_m.len()).contains(&k).then(|| self.driven_m[k] - self.driven_m[k - 1])
        };
        if !(0.0..=self.length_m).contains(&station_m) {
            return Vec::new();
        }
        let back_from = interpolate(&self.driven_m, self.turn_at_s + TURN_S);
        [speed_at(station_m), speed_at(back_from + self.length_m - station_m)].into_iter().flatten().collect()
    }

    /// The drive's events under `seed`, made as they are read.
    pub fn stream(&self, seed: u64) -> RouteStream {
        RouteStream::new(self.clone(), seed, None)
    }

    /// The same drive with the radios of one zone only, the zone drawn from
    /// `layout_id` (every other radio off): the zone alone, passed as the
    /// route passes it. Its poses and its radios' ranges are the bytes
    /// [`Self::stream`] gives under the same `seed`. A layout the route
    /// lacks is an error naming it.
    pub fn stream_alone(&self, seed: u64, layout_id: u64) -> Result<RouteStream, RouteError> {
        if !self.zones.iter().any(|z| z.layout_id == layout_id) {
            return Err(RouteError::NoSuchZone { layout_id, first: self.config.first_layout, zones: self.zones.len() });
        }
        Ok(RouteStream::new(self.clone(), seed, Some(layout_id)))
    }
}

/// `table[k]` at whole seconds, linearly between them, held past the end.
fn interpolate(table: &[f64], t_s: f64) -> f64 {
    let t = t_s.max(0.0);
    let k = (t.floor() as usize).min(table.len() - 2);
    let f = (t - k as f64).min(1.0);
    table[k] + f * (table[k + 1] - table[k])
}

/// One cone's radio, one range after another.
struct ConeRadio {
    zone: usize,
    id: u32,
    first_m: [f64; 2],
    last_m: [f64; 2],
    dz: f64,
    rng: ChaCha8Rng,
    noise: AnchorNoise,
    clock: RangeClock,
}

/// The route's events as an iterator; see the module's words.
pub struct RouteStream {
    route: Route,
    header: std::vec::IntoIter<Event>,
    pose_rng: ChaCha8Rng,
    clock: FixClock,
    radios: Vec<ConeRadio>,
    /// Each source's next event: `[0]` the pose unit, `[1 + i]` radio `i`.
    pending: Vec<Option<Keyed>>,
}

impl std::fmt::Debug for RouteStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RouteStream").field("zones", &self.route.zones.len()).finish_non_exhaustive()
    }
}

impl RouteStream {
    /// The route's stream; with `only`, that layout's zone's radios alone.
    fn new(route: Route, seed: u64, only: Option<u64>) -> Self {
        let frame = route.frame();
        let mut header =
            vec![Event::Origin { lat_deg: route.origin_lat_lon_deg[0], lon_deg: route.origin_lat_lon_deg[1] }];
        for c in route.cones_ranging(only) {
            let [lat_deg, lon_deg] = frame.to_geodetic(c.position_m);
            header.push(Event::Anchor { anchor_id: c.anchor_id, lat_deg, lon_deg });
        }
        let mut radios = Vec::new();
        // Each radio's stream by its place in the whole route, kept or not.
        let mut index = 0u64;
        for (z, zone) in route.zones.iter().enumerate() {
            let ZoneRadios { radio, noise } = &zone.radios;
            for c in &zone.cones {
                index += 1;
                if only.is_some_and(|id| id != zone.layout_id) {
                    continue;
                }
                let mut rng = rng_for(seed, 0x0002_007E_0000 + index - 1);
                let offset = noise.bias.offset_sd_m * rng.sample::<f64, _>(StandardNormal);
                let mut anchor_noise = AnchorNoise::new(noise, offset, &mut rng);
                anchor_noise.add_radio_error(c.radio.bias_m, c.radio.scale);
                let clock = RangeClock::draw(radio, &mut rng);
                radios.push(ConeRadio {
                    zone: z,
                    id: c.anchor_id,
                    first_m: c.first_position_m,
                    last_m: c.position_m,
                    dz: route.tag_height_m - c.height_m,
                    rng,
                    noise: anchor_noise,
                    clock,
                });
            }
        }
        let mut stream = Self {
            header: header.into_iter(),
            pose_rng: rng_for(seed, 0x2007E),
            clock: FixClock::new(route.pose.rate_hz, route.config.duration_s),
            pending: vec![None; 1 + radios.len()],
            radios,
            route,
        };
        stream.prime();
        stream
    }
}

impl Sources for RouteStream {
    fn fix(&mut self) -> Option<Keyed> {
        let t_nanos = self.clock.tick()?;
        let at = self.route.antenna_at(t_nanos as f64 / NANOS_PER_S);
        Some(noisy_fix(&self.route.pose, &self.route.frame(), t_nanos, at, &mut self.pose_rng))
    }

    fn pending(&mut self) -> &mut Vec<Option<Keyed>> {
        &mut self.pending
    }

    /// Radio `i`'s next range.
    fn range(&mut self, i: usize) -> Option<Keyed> {
        let duration_s = self.route.config.duration_s;
        let route = &self.route;
        let r = &mut self.radios[i];
        let ZoneRadios { radio, noise } = &route.zones[r.zone].radios;
        loop {
            let t_s = r.clock.tick(radio.jitter_sd_s, duration_s, &mut r.rng)?;
            let (antenna, heading) = route.antenna_at(t_s);
            let tag = route.lever_arm.tag_from_antenna(antenna, heading);
            let anchor = if t_s < route.turn_at_s { r.first_m } else { r.last_m };
            let horizontal = planar_m(tag, anchor);
            if horizontal > radio.max_range_m {
                // Out of reach: on to the first tick the vehicle could be back in reach by.
                let wait_s = (horizontal - radio.max_range_m) / SKIP_SPEED_MPS;
                r.clock.skip(wait_s);
                continue;
            }
            let dt_s = r.clock.ranged(t_s);
            let slant = slant_m(horizontal, r.dz);
            let view = in_view(heading, bearing_rad(tag, anchor), noise.fov.half_angle_deg);
            let draw = r.noise.step(noise, &mut r.rng, dt_s, slant, view);
            if let Some(range) = draw.range_m {
                let t_nanos = (t_s * NANOS_PER_S).round() as u64;
                let labels = Some((draw.nlos, draw.burst));
                return Some((
                    (t_nanos, 1, r.id),
                    Event::Range { t_nanos, anchor_id: r.id, range_m: range as f32, labels },
                ));
            }
        }
    }
}

impl Iterator for RouteStream {
    type Item = Event;

    fn next(&mut self) -> Option<Event> {
        if let Some(e) = self.header.next() {
            return Some(e);
        }
        self.next_merged().map(|(_, e)| e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> FieldPreset {
        FieldPreset::builtin().expect("preset")
    }

    fn short() -> RouteConfig {
        RouteConfig { zones: 3, first_layout: TEST_LAYOUTS_FROM + 900, duration_s: 400.0, moved_share: 1.0 }
    }

    #[test]
    fn a_route_is_its_config_and_seed_and_nothing_else() {
        let a = Route::draw(&short(), &base()).unwrap();
        let b = Route::draw(&short(), &base()).unwrap();
        assert_eq!(a, b);
        let (ea, eb): (Vec<Event>, Vec<Event>) = (a.stream(3).collect(), b.stream(3).collect());
        assert!(ea == eb && !ea.is_empty());
        let other: Vec<Event> = a.stream(4).collect();
        assert!(other != ea, "another seed, other noise");
        // Time never runs backwards.
        let times = crate::field::event_times(&ea);
        assert!(times.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn the_vehicle_drives_out_turns_and_comes_back_on_the_other_lane() {
        let route = Route::draw(&short(), &base()).unwrap();
        let step = 0.1;
        let mut t = 0.0;
        let mut last = route.antenna_at(0.0);
        while t < route.config.duration_s {
            t += step;
            let (at, heading) = route.antenna_at(t);
            let moved = planar_m(at, last.0);
            assert!(moved <= SPEED_MPS.1 * step + 1e-6, "{moved} m in {step} s at {t} s");
            if moved > 0.05 {
                // The heading is the direction of motion.
                let motion = bearing_rad(last.0, at);
                let off = formats::frame::angle_diff_rad(motion, heading).abs();
                assert!(off < 0.1, "heading {heading} against motion {motion} at {t} s");
            }
            last = (at, heading);
        }
        // Out along the outbound lane, back along the other, a lane to its left.
        let station = |s: f64| route.road.at(s);
        let (mid, direction) = station(route.length_m / 2.0);
        let lane_of = |p: [f64; 2]| -(p[0] - mid[0]) * direction.sin() + (p[1] - mid[1]) * direction.cos();
        let nearest = |from: f64, to: f64| {
            let mut best = (f64::INFINITY, 0.0);
            let mut t = from;
            while t < to {
                let p = route.antenna_at(t).0;
                let d = planar_m(p, mid);
                if d < best.0 {
                    best = (d, lane_of(p));
                }
                t += 0.05;
            }
            best
        };
        let (d_out, lane_out) = nearest(0.0, route.turn_at_s);
        let (d_back, lane_back) = nearest(route.turn_at_s + 5.0, route.config.duration_s);
        assert!(d_out < 2.0 && lane_out.abs() < 0.5, "out: {d_out} m off, lane {lane_out}");
        assert!(d_back < LANE_M + 2.0 && (lane_back - LANE_M).abs() < 0.5, "back: {d_back} m off, lane {lane_back}");
    }

    #[test]
    fn every_zone_is_ranged_on_both_passes_and_a_moved_cone_where_the_crew_put_it() {
        let route = Route::draw(&short(), &base()).unwrap();
        let turn_ns = (route.turn_at_s * 1e9) as u64;
        let mut before = std::collections::BTreeMap::<u32, u32>::new();
        let mut after = std::collections::BTreeMap::<u32, u32>::new();
        let cones: std::collections::BTreeMap<u32, RouteCone> = route.cones().map(|c| (c.anchor_id, *c)).collect();
        // Each range against the slant distance from where the tag was to where the cone was then.
        let mut clean_errors = Vec::new();
        let mut stream = route.stream(1);
        let mut pose_t = 0.0;
        for e in stream.by_ref() {
            match e {
                Event::Pose { t_nanos, .. } => pose_t = t_nanos as f64 / 1e9,
                Event::Range { t_nanos, anchor_id, range_m, labels } => {
                    let counts = if t_nanos < turn_ns { &mut before } else { &mut after };
                    *counts.entry(anchor_id).or_default() += 1;
                    let c = cones[&anchor_id];
                    let t_s = t_nanos as f64 / 1e9;
                    let at = if t_nanos < turn_ns { c.first_position_m } else { c.position_m };
                    let (antenna, heading) = route.antenna_at(t_s);
                    let tag = route.lever_arm.tag_from_antenna(antenna, heading);
                    let truth = slant_m(planar_m(tag, at), route.tag_height_m - c.height_m);
                    if labels == Some((false, false)) {
                        let radio = c.radio;
                        clean_errors.push((f64::from(range_m) - (radio.scale * truth + radio.bias_m)).abs());
                    }
                    assert!(t_s - pose_t < 1.0);
                }
                _ => {}
            }
        }
        // Every cone of every zone, on the way out and the way back.
        for c in route.cones() {
            assert!(before.get(&c.anchor_id).copied().unwrap_or(0) > 5, "cone {} out: {before:?}", c.anchor_id);
            assert!(after.get(&c.anchor_id).copied().unwrap_or(0) > 5, "cone {} back", c.anchor_id);
        }
        // Clean ranges are the truth through their radio's own error, give or take centimetres.
        clean_errors.sort_by(f64::total_cmp);
        let median = clean_errors[clean_errors.len() / 2];
        assert!(clean_errors.len() > 100 && median < 0.1, "median clean range error {median} m");
        // A moved cone moved by MOVE_M; the header has its final place.
        for z in &route.zones {
            let id = z.moved.expect("moved_share 1: every zone moves a cone");
            let c = cones[&id];
            assert!((planar_m(c.first_position_m, c.position_m) - MOVE_M).abs() < 1e-9);
        }
    }

    #[test]
    fn a_zone_alone_is_the_route_with_the_other_zones_radios_off() {
        let route = Route::draw(&short(), &base()).unwrap();
        let zone = &route.zones[1];
        let ids: Vec<u32> = zone.cones.iter().map(|c| c.anchor_id).collect();
        let ours = |e: &Event| match e {
            Event::Range { anchor_id, .. } | Event::Anchor { anchor_id, .. } => ids.contains(anchor_id),
            _ => true,
        };
        let whole: Vec<Event> = route.stream(5).filter(ours).collect();
        let alone: Vec<Event> = route.stream_alone(5, zone.layout_id).unwrap().collect();
        assert!(alone.iter().any(|e| matches!(e, Event::Range { .. })), "the zone's radios range");
        assert_eq!(alone, whole, "the same poses and the same ranges, byte for byte");
        let missing = route.config.first_layout + route.zones.len() as u64;
        let err = route.stream_alone(5, missing).unwrap_err().to_string();
        assert!(err.contains(&missing.to_string()), "{err}");
    }

    #[test]
    fn the_default_route_passes_its_zones_kilometres_apart_in_four_hours() {
        let route = Route::draw(&RouteConfig::default(), &base()).unwrap();
        assert_eq!(route.zones.len(), 24);
        assert!(route.length_m > 100_000.0, "{} m", route.length_m);
        let gaps: Vec<f64> = route.zones.windows(2).map(|w| w[1].station_m - w[0].station_m).collect();
        assert!(gaps.iter().all(|g| *g > 1000.0), "{gaps:?}");
        let ids: std::collections::BTreeSet<u32> = route.cones().map(|c| c.anchor_id).collect();
        assert_eq!(ids.len(), route.cones().count(), "radio ids are unique over the route");
        assert!(route.zones.iter().any(|z| z.side == "left") && route.zones.iter().any(|z| z.side == "right"));
    }

    #[test]
    fn each_zone_is_passed_out_and_back_within_the_speed_bounds() {
        let route = Route::draw(&short(), &base()).unwrap();
        for z in &route.zones {
            let speeds = route.pass_speeds_mps(z.station_m);
            assert_eq!(speeds.len(), 2, "zone {}: {speeds:?}", z.index);
            assert!(speeds.iter().all(|v| (SPEED_MPS.0..=SPEED_MPS.1).contains(v)), "{speeds:?}");
        }
        assert!(route.pass_speeds_mps(route.length_m + 1.0).is_empty(), "beyond the turn: no pass");
    }

    #[test]
    fn the_share_of_moved_cones_changes_nothing_else() {
        let still = Route::draw(&RouteConfig { moved_share: 0.0, ..short() }, &base()).unwrap();
        let moving = Route::draw(&short(), &base()).unwrap();
        for (a, b) in still.zones.iter().zip(&moving.zones) {
            assert_eq!(a.moved, None);
            assert!(b.moved.is_some());
            let first = |z: &RouteZone| z.cones.iter().map(|c| c.first_position_m).collect::<Vec<_>>();
            assert_eq!(first(a), first(b), "zone {}: the same places before the move", a.index);
        }
        assert!(moving.zones.iter().all(|z| z.radios.noise.bias.drift_reversion_s == Some(DRIFT_REVERSION_S)));
    }

    #[test]
    fn a_route_refuses_training_layouts_and_too_short_a_drive() {
        let train = RouteConfig { first_layout: TEST_LAYOUTS_FROM - 2, ..short() };
        assert!(matches!(Route::draw(&train, &base()), Err(RouteError::TrainingLayout(_))));
        let tiny = RouteConfig { duration_s: 30.0, ..short() };
        assert!(matches!(Route::draw(&tiny, &base()), Err(RouteError::TooShort { .. })));
        let bad = RouteConfig { moved_share: 2.0, ..short() };
        assert!(Route::draw(&bad, &base()).unwrap_err().to_string().contains("moved_share"));
    }
}
