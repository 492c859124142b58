//! The mapper service's settings: its config, its flags (`MapperArgs`, which
//! `conemap run` flattens in too) and their checks, and the live solver.

use std::path::PathBuf;

use mapper::map;
use runtime::config::CommonConfig;
use serde::{Deserialize, Serialize};

/// The mapper service's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapperServiceConfig {
    /// Instance, subscribers to wait for on the map topic, report.
    #[serde(flatten)]
    pub common: CommonConfig,
    /// Write the WZDx device feed here on every update (coalesced under load; the last map is always written).
    pub wzdx: Option<PathBuf>,
    /// Who publishes the feed.
    pub feed: wzdx::FeedSettings,
    /// Write the final map (JSON) here when stopping.
    pub map_out: Option<PathBuf>,
    /// Write the latency histogram summary (JSON) here when stopping.
    pub latency_out: Option<PathBuf>,
    /// Record every range the mapper is given here (CSV, [`range_log`]).
    pub ranges_out: Option<PathBuf>,
    /// Journal every bin here ([`journal`]): a mapper started again with
    /// the same journal rebuilds its map from it and goes on. The launcher
    /// puts it in `OUT/state/` and removes it when a new run starts.
    pub journal: Option<PathBuf>,
    /// Once the journal holds this many bytes, the mapper's state is saved
    /// as a snapshot beside it ([`snapshot`]) and the journal starts over:
    /// the journal stays under about this size and a restart replays at most
    /// this much (0: never; about 16 MB is an hour of driving). Not while
    /// the ranges are recorded (`ranges_out`: the record is rebuilt from
    /// the whole journal).
    pub journal_compact_bytes: u64,
    /// Antenna heights of the tag and the cones (the slant-range model).
    pub heights: map::Heights,
    /// The cone solver's settings, `loss` among them (default: Huber, see
    /// [`default_solver`]).
    pub solver: mapper::SolverOptions,
    /// Which ranges fix a cone: `best-fit` (the default: both the denoised
    /// and the raw ranges, the better-fitting kept) or `denoised`.
    pub ranges: map::Ranges,
    /// `best-fit`: the raw ranges' fit is kept where their robust residual
    /// scale is at most this times the denoised ranges' ([`DEFAULT_BEST_FIT_MARGIN`]).
    pub best_fit_margin: f64,
    /// A fit is published once its mirror image across the tag path fits
    /// the ranges worse by at least this, in units of their noise (a
    /// chi-square difference); below it the cone is held back as
    /// `side_unknown` ([`map::DEFAULT_SIDE_MIN_CHI2`]; 0: no gate).
    pub side_min_chi2: f64,
    /// A retired cone's ranges are let go into a prior, which a second
    /// pass solves its own ranges with. How far from where a prior was
    /// expanded its quadratic is trusted, metres; an update that ends
    /// further solves every pass's kept ranges together
    /// ([`map::DEFAULT_PRIOR_TRUST_M`]).
    pub prior_trust_m: f64,
    /// Check both feeds against the bundled official WZDx v4.2 schemas
    /// before every write (the default); a feed that fails is not written
    /// (the last good one stays) and is counted (`wzdx_feeds_invalid`).
    pub validate_feeds: bool,
}

impl Default for MapperServiceConfig {
    fn default() -> Self {
        Self {
            common: CommonConfig::default(),
            wzdx: None,
            feed: wzdx::FeedSettings {
                publisher: "conemap".into(),
                data_source_id: "6f0e4c1a-2b7d-4e35-9a64-5c0f3e8b7d21".into(),
                organization_name: "conemap".into(),
                road_names: Vec::new(),
            },
            map_out: None,
            latency_out: None,
            ranges_out: None,
            journal: None,
            journal_compact_bytes: DEFAULT_JOURNAL_COMPACT_BYTES,
            heights: map::Heights::default(),
            solver: default_solver(),
            ranges: map::Ranges::BestFit,
            best_fit_margin: DEFAULT_BEST_FIT_MARGIN,
            side_min_chi2: map::DEFAULT_SIDE_MIN_CHI2,
            prior_trust_m: map::DEFAULT_PRIOR_TRUST_M,
            validate_feeds: true,
        }
    }
}

/// The journal's default cap before a snapshot: 16 MiB, about an hour of
/// driving at 0.1 s bins, replayed in seconds.
pub const DEFAULT_JOURNAL_COMPACT_BYTES: u64 = 16 << 20;

/// `best-fit`'s default margin: the raw fit must lie at least 10 % closer to
/// its ranges than the denoised fit to theirs to be kept. Chosen on 20
/// held-out sites that the evaluation does not score (layouts 1000060 to
/// 1000079): margins of 0.7-0.95 gave median cone errors of 0.070-0.077 m,
/// 1.0 gave 0.083 m, raw ranges alone 0.169 m (docs/evaluation.md).
pub const DEFAULT_BEST_FIT_MARGIN: f64 = 0.9;

/// A mapper setting outside its range, named with its value and what it must be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value} must be {must}")]
pub struct SettingError {
    /// The setting's key.
    pub key: &'static str,
    /// What it was given.
    pub value: f64,
    /// What it must be.
    pub must: &'static str,
}

/// The mapper's own flags: how it solves the cones, over its config. The
/// mapper binary and `conemap run` flatten this one struct in (as a viewer's
/// flags come from rerun's `RerunArgs`), so that both take the same flags,
/// named and documented once.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct MapperArgs {
    /// The cone solver's loss: squared (least squares), huber or cauchy
    /// (robust, scale estimated from the residuals).
    #[arg(long)]
    pub loss: Option<mapper::Loss>,
    /// Which ranges fix the cones: best-fit (each cone solved from the
    /// denoised and from the raw ranges, the fit whose ranges lie closer
    /// kept; with `--method raw` the two are one), best-fit-held (best-fit
    /// that holds a kept raw fit until the denoised one is better by the
    /// margin), or denoised. Default: the mapper's.
    #[arg(long)]
    pub ranges: Option<map::Ranges>,
    /// best-fit: the raw ranges' fit is kept where their residual scale is at
    /// most this times the denoised ranges' (default 0.9).
    #[arg(long)]
    pub best_fit_margin: Option<f64>,
    /// A cone is published once its mirror image across the tag path fits
    /// the ranges worse by at least this (a chi-square difference in units
    /// of their noise); until then it is held back as `side_unknown` (a
    /// single straight pass cannot tell the two sides of the road apart).
    /// 0: publish every fit. Default: the mapper's (25).
    #[arg(long)]
    pub side_min_chi2: Option<f64>,
    /// Height of the vehicle's UWB tag antenna above the ground, metres.
    #[arg(long)]
    pub tag_height_m: Option<f64>,
    /// Height of the cones' UWB antennas above the ground, metres
    /// (per-cone heights: `[mapper.heights.cones_m]` in the config).
    #[arg(long)]
    pub cone_height_m: Option<f64>,
}

impl MapperArgs {
    /// Put the flags given over `config` (the checks come when it is used).
    pub fn apply(&self, config: &mut MapperServiceConfig) {
        if let Some(loss) = self.loss {
            config.solver = config.solver.with_loss(loss);
        }
        if let Some(ranges) = self.ranges {
            config.ranges = ranges;
        }
        if let Some(margin) = self.best_fit_margin {
            config.best_fit_margin = margin;
        }
        if let Some(v) = self.side_min_chi2 {
            config.side_min_chi2 = v;
        }
        if let Some(h) = self.tag_height_m {
            config.heights.tag_m = h;
        }
        if let Some(h) = self.cone_height_m {
            config.heights.cone_m = h;
        }
    }
}

/// `best_fit_margin` finite and within 0..=10, or why not.
pub fn check_best_fit_margin(v: f64) -> Result<(), SettingError> {
    if v.is_finite() && (0.0..=10.0).contains(&v) {
        Ok(())
    } else {
        Err(SettingError { key: "best_fit_margin", value: v, must: "a ratio within 0..=10" })
    }
}

/// `side_min_chi2` finite and at least 0, or why not.
pub fn check_side_min_chi2(v: f64) -> Result<(), SettingError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SettingError { key: "side_min_chi2", value: v, must: "a finite chi-square difference, at least 0" })
    }
}

/// `prior_trust_m` finite and at least 0, or why not.
pub fn check_prior_trust_m(v: f64) -> Result<(), SettingError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SettingError { key: "prior_trust_m", value: v, must: "a finite distance in metres, at least 0" })
    }
}

/// The live mapper's solver: the paper's weighted Gauss-Newton under a Huber
/// loss (scale from the residuals). Raw ranges carry NLOS bursts that a
/// least-squares fit follows; on the simulated field drive (seeds 7 and 11,
/// raw ranges) Huber lowered the mean cone error from 0.62/0.58 m to
/// 0.50/0.51 m, and on clean ranges it agrees with least squares (tested in
/// `mapper`). `loss = "squared"` gives the paper's solver.
pub fn default_solver() -> mapper::SolverOptions {
    mapper::SolverOptions::default().with_loss(mapper::Loss::Huber)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prior_trust_radius_that_is_no_distance_is_refused_by_name() {
        assert_eq!(check_prior_trust_m(map::DEFAULT_PRIOR_TRUST_M), Ok(()));
        assert_eq!(check_prior_trust_m(0.0), Ok(()));
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            let e = check_prior_trust_m(bad).unwrap_err();
            assert_eq!(e.key, "prior_trust_m");
            assert!(e.to_string().starts_with("prior_trust_m = "), "{e}");
        }
        // Read from a config file by that key.
        let config: MapperServiceConfig = toml::from_str("prior_trust_m = 0.25").unwrap();
        assert_eq!(config.prior_trust_m, 0.25);
    }
}
