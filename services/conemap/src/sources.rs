//! The built-in simulated sources a run can drive (`run --sim`, the `sim`
//! feature), and the model a run resolves: what the launcher and the lab's
//! tools set a pipeline up with.
//!
//! A build without the `sim` feature (the vehicle's: `cargo build -p
//! conemap`) links no simulator: no `--sim` flags, and a config that names
//! a simulated source is refused with [`crate::Error::NoSimulator`].

use std::path::Path;

use crate::pipeline::PipelineConfig;

#[cfg(not(feature = "sim"))]
pub use absent::*;
#[cfg(feature = "sim")]
pub use simulated::*;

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

/// A build without the simulator: [`describe`], [`truth`] and [`drive_s`]
/// as the simulated build has them, refusing a simulated source.
#[cfg(not(feature = "sim"))]
mod absent {
    use ingest_service::service::SourceConfig;

    /// [`crate::Error::NoSimulator`] for a simulated source.
    fn refuse_simulated(source: &SourceConfig) -> crate::Result<()> {
        match source {
            SourceConfig::Sim { .. } | SourceConfig::Site { .. } | SourceConfig::Route { .. } => {
                Err(crate::Error::NoSimulator)
            }
            SourceConfig::Log { .. } | SourceConfig::Serial(_) => Ok(()),
        }
    }

    /// No simulated source to describe: `None`, or the refusal.
    pub fn describe(source: &SourceConfig) -> crate::Result<Option<String>> {
        refuse_simulated(source).map(|()| None)
    }

    /// No simulated cones: `None`, or the refusal.
    pub fn truth(source: &SourceConfig) -> crate::Result<Option<Vec<(u32, f64, f64)>>> {
        refuse_simulated(source).map(|()| None)
    }

    /// No simulated drive: `None`, or the refusal.
    pub fn drive_s(source: &SourceConfig) -> crate::Result<Option<f64>> {
        refuse_simulated(source).map(|()| None)
    }
}

#[cfg(feature = "sim")]
mod simulated {
    use clap::ValueEnum;
    use ingest_service::service::SourceConfig;
    use ingest_service::source::RouteSpec;

    use super::PipelineConfig;
    use crate::Error;

    /// A built-in simulation.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
    pub enum Sim {
        /// A randomised work zone that no shipped model was trained on (the
        /// held-out layout `--layout`): what a new site gets. The default.
        Site,
        /// The paper's four-cone field site, driven past at road speed.
        Field,
        /// A day on the road: one drive of hours down a road past many held-out
        /// work zones kilometres apart, out and back (`--zones`, `--duration-s`,
        /// the first zone's layout `--layout`).
        Route,
    }

    /// `conemap run`'s simulator flags.
    #[derive(Debug, clap::Args)]
    pub struct SimArgs {
        /// Feed the built-in simulator (the default when neither --replay nor a
        /// config with a serial source is given).
        #[arg(long, value_enum)]
        pub sim: Option<Sim>,
        /// `--sim site`: which held-out layout (from 1000000; training layouts
        /// are refused); `--sim route`: the first zone's (zone k is layout + k).
        #[arg(long, default_value_t = DEFAULT_LAYOUT)]
        pub layout: u64,
        /// `--sim field`: seconds of driving (default 60); `--sim route`: out
        /// and back (default 4 h). A site's drive is as long as its passes.
        #[arg(long)]
        pub duration_s: Option<f64>,
        /// `--sim route`: work zones along the road.
        #[arg(long, default_value_t = 24)]
        pub zones: usize,
        /// `--sim route`: share of the zones where the crew moves a cone while the vehicle turns.
        #[arg(long, default_value_t = 0.25)]
        pub moved_share: f64,
        /// `--sim route`: the radios of this layout's zone only, every other
        /// radio off: the zone alone, passed exactly as the route passes it.
        #[arg(long, value_name = "LAYOUT")]
        pub alone: Option<u64>,
        /// `--sim site`: drive every pass at this speed, m/s, instead of the
        /// site's own (its passes laid out as before): the same zone as a
        /// vehicle at road speed passes it.
        #[arg(long)]
        pub pass_speed: Option<f64>,
        /// Simulator seed.
        #[arg(long, default_value_t = 7)]
        pub seed: u64,
    }

    impl SimArgs {
        /// Set `p`'s source from these flags where they choose it: `--sim`, or
        /// neither a replay nor a config (the default drive). Flags that do not
        /// belong to the chosen source are refused by name.
        pub fn apply(&self, p: &mut PipelineConfig, replay: bool, config: bool) -> crate::Result<()> {
            if self.pass_speed.is_some() && (replay || self.sim.is_some_and(|s| s != Sim::Site)) {
                return Err(Error::Usage(
                    "--pass-speed is for --sim site: a replay, a route and the field drive have speeds of their own"
                        .into(),
                ));
            }
            if self.alone.is_some() && self.sim != Some(Sim::Route) {
                return Err(Error::Usage("--alone is for --sim route: it keeps one zone's radios of the route".into()));
            }
            if replay {
                return Ok(());
            }
            if self.sim.is_none() && config {
                if self.duration_s.is_some() {
                    return Err(Error::Usage("--duration-s is for the built-in simulator (--sim field)".into()));
                }
                return Ok(());
            }
            match self.sim.unwrap_or(Sim::Site) {
                Sim::Field => {
                    p.ingest.source =
                        SourceConfig::Sim { seed: self.seed, duration_s: self.duration_s.unwrap_or(60.0) };
                }
                Sim::Site => {
                    if self.duration_s.is_some() {
                        return Err(Error::Usage(
                            "--duration-s is for --sim field and route: a site's drive is as long as its passes".into(),
                        ));
                    }
                    drive_site(p, self.layout, self.seed, Vec::new(), self.pass_speed)?;
                }
                Sim::Route => {
                    let spec = RouteSpec {
                        first_layout: self.layout,
                        zones: self.zones,
                        duration_s: self.duration_s.unwrap_or(DEFAULT_ROUTE_S),
                        moved_share: self.moved_share,
                        alone: self.alone,
                    };
                    drive_route(p, spec, self.seed)?;
                }
            }
            Ok(())
        }
    }

    /// What a simulated source is, for the run's first lines (`None` for a
    /// source that is not simulated).
    pub fn describe(source: &SourceConfig) -> crate::Result<Option<String>> {
        if let Some((spec, seed)) = source.route_spec() {
            let r = route(&spec)?;
            let RouteSpec { first_layout, zones, duration_s, .. } = spec;
            let alone = spec.alone.map(|l| format!(", the radios of layout {l}'s zone alone")).unwrap_or_default();
            return Ok(Some(format!(
                "simulated route, {zones} held-out zones (layouts {first_layout}..{}), {} cones, {:.0} km out and back in {:.1} h, seed {seed}{alone}",
                first_layout + zones as u64 - 1,
                r.cones().count(),
                r.length_m / 1000.0,
                duration_s / 3600.0
            )));
        }
        if let SourceConfig::Site { layout, seed, .. } = *source {
            let site = held_out_site(layout)?;
            return Ok(Some(format!(
                "simulated site, held-out layout {layout} (never trained on): {}, {} cones, {:.0} s of driving, seed {seed}",
                site.family.name(),
                site.cones.len(),
                site.duration_s
            )));
        }
        Ok(None)
    }

    /// The true cones `(id, lat, lon)` of a simulated source (`None` for one
    /// that is not simulated).
    pub fn truth(source: &SourceConfig) -> crate::Result<Option<Vec<(u32, f64, f64)>>> {
        Ok(Some(match source {
            SourceConfig::Sim { seed, .. } => {
                let preset = sim_feeder::preset::FieldPreset::builtin()?;
                // The header of a drive: origin and anchors only (a second of driving).
                sim_feeder::field::simulate(&preset, *seed, 1.0)
                    .iter()
                    .filter_map(formats::eventlog::Event::anchor)
                    .collect()
            }
            SourceConfig::Site { layout, moved, .. } => {
                held_out_site(*layout)?.with_moved(moved).map_err(Error::Usage)?.cones_geodetic()
            }
            SourceConfig::Route { first_layout, zones, duration_s, moved_share, alone, .. } => {
                let spec = RouteSpec {
                    first_layout: *first_layout,
                    zones: *zones,
                    duration_s: *duration_s,
                    moved_share: *moved_share,
                    alone: *alone,
                };
                let r = route(&spec)?;
                let frame = r.frame();
                r.cones_ranging(*alone)
                    .map(|c| {
                        let [lat, lon] = frame.to_geodetic(c.position_m);
                        (c.anchor_id, lat, lon)
                    })
                    .collect()
            }
            SourceConfig::Log { .. } | SourceConfig::Serial(_) => return Ok(None),
        }))
    }

    /// How long a simulated source drives, in sensor seconds (`None` for one
    /// that is not simulated).
    pub fn drive_s(source: &SourceConfig) -> crate::Result<Option<f64>> {
        Ok(match source {
            SourceConfig::Sim { duration_s, .. } | SourceConfig::Route { duration_s, .. } => Some(*duration_s),
            SourceConfig::Site { layout, .. } => Some(held_out_site(*layout)?.duration_s),
            SourceConfig::Log { .. } | SourceConfig::Serial(_) => None,
        })
    }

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
        p.ingest.source = SourceConfig::Site { layout, seed, moved, pass_speed_mps };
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
        p.ingest.source = SourceConfig::Route {
            first_layout: spec.first_layout,
            zones: spec.zones,
            seed,
            duration_s: spec.duration_s,
            moved_share: spec.moved_share,
            alone: spec.alone,
        };
        Ok(())
    }
}
