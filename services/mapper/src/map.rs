//! The online map: every cone's weighted Gauss-Newton estimate, updated as
//! denoised bins arrive, and the convex-hull work zone. Pure: it reads the
//! pipeline's payloads ([`DenoisedBin`] in, [`MapState`] out) as plain data,
//! with no IPC (the mapper service publishes the state it keeps).

use crate::{AnchorOutcome, ConvexPolygon, OnlineAnchor, PassPrior, RangeObservation, SolverOptions};
use formats::LocalFrame;
use ipc_types::{
    ConeEstimate, DenoisedBin, FrameOrigin, MAX_MAP_CONES, MAX_POLYGON_VERTICES, MAX_SLOTS, MapState, cone_status,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Observations one cone's estimate rests on at most: the newest ones (at
/// 0.1 s bins, five minutes within range). Older ones are let go in one
/// block when twice as many have gathered, so memory stays flat however
/// long the drive, and nothing is allocated per bin.
pub const WINDOW: usize = 3000;

#[derive(Debug)]
struct Cone {
    anchor_id: Option<u32>,
    solver: OnlineAnchor,
    /// The same cone from the raw ranges ([`Ranges::BestFit`] only).
    raw: Option<OnlineAnchor>,
    /// The last best-fit choice.
    fit: Option<FitChoice>,
    estimate: ConeEstimate,
}

impl Cone {
    /// This cone as the retired store keeps it, in storage from `spare`:
    /// each fit's observations let go into a prior
    /// ([`OnlineAnchor::assign_marginalised`]), so that a cone heard again
    /// solves its new ranges only, with at most [`RETIRED_OBSERVATIONS`] of
    /// them kept as the record of where it was ranged from (the zones' tag
    /// paths). What the store holds stays within the memory it was given
    /// at start, however many cones pass through it.
    fn kept_in(&mut self, spare: &mut Vec<OnlineAnchor>, trust_m: f64, counters: &mut MapCounters) -> Self {
        let mut keep = |a: &mut OnlineAnchor| {
            let mut stored = spare_store(spare, a.options());
            stored.assign_marginalised(a, RETIRED_OBSERVATIONS, trust_m);
            if stored.prior().is_some() {
                counters.fits_let_go += 1;
            } else {
                counters.fits_kept_whole += 1;
            }
            stored
        };
        Self {
            anchor_id: self.anchor_id,
            solver: keep(&mut self.solver),
            raw: self.raw.as_mut().map(&mut keep),
            fit: self.fit,
            estimate: self.estimate,
        }
    }

    /// This retired cone, as it is, in storage from `spare` (a restored
    /// store: the cone was let go when it was saved).
    fn copied_in(&self, spare: &mut Vec<OnlineAnchor>) -> Self {
        let mut copy = |a: &OnlineAnchor| {
            let mut stored = spare_store(spare, a.options());
            stored.assign(a);
            stored
        };
        Self {
            anchor_id: self.anchor_id,
            solver: copy(&self.solver),
            raw: self.raw.as_ref().map(&mut copy),
            fit: self.fit,
            estimate: self.estimate,
        }
    }

    /// Hand a retired cone's storage back to `spare`.
    fn release(self, spare: &mut Vec<OnlineAnchor>) {
        spare.push(self.solver);
        spare.extend(self.raw);
    }

    /// Empty for `anchor_id`, keeping the storage.
    fn clear(&mut self, anchor_id: Option<u32>) {
        self.anchor_id = anchor_id;
        self.solver.reset();
        if let Some(raw) = &mut self.raw {
            raw.reset();
        }
        self.fit = None;
        self.estimate = ConeEstimate { anchor_id: anchor_id.unwrap_or(0), ..ConeEstimate::default() };
    }

    /// Become `kept` (a retired cone resumed), in this slot's storage.
    fn resume(&mut self, kept: &Self) {
        self.anchor_id = kept.anchor_id;
        self.solver.assign(&kept.solver);
        if let (Some(raw), Some(kept_raw)) = (&mut self.raw, &kept.raw) {
            raw.assign(kept_raw);
        }
        self.fit = kept.fit;
        self.estimate = kept.estimate;
    }

    /// The solver whose fit the cone's last best-fit choice kept.
    fn kept(&self) -> &OnlineAnchor {
        match (&self.raw, self.fit.is_some_and(|f| f.raw_kept)) {
            (Some(raw), true) => raw,
            _ => &self.solver,
        }
    }
}

/// A retired fit's storage from `spare`, or new storage where it is spent.
fn spare_store(spare: &mut Vec<OnlineAnchor>, options: SolverOptions) -> OnlineAnchor {
    spare.pop().unwrap_or_else(|| OnlineAnchor::store(RETIRED_OBSERVATIONS, options))
}

/// Whether the fit of `kept` is published under a side gate of `min_chi2`
/// ([`OnlineMap::with_side_gate`]): its mirror image across the tag path
/// fits the ranges worse by at least that, or it is one place with its
/// mirror on a path that is no line ([`SIDE_MIN_FLIP_M`]).
fn side_known(min_chi2: f64, kept: Option<&OnlineAnchor>) -> bool {
    min_chi2 <= 0.0
        || kept.and_then(OnlineAnchor::mirror_test).is_some_and(|t| {
            t.delta_chi2 >= min_chi2 || (t.flip_m < SIDE_MIN_FLIP_M && t.across_m >= SIDE_LOOP_ACROSS_SHARE * t.along_m)
        })
}

/// The least [`OnlineAnchor::mirror_delta_chi2`] at which a fit is
/// published: below it the mirror image across the tag path fits nearly as
/// well, and the cone is held back as [`cone_status::SIDE_UNKNOWN`].
/// Chosen on validation layouts 1000000-1000019 cut to their first 15, 30
/// and 45 s (`conemap-lab eval-drives --cut-s`, reports/eval-drives/side-gate):
/// at 25 the gate published no fewer good fits (within 0.5 m) than at 9-16
/// and fewer than half the fits on the wrong side of the path; no whole
/// drive's fit is held back below 1000 (docs/evaluation.md).
pub const DEFAULT_SIDE_MIN_CHI2: f64 = 25.0;

/// A fit whose mirror image across the tag path lies nearer than this,
/// metres, on a path that is no line (spread across its line at least
/// [`SIDE_LOOP_ACROSS_SHARE`] of its spread along it: a loop, an area), is
/// not held back whatever its mirror test: the two sides are one place (a
/// cone inside the loop, on its line). On a straight pass a fit on the
/// path's line is no such place but a fit the ranges have not placed
/// across the path yet: it is held back.
pub const SIDE_MIN_FLIP_M: f64 = 1.0;

/// How far from where it was expanded a prior is trusted, metres
/// ([`crate::PassPrior::trust_m`]). Chosen on the validation route
/// (`conemap run --sim route --layout 1000000 --speed 0 --no-visualiser`,
/// 24 zones, 151 cones scored, `[mapper] prior_trust_m` through
/// `--config`, 1e9 for "everywhere"): every pass's ranges solved together
/// (as before the priors) gave a median cone error of 0.322 m, a mean of
/// 0.689 m and 15 cones over 1 m; a prior trusted everywhere 0.328, 0.735
/// and 21 (a second pass's first ranges drew cones along a straight first
/// pass's weak direction and across to the mirror side); within 1, 0.5
/// and 0.25 m: 0.328, 0.316 and 0.301 m, means 0.700, 0.689 and 0.687 m,
/// 16, 15 and 15 over 1 m, with 114, 295 and 629 updates solving every
/// range again. 0.5 m is the widest radius with the big errors of every
/// range solved. Nothing was chosen on the test layouts.
pub const DEFAULT_PRIOR_TRUST_M: f64 = 0.5;

/// See [`SIDE_MIN_FLIP_M`]: across-path over along-path spread (RMS). A
/// road pass with a lane change is under 0.1; the LIAS robot's loops are 0.8.
pub const SIDE_LOOP_ACROSS_SHARE: f64 = 0.25;

/// How [`Ranges::BestFit`] chose a cone's estimate at its last update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitChoice {
    /// The cone's radio id.
    pub anchor_id: u32,
    /// Robust residual scale of the raw ranges at their fit, metres (`None`: no fit).
    pub raw_scale_m: Option<f64>,
    /// The same of the denoised ranges at theirs.
    pub denoised_scale_m: Option<f64>,
    /// Whether the raw ranges' fit was kept.
    pub raw_kept: bool,
    /// The raw ranges' fit, east/north metres.
    pub raw_position_m: Option<[f64; 2]>,
    /// The denoised ranges' fit.
    pub denoised_position_m: Option<[f64; 2]>,
}

/// Which ranges fix a cone (the live mapper's default: [`Ranges::BestFit`],
/// see `MapperServiceConfig`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Ranges {
    /// The denoiser's output (with `raw` as the method, the raw ranges).
    #[default]
    Denoised,
    /// Each cone solved twice, from the denoised and from the raw ranges.
    /// The raw ranges' fit is kept where they lie closer to it than the
    /// denoised ranges to theirs: their robust residual scale
    /// ([`OnlineAnchor::residual_scale_m`]) at most a margin times the
    /// denoised ranges' own.
    /// Good ranges fit their cone to a few centimetres and a denoiser can
    /// only add error to them; ranges with NLOS bursts and outliers fit
    /// worse than the denoiser's, where it removed them.
    BestFit,
    /// [`Ranges::BestFit`] that holds a cone's last choice: once its raw
    /// fit is kept, the denoised fit takes over only where the denoised
    /// ranges lie closer to theirs by the same margin (the raw scale above
    /// `1 / margin` times the denoised one), so that a ratio wavering near
    /// the margin (a pass cut short, a few bins more or less) does not
    /// swap the cone between two fits a metre apart.
    BestFitHeld,
}

impl Ranges {
    /// Whether each cone is solved from the raw ranges too.
    pub fn best_fit(self) -> bool {
        matches!(self, Self::BestFit | Self::BestFitHeld)
    }
}

impl std::fmt::Display for Ranges {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Denoised => "denoised",
            Self::BestFit => "best-fit",
            Self::BestFitHeld => "best-fit-held",
        })
    }
}

/// Counters of the online map.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MapCounters {
    /// Observations taken.
    pub observations: u64,
    /// Observations refused: non-finite values, or a denoiser's variance
    /// that gives no finite positive weight.
    pub refused: u64,
    /// Bins without a pose (their ranges cannot be placed).
    pub bins_without_pose: u64,
    /// Solves that failed (ill-conditioned) after a first fix.
    pub failed_updates: u64,
    /// [`Ranges::BestFit`]: updates whose estimate came from the raw ranges.
    pub raw_fits_chosen: u64,
    /// [`Ranges::BestFit`]: updates whose estimate came from the denoised ranges.
    pub denoised_fits_chosen: u64,
    /// Cones with a fix whose slot went to another anchor: kept in the map.
    pub cones_retired: u64,
    /// Retired cones dropped from the map, oldest first, to stay within
    /// [`ipc_types::MAX_MAP_CONES`].
    pub cones_forgotten: u64,
    /// Anchors back in a slot that went on from their own cone (its
    /// observations kept) instead of starting over.
    pub cones_resumed: u64,
    /// Fits retired into a prior in place of their ranges.
    pub fits_let_go: u64,
    /// Fits retired with their ranges (too few, or no fix to expand about).
    pub fits_kept_whole: u64,
    /// Updates of a resumed cone that left the prior's trust radius and
    /// solved every pass's ranges together ([`crate::PassPrior::trust_m`]).
    pub prior_reexpansions: u64,
}

pub use formats::survey::{DEFAULT_ANTENNA_HEIGHT_M, Heights, MAX_ANTENNA_HEIGHT_M};

/// One solver's saved state: its observations, warm start, and the passes
/// let go with the record they stand for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct AnchorSnapshot {
    observations: Vec<RangeObservation>,
    warm_start_m: Option<[f64; 2]>,
    prior: Option<(PassPrior, usize)>,
}

impl AnchorSnapshot {
    fn of(a: &OnlineAnchor) -> Self {
        Self {
            observations: a.observations().to_vec(),
            warm_start_m: a.warm_start_m(),
            prior: a.prior().map(|p| (*p, a.record())),
        }
    }

    fn restore(&self, options: SolverOptions) -> Result<OnlineAnchor, RestoreError> {
        if self.observations.len() > 2 * WINDOW {
            return Err(RestoreError::Observations { saved: self.observations.len(), window: 2 * WINDOW });
        }
        let anchor = OnlineAnchor::restore(2 * WINDOW, options, &self.observations, self.warm_start_m)?;
        Ok(match self.prior {
            Some((prior, record)) => anchor.with_prior(prior, record)?,
            None => anchor,
        })
    }
}

/// Why a snapshot cannot be this map's ([`OnlineMap::restore`]).
#[derive(Debug, thiserror::Error)]
pub enum RestoreError {
    /// More cones than a map holds.
    #[error("{cones} cones and {retired} retired ones: a map holds {MAX_SLOTS} and at most {MAX_RETIRED}")]
    Size {
        /// Cones in slots saved.
        cones: usize,
        /// Retired cones saved.
        retired: usize,
    },
    /// Saved by a map that fixes its cones from other ranges.
    #[error("saved with another choice of ranges (best-fit or denoised)")]
    Ranges,
    /// A fit with more observations than a slot holds.
    #[error("{saved} observations, more than the window's {window}")]
    Observations {
        /// Observations saved.
        saved: usize,
        /// What a slot holds.
        window: usize,
    },
    /// A saved observation the solver refuses.
    #[error(transparent)]
    Observation(#[from] crate::LocaliseError),
    /// A saved prior no pass leaves.
    #[error(transparent)]
    Prior(#[from] crate::PriorError),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ConeSnapshot {
    anchor_id: Option<u32>,
    solver: AnchorSnapshot,
    raw: Option<AnchorSnapshot>,
    fit: Option<FitChoice>,
    estimate: ConeEstimate,
}

/// The whole map, saved ([`OnlineMap::snapshot`]): restored
/// ([`OnlineMap::restore`]) it maps every later bin as the saved map would
/// have, to the bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSnapshot {
    cones: Vec<ConeSnapshot>,
    retired: Vec<ConeSnapshot>,
    counters: MapCounters,
    bin_index: u64,
    t_sensor_nanos: u64,
    origin: FrameOrigin,
}

/// The live map.
#[derive(Debug)]
pub struct OnlineMap {
    heights: Heights,
    margin: f64,
    cones: Vec<Cone>,
    scratch: Vec<RangeObservation>,
    /// Cones that gave their slot up, oldest first, with their observations:
    /// those with a fix stay in the map, and an anchor that gets a slot
    /// again (a binner restarted with its slots dealt anew, a cone silent
    /// for a while) goes on from them instead of from nothing.
    retired: Vec<Cone>,
    /// The retired store's storage not in use: allocated whole when the
    /// map is made ([`MAX_RETIRED`] cones of [`RETIRED_OBSERVATIONS`] a
    /// fit), so that the map's memory does not grow with the cones mapped.
    spare: Vec<OnlineAnchor>,
    /// How a new cone solves.
    options: SolverOptions,
    best_fit: bool,
    /// [`Ranges::BestFitHeld`].
    hold: bool,
    /// [`OnlineMap::with_side_gate`].
    side_min_chi2: f64,
    /// [`OnlineMap::with_prior_trust`].
    prior_trust_m: f64,
    state: MapState,
    counters: MapCounters,
    /// Counts the bins that changed the map's cones (see [`Self::revision`]).
    revision: u64,
    /// [`Self::content_digest`] of the state as last rebuilt.
    content_digest: u64,
    /// The wrapping sum of [`cone_digest`] over the published cones of the
    /// retired store, kept as cones come and go: the store's part of the
    /// content digest without a pass over it.
    retired_sum: u64,
    /// How many cones that sum holds.
    retired_published: u64,
    /// The retired store as the state shows it, made again when the store
    /// changes ([`Self::retired_changed`]).
    retired_view: RetiredView,
    /// Whether the store changed since the view was made.
    retired_changed: bool,
}

/// The retired store as the map's state shows it, made when the store
/// changes (a cone retires, resumes or is forgotten: a few hundred times
/// over a day) instead of at every bin that changes the cones, so that a
/// bin costs the zone in hand and not the cones mapped before. Its storage
/// is reserved when the map is made.
#[derive(Debug)]
struct RetiredView {
    /// The estimates the state shows (every one but those still pending),
    /// in the store's order.
    estimates: Vec<ConeEstimate>,
    /// The published positions, group by group.
    points: Vec<[f64; 2]>,
    /// The published cones in groups that chains of gaps under
    /// [`crate::zones::ZONE_GAP_M`] link (their zones, as far as the store
    /// goes): a zone in hand takes in a group whole or not at all.
    groups: Vec<RetiredGroup>,
    /// Scratch of the grouping: the published positions in the store's
    /// order, each one's group root, and an order of them.
    published: Vec<[f64; 2]>,
    root: Vec<usize>,
    order: Vec<usize>,
}

/// One group of [`RetiredView::groups`].
#[derive(Debug, Clone)]
struct RetiredGroup {
    /// Its positions in [`RetiredView::points`].
    points: std::ops::Range<usize>,
    /// Its bounding box, [east, north] least and greatest, metres.
    min_m: [f64; 2],
    max_m: [f64; 2],
}

impl RetiredView {
    fn with_capacity(n: usize) -> Self {
        Self {
            estimates: Vec::with_capacity(n),
            points: Vec::with_capacity(n),
            groups: Vec::with_capacity(n),
            published: Vec::with_capacity(n),
            root: Vec::with_capacity(n),
            order: Vec::with_capacity(n),
        }
    }

    /// Made again from `retired`: the published cones grouped by
    /// [`crate::zones::link_roots`], then laid out group by group.
    fn rebuild(&mut self, retired: &[Cone]) {
        self.estimates.clear();
        self.estimates.extend(retired.iter().map(|r| r.estimate).filter(|e| e.status != cone_status::PENDING));
        self.published.clear();
        self.published.extend(self.estimates.iter().filter(|e| cone_status::published(e.status)).map(|e| e.position_m));
        crate::zones::link_roots(&self.published, &mut self.order, &mut self.root);
        let root = &self.root;
        self.order.sort_unstable_by_key(|&i| (root[i], i));
        self.points.clear();
        self.groups.clear();
        for (k, &i) in self.order.iter().enumerate() {
            let p = self.published[i];
            let at = self.points.len();
            self.points.push(p);
            match self.groups.last_mut() {
                Some(g) if k > 0 && self.root[self.order[k - 1]] == self.root[i] => {
                    g.points.end = at + 1;
                    g.min_m = [g.min_m[0].min(p[0]), g.min_m[1].min(p[1])];
                    g.max_m = [g.max_m[0].max(p[0]), g.max_m[1].max(p[1])];
                }
                _ => self.groups.push(RetiredGroup { points: at..at + 1, min_m: p, max_m: p }),
            }
        }
    }

    /// The groups a chain of gaps links to one of `seeds`: those with a
    /// point linked to a seed (a group is closed under the links among
    /// retired cones).
    fn linked_to<'a>(&'a self, seeds: &'a [[f64; 2]]) -> impl Iterator<Item = &'a [[f64; 2]]> + 'a {
        let gap = crate::zones::ZONE_GAP_M;
        self.groups
            .iter()
            .filter(move |g| {
                seeds.iter().any(|s| {
                    s[0] > g.min_m[0] - gap
                        && s[0] < g.max_m[0] + gap
                        && s[1] > g.min_m[1] - gap
                        && s[1] < g.max_m[1] + gap
                })
            })
            .map(|g| &self.points[g.points.clone()])
            .filter(move |points| points.iter().any(|p| seeds.iter().any(|s| crate::zones::linked(*s, *p))))
    }
}

/// Bytes of one cone in [`cone_digest`]'s layout.
const CONE_DIGEST_BYTES: usize = 4 + 1 + 4 + 6 * 8;

/// XXH3-64 of what a cone shows, over a defined layout: its radio id (u32),
/// status (u8) and observations (u32), then east, north and the four
/// covariance terms (the f64 bits), every number little-endian. Stable
/// across releases and machines, so that digests can be compared anywhere.
pub fn cone_digest(c: &ConeEstimate) -> u64 {
    xxhash_rust::xxh3::xxh3_64(&cone_bytes(c))
}

/// [`MapState::retired_digest`] of a retired store whose published cones'
/// [`cone_digest`]s sum (wrapping) to `sum`, `count` of them: XXH3-64 of
/// the two as little-endian u64s, 0 for an empty store.
fn retired_digest(sum: u64, count: u64) -> u64 {
    if count == 0 {
        return 0;
    }
    let mut b = [0u8; 16];
    b[..8].copy_from_slice(&sum.to_le_bytes());
    b[8..].copy_from_slice(&count.to_le_bytes());
    xxhash_rust::xxh3::xxh3_64(&b)
}

fn cone_bytes(c: &ConeEstimate) -> [u8; CONE_DIGEST_BYTES] {
    let mut b = [0u8; CONE_DIGEST_BYTES];
    b[..4].copy_from_slice(&c.anchor_id.to_le_bytes());
    b[4] = c.status;
    b[5..9].copy_from_slice(&c.observations.to_le_bytes());
    for (k, v) in c.position_m.iter().chain(&c.covariance_m2).enumerate() {
        b[9 + 8 * k..17 + 8 * k].copy_from_slice(&v.to_bits().to_le_bytes());
    }
    b
}

/// Retired cones kept at most: the map's room beside the slots.
const MAX_RETIRED: usize = MAX_MAP_CONES - MAX_SLOTS;

/// Observations a retired cone keeps of each fit at most, thinned evenly
/// where it had more: about 50 s of ranging at 10 Hz, more than a pass at
/// road speed takes (a cone passed at 15 m/s is in reach for under 30 s).
/// A cone heard again goes on from them.
pub const RETIRED_OBSERVATIONS: usize = 512;

impl Default for OnlineMap {
    fn default() -> Self {
        Self::new(SolverOptions::default(), Heights::default())
    }
}

/// An empty cone for `anchor_id`.
fn fresh_cone(options: SolverOptions, best_fit: bool, anchor_id: Option<u32>) -> Cone {
    Cone {
        anchor_id,
        solver: OnlineAnchor::with_capacity(2 * WINDOW, options),
        raw: best_fit.then(|| OnlineAnchor::with_capacity(2 * WINDOW, options)),
        fit: None,
        estimate: ConeEstimate { anchor_id: anchor_id.unwrap_or(0), ..ConeEstimate::default() },
    }
}

/// Whether best-fit keeps the raw fit, from the robust residual scales of
/// the raw and the denoised fits (`None`: no fit): the raw one must be at
/// most `margin` times the denoised one; `held` (a raw fit kept last time,
/// under [`Ranges::BestFitHeld`]), at most `1 / margin` times, so that only
/// a denoised fit better by the margin takes over.
fn keep_raw(raw_scale_m: Option<f64>, denoised_scale_m: Option<f64>, margin: f64, held: bool) -> bool {
    let limit = if held { margin.max(1.0 / margin) } else { margin };
    raw_scale_m.is_some_and(|r| denoised_scale_m.is_none_or(|d| r <= limit * d))
}

/// Push `observation` into `solver`, first letting go of the oldest
/// [`WINDOW`] observations when twice as many have gathered.
fn push_windowed(
    solver: &mut OnlineAnchor,
    scratch: &mut Vec<RangeObservation>,
    observation: RangeObservation,
) -> Result<(), crate::LocaliseError> {
    if solver.observations().len() >= 2 * WINDOW {
        scratch.clear();
        scratch.extend_from_slice(&solver.observations()[WINDOW..]);
        solver.reset();
        // Same capacity, valid observations: cannot fail.
        let _ = solver.extend(scratch);
    }
    solver.push(observation)
}

impl OnlineMap {
    /// An empty map with storage for every slot reserved, solving with
    /// `options` over the antenna `heights` from the denoised ranges.
    pub fn new(options: SolverOptions, heights: Heights) -> Self {
        Self::with_ranges(options, heights, Ranges::Denoised, 1.0)
    }

    /// [`OnlineMap::new`], fixing the cones from `ranges`; [`Ranges::BestFit`]
    /// keeps the raw fit where its residual scale is at most `margin` times
    /// the denoised fit's. Bins whose denoised ranges are the raw ones
    /// (`passthrough`) are solved once.
    pub fn with_ranges(options: SolverOptions, heights: Heights, ranges: Ranges, margin: f64) -> Self {
        let best_fit = ranges.best_fit();
        let cones = (0..MAX_SLOTS).map(|_| fresh_cone(options, best_fit, None)).collect();
        Self {
            heights,
            margin,
            cones,
            scratch: Vec::with_capacity(WINDOW),
            retired: Vec::with_capacity(MAX_RETIRED),
            spare: (0..MAX_RETIRED * (1 + usize::from(best_fit)))
                .map(|_| OnlineAnchor::store(RETIRED_OBSERVATIONS, options))
                .collect(),
            options,
            best_fit,
            hold: ranges == Ranges::BestFitHeld,
            side_min_chi2: DEFAULT_SIDE_MIN_CHI2,
            prior_trust_m: DEFAULT_PRIOR_TRUST_M,
            state: MapState::default(),
            counters: MapCounters::default(),
            revision: 0,
            content_digest: 0,
            retired_sum: 0,
            retired_published: 0,
            retired_view: RetiredView::with_capacity(MAX_RETIRED),
            retired_changed: true,
        }
    }

    /// This map, publishing a fit only once its mirror image across the
    /// tag path fits the ranges worse by `min_chi2` in units of their noise
    /// ([`OnlineAnchor::mirror_delta_chi2`]); until then the cone is
    /// [`cone_status::SIDE_UNKNOWN`]. 0: every fit published (no gate).
    /// The default is [`DEFAULT_SIDE_MIN_CHI2`].
    pub fn with_side_gate(mut self, min_chi2: f64) -> Self {
        self.side_min_chi2 = min_chi2;
        self
    }

    /// This map, trusting a retired cone's prior within `trust_m` of where
    /// it was expanded ([`crate::PassPrior::trust_m`]): a resumed cone's
    /// update that ends further solves every pass's kept ranges together.
    /// The default is [`DEFAULT_PRIOR_TRUST_M`].
    pub fn with_prior_trust(mut self, trust_m: f64) -> Self {
        self.prior_trust_m = trust_m;
        self
    }

    /// Counters so far.
    pub fn counters(&self) -> MapCounters {
        self.counters
    }

    /// The map as it stands, to save.
    pub fn snapshot(&self) -> MapSnapshot {
        let cone = |c: &Cone| ConeSnapshot {
            anchor_id: c.anchor_id,
            solver: AnchorSnapshot::of(&c.solver),
            raw: c.raw.as_ref().map(AnchorSnapshot::of),
            fit: c.fit,
            estimate: c.estimate,
        };
        MapSnapshot {
            cones: self.cones.iter().map(cone).collect(),
            retired: self.retired.iter().map(cone).collect(),
            counters: self.counters,
            bin_index: self.state.bin_index,
            t_sensor_nanos: self.state.header.t_sensor_nanos,
            origin: self.state.origin,
        }
    }

    /// This map (empty, as [`Self::with_ranges`] made it) set to `saved`;
    /// what in it cannot be this map's is named.
    pub fn restore(&mut self, saved: &MapSnapshot) -> Result<(), RestoreError> {
        if saved.cones.len() != MAX_SLOTS || saved.retired.len() > MAX_RETIRED {
            return Err(RestoreError::Size { cones: saved.cones.len(), retired: saved.retired.len() });
        }
        let (options, best_fit) = (self.options, self.best_fit);
        let cone = |c: &ConeSnapshot| -> Result<Cone, RestoreError> {
            if c.raw.is_some() != best_fit {
                return Err(RestoreError::Ranges);
            }
            Ok(Cone {
                anchor_id: c.anchor_id,
                solver: c.solver.restore(options)?,
                raw: c.raw.as_ref().map(|r| r.restore(options)).transpose()?,
                fit: c.fit,
                estimate: c.estimate,
            })
        };
        self.cones = saved.cones.iter().map(cone).collect::<Result<_, _>>()?;
        let retired: Vec<Cone> = saved.retired.iter().map(cone).collect::<Result<_, _>>()?;
        for r in std::mem::take(&mut self.retired) {
            r.release(&mut self.spare);
        }
        self.retired = retired.iter().map(|r| r.copied_in(&mut self.spare)).collect();
        self.retired_changed = true;
        let published = self.retired.iter().map(|r| r.estimate).filter(|e| e.status != cone_status::PENDING);
        (self.retired_sum, self.retired_published) =
            published.fold((0u64, 0u64), |(sum, n), e| (sum.wrapping_add(cone_digest(&e)), n + 1));
        self.counters = saved.counters;
        self.rebuild(saved.bin_index, saved.t_sensor_nanos, saved.origin);
        Ok(())
    }

    /// The map after the last bin.
    pub fn state(&self) -> &MapState {
        &self.state
    }

    /// Under [`Ranges::BestFit`], each current cone's last choice.
    pub fn fit_choices(&self) -> Vec<FitChoice> {
        self.cones.iter().filter(|c| c.anchor_id.is_some()).filter_map(|c| c.fit).collect()
    }

    /// Every published cone (a fix, not held back) with a sample of the tag
    /// positions its kept fit was ranged from, in order: what
    /// [`crate::zones::zones`] makes work zones of.
    pub fn zone_cones(&self) -> Vec<crate::zones::ZoneCone> {
        const MAX_TAGS: usize = 200;
        self.cones
            .iter()
            .chain(&self.retired)
            .filter(|c| c.anchor_id.is_some() && cone_status::published(c.estimate.status))
            .map(|c| {
                let obs = c.kept().observations();
                let step = obs.len().div_ceil(MAX_TAGS).max(1);
                crate::zones::ZoneCone {
                    anchor_id: c.estimate.anchor_id,
                    position_m: c.estimate.position_m,
                    lat_lon_deg: c.estimate.lat_lon_deg,
                    tags_m: obs.iter().step_by(step).filter(|o| o.weight > 0.0).map(|o| o.tag_m).collect(),
                }
            })
            .collect()
    }

    /// Every cone's mirror test now, by radio id: how much worse the kept
    /// fit's mirror image across the tag path fits its ranges, in units of
    /// their noise ([`OnlineAnchor::mirror_delta_chi2`]; near 0, a single
    /// straight pass that cannot tell the two sides apart). Worked out here
    /// (a few passes over each cone's observations), for the map file.
    pub fn mirror_tests(&self) -> BTreeMap<u32, f64> {
        self.cones
            .iter()
            .chain(&self.retired)
            .filter_map(|c| Some((c.anchor_id?, c.kept().mirror_delta_chi2()?)))
            .collect()
    }

    /// Take one denoised bin. Each range weighs by the inverse of the
    /// variance the denoiser estimates for it where it estimates one, else 1
    /// (`w = m`: no labels on real data), with the fix's own error added to
    /// that variance where the receiver gives one
    /// ([`DenoisedBin::map_weight`]).
    pub fn update(&mut self, bin: &DenoisedBin) -> &MapState {
        let b = &bin.bin;
        if b.has_pose == 0 {
            self.counters.bins_without_pose += 1;
        }
        let frame = LocalFrame::new(b.origin.lat_deg, b.origin.lon_deg);
        // Whether this bin changes the cones: most bins far from any cone
        // change nothing, and cost nothing however many cones were mapped.
        let mut changed = b.origin != self.state.origin;
        // Slots whose anchor changed give their cone up first (all of them,
        // so that an anchor moved to another slot finds its own cone).
        for s in 0..MAX_SLOTS {
            let owner = (b.owned[s] == 1).then_some(b.anchor_id[s]);
            if owner != self.cones[s].anchor_id {
                changed = true;
                if let Some(id) = self.cones[s].anchor_id {
                    if let Some(at) = self.retired.iter().position(|r| r.anchor_id == Some(id)) {
                        self.take_retired(at).release(&mut self.spare);
                    }
                    if self.retired.len() >= MAX_RETIRED {
                        self.take_retired(0).release(&mut self.spare);
                        self.counters.cones_forgotten += 1;
                    }
                    let old = &mut self.cones[s];
                    if old.estimate.status != cone_status::PENDING {
                        self.counters.cones_retired += 1;
                        self.retired_sum = self.retired_sum.wrapping_add(cone_digest(&old.estimate));
                        self.retired_published += 1;
                    }
                    self.retired.push(old.kept_in(&mut self.spare, self.prior_trust_m, &mut self.counters));
                    self.retired_changed = true;
                }
                self.cones[s].clear(None);
            }
        }
        for s in 0..MAX_SLOTS {
            let owner = (b.owned[s] == 1).then_some(b.anchor_id[s]);
            if owner.is_some() && self.cones[s].anchor_id.is_none() {
                // Its own cone if it had one: its observations go on.
                match self.retired.iter().position(|r| r.anchor_id == owner) {
                    Some(at) => {
                        self.counters.cones_resumed += 1;
                        let kept = self.take_retired(at);
                        self.cones[s].resume(&kept);
                        kept.release(&mut self.spare);
                    }
                    None => self.cones[s].clear(owner),
                }
            }
        }
        for s in 0..MAX_SLOTS {
            let owner = (b.owned[s] == 1).then_some(b.anchor_id[s]);
            let cone = &mut self.cones[s];
            if owner.is_none() || b.mask[s] == 0 || b.has_pose == 0 {
                continue;
            }
            // Raw ranges go with the tag where they were measured; a denoiser's
            // output with the instant it was trained on.
            let tag_m = bin.denoised_tag_m(s);
            let Some(weight) = bin.map_weight(s) else {
                self.counters.refused += 1;
                continue;
            };
            let observation = RangeObservation {
                tag_m,
                range_m: f64::from(bin.denoised_m[s]),
                height_m: self.heights.difference_m(b.anchor_id[s]),
                weight,
            };
            if push_windowed(&mut cone.solver, &mut self.scratch, observation).is_err() {
                self.counters.refused += 1;
                continue;
            }
            self.counters.observations += 1;
            changed = true;
            let before = cone.solver.reexpanded() + cone.raw.as_ref().map_or(0, OnlineAnchor::reexpanded);
            let mut outcome = cone.solver.update();
            let mut raw_chosen = false;
            if let Some(raw) = cone.raw.as_mut().filter(|_| bin.passthrough == 0) {
                // The raw range weighs 1 (less by the fix's own error): the
                // variance is the denoised range's.
                let raw_observation = RangeObservation {
                    tag_m: b.range_tag_m[s],
                    range_m: f64::from(b.range_m[s]),
                    weight: b.raw_weight(),
                    ..observation
                };
                if push_windowed(raw, &mut self.scratch, raw_observation).is_ok() {
                    let raw_outcome = raw.update();
                    let scale = |o: &AnchorOutcome, a: &mut OnlineAnchor| o.fit().and(a.residual_scale_m());
                    let (raw_scale_m, denoised_scale_m) = (scale(&raw_outcome, raw), scale(&outcome, &mut cone.solver));
                    let (raw_position_m, denoised_position_m) = (raw_outcome.position_m(), outcome.position_m());
                    let held = self.hold && cone.fit.is_some_and(|f| f.raw_kept);
                    let raw_kept = keep_raw(raw_scale_m, denoised_scale_m, self.margin, held);
                    if raw_kept {
                        outcome = raw_outcome;
                        raw_chosen = true;
                        self.counters.raw_fits_chosen += 1;
                    } else {
                        self.counters.denoised_fits_chosen += 1;
                    }
                    cone.fit = Some(FitChoice {
                        anchor_id: b.anchor_id[s],
                        raw_scale_m,
                        denoised_scale_m,
                        raw_kept,
                        raw_position_m,
                        denoised_position_m,
                    });
                } else {
                    self.counters.refused += 1;
                }
            }
            let after = cone.solver.reexpanded() + cone.raw.as_ref().map_or(0, OnlineAnchor::reexpanded);
            self.counters.prior_reexpansions += after - before;
            // Tested at every update, not once: a pass's first bins can
            // pass a test that the rest of the pass undoes.
            let kept = if raw_chosen { cone.raw.as_ref() } else { Some(&cone.solver) };
            let side_known = outcome.fit().is_some() && side_known(self.side_min_chi2, kept);
            let e = &mut cone.estimate;
            e.observations = cone.solver.observation_count() as u32;
            match outcome {
                AnchorOutcome::Converged(fit) | AnchorOutcome::MaxIterations(fit) => {
                    e.status = if side_known { cone_status::LOCALISED } else { cone_status::SIDE_UNKNOWN };
                    e.iterations = fit.iterations;
                    e.position_m = fit.position_m;
                    e.lat_lon_deg = frame.to_geodetic(fit.position_m);
                    let c = fit.covariance_m2;
                    e.covariance_m2 = [c[0][0], c[0][1], c[1][0], c[1][1]];
                }
                AnchorOutcome::TooFewObservations { .. } => e.status = cone_status::PENDING,
                AnchorOutcome::IllConditioned { .. } => {
                    if e.status == cone_status::LOCALISED || e.status == cone_status::FAILED {
                        e.status = cone_status::FAILED;
                        self.counters.failed_updates += 1;
                    }
                }
            }
        }
        if changed {
            self.rebuild(b.index, b.header.t_sensor_nanos, b.origin);
        } else {
            self.state.bin_index = b.index;
            self.state.header.t_sensor_nanos = b.header.t_sensor_nanos;
        }
        &self.state
    }

    /// Retired cone `at` out of the store, and out of its digest.
    fn take_retired(&mut self, at: usize) -> Cone {
        let cone = self.retired.remove(at);
        self.retired_changed = true;
        if cone.estimate.status != cone_status::PENDING {
            self.retired_sum = self.retired_sum.wrapping_sub(cone_digest(&cone.estimate));
            self.retired_published -= 1;
        }
        cone
    }

    /// XXH3-64 of the map's content as it stands (bin index and time left
    /// out): the cones in slots in slot order ([`cone_digest`]'s layout),
    /// then the retired store's published cones through
    /// [`MapState::retired_digest`], then the polygon's vertices (east,
    /// north f64 bits), all little-endian. Made when the cones change, so
    /// that it costs a bin the cones in slots, not every cone mapped.
    pub fn content_digest(&self) -> u64 {
        self.content_digest
    }

    /// How many bins so far changed the map's cones (their slots, fits or
    /// statuses): equal revisions, the same cones. What is made from the
    /// cones (the zones) need not be made again while it stands.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// The map's cones and polygon from the cones as they stand. The
    /// polygon is the work zone's in hand: the hull of the published cones
    /// that a chain of gaps under [`crate::zones::ZONE_GAP_M`] links to a
    /// published cone in a slot (what [`crate::zones::zones`] would make one
    /// zone). With no such cone (the vehicle between zones) the last zone's
    /// polygon stays; zones far behind are never in it, so that its cost is
    /// the zone's, not the drive's.
    fn rebuild(&mut self, bin_index: u64, t_sensor_nanos: u64, origin: FrameOrigin) {
        self.rebuild_state(bin_index, t_sensor_nanos, origin);
        self.content_digest = self.digest_content();
    }

    /// The state of [`Self::rebuild`]: the cones in slots, then the
    /// retired store's (copied from its view, and only when it or the
    /// count of cones in slots changed), and the zone in hand's polygon.
    fn rebuild_state(&mut self, bin_index: u64, t_sensor_nanos: u64, origin: FrameOrigin) {
        self.revision += 1;
        let store_changed = std::mem::take(&mut self.retired_changed);
        if store_changed {
            self.retired_view.rebuild(&self.retired);
        }
        let st = &mut self.state;
        st.bin_index = bin_index;
        st.header.t_sensor_nanos = t_sensor_nanos;
        st.origin = origin;
        // Published positions of the cones in slots: the zone's seeds.
        let mut points = [[0.0f64; 2]; MAX_MAP_CONES];
        let mut n_seeds = 0;
        let mut n_in_slots = 0;
        for c in self.cones.iter().filter(|c| c.anchor_id.is_some()) {
            st.cones[n_in_slots] = c.estimate;
            n_in_slots += 1;
            // A failed update keeps its last fix; a fit whose side is not
            // known yet is no corner of the work zone.
            if cone_status::published(c.estimate.status) {
                points[n_seeds] = c.estimate.position_m;
                n_seeds += 1;
            }
        }
        // Cones out of their slot show their last fix.
        let view = &self.retired_view;
        if store_changed || n_in_slots != st.n_in_slots as usize {
            st.cones[n_in_slots..n_in_slots + view.estimates.len()].copy_from_slice(&view.estimates);
        }
        st.n_in_slots = n_in_slots as u32;
        st.n_cones = (n_in_slots + view.estimates.len()) as u32;
        st.retired_digest = retired_digest(self.retired_sum, self.retired_published);
        if n_seeds == 0 {
            return;
        }
        // The zone: its seeds and the retired groups linked to one of them.
        let mut members = n_seeds;
        let (seeds, rest) = points.split_at_mut(n_seeds);
        for group in view.linked_to(seeds) {
            rest[members - n_seeds..members - n_seeds + group.len()].copy_from_slice(group);
            members += group.len();
        }
        st.n_polygon_vertices = 0;
        if members >= 3
            && let Ok(hull) = ConvexPolygon::hull(&points[..members])
        {
            for (i, v) in hull.vertices_m().into_iter().take(MAX_POLYGON_VERTICES).enumerate() {
                st.polygon_m[i] = v;
                st.n_polygon_vertices = i as u32 + 1;
            }
        }
    }

    /// See [`Self::content_digest`].
    fn digest_content(&self) -> u64 {
        let mut h = xxhash_rust::xxh3::Xxh3::new();
        for c in self.cones.iter().filter(|c| c.anchor_id.is_some()) {
            h.update(&cone_bytes(&c.estimate));
        }
        h.update(&self.state.retired_digest.to_le_bytes());
        for v in self.state.polygon() {
            h.update(&v[0].to_bits().to_le_bytes());
            h.update(&v[1].to_bits().to_le_bytes());
        }
        h.digest()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cones a feed would publish (localised or last fixed).
    fn published(st: &MapState) -> Vec<&ConeEstimate> {
        st.cones().iter().filter(|c| cone_status::published(c.status)).collect()
    }

    /// A tag driving a straight line past four cones, with exact ranges.
    fn drive(map: &mut OnlineMap, cones: &[(u32, [f64; 2])], bins: u64) {
        drive_slant(map, cones, bins, &Heights::default());
    }

    /// Bin `k`, the tag at `tag`, every cone of `cones` observed: `ranges(id, p)`
    /// gives its raw and denoised range.
    fn bin_at(
        k: u64,
        tag: [f64; 2],
        cones: &[(u32, [f64; 2])],
        ranges: impl Fn(u32, [f64; 2]) -> (f32, f32),
    ) -> DenoisedBin {
        let mut bin = DenoisedBin::default();
        bin.bin.index = k;
        bin.bin.has_pose = 1;
        bin.bin.tag_m = tag;
        for (s, (id, p)) in cones.iter().enumerate() {
            bin.bin.owned[s] = 1;
            bin.bin.anchor_id[s] = *id;
            bin.bin.mask[s] = 1;
            bin.bin.range_tag_m[s] = tag;
            (bin.bin.range_m[s], bin.denoised_m[s]) = ranges(*id, *p);
        }
        bin
    }

    /// [`drive`] with the slant ranges of antennas at `heights`.
    fn drive_slant(map: &mut OnlineMap, cones: &[(u32, [f64; 2])], bins: u64, heights: &Heights) {
        for k in 0..bins {
            let tag = [-30.0 + 0.6 * (k % 100) as f64, 2.0 * (k as f64 * 0.05).sin()];
            map.update(&bin_at(k, tag, cones, |id, p| {
                let dz = heights.difference_m(id);
                let d = ((tag[0] - p[0]).powi(2) + (tag[1] - p[1]).powi(2) + dz * dz).sqrt() as f32;
                (d, d)
            }));
        }
    }

    /// The largest distance of a mapped cone from its true place, metres.
    fn worst_error_m(st: &MapState, cones: &[(u32, [f64; 2])]) -> f64 {
        st.cones()
            .iter()
            .zip(cones)
            .map(|(c, (_, p))| (c.position_m[0] - p[0]).hypot(c.position_m[1] - p[1]))
            .fold(0.0, f64::max)
    }

    #[test]
    fn slant_ranges_over_configured_heights_place_the_cones() {
        let cones = [(11, [0.0, 6.0]), (12, [8.0, 6.0]), (13, [6.0, 11.0])];
        let heights = Heights { tag_m: 2.0, cone_m: 0.5, cones_m: BTreeMap::from([(13, 1.2)]) };
        assert_eq!(heights.difference_m(13), 0.8);
        let error = |map_heights: Heights| {
            let mut map = OnlineMap::new(SolverOptions::default(), map_heights);
            drive_slant(&mut map, &cones, 100, &heights);
            worst_error_m(map.state(), &cones)
        };
        assert!(error(heights.clone()) < 1e-3, "{}", error(heights.clone()));
        assert!(error(Heights::default()) > 0.05, "planar model on slant ranges");
        let parsed: Heights = toml::from_str("tag_m = 2.0\ncone_m = 0.5\n[cones_m]\n13 = 1.2\n").unwrap();
        assert_eq!(parsed, heights);
        assert!(Heights { tag_m: f64::NAN, ..Heights::default() }.check().unwrap_err().contains("tag_m"));
        let bad = Heights { cones_m: BTreeMap::from([(7, 500.0)]), ..Heights::default() };
        assert!(bad.check().unwrap_err().contains("cones_m.7"));
    }

    /// A straight pass cannot tell the side of the road a cone is on: its
    /// fit is held back (`side_unknown`: no corner of the polygon, not in
    /// the feed) until a lane change bends the path, and is then published
    /// on the right side. Without the gate the straight pass's fit is
    /// published at once.
    #[test]
    fn a_fit_whose_mirror_fits_as_well_is_held_back_until_the_path_bends() {
        let cones = [(41, [0.0, 6.0]), (42, [8.0, 7.0]), (43, [5.0, 12.0])];
        let noisy = |k: u64, tag: [f64; 2], p: [f64; 2]| {
            ((tag[0] - p[0]).hypot(tag[1] - p[1]) + 0.03 * (1.7 * k as f64).sin()) as f32
        };
        let straight = |k: u64| [-40.0 + 0.4 * k as f64, 0.0];
        let drive = |map: &mut OnlineMap, ks: std::ops::Range<u64>, path: &dyn Fn(u64) -> [f64; 2]| {
            for k in ks {
                let tag = path(k);
                map.update(&bin_at(k, tag, &cones, |_, p| (noisy(k, tag, p), noisy(k, tag, p))));
            }
        };
        let mut gated = OnlineMap::with_ranges(SolverOptions::default(), Heights::default(), Ranges::BestFit, 0.9);
        let mut ungated = OnlineMap::with_ranges(SolverOptions::default(), Heights::default(), Ranges::BestFit, 0.9)
            .with_side_gate(0.0);
        drive(&mut gated, 0..150, &straight);
        drive(&mut ungated, 0..150, &straight);
        let st = gated.state();
        assert!(st.cones().iter().all(|c| c.status == cone_status::SIDE_UNKNOWN), "{:?}", st.cones());
        assert!(st.polygon().is_empty() && published(st).is_empty());
        assert!(gated.mirror_tests().values().all(|d| *d < DEFAULT_SIDE_MIN_CHI2), "{:?}", gated.mirror_tests());
        assert!(ungated.state().cones().iter().all(|c| c.status == cone_status::LOCALISED));
        assert_eq!(published(ungated.state()).len(), 3);
        // A lane change: 3.5 m to the left over 20 m, then on.
        let bend = |k: u64| {
            let x = -40.0 + 0.4 * k as f64;
            [x, 3.5 * ((x - 20.0) / 20.0).clamp(0.0, 1.0)]
        };
        drive(&mut gated, 150..250, &bend);
        let st = gated.state();
        assert!(st.cones().iter().all(|c| c.status == cone_status::LOCALISED), "{:?}", st.cones());
        assert!(worst_error_m(st, &cones) < 0.1, "{}", worst_error_m(st, &cones));
        assert_eq!((st.polygon().len(), published(st).len()), (3, 3));
    }

    /// Every third bin a burst adds 3 m to every range; the denoiser says so
    /// by a large variance. Weighted by it the map keeps near the cones; every
    /// range alike, it is pulled off. A NaN variance is refused and counted.
    #[test]
    fn ranges_weigh_by_the_variance_the_denoiser_estimates() {
        let cones = [(21, [0.0, 6.0]), (22, [8.0, 7.0]), (23, [5.0, 12.0])];
        let worst = |with_variance: bool| {
            let mut map = OnlineMap::default();
            for k in 0..300u64 {
                let tag = [-30.0 + 0.6 * (k % 100) as f64, 2.0 * (k as f64 * 0.05).sin()];
                let burst = k % 3 == 0;
                let mut bin = bin_at(k, tag, &cones, |_, p| {
                    let d = (tag[0] - p[0]).hypot(tag[1] - p[1]) as f32 + if burst { 3.0 } else { 0.0 };
                    (d, d)
                });
                bin.has_variance = u8::from(with_variance);
                bin.log_variance = [if burst { 9f32.ln() } else { 0.01f32.ln() }; MAX_SLOTS];
                map.update(&bin);
            }
            worst_error_m(map.state(), &cones)
        };
        let (weighted, alike) = (worst(true), worst(false));
        assert!(weighted < 0.5 * alike, "weighted {weighted} m, alike {alike} m");

        let mut map = OnlineMap::default();
        let mut bin = bin_at(0, [0.0, 0.0], &cones, |_, p| (p[0].hypot(p[1]) as f32, p[0].hypot(p[1]) as f32));
        bin.has_variance = 1;
        bin.log_variance[1] = f32::NAN;
        map.update(&bin);
        let counters = map.counters();
        assert_eq!((counters.refused, counters.observations), (1, 2), "{counters:?}");
    }

    /// Every third bin the fix is off by 1.5 m (a float solution) and its
    /// receiver says so in GST: weighed by the fix's own error the map keeps
    /// near the cones, raw and denoised; ignoring it, it is pulled off.
    #[test]
    fn ranges_placed_by_a_poor_fix_weigh_less_by_its_own_error() {
        let cones = [(31, [0.0, 6.0]), (32, [8.0, 7.0]), (33, [5.0, 12.0])];
        let worst = |with_sigma: bool, variance: bool| {
            let mut map = OnlineMap::default();
            for k in 0..300u64 {
                let tag = [-30.0 + 0.6 * (k % 100) as f64, 2.0 * (k as f64 * 0.05).sin()];
                let poor = k % 3 == 0;
                let fix = if poor { [tag[0] + 1.5, tag[1] - 1.0] } else { tag };
                let mut bin = bin_at(k, fix, &cones, |_, p| {
                    let d = (tag[0] - p[0]).hypot(tag[1] - p[1]) as f32;
                    (d, d)
                });
                bin.has_variance = u8::from(variance);
                bin.log_variance = [0.01f32.ln(); MAX_SLOTS];
                if with_sigma {
                    bin.bin.pose_sigma_m = if poor { 1.5 } else { 0.02 };
                }
                map.update(&bin);
            }
            worst_error_m(map.state(), &cones)
        };
        for variance in [false, true] {
            let (weighted, alike) = (worst(true, variance), worst(false, variance));
            assert!(weighted < 0.3 * alike, "variance {variance}: weighted {weighted} m, alike {alike} m");
        }
    }

    #[test]
    fn a_held_raw_fit_gives_way_only_to_a_denoised_fit_better_by_the_margin() {
        let keep = |r: f64, d: f64, held| keep_raw(Some(r), Some(d), 0.9, held);
        // Taken when 10 % closer to its ranges, as best-fit does.
        assert!(keep(0.35, 0.40, false) && !keep(0.38, 0.40, false));
        // Held: kept while the denoised fit is not 10 % better (the GNSS-unplug drive's
        // last bins: 0.367 against 0.378 m), given up when it is.
        assert!(keep(0.367, 0.378, true) && keep(0.44, 0.40, true) && !keep(0.45, 0.40, true));
        assert!(!keep_raw(None, Some(0.4), 0.9, true) && keep_raw(Some(0.4), None, 0.9, false));
        // A margin above 1 (a raw fit kept though somewhat worse) holds as it is.
        assert!(keep_raw(Some(1.05), Some(1.0), 1.1, true) && !keep_raw(Some(1.15), Some(1.0), 1.1, true));
    }

    #[test]
    fn anchors_dealt_new_slots_go_on_from_their_own_cones() {
        // A binner restarted mid-drive deals the slots anew: the same cones, in reverse order.
        let cones: Vec<(u32, [f64; 2])> = (0..4).map(|k| (k + 1, [8.0 * k as f64 - 12.0, 6.0])).collect();
        let mut map = OnlineMap::default();
        drive(&mut map, &cones, 60);
        let before: Vec<u32> = map.state().cones().iter().map(|c| c.observations).collect();
        let reversed: Vec<(u32, [f64; 2])> = cones.iter().rev().copied().collect();
        let tag = [0.0, 0.0];
        map.update(&bin_at(60, tag, &reversed, |_, p| {
            let d = (tag[0] - p[0]).hypot(tag[1] - p[1]) as f32;
            (d, d)
        }));
        assert_eq!(map.counters().cones_resumed, 4, "{:?}", map.counters());
        let st = map.state();
        assert_eq!(st.n_cones, 4, "each cone once");
        for c in st.cones() {
            let (_, p) = cones.iter().find(|(id, _)| *id == c.anchor_id).unwrap();
            let had = before[(c.anchor_id - 1) as usize];
            assert_eq!(c.observations, had + 1, "cone {}: its observations went on", c.anchor_id);
            assert!((c.position_m[0] - p[0]).hypot(c.position_m[1] - p[1]) < 1e-3, "{c:?}");
        }
    }

    #[test]
    fn a_cone_whose_slot_goes_to_another_stays_in_the_map() {
        // Twelve cones own the slots; then cone 1's slot goes to cone 99 (1 fell silent).
        let first: Vec<(u32, [f64; 2])> = (0..12).map(|k| (k + 1, [5.0 * k as f64 - 25.0, 6.0])).collect();
        let mut map = OnlineMap::default();
        drive(&mut map, &first, 100);
        let mut second = first.clone();
        second[0] = (99, [0.0, 14.0]);
        for k in 100..200 {
            let tag = [-30.0 + 0.6 * (k % 100) as f64, 2.0 * (k as f64 * 0.05).sin()];
            map.update(&bin_at(k, tag, &second, |_, p| {
                let d = (tag[0] - p[0]).hypot(tag[1] - p[1]) as f32;
                (d, d)
            }));
        }
        let st = map.state();
        assert_eq!(st.n_cones, 13, "twelve in slots and the retired one");
        for (id, p) in first.iter().chain(&second[..1]) {
            let c = st.cones().iter().find(|c| c.anchor_id == *id).expect("in the map");
            assert_eq!(c.status, cone_status::LOCALISED, "cone {id}");
            assert!((c.position_m[0] - p[0]).hypot(c.position_m[1] - p[1]) < 1e-3, "cone {id}: {:?}", c.position_m);
        }
        assert_eq!(map.counters().cones_retired, 1);
        // Cone 1 back in a slot, not yet fixed again: it shows its retired fix, once.
        second[0] = (1, first[0].1);
        let mut bin = bin_at(200, [0.0, 0.0], &second, |_, _| (1.0, 1.0));
        bin.bin.mask = [0; MAX_SLOTS];
        let st = map.update(&bin);
        let ones: Vec<_> = st.cones().iter().filter(|c| c.anchor_id == 1).collect();
        assert_eq!(ones.len(), 1);
        assert_eq!(ones[0].status, cone_status::LOCALISED);
        assert!(st.cones().iter().any(|c| c.anchor_id == 99), "99 retired in its turn");
        assert!(st.n_polygon_vertices >= 3);
    }

    /// The content digest from nothing: what the kept sums must equal.
    fn digest_from_scratch(map: &OnlineMap) -> u64 {
        let published = map.retired.iter().map(|r| r.estimate).filter(|e| e.status != cone_status::PENDING);
        let (sum, n) = published.fold((0u64, 0u64), |(s, n), e| (s.wrapping_add(cone_digest(&e)), n + 1));
        let mut h = xxhash_rust::xxh3::Xxh3::new();
        for c in map.cones.iter().filter(|c| c.anchor_id.is_some()) {
            h.update(&cone_bytes(&c.estimate));
        }
        h.update(&retired_digest(sum, n).to_le_bytes());
        for v in map.state.polygon() {
            h.update(&v[0].to_bits().to_le_bytes());
            h.update(&v[1].to_bits().to_le_bytes());
        }
        h.digest()
    }

    #[test]
    fn the_content_digest_follows_cones_retired_resumed_and_restored() {
        // A fixed cone's digest is a property of the layout: it must never
        // change. The value is Python's xxhash.xxh3_64 of the same 57 bytes.
        let cone = ConeEstimate {
            anchor_id: 7,
            status: cone_status::LOCALISED,
            observations: 42,
            position_m: [1.5, -2.25],
            covariance_m2: [0.01, 0.002, 0.002, 0.03],
            ..ConeEstimate::default()
        };
        assert_eq!(cone_digest(&cone), 0x5b83_1868_af89_f3b0, "{:#x}", cone_digest(&cone));
        let zone = |first_id: u32, east_m: f64| -> Vec<(u32, [f64; 2])> {
            (0..12).map(|k| (first_id + k, [east_m + 5.0 * k as f64 - 25.0, 6.0])).collect()
        };
        let mut map = OnlineMap::default();
        let mut seen = std::collections::BTreeSet::new();
        let mut retired_digests = std::collections::BTreeSet::new();
        // Three zones, then the first again (its cones resume).
        for (z, (first_id, east_m)) in [(1, 0.0), (101, 3000.0), (201, 6000.0), (1, 0.0)].into_iter().enumerate() {
            for k in 0..100u64 {
                let before = map.revision();
                drive_from(&mut map, &zone(first_id, east_m), 100 * z as u64 + k, 1, east_m);
                assert_eq!(map.content_digest(), digest_from_scratch(&map), "zone {z}, bin {k}");
                if map.revision() != before {
                    seen.insert(map.content_digest());
                }
                let st = map.state();
                assert_eq!(st.cones_in_slots().len(), 12, "the zone in hand owns the slots");
                assert!(st.cones_retired().iter().all(|c| c.status != cone_status::PENDING));
                assert_eq!(st.retired_digest == 0, st.cones_retired().is_empty());
                retired_digests.insert(st.retired_digest);
            }
        }
        // One per state of the store: empty, the first zone, the first two,
        // then the second and third (the first resumed as the third retired).
        assert_eq!(retired_digests.len(), 4, "{retired_digests:?} {:?}", map.counters());
        assert!(map.counters().cones_retired >= 24 && map.counters().cones_resumed >= 12, "{:?}", map.counters());
        assert!(seen.len() > 300, "every change of the cones changes the digest: {} of 400", seen.len());
        let mut restored = OnlineMap::default();
        restored.restore(&map.snapshot()).unwrap();
        assert_eq!(restored.content_digest(), map.content_digest(), "a restored map digests as the map it was");
    }

    #[test]
    fn exact_ranges_place_every_cone_and_the_polygon() {
        let cones = [(11, [0.0, 6.0]), (12, [8.0, 6.0]), (13, [6.0, 11.0]), (14, [2.0, 11.0])];
        let mut map = OnlineMap::default();
        drive(&mut map, &cones, 100);
        let st = map.state();
        assert_eq!(st.n_cones, 4);
        for (c, (id, p)) in st.cones().iter().zip(&cones) {
            assert_eq!(c.anchor_id, *id);
            assert_eq!(c.status, cone_status::LOCALISED);
            let err = ((c.position_m[0] - p[0]).powi(2) + (c.position_m[1] - p[1]).powi(2)).sqrt();
            assert!(err < 1e-3, "cone {id}: error {err} m");
        }
        assert_eq!(st.n_polygon_vertices, 4);
    }

    #[test]
    fn best_fit_keeps_good_raw_ranges_and_takes_the_denoised_ones_over_bursts() {
        let cones = [(11, [0.0, 6.0]), (12, [8.0, 6.0]), (13, [6.0, 11.0])];
        // Exact raw ranges; the "denoised" ones off by a range-rate-like wobble:
        // best-fit keeps the raw fit.
        let run_with = |margin: f64, raw_off: &dyn Fn(u64) -> f32, denoised_off: &dyn Fn(u64) -> f32| {
            let mut map = OnlineMap::with_ranges(SolverOptions::default(), Heights::default(), Ranges::BestFit, margin);
            for k in 0..300u64 {
                let tag = [-30.0 + 0.2 * k as f64, 2.0 * (k as f64 * 0.05).sin()];
                map.update(&bin_at(k, tag, &cones, |_, p| {
                    let d = (tag[0] - p[0]).hypot(tag[1] - p[1]) as f32;
                    (d + raw_off(k), d + denoised_off(k))
                }));
            }
            let worst = map
                .state()
                .cones()
                .iter()
                .zip(&cones)
                .map(|(c, (_, p))| (c.position_m[0] - p[0]).hypot(c.position_m[1] - p[1]))
                .fold(0.0, f64::max);
            (worst, map.counters(), map.fit_choices())
        };
        let run = |raw_off: &dyn Fn(u64) -> f32, denoised_off: &dyn Fn(u64) -> f32| {
            let (worst, counters, _) = run_with(0.9, raw_off, denoised_off);
            (worst, counters)
        };
        let wobble = |k: u64| 0.1 * ((k as f32) * 0.7).sin();
        let (worst, counters) = run(&|_| 0.0, &wobble);
        assert!(worst < 1e-3, "the exact raw ranges' fit: {worst} m");
        assert!(counters.raw_fits_chosen > counters.denoised_fits_chosen, "{counters:?}");
        // Raw ranges with a 2 m burst on every third bin, denoised ones exact.
        let (worst, counters) = run(&|k| if k % 3 == 0 { 2.0 } else { 0.0 }, &|_| 0.0);
        assert!(worst < 1e-3, "the exact denoised ranges' fit: {worst} m");
        assert!(counters.denoised_fits_chosen > counters.raw_fits_chosen, "{counters:?}");
        // Raw ranges 3 cm off either way, denoised ones 2.9 cm: the denoised fit
        // lies a little closer; kept under a margin of 0.9, not under 1.1.
        let off = |cm: f32| move |k: u64| if k.is_multiple_of(2) { cm / 100.0 } else { -cm / 100.0 };
        let (_, _, choices) = run_with(0.9, &off(3.0), &off(2.9));
        assert_eq!(choices.len(), 3);
        assert!(choices.iter().all(|c| !c.raw_kept && c.raw_scale_m.unwrap() > 0.02), "{choices:?}");
        let (_, _, choices) = run_with(1.1, &off(3.0), &off(2.9));
        assert!(choices.iter().all(|c| c.raw_kept), "{choices:?}");
        assert!(OnlineMap::default().cones[0].raw.is_none(), "denoised ranges: one solver per cone");
        // Passed-through raw ranges are their own best fit: solved once.
        let mut map = OnlineMap::with_ranges(SolverOptions::default(), Heights::default(), Ranges::BestFit, 0.9);
        for k in 0..50u64 {
            let mut bin = bin_at(k, [k as f64, 1.0], &cones, |_, p| ((p[0] - k as f64).hypot(p[1] - 1.0) as f32, 0.0));
            bin.denoised_m = bin.bin.range_m;
            bin.passthrough = 1;
            map.update(&bin);
        }
        assert!(map.fit_choices().is_empty() && map.counters().raw_fits_chosen == 0);
    }

    #[test]
    fn raw_ranges_and_outputs_at_the_measurement_go_with_the_tag_where_they_were_measured() {
        let cones = [(11, [0.0, 6.0]), (12, [8.0, 6.0]), (13, [6.0, 11.0])];
        // Each range measured 0.6 m of driving before the bin's close.
        let error = |passthrough: u8, at_measurement: u8| {
            let mut map = OnlineMap::default();
            for k in 0..300u64 {
                let close = [-30.0 + 0.2 * k as f64, 2.0 * (k as f64 * 0.05).sin()];
                let measured = [close[0] - 0.6, close[1]];
                let mut bin = bin_at(k, close, &cones, |_, p| {
                    let d = (measured[0] - p[0]).hypot(measured[1] - p[1]) as f32;
                    (d, d)
                });
                bin.bin.range_tag_m = [measured; MAX_SLOTS];
                bin.passthrough = passthrough;
                bin.at_measurement = at_measurement;
                map.update(&bin);
            }
            map.state()
                .cones()
                .iter()
                .zip(&cones)
                .map(|(c, (_, p))| (c.position_m[0] - p[0]).hypot(c.position_m[1] - p[1]))
                .fold(0.0, f64::max)
        };
        assert!(error(1, 0) < 1e-3, "passed-through ranges at their own tag: {} m", error(1, 0));
        assert!(error(0, 1) < 1e-3, "a model trained on that instant, likewise: {} m", error(0, 1));
        assert!(error(0, 0) > 0.3, "the same ranges taken as the close's: {} m", error(0, 0));
    }

    #[test]
    fn the_window_bounds_storage_and_keeps_the_fix() {
        let cones = [(1, [0.0, 6.0]), (2, [8.0, 6.0]), (3, [6.0, 11.0])];
        let mut map = OnlineMap::default();
        drive(&mut map, &cones, (2 * WINDOW + 10) as u64);
        for cone in &map.cones[..3] {
            assert!(cone.solver.observations().len() <= 2 * WINDOW);
            assert_eq!(cone.solver.capacity(), 2 * WINDOW, "storage never grew");
        }
        assert!(map.state().cones().iter().all(|c| c.status == cone_status::LOCALISED));
    }

    #[test]
    fn a_restored_snapshot_maps_on_as_the_map_it_was_taken_of() {
        let cones: Vec<(u32, [f64; 2])> = (0..5).map(|k| (k + 1, [6.0 * k as f64 - 12.0, 7.0])).collect();
        let bin = |k: u64| {
            let tag = [-30.0 + 0.6 * (k % 100) as f64, 2.0 * (k as f64 * 0.05).sin()];
            // Noisy ranges, the raw ones noisier, so both fits and the choice between them matter.
            bin_at(k, tag, &cones, |id, p| {
                let d = ((tag[0] - p[0]).powi(2) + (tag[1] - p[1]).powi(2)).sqrt();
                let wobble = ((k * 7 + u64::from(id) * 13) % 11) as f64 / 11.0 - 0.5;
                ((d + 0.2 * wobble) as f32, (d + 0.05 * wobble) as f32)
            })
        };
        let new = || OnlineMap::with_ranges(SolverOptions::default(), Heights::default(), Ranges::BestFit, 0.9);
        let mut whole = new();
        let mut first = new();
        for k in 0..300 {
            whole.update(&bin(k));
            first.update(&bin(k));
        }
        let saved = first.snapshot();
        let bytes = postcard::to_allocvec(&saved).unwrap();
        let mut resumed = new();
        resumed.restore(&postcard::from_bytes(&bytes).unwrap()).unwrap();
        assert_eq!(resumed.state(), first.state(), "the restored map is the saved one");
        for k in 300..500 {
            assert_eq!(resumed.update(&bin(k)), whole.update(&bin(k)), "bin {k}");
        }
        assert_eq!(resumed.counters(), whole.counters());
        assert_eq!(resumed.fit_choices(), whole.fit_choices());
        // A snapshot of another kind of map is refused, named.
        let mut denoised = OnlineMap::new(SolverOptions::default(), Heights::default());
        let err = denoised.restore(&saved).unwrap_err();
        assert!(matches!(err, RestoreError::Ranges) && err.to_string().contains("best-fit"), "{err}");
    }

    /// Drive past `cones` with the tag's path moved `east_m` east, bins
    /// numbered from `first`.
    fn drive_from(map: &mut OnlineMap, cones: &[(u32, [f64; 2])], first: u64, bins: u64, east_m: f64) {
        for k in first..first + bins {
            let tag = [east_m - 30.0 + 0.6 * (k % 100) as f64, 2.0 * (k as f64 * 0.05).sin()];
            map.update(&bin_at(k, tag, cones, |_, p| {
                let d = (tag[0] - p[0]).hypot(tag[1] - p[1]) as f32;
                (d, d)
            }));
        }
    }

    /// The zone a chain of gaps links to `seeds`, the plain way: a search
    /// from the seeds over every point.
    fn chained(seeds: &[[f64; 2]], points: &[[f64; 2]]) -> Vec<[f64; 2]> {
        let mut zone: Vec<[f64; 2]> = seeds.to_vec();
        let mut left: Vec<[f64; 2]> = points.to_vec();
        let mut next = 0;
        while next < zone.len() {
            let p = zone[next];
            next += 1;
            let (near, far): (Vec<_>, Vec<_>) = left.into_iter().partition(|q| crate::zones::linked(p, *q));
            zone.extend(near);
            left = far;
        }
        zone.drain(..seeds.len());
        zone.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        zone
    }

    #[test]
    fn the_retired_groups_give_the_zone_a_search_over_every_cone_gives() {
        let retired_at = |points: &[[f64; 2]]| -> Vec<Cone> {
            points
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    let mut c = fresh_cone(SolverOptions::default(), false, Some(k as u32));
                    c.estimate.position_m = *p;
                    // Every fifth pending (not shown), every seventh held back (shown, no corner).
                    c.estimate.status = match k % 35 {
                        0 => cone_status::PENDING,
                        7 | 14 | 21 | 28 => cone_status::SIDE_UNKNOWN,
                        _ => cone_status::LOCALISED,
                    };
                    c
                })
                .collect()
        };
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut view = RetiredView::with_capacity(MAX_RETIRED);
        for trial in 0..200 {
            // Chains of cones wandering off in one direction or another, some crossing.
            let n = 1 + (uniform() * 150.0) as usize;
            let mut points = Vec::with_capacity(n);
            let mut at = [0.0, 0.0];
            for _ in 0..n {
                if uniform() < 0.1 {
                    at = [uniform() * 2000.0 - 1000.0, uniform() * 2000.0 - 1000.0];
                }
                let step = if trial % 2 == 0 {
                    [uniform() * 70.0, uniform() * 10.0]
                } else {
                    [uniform() * 10.0, uniform() * 70.0]
                };
                at = [at[0] + step[0] - 5.0, at[1] + step[1] - 5.0];
                points.push(at);
            }
            let retired = retired_at(&points);
            view.rebuild(&retired);
            let shown: Vec<ConeEstimate> =
                retired.iter().map(|r| r.estimate).filter(|e| e.status != cone_status::PENDING).collect();
            assert_eq!(view.estimates, shown);
            let published: Vec<[f64; 2]> =
                shown.iter().filter(|e| cone_status::published(e.status)).map(|e| e.position_m).collect();
            assert_eq!(view.points.len(), published.len());
            for _ in 0..5 {
                let seeds: Vec<[f64; 2]> = (0..1 + (uniform() * 4.0) as usize)
                    .map(|_| {
                        let p =
                            published.get((uniform() * published.len() as f64) as usize).copied().unwrap_or_default();
                        [p[0] + uniform() * 120.0 - 60.0, p[1] + uniform() * 120.0 - 60.0]
                    })
                    .collect();
                let mut grouped: Vec<[f64; 2]> = view.linked_to(&seeds).flatten().copied().collect();
                grouped.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
                assert_eq!(grouped, chained(&seeds, &published), "trial {trial}, seeds {seeds:?}");
            }
        }
    }

    #[test]
    fn the_polygon_is_the_zone_in_hand_and_a_bin_far_from_cones_changes_nothing() {
        let zone = |first_id: u32, east_m: f64| -> Vec<(u32, [f64; 2])> {
            (0..4).map(|k| (first_id + k, [east_m + 6.0 * f64::from(k) - 9.0, 6.0])).collect()
        };
        let (a, b) = (zone(1, 0.0), zone(11, 1000.0));
        let mut map = OnlineMap::with_ranges(SolverOptions::default(), Heights::default(), Ranges::BestFit, 0.9)
            .with_side_gate(0.0);
        drive_from(&mut map, &a, 0, 200, 0.0);
        let xs = |st: &MapState| st.polygon().iter().map(|v| v[0]).collect::<Vec<f64>>();
        let first = xs(map.state());
        assert!(first.len() >= 3 && first.iter().all(|x| x.abs() < 20.0), "zone A's polygon: {first:?}");
        // Zone B a kilometre on: A's cones give their slots up and stay in
        // the map, B's polygon is B's alone.
        drive_from(&mut map, &b, 200, 200, 1000.0);
        let st = map.state();
        assert_eq!(st.n_cones, 8, "both zones' cones are in the map");
        let second = xs(st);
        assert!(second.len() >= 3 && second.iter().all(|x| (x - 1000.0).abs() < 20.0), "zone B's polygon: {second:?}");
        // Between zones: the cones leave their slots (a change), then
        // nothing changes, and B's polygon stays.
        let mut idle = DenoisedBin::default();
        idle.bin.has_pose = 1;
        idle.bin.index = 400;
        map.update(&idle);
        let revision = map.revision();
        for k in 401..500 {
            idle.bin.index = k;
            idle.bin.header.t_sensor_nanos = k * 100_000_000;
            let st = map.update(&idle);
            assert_eq!((st.bin_index, st.header.t_sensor_nanos), (k, k * 100_000_000));
        }
        assert_eq!(map.revision(), revision, "no cone changed");
        assert_eq!(xs(map.state()), second);
        assert_eq!(map.state().n_cones, 8);
        // The retired store's storage all accounted for: two fits a cone.
        assert_eq!(map.spare.len() + 2 * map.retired.len(), 2 * MAX_RETIRED);
    }

    #[test]
    fn the_retired_store_keeps_a_bounded_share_of_each_fit_and_gives_it_back() {
        let cones: Vec<(u32, [f64; 2])> = (0..3).map(|k| (k + 1, [8.0 * f64::from(k) - 8.0, 6.0])).collect();
        let mut map = OnlineMap::with_ranges(SolverOptions::default(), Heights::default(), Ranges::BestFit, 0.9)
            .with_side_gate(0.0);
        // Longer in reach than the store keeps: thinned when retired.
        let bins = 2 * RETIRED_OBSERVATIONS as u64;
        drive_from(&mut map, &cones, 0, bins, 0.0);
        let before: Vec<ConeEstimate> = map.state().cones().to_vec();
        let mut idle = DenoisedBin::default();
        idle.bin.has_pose = 1;
        idle.bin.index = bins;
        map.update(&idle);
        assert_eq!(map.retired.len(), 3);
        for r in &map.retired {
            for a in [Some(&r.solver), r.raw.as_ref()] {
                let a = a.expect("both fits kept");
                // Let go into a prior, a thinned record kept of where it was ranged from.
                assert_eq!((a.observations().len(), a.record()), (RETIRED_OBSERVATIONS, RETIRED_OBSERVATIONS));
                assert_eq!(a.observation_count(), bins as usize);
                assert!(a.prior().is_some());
                assert!(a.capacity() <= 2 * RETIRED_OBSERVATIONS, "store storage, not a slot's");
            }
        }
        // Retired, each cone shows the fix it had.
        let after: Vec<ConeEstimate> = map.state().cones().to_vec();
        assert_eq!(after, before);
        // Heard again, each goes on from what the store kept, in its slot's storage.
        drive_from(&mut map, &cones, bins + 1, 50, 0.0);
        assert!(map.retired.is_empty());
        assert_eq!(map.spare.len(), 2 * MAX_RETIRED);
        assert_eq!(map.counters().cones_resumed, 3);
        for c in map.state().cones() {
            assert_eq!(c.observations as usize, bins as usize + 50, "{c:?}");
        }
        for c in &map.cones[..3] {
            // The second pass solved alone with the first's prior.
            assert_eq!(c.solver.observations().len() - c.solver.record(), 50);
        }
        assert!(worst_error_m(map.state(), &cones) < 1e-3);
    }
}
