//! Regime presets: every parameter of the simulator, read from one TOML file
//! per regime (`presets/*.toml`, compiled in; `--preset FILE` reads another).
//!
//! Files are strict: an unknown or missing key is an error naming the key and
//! line, and every value is range-checked with an error naming the file, key
//! and value.

use std::path::{Path, PathBuf};

use formats::LeverArm;
use formats::N_MAX_ANCHORS;
use serde::{Deserialize, Serialize};

/// The three built-in regimes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Regime {
    /// Burst NLOS and heavy tails: 1440 episodes, T=250, 50 Hz.
    Challenging,
    /// Lower noise, no bursts, wider field of view: 800 episodes, T=220, 50 Hz.
    Clean,
    /// The paper's four-cone trapezoid site, driven past at road speed.
    Field,
}

impl Regime {
    /// Lower-case name, as in file names and `meta.json`.
    pub fn name(self) -> &'static str {
        match self {
            Regime::Challenging => "challenging",
            Regime::Clean => "clean",
            Regime::Field => "field",
        }
    }

    /// The compiled-in preset text and its file name.
    fn builtin(self) -> (&'static str, &'static str) {
        match self {
            Regime::Challenging => ("presets/challenging.toml", include_str!("../presets/challenging.toml")),
            Regime::Clean => ("presets/clean.toml", include_str!("../presets/clean.toml")),
            Regime::Field => ("presets/field.toml", include_str!("../presets/field.toml")),
        }
    }
}

/// A preset could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PresetError {
    /// The file could not be read.
    #[error("cannot read preset {path}")]
    Read {
        /// The preset file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a preset (unknown, missing or mistyped key).
    #[error("preset {path} is not a valid preset file")]
    Parse {
        /// The preset file.
        path: PathBuf,
        /// The parser's message, with key and line.
        source: Box<toml::de::Error>,
    },
    /// A value is outside its allowed range.
    #[error("preset {path}: `{key}` = {value} is out of range: {expected}")]
    OutOfRange {
        /// The preset file.
        path: PathBuf,
        /// Dotted key, e.g. `noise.los.sigma_base_m`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// The file is for another regime than the one asked for.
    #[error("preset {path} is for regime `{found}`, not `{wanted}`")]
    WrongRegime {
        /// The preset file.
        path: PathBuf,
        /// The regime asked for.
        wanted: &'static str,
        /// The regime the file declares.
        found: &'static str,
    },
}

/// Range checks with errors that name the file and key.
struct Check<'a> {
    path: &'a Path,
}

impl Check<'_> {
    fn fail(&self, key: &str, value: impl ToString, expected: impl ToString) -> PresetError {
        PresetError::OutOfRange {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            value: value.to_string(),
            expected: expected.to_string(),
        }
    }

    fn non_negative(&self, key: &str, v: f64) -> Result<(), PresetError> {
        if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(self.fail(key, v, "a finite number >= 0")) }
    }

    fn positive(&self, key: &str, v: f64) -> Result<(), PresetError> {
        if v.is_finite() && v > 0.0 { Ok(()) } else { Err(self.fail(key, v, "a finite number > 0")) }
    }

    fn probability(&self, key: &str, v: f64) -> Result<(), PresetError> {
        if (0.0..=1.0).contains(&v) { Ok(()) } else { Err(self.fail(key, v, "a probability in [0, 1]")) }
    }

    fn within(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<(), PresetError> {
        if (lo..=hi).contains(&v) { Ok(()) } else { Err(self.fail(key, v, format!("a number in [{lo}, {hi}]"))) }
    }

    fn count(&self, key: &str, v: u64, lo: u64, hi: u64) -> Result<(), PresetError> {
        if (lo..=hi).contains(&v) { Ok(()) } else { Err(self.fail(key, v, format!("an integer in [{lo}, {hi}]"))) }
    }

    fn ordered(&self, key_lo: &str, lo: f64, key_hi: &str, hi: f64) -> Result<(), PresetError> {
        if lo <= hi { Ok(()) } else { Err(self.fail(key_hi, hi, format!("at least `{key_lo}` ({lo})"))) }
    }
}

/// Zero-mean LOS noise: heteroscedastic AR(1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LosNoise {
    /// Noise standard deviation at zero distance, metres.
    pub sigma_base_m: f64,
    /// Added standard deviation per metre of true distance.
    pub sigma_per_m: f64,
    /// AR(1) correlation time, seconds (0: white).
    pub corr_time_s: f64,
}

/// Signed per-anchor calibration offset with a random-walk drift.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bias {
    /// Standard deviation of an anchor's offset, metres (drawn once per layout).
    pub offset_sd_m: f64,
    /// Random-walk drift, metres per square-root second.
    pub drift_sd_m_per_sqrt_s: f64,
    /// Where set, the drift reverts to the offset with this time constant,
    /// seconds (Ornstein-Uhlenbeck): the same random walk over much less
    /// than it, a bounded wander (standard deviation
    /// `drift_sd_m_per_sqrt_s * sqrt(tau / 2)`) over much more. Unset: the
    /// paper's random walk, which over hours leaves a radio's bias farther
    /// from its own than real radios' whole bias.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift_reversion_s: Option<f64>,
}

/// Isolated signed heavy-tailed impulses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outliers {
    /// Probability that a sample carries an impulse.
    pub prob: f64,
    /// Laplace scale `b` of the impulse, metres.
    pub scale_m: f64,
}

/// NLOS bursts: a two-state Markov chain with geometric dwell, adding a
/// sustained positive bias while in the NLOS state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NlosBurst {
    /// Bursts started per second of line-of-sight time, of the median anchor
    /// when `rate_log_sd` spreads it (0 disables the term).
    pub rate_hz: f64,
    /// Mean burst length, seconds.
    pub mean_dwell_s: f64,
    /// Mean of a burst's bias level (exponentially distributed), metres.
    pub bias_mean_m: f64,
    /// Standard deviation of the AR(1) variation around the level, metres.
    pub bias_sd_m: f64,
    /// Spread of the burst rate between anchors: each anchor's rate is
    /// `rate_hz exp(s z)` with `z` standard normal (so `rate_hz` is the
    /// median anchor's), drawn once per anchor and episode, so that some
    /// cones are mostly blocked and others mostly clear. Optional; 0 (every
    /// anchor alike) when absent.
    #[serde(default)]
    pub rate_log_sd: f64,
}

/// Outage bursts: segments in which the radio loses lock; samples go missing
/// or come back with one large signed error per burst.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutageBurst {
    /// Outages started per second outside an outage (0 disables the term).
    pub rate_hz: f64,
    /// Mean outage length, seconds.
    pub mean_dwell_s: f64,
    /// Probability that a sample inside an outage is missing.
    pub drop_prob: f64,
    /// Laplace scale of the per-burst signed error, metres.
    pub error_scale_m: f64,
}

/// Anchors outside the front-facing field of view: blocked by the vehicle
/// body, labelled NLOS and offset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldOfView {
    /// Half-width of the field of view around the heading, degrees (180: all in view).
    pub half_angle_deg: f64,
    /// Mean positive offset outside the field of view, metres.
    pub offset_m: f64,
    /// Per-sample standard deviation of that offset, metres.
    pub offset_sd_m: f64,
}

/// A real radio's own systematic error (antenna delay, clock): each anchor
/// draws a bias `b ~ N(bias_mean_m, bias_sd_m)` and a scale error
/// `k ~ N(scale_mean, scale_sd)` once, and measures
/// `d + b + k (d - scale_about_m) + ...`: the bias is the error at
/// `scale_about_m`, where a fit's bias and scale are least correlated.
/// Fitted to real recordings (`sim-feeder fit-radio`); absent (zero) in the
/// paper's regimes.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioError {
    /// Mean of the anchors' biases, metres.
    pub bias_mean_m: f64,
    /// Standard deviation of the anchors' biases, metres.
    pub bias_sd_m: f64,
    /// Mean of the anchors' scale errors (scale - 1).
    pub scale_mean: f64,
    /// Standard deviation of the anchors' scale errors.
    pub scale_sd: f64,
    /// The distance the bias is given at, metres (0: the error at zero range).
    #[serde(default)]
    pub scale_about_m: f64,
}

impl RadioError {
    /// Whether any term is set (when none is, no draw is made and a
    /// preset's random streams are those it had before the term existed).
    pub fn is_set(&self) -> bool {
        self.bias_mean_m != 0.0 || self.bias_sd_m != 0.0 || self.scale_mean != 0.0 || self.scale_sd != 0.0
    }
}

/// The six-term observation model, plus i.i.d. packet loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseModel {
    /// Zero-mean LOS noise.
    pub los: LosNoise,
    /// Per-anchor offset and drift.
    pub bias: Bias,
    /// Signed Laplace impulses.
    pub outliers: Outliers,
    /// NLOS bursts.
    pub nlos_burst: NlosBurst,
    /// Outage bursts.
    pub outage_burst: OutageBurst,
    /// Field-of-view offset.
    pub fov: FieldOfView,
    /// Probability that any one sample is lost in transit.
    pub packet_loss_prob: f64,
    /// Each radio's own bias and scale (optional; none when absent).
    #[serde(default, skip_serializing_if = "is_unset")]
    pub radio: RadioError,
}

fn is_unset(r: &RadioError) -> bool {
    !r.is_set()
}

impl NoiseModel {
    fn check(&self, c: &Check) -> Result<(), PresetError> {
        c.non_negative("noise.los.sigma_base_m", self.los.sigma_base_m)?;
        c.non_negative("noise.los.sigma_per_m", self.los.sigma_per_m)?;
        c.non_negative("noise.los.corr_time_s", self.los.corr_time_s)?;
        c.non_negative("noise.bias.offset_sd_m", self.bias.offset_sd_m)?;
        c.non_negative("noise.bias.drift_sd_m_per_sqrt_s", self.bias.drift_sd_m_per_sqrt_s)?;
        if let Some(tau) = self.bias.drift_reversion_s {
            c.positive("noise.bias.drift_reversion_s", tau)?;
        }
        c.probability("noise.outliers.prob", self.outliers.prob)?;
        c.non_negative("noise.outliers.scale_m", self.outliers.scale_m)?;
        c.non_negative("noise.nlos_burst.rate_hz", self.nlos_burst.rate_hz)?;
        c.positive("noise.nlos_burst.mean_dwell_s", self.nlos_burst.mean_dwell_s)?;
        c.non_negative("noise.nlos_burst.bias_mean_m", self.nlos_burst.bias_mean_m)?;
        c.non_negative("noise.nlos_burst.bias_sd_m", self.nlos_burst.bias_sd_m)?;
        c.non_negative("noise.nlos_burst.rate_log_sd", self.nlos_burst.rate_log_sd)?;
        c.non_negative("noise.outage_burst.rate_hz", self.outage_burst.rate_hz)?;
        c.positive("noise.outage_burst.mean_dwell_s", self.outage_burst.mean_dwell_s)?;
        c.probability("noise.outage_burst.drop_prob", self.outage_burst.drop_prob)?;
        c.non_negative("noise.outage_burst.error_scale_m", self.outage_burst.error_scale_m)?;
        c.within("noise.fov.half_angle_deg", self.fov.half_angle_deg, 0.0, 180.0)?;
        c.non_negative("noise.fov.offset_m", self.fov.offset_m)?;
        c.non_negative("noise.fov.offset_sd_m", self.fov.offset_sd_m)?;
        c.non_negative("noise.radio.bias_sd_m", self.radio.bias_sd_m)?;
        c.non_negative("noise.radio.scale_sd", self.radio.scale_sd)?;
        c.within("noise.radio.scale_mean", self.radio.scale_mean, -0.2, 0.2)?;
        c.probability("noise.packet_loss_prob", self.packet_loss_prob)
    }
}

/// Size and layout of a simulated regime's dataset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetShape {
    /// Episodes in the whole set, before the 70/15/15 split.
    pub episodes: u64,
    /// Time steps per episode (T).
    pub steps: u64,
    /// Sample rate, hertz.
    pub rate_hz: f64,
    /// Anchor slots per episode (N_max), at most 12.
    pub n_max: u64,
    /// Fewest anchors in a layout.
    pub min_anchors: u64,
    /// Most anchors in a layout.
    pub max_anchors: u64,
    /// Trajectories driven through each anchor layout.
    pub trajectories_per_layout: u64,
    /// Side of the square, centred on the origin, that anchors are drawn in, metres.
    pub area_m: f64,
}

/// Bounded random walk of the tag in speed and heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomWalk {
    /// Lowest speed, metres per second.
    pub speed_min_mps: f64,
    /// Highest speed, metres per second.
    pub speed_max_mps: f64,
    /// Speed random-walk intensity, metres per second per square-root second.
    pub speed_sd_mps_per_sqrt_s: f64,
    /// Heading random-walk intensity, radians per square-root second.
    pub heading_sd_rad_per_sqrt_s: f64,
    /// Share of episodes driven at one constant heading (a straight road):
    /// from a straight pass the anchors on either side of it give the same
    /// ranges, the mirror ambiguity of range-only mapping. Optional; 0 when absent.
    #[serde(default)]
    pub straight_share: f64,
}

/// A `challenging` or `clean` regime.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodePreset {
    /// Which regime this file describes.
    pub regime: Regime,
    /// Dataset size and layout.
    pub dataset: DatasetShape,
    /// Tag motion.
    pub trajectory: RandomWalk,
    /// Observation model.
    pub noise: NoiseModel,
}

impl EpisodePreset {
    fn check(&self, c: &Check) -> Result<(), PresetError> {
        let d = &self.dataset;
        c.count("dataset.episodes", d.episodes, 1, u32::MAX.into())?;
        c.count("dataset.steps", d.steps, 2, 1_000_000)?;
        c.positive("dataset.rate_hz", d.rate_hz)?;
        c.count("dataset.n_max", d.n_max, 1, N_MAX_ANCHORS as u64)?;
        c.count("dataset.min_anchors", d.min_anchors, 1, d.n_max)?;
        c.count("dataset.max_anchors", d.max_anchors, d.min_anchors, d.n_max)?;
        c.count("dataset.trajectories_per_layout", d.trajectories_per_layout, 1, u32::MAX.into())?;
        c.positive("dataset.area_m", d.area_m)?;
        let t = &self.trajectory;
        c.non_negative("trajectory.speed_min_mps", t.speed_min_mps)?;
        c.non_negative("trajectory.speed_max_mps", t.speed_max_mps)?;
        c.ordered("trajectory.speed_min_mps", t.speed_min_mps, "trajectory.speed_max_mps", t.speed_max_mps)?;
        c.non_negative("trajectory.speed_sd_mps_per_sqrt_s", t.speed_sd_mps_per_sqrt_s)?;
        c.non_negative("trajectory.heading_sd_rad_per_sqrt_s", t.heading_sd_rad_per_sqrt_s)?;
        c.probability("trajectory.straight_share", t.straight_share)?;
        self.noise.check(c)
    }
}

/// The four-cone site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Site {
    /// Latitude of the local frame origin (the start of the near straight's centre line), degrees.
    pub origin_lat_deg: f64,
    /// Longitude of the local frame origin, degrees.
    pub origin_lon_deg: f64,
    /// Short base of the trapezoid, metres.
    pub short_base_m: f64,
    /// Long base of the trapezoid (the side nearer the road), metres.
    pub long_base_m: f64,
    /// Height of the trapezoid, metres.
    pub height_m: f64,
    /// Distance from the near lane's centre line to the long base, metres.
    pub lane_offset_m: f64,
    /// Along-road position of the site's centre from the origin, metres.
    pub along_road_m: f64,
    /// Radio ids of the four anchors: long base west, long base east, short base east, short base west.
    pub anchor_ids: [u32; 4],
    /// Anchor antenna height above ground, metres.
    pub anchor_height_m: f64,
    /// UWB tag height above ground, metres.
    pub tag_height_m: f64,
    /// GNSS antenna height above ground, metres (recorded; ranges are horizontal at the antenna).
    pub antenna_height_m: f64,
}

/// The loop the vehicle drives: a stadium (two straights joined by half
/// circles), the near straight passing the site heading east.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drive {
    /// Length of each straight, metres.
    pub straight_m: f64,
    /// Radius of the turns, metres.
    pub turn_radius_m: f64,
    /// Lowest speed, metres per second.
    pub speed_min_mps: f64,
    /// Highest speed, metres per second.
    pub speed_max_mps: f64,
    /// Speed random-walk intensity, metres per second per square-root second.
    pub speed_sd_mps_per_sqrt_s: f64,
    /// Length of the drive, seconds.
    pub duration_s: f64,
}

/// UWB ranging as the radios do it: each anchor on its own clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Radio {
    /// Nominal ranging rate per anchor, hertz.
    pub rate_hz: f64,
    /// Relative spread of the per-anchor rates (0.05: each within +-5 %).
    pub rate_spread: f64,
    /// Standard deviation of each event's timing jitter, seconds.
    pub jitter_sd_s: f64,
    /// Horizontal distance beyond which no range is reported, metres.
    pub max_range_m: f64,
}

/// RTK/INS output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseOutput {
    /// Fix rate, hertz.
    pub rate_hz: f64,
    /// Standard deviation of the horizontal position error, metres.
    pub position_sd_m: f64,
    /// Standard deviation of the heading error, degrees.
    pub heading_sd_deg: f64,
}

/// How the field stream is binned into dataset episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldBinning {
    /// Bin width, seconds.
    pub bin_s: f64,
    /// Bins per dataset episode.
    pub episode_bins: u64,
    /// Longest gap between two poses that is interpolated across, seconds.
    pub max_pose_gap_s: f64,
}

/// The `field` regime.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldPreset {
    /// Always `field`.
    pub regime: Regime,
    /// The cones.
    pub site: Site,
    /// The vehicle's loop.
    pub drive: Drive,
    /// UWB timing.
    pub radio: Radio,
    /// RTK/INS output.
    pub pose: PoseOutput,
    /// GNSS antenna to UWB tag.
    pub lever_arm: LeverArm,
    /// Binning into episodes.
    pub binning: FieldBinning,
    /// Observation model.
    pub noise: NoiseModel,
}

impl FieldPreset {
    fn check(&self, c: &Check) -> Result<(), PresetError> {
        let s = &self.site;
        c.within("site.origin_lat_deg", s.origin_lat_deg, -89.0, 89.0)?;
        c.within("site.origin_lon_deg", s.origin_lon_deg, -180.0, 180.0)?;
        c.positive("site.short_base_m", s.short_base_m)?;
        c.positive("site.long_base_m", s.long_base_m)?;
        c.positive("site.height_m", s.height_m)?;
        c.positive("site.lane_offset_m", s.lane_offset_m)?;
        c.within("site.along_road_m", s.along_road_m, 0.0, self.drive.straight_m)?;
        c.non_negative("site.anchor_height_m", s.anchor_height_m)?;
        c.non_negative("site.tag_height_m", s.tag_height_m)?;
        c.non_negative("site.antenna_height_m", s.antenna_height_m)?;
        let mut ids = s.anchor_ids;
        ids.sort_unstable();
        if ids.windows(2).any(|w| w[0] == w[1]) {
            return Err(c.fail("site.anchor_ids", format!("{:?}", s.anchor_ids), "four distinct ids"));
        }
        let d = &self.drive;
        c.positive("drive.straight_m", d.straight_m)?;
        c.positive("drive.turn_radius_m", d.turn_radius_m)?;
        c.positive("drive.speed_min_mps", d.speed_min_mps)?;
        c.ordered("drive.speed_min_mps", d.speed_min_mps, "drive.speed_max_mps", d.speed_max_mps)?;
        c.non_negative("drive.speed_sd_mps_per_sqrt_s", d.speed_sd_mps_per_sqrt_s)?;
        c.within("drive.duration_s", d.duration_s, 1.0, 7.0 * 86_400.0)?;
        let r = &self.radio;
        c.within("radio.rate_hz", r.rate_hz, 0.1, 1000.0)?;
        c.within("radio.rate_spread", r.rate_spread, 0.0, 0.5)?;
        c.non_negative("radio.jitter_sd_s", r.jitter_sd_s)?;
        c.positive("radio.max_range_m", r.max_range_m)?;
        let p = &self.pose;
        c.within("pose.rate_hz", p.rate_hz, 0.1, 1000.0)?;
        c.non_negative("pose.position_sd_m", p.position_sd_m)?;
        c.non_negative("pose.heading_sd_deg", p.heading_sd_deg)?;
        c.within("lever_arm.forward_m", self.lever_arm.forward_m, -10.0, 10.0)?;
        c.within("lever_arm.right_m", self.lever_arm.right_m, -10.0, 10.0)?;
        let b = &self.binning;
        c.within("binning.bin_s", b.bin_s, 0.001, 10.0)?;
        c.count("binning.episode_bins", b.episode_bins, 2, 1_000_000)?;
        c.positive("binning.max_pose_gap_s", b.max_pose_gap_s)?;
        self.noise.check(c)
    }
}

impl EpisodePreset {
    /// The compiled-in preset of `challenging` or `clean`.
    pub fn builtin(regime: Regime) -> Result<Self, PresetError> {
        match Preset::builtin(regime)? {
            Preset::Episodes(p) => Ok(p),
            Preset::Field(_) => Err(PresetError::WrongRegime {
                path: Path::new(regime.builtin().0).into(),
                wanted: "challenging or clean",
                found: regime.name(),
            }),
        }
    }
}

impl FieldPreset {
    /// The compiled-in `field` preset.
    pub fn builtin() -> Result<Self, PresetError> {
        Self::field_only(Preset::builtin(Regime::Field)?, Path::new(Regime::Field.builtin().0))
    }

    /// A `field` preset file.
    pub fn from_file(path: &Path) -> Result<Self, PresetError> {
        Self::field_only(Preset::from_file(path, Regime::Field)?, path)
    }

    fn field_only(preset: Preset, path: &Path) -> Result<Self, PresetError> {
        match preset {
            Preset::Field(p) => Ok(p),
            Preset::Episodes(p) => {
                Err(PresetError::WrongRegime { path: path.into(), wanted: "field", found: p.regime.name() })
            }
        }
    }
}

/// A loaded, checked preset of any regime.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Preset {
    /// `challenging` or `clean`.
    Episodes(EpisodePreset),
    /// `field`.
    Field(FieldPreset),
}

impl Preset {
    /// The regime's own compiled-in preset.
    pub fn builtin(regime: Regime) -> Result<Self, PresetError> {
        let (name, text) = regime.builtin();
        Self::parse(Path::new(name), text, regime)
    }

    /// Read a preset file; it must declare `regime`.
    pub fn from_file(path: &Path, regime: Regime) -> Result<Self, PresetError> {
        let text = std::fs::read_to_string(path).map_err(|source| PresetError::Read { path: path.into(), source })?;
        Self::parse(path, &text, regime)
    }

    /// Parse preset text; `path` only names it in errors.
    pub fn parse(path: &Path, text: &str, regime: Regime) -> Result<Self, PresetError> {
        let parse_err = |source| PresetError::Parse { path: path.into(), source: Box::new(source) };
        #[derive(Deserialize)]
        struct Head {
            regime: Regime,
        }
        // Read the regime first so a wrong file fails with that, not with a missing key.
        let head: Head = toml::from_str::<toml::Table>(text)
            .map_err(parse_err)
            .and_then(|table| Head::deserialize(table).map_err(parse_err))?;
        if head.regime != regime {
            return Err(PresetError::WrongRegime {
                path: path.into(),
                wanted: regime.name(),
                found: head.regime.name(),
            });
        }
        let check = Check { path };
        let preset = match regime {
            Regime::Field => {
                let p: FieldPreset = toml::from_str(text).map_err(parse_err)?;
                p.check(&check)?;
                Preset::Field(p)
            }
            Regime::Challenging | Regime::Clean => {
                let p: EpisodePreset = toml::from_str(text).map_err(parse_err)?;
                p.check(&check)?;
                Preset::Episodes(p)
            }
        };
        Ok(preset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_presets_load() {
        for regime in [Regime::Challenging, Regime::Clean, Regime::Field] {
            Preset::builtin(regime).unwrap_or_else(|e| panic!("{}: {e}", regime.name()));
        }
    }

    fn challenging_with(from: &str, to: &str) -> Result<Preset, PresetError> {
        let (_, text) = Regime::Challenging.builtin();
        assert!(text.contains(from), "test edits a line that exists: {from}");
        Preset::parse(Path::new("edited.toml"), &text.replacen(from, to, 1), Regime::Challenging)
    }

    #[test]
    fn negative_noise_is_named() {
        let err = challenging_with("sigma_base_m = ", "sigma_base_m = -").expect_err("negative sd");
        let msg = err.to_string();
        assert!(msg.contains("edited.toml") && msg.contains("noise.los.sigma_base_m") && msg.contains("-0."), "{msg}");
    }

    #[test]
    fn probability_above_one_is_named() {
        let err = challenging_with("packet_loss_prob = ", "packet_loss_prob = 1").expect_err("prob > 1");
        assert!(err.to_string().contains("noise.packet_loss_prob"), "{err}");
    }

    #[test]
    fn n_max_over_twelve_is_refused() {
        let err = challenging_with("n_max = 12", "n_max = 16").expect_err("n_max 16");
        let msg = err.to_string();
        assert!(msg.contains("dataset.n_max") && msg.contains("16") && msg.contains("[1, 12]"), "{msg}");
    }

    #[test]
    fn missing_and_unknown_keys_are_named() {
        // The parser's message (with the key and line) is the error's source.
        let chain = |e: PresetError| {
            format!("{e}: {}", std::error::Error::source(&e).map(|s| s.to_string()).unwrap_or_default())
        };
        let err = chain(challenging_with("rate_hz = 50.0", "# rate_hz removed").expect_err("missing key"));
        assert!(err.contains("edited.toml") && err.contains("missing field `rate_hz`"), "{err}");
        let err = chain(challenging_with("rate_hz = 50.0", "rate_hz = 50.0\nrate_khz = 1.0").expect_err("unknown key"));
        assert!(err.contains("rate_khz"), "{err}");
    }

    #[test]
    fn wrong_regime_file_is_refused() {
        let (_, text) = Regime::Clean.builtin();
        let err = Preset::parse(Path::new("clean.toml"), text, Regime::Challenging).expect_err("wrong regime");
        assert!(matches!(err, PresetError::WrongRegime { .. }), "{err}");
    }
}
