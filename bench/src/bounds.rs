//! How much of the range error geometry alone removes: each anchor is
//! localised from the episode's ranges by the shared solver, and every range
//! replaced by the distance from the tag to that estimate.
//!
//! With the oracle's labels (only the LOS ranges enter the solve) this is a
//! yardstick, not a method: it says what the ranges' geometry allows once the
//! NLOS samples are known, and so how far a learned model is from what its
//! inputs permit. Over the whole episode it looks ahead, as PoseKalman's
//! two-sided smoother does; causally (at each step, the ranges up to it,
//! through the live mapper's [`OnlineAnchor`]) it sees what the paper's
//! forward GRU sees. Without labels (every range weighted alike, Huber loss)
//! it is a method any user could run, and the comparison says how much of
//! the oracle's advantage is the labels.
//!
//! Where no usable estimate exists yet (fewer than three weighted ranges, or
//! a geometry that does not fix the anchor) the raw range stands.

use std::path::{Path, PathBuf};

use crate::error::BenchError;
use formats::dataset::Dataset;
use indicatif::ProgressBar;
use mapper::{AnchorOutcome, EpisodeError, Loss, OnlineAnchor, RangeObservation, SolverOptions, localise_episode};
use ndarray::{Array2, Array3, Axis};
use serde::Serialize;

use crate::range_metrics::range_metrics;
use crate::run::{DENOISED_ARRAY, dataset_regime, denoised_path};

/// Which ranges the solve sees at each step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Window {
    /// Every range of the episode (looks ahead).
    Episode,
    /// The ranges up to and including the step (causal).
    Causal,
}

/// How the solve weights the ranges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Labels {
    /// The simulator's oracle: LOS ranges only, least squares.
    Oracle,
    /// No labels: every range alike, Huber IRLS.
    None,
}

/// The geometric ranges of a split and how often geometry gave them.
#[derive(Debug, Clone)]
pub struct Geometric {
    /// Ranges [E,T,N]: the distance to the estimate, or the raw range where there was none.
    pub d_hat: Array3<f32>,
    /// Which observed samples had an estimate [E,T,N].
    pub estimated: Array3<bool>,
}

impl Geometric {
    /// Share of the observed samples of `data` that had an estimate.
    pub fn estimated_share(&self, data: &Dataset) -> f64 {
        share_where(data, &self.estimated)
    }
}

/// Share of the observed samples of `data` where `subset` is set (0 with none observed).
pub fn share_where(data: &Dataset, subset: &Array3<bool>) -> f64 {
    let observed = data.mask.iter().filter(|&&m| m != 0).count();
    let within = data.mask.iter().zip(subset).filter(|(m, s)| **m != 0 && **s).count();
    if observed == 0 { 0.0 } else { within as f64 / observed as f64 }
}

/// MSE of `d_hat` over the observed samples of `data` where `subset` is set:
/// (LOS, NLOS, all), m^2, NaN where a subset is empty.
pub fn mse_where(data: &Dataset, d_hat: &Array3<f32>, subset: &Array3<bool>) -> (f64, f64, f64) {
    let mut sums = [(0.0f64, 0u64); 2];
    for (idx, &m) in data.mask.indexed_iter() {
        if m == 0 || !subset[idx] {
            continue;
        }
        let k = usize::from(data.nlos[idx] != 0);
        sums[k].0 += f64::from(d_hat[idx] - data.d_gt[idx]).powi(2);
        sums[k].1 += 1;
    }
    let mean = |(s, n): (f64, u64)| if n == 0 { f64::NAN } else { s / n as f64 };
    (mean(sums[0]), mean(sums[1]), mean((sums[0].0 + sums[1].0, sums[0].1 + sums[1].1)))
}

fn options(labels: Labels) -> SolverOptions {
    match labels {
        Labels::Oracle => SolverOptions::default(),
        Labels::None => SolverOptions::default().with_loss(Loss::Huber),
    }
}

/// The solve weight of sample `(e, t, n)`: 0 where masked, and on NLOS with the oracle.
fn weight(data: &Dataset, labels: Labels, e: usize, t: usize, n: usize) -> f32 {
    let observed = data.mask[[e, t, n]] != 0;
    let usable = match labels {
        Labels::Oracle => data.nlos[[e, t, n]] == 0,
        Labels::None => true,
    };
    f32::from(u8::from(observed && usable))
}

/// Where range `(e, t, n)` was measured, [east, north].
fn tag_m(data: &Dataset, e: usize, t: usize, n: usize) -> [f64; 2] {
    match &data.range_pose {
        Some(p) => [f64::from(p[[e, t, n, 0]]), f64::from(p[[e, t, n, 1]])],
        None => [f64::from(data.pose[[e, t, 0]]), f64::from(data.pose[[e, t, 1]])],
    }
}

/// The slant range from the tag at `(e, t, n)` to `anchor_m`.
fn predicted(data: &Dataset, e: usize, t: usize, n: usize, anchor_m: [f64; 2]) -> f32 {
    let [x, y] = tag_m(data, e, t, n);
    let h = f64::from(data.height[[e, n]]);
    ((x - anchor_m[0]).powi(2) + (y - anchor_m[1]).powi(2) + h * h).sqrt() as f32
}

/// Every range of `data` replaced by its geometric prediction.
pub fn geometric_ranges(
    data: &Dataset,
    window: Window,
    labels: Labels,
    mut progress: impl FnMut(),
) -> Result<Geometric, EpisodeError> {
    let (episodes, steps, slots) = data.d_obs.dim();
    let mut d_hat = data.d_obs.clone();
    let mut estimated = Array3::from_elem(data.d_obs.dim(), false);
    let options = options(labels);
    for e in 0..episodes {
        let mut record = |t: usize, n: usize, position: Option<[f64; 2]>| {
            if let Some(a) = position.filter(|_| data.mask[[e, t, n]] != 0) {
                estimated[[e, t, n]] = true;
                d_hat[[e, t, n]] = predicted(data, e, t, n, a);
            }
        };
        match window {
            Window::Episode => {
                let weights = Array2::from_shape_fn((steps, slots), |(t, n)| weight(data, labels, e, t, n));
                let outcomes = localise_episode(
                    data.pose.index_axis(Axis(0), e),
                    data.range_pose.as_ref().map(|p| p.index_axis(Axis(0), e)),
                    data.d_obs.index_axis(Axis(0), e),
                    weights.view(),
                    data.slot_valid.index_axis(Axis(0), e),
                    data.height.index_axis(Axis(0), e),
                    &options,
                )?;
                for (n, outcome) in outcomes.iter().enumerate() {
                    let position = outcome.as_ref().and_then(AnchorOutcome::position_m);
                    for t in 0..steps {
                        record(t, n, position);
                    }
                }
            }
            Window::Causal => {
                for n in (0..slots).filter(|&n| data.slot_valid[[e, n]] != 0) {
                    let mut anchor = OnlineAnchor::with_capacity(steps, options);
                    for t in 0..steps {
                        let observation = RangeObservation {
                            tag_m: tag_m(data, e, t, n),
                            range_m: f64::from(data.d_obs[[e, t, n]]),
                            height_m: f64::from(data.height[[e, n]]),
                            weight: f64::from(weight(data, labels, e, t, n)),
                        };
                        anchor.push(observation).map_err(|source| EpisodeError::Slot { slot: n, source })?;
                        let position = if data.mask[[e, t, n]] == 0 { None } else { anchor.update().position_m() };
                        record(t, n, position);
                    }
                }
            }
        }
        progress();
    }
    Ok(Geometric { d_hat, estimated })
}

/// One row of the yardsticks' table: a yardstick, or a method of the `eval` report.
#[derive(Debug, Serialize)]
pub struct Row {
    /// `raw`, `geometric` or the method's name.
    pub name: String,
    /// A yardstick's window.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub window: Option<Window>,
    /// A yardstick's labels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub labels: Option<Labels>,
    /// Share of observed samples with a geometric estimate (the raw range elsewhere).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimated_share: Option<f64>,
    /// MSE over the LOS samples, m^2.
    pub mse_los_m2: f64,
    /// MSE over the NLOS samples, m^2.
    pub mse_nlos_m2: f64,
    /// MSE over every observed sample, m^2.
    pub mse_overall_m2: f64,
}

/// MSE over the samples where a yardstick had an estimate: (LOS, NLOS, all), m^2.
#[derive(Debug, Serialize)]
pub struct OnEstimates {
    /// The yardstick or method.
    pub name: String,
    /// On the whole-episode oracle's estimates.
    pub whole_episode: [f64; 3],
    /// On the causal oracle's estimates.
    pub causal: [f64; 3],
}

/// Lower ends of the buckets of [`los_seen`]: how many LOS ranges a stream
/// had up to and including a sample.
pub const LOS_SEEN_BUCKETS: [u32; 5] = [0, 1, 3, 10, 30];

/// The observed LOS samples of each stream up to and including each step [E,T,N].
pub fn los_seen(data: &Dataset) -> Array3<u32> {
    let mut out = Array3::zeros(data.mask.dim());
    let (episodes, steps, slots) = data.mask.dim();
    for e in 0..episodes {
        for n in 0..slots {
            let mut seen = 0;
            for t in 0..steps {
                seen += u32::from(data.mask[[e, t, n]] != 0 && data.nlos[[e, t, n]] == 0);
                out[[e, t, n]] = seen;
            }
        }
    }
    out
}

/// Overall MSE per bucket of LOS ranges seen.
#[derive(Debug, Serialize)]
pub struct BySeen {
    /// The bucket's lower ends, [`LOS_SEEN_BUCKETS`].
    pub buckets: Vec<u32>,
    /// Share of the observed samples in each bucket.
    pub share: Vec<f64>,
    /// Each yardstick or method and its MSE per bucket, m^2.
    pub mse_m2: Vec<(String, Vec<f64>)>,
}

fn by_seen(data: &Dataset, seen: &Array3<u32>, ranges: &[(String, &Array3<f32>)]) -> BySeen {
    let bucket = |k: u32| LOS_SEEN_BUCKETS.iter().rposition(|&lo| k >= lo).unwrap_or(0);
    let subsets: Vec<Array3<bool>> = (0..LOS_SEEN_BUCKETS.len()).map(|b| seen.mapv(|k| bucket(k) == b)).collect();
    let share = subsets.iter().map(|s| share_where(data, s)).collect();
    let mse_m2 = ranges
        .iter()
        .map(|(name, d_hat)| (name.clone(), subsets.iter().map(|s| mse_where(data, d_hat, s).2).collect()))
        .collect();
    BySeen { buckets: LOS_SEEN_BUCKETS.to_vec(), share, mse_m2 }
}

/// The yardsticks' report.
#[derive(Debug, Serialize)]
pub struct Report {
    /// The tool and its version.
    pub tool: String,
    /// The dataset directory.
    pub data: String,
    /// Its regime.
    pub regime: String,
    /// Test episodes scored.
    pub test_episodes: usize,
    /// Raw and the four yardsticks.
    pub rows: Vec<Row>,
    /// The `eval` report beside, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_report: Option<String>,
    /// Its methods, by its own figures.
    pub compared: Vec<Row>,
    /// Where the oracle yardsticks had an estimate, they and each method with its denoised ranges.
    pub on_estimates: Vec<OnEstimates>,
    /// Share of observed samples in each of those subsets (whole episode, causal).
    pub on_estimates_share: [f64; 2],
    /// Overall MSE by how many LOS ranges the stream had had.
    pub by_los_seen: BySeen,
}

/// Each method of an `eval` report whose denoised test ranges lie beside it
/// (`denoised/<method>.npz`, as `eval` writes them).
fn denoised(path: &Path, names: &[String]) -> Result<Vec<(String, Array3<f32>)>, BenchError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for name in names {
        let file = denoised_path(dir, name);
        if !file.exists() {
            continue;
        }
        let unreadable = |source| BenchError::NpzRead { path: file.clone(), source };
        let mut npz =
            ndarray_npy::NpzReader::new(std::fs::File::open(&file).map_err(formats::IoError::at("opening", &file))?)
                .map_err(unreadable)?;
        let d_hat = npz.by_name(DENOISED_ARRAY).map_err(unreadable)?;
        out.push((name.clone(), d_hat));
    }
    Ok(out)
}

/// The methods of an `eval` report, by their range figures.
fn compared(path: &Path, data: &Path) -> Result<Vec<Row>, BenchError> {
    let text = std::fs::read_to_string(path).map_err(formats::IoError::at("reading", path))?;
    let report: serde_json::Value = serde_json::from_str(&text).map_err(BenchError::json("parsing", path))?;
    let wrong = |problem: String| BenchError::Report { path: path.into(), problem };
    let same = report["data"].as_str().map(PathBuf::from);
    if same.as_ref().map(|d| d.canonicalize().ok()) != Some(data.canonicalize().ok()) {
        return Err(wrong(format!("its data ({:?}) is not {}", report["data"], data.display())));
    }
    let methods = report["methods"].as_array().ok_or_else(|| wrong("no `methods` array".into()))?;
    methods
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let mse = |subset: &str| -> Result<f64, BenchError> {
                m["eval"]["range"][subset]["mse_m2"]
                    .as_f64()
                    .ok_or_else(|| wrong(format!("no number at methods[{k}].eval.range.{subset}.mse_m2")))
            };
            Ok(Row {
                name: m["name"].as_str().ok_or_else(|| wrong(format!("no methods[{k}].name")))?.into(),
                window: None,
                labels: None,
                estimated_share: None,
                mse_los_m2: mse("los")?,
                mse_nlos_m2: mse("nlos")?,
                mse_overall_m2: mse("overall")?,
            })
        })
        .collect()
}

/// The report as Markdown (its heading at level 1).
pub fn markdown(r: &Report) -> String {
    let mut out = format!(
        "# Geometric yardsticks: {} regime\n\nWritten by `bounds` ({}) on `{}`, {} test episodes. Each anchor is \
         localised from the episode's raw ranges by the shared solver and every range replaced by the slant distance \
         from the tag to that estimate (the raw range where there is no estimate yet). **Oracle**: only the LOS \
         ranges enter the solve (the simulator's labels; a yardstick, not a method). **No labels**: every range \
         alike, Huber IRLS. **Whole episode** looks ahead (as a two-sided smoother does); **causal**: at each step \
         the ranges up to it (the live mapper's online solve, what a forward GRU sees). Nothing here is trained, \
         so no layout was seen in training.\n\n\
         | ranges | window | labels | with an estimate | MSE LOS (m^2) | MSE NLOS (m^2) | MSE overall (m^2) |\n\
         |---|---|---|---|---|---|---|\n",
        r.regime, r.tool, r.data, r.test_episodes
    );
    for row in &r.rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {:.4} | {:.4} | {:.4} |\n",
            row.name,
            row.window.map_or("-", |w| if w == Window::Episode { "whole episode" } else { "causal" }),
            row.labels.map_or("-", |l| if l == Labels::Oracle { "oracle" } else { "none" }),
            row.estimated_share.map_or("-".into(), |s| format!("{:.1} %", 100.0 * s)),
            row.mse_los_m2,
            row.mse_nlos_m2,
            row.mse_overall_m2
        ));
    }
    if !r.on_estimates.is_empty() {
        out.push_str(&format!(
            "\nOn the samples where each oracle yardstick has an estimate ({:.1} % of the observed samples for the \
             whole episode, {:.1} % causally), it and each method with its denoised ranges beside the report:\n\n\
             | ranges | whole episode: LOS | NLOS | overall | causal: LOS | NLOS | overall |\n|---|---|---|---|---|---|---|\n",
            100.0 * r.on_estimates_share[0],
            100.0 * r.on_estimates_share[1]
        ));
        for row in &r.on_estimates {
            let [a, b, c] = row.whole_episode;
            let [d, e, f] = row.causal;
            out.push_str(&format!("| {} | {a:.4} | {b:.4} | {c:.4} | {d:.4} | {e:.4} | {f:.4} |\n", row.name));
        }
    }
    let b = &r.by_los_seen;
    let label = |i: usize| match b.buckets.get(i + 1) {
        Some(next) if *next == b.buckets[i] + 1 => b.buckets[i].to_string(),
        Some(next) => format!("{}-{}", b.buckets[i], next - 1),
        None => format!("{}+", b.buckets[i]),
    };
    out.push_str(&format!(
        "\nOverall MSE (m^2) by how many LOS ranges the sample's stream had had up to and including it (the \
         oracle's count; where a causal solve can first see the anchor is at 3):\n\n| ranges | {} |\n|---|{}\n\
         | share of the samples | {} |\n",
        (0..b.buckets.len()).map(label).collect::<Vec<_>>().join(" | "),
        "---|".repeat(b.buckets.len()),
        b.share.iter().map(|s| format!("{:.1} %", 100.0 * s)).collect::<Vec<_>>().join(" | ")
    ));
    for (name, mse) in &b.mse_m2 {
        out.push_str(&format!(
            "| {name} | {} |\n",
            mse.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(" | ")
        ));
    }
    if let Some(path) = &r.eval_report {
        out.push_str(&format!(
            "\nBeside them, the methods of `{path}` (same test split; their training and labels as that report \
             says):\n\n| method | MSE LOS (m^2) | MSE NLOS (m^2) | MSE overall (m^2) |\n|---|---|---|---|\n"
        ));
        for row in &r.compared {
            out.push_str(&format!(
                "| {} | {:.4} | {:.4} | {:.4} |\n",
                row.name, row.mse_los_m2, row.mse_nlos_m2, row.mse_overall_m2
            ));
        }
    }
    out
}

/// Every yardstick on the test split of the dataset in `data`, beside the
/// methods of the `eval` report at `eval` (and, where `eval` wrote them
/// beside it, their denoised ranges), with a progress bar per episode.
pub fn report(data: &Path, eval: Option<&Path>, bar: &ProgressBar) -> Result<Report, BenchError> {
    let regime = dataset_regime(data)?;
    let test = Dataset::read_npz(&data.join("test.npz"))?;
    let compared = match &eval {
        Some(p) => compared(p, data)?,
        None => Vec::new(),
    };
    let variants = [
        (Window::Episode, Labels::Oracle),
        (Window::Causal, Labels::Oracle),
        (Window::Episode, Labels::None),
        (Window::Causal, Labels::None),
    ];
    let episodes = test.shape().episodes;
    bar.set_length((variants.len() * episodes) as u64);
    let raw = range_metrics(&test, &test.d_obs);
    let mut rows = vec![Row {
        name: "raw".into(),
        window: None,
        labels: None,
        estimated_share: None,
        mse_los_m2: raw.los.mse_m2,
        mse_nlos_m2: raw.nlos.mse_m2,
        mse_overall_m2: raw.overall.mse_m2,
    }];
    let mut yardsticks = Vec::new();
    for (window, labels) in variants {
        let g = geometric_ranges(&test, window, labels, || bar.inc(1))?;
        let m = range_metrics(&test, &g.d_hat);
        rows.push(Row {
            name: "geometric".into(),
            window: Some(window),
            labels: Some(labels),
            estimated_share: Some(g.estimated_share(&test)),
            mse_los_m2: m.los.mse_m2,
            mse_nlos_m2: m.nlos.mse_m2,
            mse_overall_m2: m.overall.mse_m2,
        });
        if labels == Labels::Oracle {
            yardsticks.push(g);
        }
    }
    let [episode, causal] = [&yardsticks[0], &yardsticks[1]];
    let triple = |(a, b, c): (f64, f64, f64)| [a, b, c];
    let mut on_estimates = vec![OnEstimates {
        name: "geometric, oracle (each on its own estimates)".into(),
        whole_episode: triple(mse_where(&test, &episode.d_hat, &episode.estimated)),
        causal: triple(mse_where(&test, &causal.d_hat, &causal.estimated)),
    }];
    let names: Vec<String> = compared.iter().map(|r| r.name.clone()).collect();
    let methods = match &eval {
        Some(path) => denoised(path, &names)?,
        None => Vec::new(),
    };
    for (name, d_hat) in &methods {
        if d_hat.dim() != test.d_obs.dim() {
            return Err(BenchError::Shape(format!(
                "{name}: denoised ranges of shape {:?}, the test split is {:?}",
                d_hat.dim(),
                test.d_obs.dim()
            )));
        }
        on_estimates.push(OnEstimates {
            name: name.clone(),
            whole_episode: triple(mse_where(&test, d_hat, &episode.estimated)),
            causal: triple(mse_where(&test, d_hat, &causal.estimated)),
        });
    }
    let mut ranges: Vec<(String, &Array3<f32>)> = vec![
        ("raw".into(), &test.d_obs),
        ("geometric, oracle, whole episode".into(), &episode.d_hat),
        ("geometric, oracle, causal".into(), &causal.d_hat),
    ];
    ranges.extend(methods.iter().filter(|(name, _)| name != "raw").map(|(name, d)| (name.clone(), d)));
    let by_los_seen = by_seen(&test, &los_seen(&test), &ranges);
    Ok(Report {
        tool: format!("bench {}", env!("CARGO_PKG_VERSION")),
        data: data.display().to_string(),
        regime,
        test_episodes: episodes,
        rows,
        eval_report: eval.map(|p| p.display().to_string()),
        compared,
        on_estimates,
        on_estimates_share: [episode.estimated_share(&test), causal.estimated_share(&test)],
        by_los_seen,
    })
}

/// Write `r` as OUT/report.json and OUT/report.md.
pub fn write(r: &Report, out: &Path) -> Result<(), BenchError> {
    std::fs::create_dir_all(out).map_err(formats::IoError::at("creating", out))?;
    let json = out.join("report.json");
    let text = serde_json::to_string_pretty(r).map_err(BenchError::json("encoding", &json))?;
    std::fs::write(&json, text + "\n").map_err(formats::IoError::at("writing", &json))?;
    let md = out.join("report.md");
    std::fs::write(&md, markdown(r)).map_err(formats::IoError::at("writing", &md))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn los_seen_counts_each_streams_observed_los_ranges_so_far() {
        let data = crate::testing::challenging(5, 6);
        let seen = los_seen(&data);
        let (_, steps, slots) = data.mask.dim();
        for n in 0..slots {
            let by_hand = (0..steps).filter(|&t| data.mask[[0, t, n]] != 0 && data.nlos[[0, t, n]] == 0).count();
            assert_eq!(seen[[0, steps - 1, n]] as usize, by_hand, "slot {n}");
            assert!((1..steps).all(|t| seen[[0, t, n]] >= seen[[0, t - 1, n]]));
        }
    }

    #[test]
    fn exact_ranges_are_predicted_exactly() {
        let mut data = crate::testing::challenging(5, 6);
        data.d_obs = &data.d_gt * &data.mask.mapv(f32::from);
        for window in [Window::Episode, Window::Causal] {
            let g = geometric_ranges(&data, window, Labels::Oracle, || {}).expect("geometry");
            let m = range_metrics(&data, &g.d_hat);
            // A mirror image across a straight path predicts the same ranges along it.
            assert!(m.overall.mse_m2 < 1e-4, "{window:?}: {:?}", m.overall);
            assert!(g.estimated_share(&data) > 0.5, "{window:?}: {}", g.estimated_share(&data));
        }
    }

    #[test]
    fn the_oracle_geometry_removes_most_of_the_nlos_error_and_the_causal_one_less() {
        let data = crate::testing::challenging(5, 6);
        let raw = range_metrics(&data, &data.d_obs);
        let mse = |window, labels| {
            let g = geometric_ranges(&data, window, labels, || {}).expect("geometry");
            range_metrics(&data, &g.d_hat)
        };
        let episode = mse(Window::Episode, Labels::Oracle);
        let causal = mse(Window::Causal, Labels::Oracle);
        assert!(episode.nlos.mse_m2 < 0.5 * raw.nlos.mse_m2, "{:?} against raw {:?}", episode.nlos, raw.nlos);
        assert!(episode.overall.mse_m2 <= causal.overall.mse_m2, "{episode:?} against {causal:?}");
        // On the samples with an estimate, the whole figure splits into its parts.
        let g = geometric_ranges(&data, Window::Episode, Labels::Oracle, || {}).expect("geometry");
        let all = Array3::from_elem(g.d_hat.dim(), true);
        let (los, nlos, overall) = mse_where(&data, &g.d_hat, &all);
        assert!((overall - episode.overall.mse_m2).abs() < 1e-6 && (los - episode.los.mse_m2).abs() < 1e-6);
        assert!((nlos - episode.nlos.mse_m2).abs() < 1e-6);
        let (_, _, on_estimates) = mse_where(&data, &g.d_hat, &g.estimated);
        assert!(on_estimates < overall, "the raw fallback is the worse part: {on_estimates} against {overall}");
        // Deterministic: no seed, the same figures twice.
        assert_eq!(mse(Window::Causal, Labels::None).overall, mse(Window::Causal, Labels::None).overall);
    }
}
