//! Cone localisation from UWB ranges under a known tag trajectory, and the
//! work-zone polygon metrics (paper section 4.4).
//!
//! Each cone carries an anchor; the tag's positions `p_t` come from RTK/INS,
//! and the denoised ranges `d_t` with weights `w_t` fix the anchor by
//! `a = argmin sum_t w_t (|p_t - a| - d_t)^2`:
//! - [`localise_anchor`] solves one anchor from a batch of observations
//!   (linearised least-squares start, damped Gauss-Newton refinement);
//! - [`OnlineAnchor`] is the same solve as the live mapper runs it, one bin
//!   at a time, warm started and allocation-free;
//! - [`localise_episode`] and [`map_weights`] apply it to an episode in the
//!   dataset's array layout;
//! - [`evaluate_episode`] scores the result: Anchor Error_w, and IoU and
//!   boundary Hausdorff distance of the convex-hull work zone;
//! - [`map::OnlineMap`] is the live mapper's whole map: every cone met on a
//!   drive, from the pipeline's denoised bins (read as plain data) to its
//!   map state, with the side gate, retired cones and the work zone;
//! - [`map_file`] is the final map file (`map.json`) and the timeline
//!   digest it carries, which a replay must reproduce bit for bit;
//! - [`zones`] makes work zones of the mapped cones (which cones are one
//!   zone, its direction of travel, what it does to the lanes), for the
//!   vehicle's map and the fleet's fused one.
//!
//! Pure algorithm: no I/O, no IPC, no randomness. Coordinates are a local
//! planar frame in metres, [east, north].

mod episode;
mod hausdorff;
mod init;
pub mod map;
pub mod map_file;
mod metrics;
mod observation;
mod online;
mod options;
mod polygon;
mod prior;
mod solver;
pub mod split;
pub mod zones;

pub use episode::{EpisodeError, SIM_NLOS_WEIGHT, localise_episode, map_weight, map_weights};
pub use hausdorff::{boundary_hausdorff_m, directed_boundary_hausdorff_m};
pub use init::PathMoments;
pub use metrics::{EpisodeMetrics, PolygonError, PolygonMetrics, anchor_error_m, evaluate_episode, polygon_metrics};
pub use online::{MIRROR_NOISE_FLOOR_M, MirrorTest, OnlineAnchor, PriorError, WARM_START_MAX_ITERATIONS};
pub use options::{
    CAUCHY_C, DEFAULT_COST_TOLERANCE, DEFAULT_INITIAL_DAMPING, DEFAULT_MAX_CONDITION_NUMBER, DEFAULT_MAX_ITERATIONS,
    DEFAULT_STEP_TOLERANCE_M, HUBER_K, Loss, OptionsError, SolverOptions,
};
pub use polygon::{ConvexPolygon, HullError, ZERO_AREA_RELATIVE};
pub use prior::{PassPrior, PriorMode};
pub use solver::{AnchorFit, AnchorOutcome, LocaliseError, RangeObservation, SolveStatus, localise_anchor};
