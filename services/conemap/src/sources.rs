//! The built-in simulated sources a run can drive (`run --sim`), and the
//! model a run resolves: what the launcher and the lab's tools set a
//! pipeline up with.

use std::path::Path;

use ingest_service::source::RouteSpec;

use crate::Error;
use crate::pipeline::PipelineConfig;

/// `run --sim route`'s drive unless `--duration-s` says otherwise: four hours.
pub const DEFAULT_ROUTE_S: f64 = 4.0 * 3600.0;

/// The held-out layout `run --sim site` drives unless `--layout` says
/// otherwise: from the final test range (no choice was made on it), the
/// first that is a road work zone (a taper or a lane shift) driven in at
/// most two minutes, picked by its drawn geometry before it was ever run:
/// a shoulder taper of eight cones, 112 s of driving.
pub const DEFAULT_LAYOUT: u64 = sim_feeder::sites::FINAL_TEST_LAYOUTS_FROM + 9;

/// The drive of held-out layout `layout` (refused for a training layout).
pub fn held_out_site(layout: u64) -> crate::Result<sim_feeder::sites::SiteDrive> {
    use sim_feeder::sites::{TEST_LAYOUTS_FROM, draw, is_test_layout};
    if !is_test_layout(layout) {
        return Err(Error::Usage(format!(
            "--layout {layout} is a training layout: the demo drives held-out layouts (from {TEST_LAYOUTS_FROM})"
        )));
    }
    Ok(draw(layout, &sim_feeder::preset::FieldPreset::builtin()?))
}

/// Drive held-out layout `layout` under `seed` with cones `moved`: the
/// source, and the simulated vehicle and cones as a user would configure theirs.
pub fn drive_site(
    p: &mut PipelineConfig,
    layout: u64,
    seed: u64,
    moved: Vec<(u32, [f64; 2])>,
    pass_speed_mps: Option<f64>,
) -> crate::Result<()> {
    if let Some(v) = pass_speed_mps
        && !(v.is_finite() && (0.5..=45.0).contains(&v))
    {
        return Err(Error::Usage(format!("--pass-speed {v}: give 0.5 to 45 m/s")));
    }
    let site = held_out_site(layout)?;
    p.binner.lever_arm = site.lever_arm;
    p.mapper.heights.tag_m = site.tag_height_m;
    p.mapper.heights.cones_m = site.cones.iter().map(|c| (c.anchor_id, c.height_m)).collect();
    p.ingest.source = ingest_service::service::SourceConfig::Site { layout, seed, moved, pass_speed_mps };
    Ok(())
}

/// The route of `spec`, refused by name where it cannot be drawn.
pub fn route(spec: &RouteSpec) -> crate::Result<sim_feeder::route::Route> {
    let config = sim_feeder::route::RouteConfig {
        zones: spec.zones,
        first_layout: spec.first_layout,
        duration_s: spec.duration_s,
        moved_share: spec.moved_share,
    };
    Ok(sim_feeder::route::Route::draw(&config, &sim_feeder::preset::FieldPreset::builtin()?)?)
}

/// Drive the route of `spec` under `seed`: the source, and the simulated
/// vehicle and every zone's cones as a user would configure theirs.
pub fn drive_route(p: &mut PipelineConfig, spec: RouteSpec, seed: u64) -> crate::Result<()> {
    let r = route(&spec)?;
    p.binner.lever_arm = r.lever_arm;
    p.mapper.heights.tag_m = r.tag_height_m;
    p.mapper.heights.cones_m = r.cones().map(|c| (c.anchor_id, c.height_m)).collect();
    p.ingest.source = ingest_service::service::SourceConfig::Route {
        first_layout: spec.first_layout,
        zones: spec.zones,
        seed,
        duration_s: spec.duration_s,
        moved_share: spec.moved_share,
        alone: spec.alone,
    };
    Ok(())
}

/// The model: `model`, then the config's key, then `$CONEMAP_MODEL`, then
/// the models installed beside the executable (see
/// `denoiser_service::model_candidates`), resolved once so that the service
/// and the summary name the same directory.
pub fn resolve_model(p: &mut PipelineConfig, model: Option<&Path>) -> crate::Result<()> {
    if let Some(model) = model {
        p.denoiser.model = Some(std::path::absolute(model).map_err(formats::IoError::at("resolving", model))?);
    } else if p.denoiser.model.is_none() {
        p.denoiser.model = denoiser_service::default_dir(p.denoiser.method)?;
    }
    Ok(())
}
