//! The evaluation harness: one judge for every denoiser (paper sections
//! 4.3-4.4). Every method sees the same test episodes, masks and stress
//! perturbations, and its output goes through the same metrics and the same
//! cone-localisation solver.

pub use error::BenchError;
pub use mapper::split as downstream;
pub mod bounds;
pub mod error;
pub mod evaluate;
pub mod field;
pub mod field_table;
pub mod methods;
pub mod model_score;
pub mod orderings;
pub mod paper;
pub mod plots;
pub mod range_metrics;
pub mod report;
pub mod run;
pub mod statistics;
pub mod stress;

#[cfg(test)]
mod testing {
    use formats::dataset::Dataset;

    /// `episodes` episodes of the built-in challenging regime under `seed`.
    pub fn challenging(seed: u64, episodes: usize) -> Dataset {
        sim_feeder::regime::builtin_sample(sim_feeder::preset::Regime::Challenging, seed, episodes).expect("preset")
    }
}
