//! The field section of `reproduce` (paper section 5.1, table
//! `real_results`): every method on held-out randomised work zones and on the
//! paper's trapezoid, neither ever trained on, scored against the slant
//! reference and mapped by the shared solvers, without NLOS labels; then the
//! paper's two field calibrations as separate, opt-in rows (see [`crate::field`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::BenchError;
use formats::dataset::Dataset;
use indicatif::ProgressBar;
use mapper::{Loss, SolverOptions};
use range_filters::Denoiser;
use serde::Serialize;
use sim_feeder::generate::{Request, SitesRequest, generate, generate_sites};
use sim_feeder::preset::{FieldPreset, Preset, Regime};
use sim_feeder::sites::{self, FAMILIES, NEAR_CLEAN_SEVERITY};

use crate::evaluate::{Settings, denoise_all};
use crate::field::{COLUMNS, FitCounts, Scored, calibrate_input, calibrate_output, score, segments};
use crate::methods::{Sources, prepare};
use crate::report::{Row, col, table};

/// The methods of the paper's field table, in its order, with its labels.
pub const METHODS: [(&str, &str); 6] = [
    ("raw", "Raw"),
    ("kalman", "Kalman (1D)"),
    ("mlp", "MLP"),
    ("posemlp", "PoseMLP"),
    ("posekalman", "PoseKalman"),
    ("proposed", "Proposed method"),
];

/// The paper's table `real_results`: MSE, MAE, Anchor Error_w, IoU, Hausdorff,
/// every row on calibrated input, the proposed one also output-calibrated.
pub const PAPER_FIELD: [(&str, [f64; 5]); 6] = [
    ("Raw (calibrated input)", [4.286, 1.524, 13.631, 0.000, 12.395]),
    ("Kalman (1D)", [12.478, 2.533, 38.827, 0.045, 56.029]),
    ("MLP", [13.596, 3.101, 18.088, 0.013, 29.589]),
    ("PoseMLP", [26.364, 4.638, 27.062, 0.015, 71.999]),
    ("PoseKalman", [4.261, 1.536, 13.989, 0.000, 14.372]),
    ("Proposed method (field-calibrated)", [1.418, 0.750, 12.225, 0.046, 22.858]),
];

/// What to run.
#[derive(Debug, Clone)]
pub struct FieldRequest {
    /// Datasets go to WORK/datasets/{sites,trapezoid}, baselines to WORK/baselines/field.
    pub work: PathBuf,
    /// The proposed model's directory.
    pub model: PathBuf,
    /// Which layouts trained the proposed model, for the report.
    pub model_seen: String,
    /// Seed of the datasets and the MLP trainings.
    pub seed: u64,
    /// Small datasets: a smoke run.
    pub quick: bool,
}

impl FieldRequest {
    /// The sites and the trapezoid's episodes, their ranges' reference taken at `target`.
    fn sizes(&self, target: formats::RangeTarget) -> (SitesRequest, u64) {
        let (train, val, test, trapezoid) = if self.quick { (4, 2, 4, 24) } else { (300, 40, 60, 200) };
        (SitesRequest { train, val, test, seed: self.seed, target }, trapezoid)
    }
}

/// One solver's figures per method.
pub type PerMethod = BTreeMap<String, Scored>;

/// A set of episodes scored with both solvers.
#[derive(Debug, Clone, Serialize)]
pub struct Group {
    /// The group's name (a family, a noise class, all).
    pub name: String,
    /// Episodes.
    pub episodes: usize,
    /// Least squares, the paper's shared solver.
    pub squared: PerMethod,
    /// Huber IRLS, the product's mapper.
    pub huber: PerMethod,
}

/// The calibrated rows of one dataset, least-squares solver.
#[derive(Debug, Clone, Serialize)]
pub struct Calibrated {
    /// Scored episodes (those outside every calibration segment).
    pub scored_episodes: usize,
    /// Calibration episodes.
    pub calibration_episodes: usize,
    /// Sites with one episode, left out.
    pub sites_left_out: usize,
    /// How the input slots were fitted.
    pub input_fits: FitCounts,
    /// Sites whose output calibration was not determined.
    pub output_unfitted: usize,
    /// Rows, labelled as the paper labels them.
    pub rows: Vec<(String, Scored)>,
}

/// Everything the field section reports.
#[derive(Debug, Clone, Serialize)]
pub struct FieldReport {
    /// Held-out sites dataset.
    pub sites_data: String,
    /// Trapezoid dataset.
    pub trapezoid_data: String,
    /// Where the reference range is taken (the proposed model's target).
    pub range_target: formats::RangeTarget,
    /// What each method saw in training.
    pub seen_in_training: String,
    /// How each method was tuned or trained.
    pub preparation: BTreeMap<String, serde_json::Value>,
    /// Held-out layouts: all, per family, per noise class.
    pub held_out: Vec<Group>,
    /// The paper's trapezoid.
    pub trapezoid: Group,
    /// Calibrated rows on held-out layouts.
    pub held_out_calibrated: Calibrated,
    /// Calibrated rows on the trapezoid.
    pub trapezoid_calibrated: Calibrated,
}

fn solver(loss: Loss) -> SolverOptions {
    SolverOptions::default().with_loss(loss)
}

fn group(
    name: String,
    data: &Dataset,
    outputs: &[(String, ndarray::Array3<f32>)],
    episodes: &[usize],
) -> Result<Group, BenchError> {
    let (mut squared, mut huber) = (PerMethod::new(), PerMethod::new());
    for (method, d_hat) in outputs {
        squared.insert(method.clone(), score(data, d_hat, episodes, &solver(Loss::Squared))?);
        huber.insert(method.clone(), score(data, d_hat, episodes, &solver(Loss::Huber))?);
    }
    Ok(Group { name, episodes: episodes.len(), squared, huber })
}

fn calibrated(
    data: &Dataset,
    methods: &[(String, Box<dyn Denoiser>)],
    settings: &Settings,
) -> Result<Calibrated, BenchError> {
    let seg = segments(data);
    let (input, input_fits) = calibrate_input(data, &seg);
    let squared = solver(Loss::Squared);
    let mut rows = vec![("Raw (uncalibrated)".to_string(), score(data, &data.d_obs, &seg.scored, &squared)?)];
    let mut output_unfitted = 0;
    for (name, denoiser) in methods {
        let d_hat = denoise_all(denoiser.as_ref(), &input, settings);
        let label = METHODS.iter().find(|(m, _)| m == name).map_or(name.as_str(), |(_, l)| l);
        let label = if name == "raw" { "Raw (calibrated input)".to_string() } else { label.to_string() };
        rows.push((label, score(&input, &d_hat, &seg.scored, &squared)?));
        if name == "proposed" {
            let (out, unfitted) = calibrate_output(&input, &d_hat, &seg);
            output_unfitted = unfitted;
            rows.push(("Proposed method (field-calibrated)".into(), score(&input, &out, &seg.scored, &squared)?));
        }
    }
    Ok(Calibrated {
        scored_episodes: seg.scored.len(),
        calibration_episodes: seg.calibration.values().map(Vec::len).sum(),
        sites_left_out: seg.sites_left_out,
        input_fits,
        output_unfitted,
        rows,
    })
}

/// Generate the datasets, prepare every method (tuned on the sites'
/// validation layouts, learned ones trained on their training layouts,
/// the proposed model loaded), and score them.
pub fn field_evaluation(req: &FieldRequest, bar: &ProgressBar) -> Result<FieldReport, BenchError> {
    // The datasets take the reference where the proposed model was trained
    // to put its output (and every method is scored there, its maps solved
    // against the tag where each range was measured where that is the target).
    let target = denoisers::proposed::ProposedDenoiser::load(&req.model)
        .map_err(|source| BenchError::Model { path: req.model.clone(), source })?
        .file()
        .model
        .target;
    let (sites_request, trapezoid_episodes) = req.sizes(target);
    let base = FieldPreset::builtin()?;
    let source = "built-in presets/field.toml";
    let sites_dir = req.work.join("datasets").join("sites");
    bar.set_message("field: generating the sites");
    generate_sites(&base, source, sites_request, &sites_dir, &ProgressBar::hidden())?;
    let trapezoid_dir = req.work.join("datasets").join("trapezoid");
    let preset = Preset::builtin(Regime::Field)?;
    let request = Request {
        preset: &preset,
        preset_source: source.into(),
        seed: req.seed,
        episodes: Some(trapezoid_episodes),
        target,
    };
    generate(&request, &trapezoid_dir, &ProgressBar::hidden())?;
    let read = |dir: &Path, split: &str| Dataset::read_npz(&dir.join(format!("{split}.npz")));
    let (train, val, test) = (read(&sites_dir, "train")?, read(&sites_dir, "val")?, read(&sites_dir, "test")?);
    let trapezoid =
        Dataset::concat(&[read(&trapezoid_dir, "train")?, read(&trapezoid_dir, "val")?, read(&trapezoid_dir, "test")?])
            .ok_or_else(|| BenchError::Shape("the trapezoid's splits differ in shape".into()))?;

    let models = req.work.join("baselines").join("field");
    let sources = Sources { train: &train, val: &val, oracle: false, models: &models, proposed: &req.model };
    let mut methods: Vec<(String, Box<dyn Denoiser>)> = Vec::new();
    let mut preparation = BTreeMap::new();
    for (name, _) in METHODS {
        bar.set_message(format!("field: preparing {name}"));
        let prepared = prepare(name, &sources, &ProgressBar::hidden())?;
        preparation.insert(name.to_string(), prepared.preparation);
        methods.push((name.to_string(), prepared.denoiser));
    }
    let settings = Settings { oracle: false, seed: req.seed };
    let run_all = |data: &Dataset| -> Vec<(String, ndarray::Array3<f32>)> {
        methods.iter().map(|(n, m)| (n.clone(), denoise_all(m.as_ref(), data, &settings))).collect()
    };

    bar.set_message("field: held-out layouts");
    let outputs = run_all(&test);
    let drawn: BTreeMap<u32, sites::SiteDrive> =
        test.layout.iter().map(|&id| (id, sites::draw(u64::from(id), &base))).collect();
    let episodes_where = |keep: &dyn Fn(&sites::SiteDrive) -> bool| -> Vec<usize> {
        (0..test.shape().episodes).filter(|&e| keep(&drawn[&test.layout[e]])).collect()
    };
    let mut held_out = vec![group("all".into(), &test, &outputs, &episodes_where(&|_| true))?];
    for family in FAMILIES {
        let episodes = episodes_where(&|d| d.family == family);
        if !episodes.is_empty() {
            held_out.push(group(family.name().into(), &test, &outputs, &episodes)?);
        }
    }
    for (name, clean) in [("near-clean drives", true), ("noisy drives", false)] {
        let episodes = episodes_where(&|d| (d.severity < NEAR_CLEAN_SEVERITY) == clean);
        if !episodes.is_empty() {
            held_out.push(group(name.into(), &test, &outputs, &episodes)?);
        }
    }
    bar.set_message("field: the trapezoid");
    let all: Vec<usize> = (0..trapezoid.shape().episodes).collect();
    let trapezoid_group = group("the paper's trapezoid".into(), &trapezoid, &run_all(&trapezoid), &all)?;
    bar.set_message("field: calibrated rows");
    let held_out_calibrated = calibrated(&test, &methods, &settings)?;
    let trapezoid_calibrated = calibrated(&trapezoid, &methods, &settings)?;
    let train_layouts = sites_request.train;
    let (val_from, val_to) = (sites::TEST_LAYOUTS_FROM, sites::TEST_LAYOUTS_FROM + sites_request.val);
    let seen_in_training = format!(
        "MLP and PoseMLP: sites layouts 0..{train_layouts} (seed {seed}), checkpoint by validation layouts {val_from}..{val_to}; \
         Kalman and PoseKalman: tuned on layouts {val_from}..{val_to} without NLOS labels; proposed ({model}): {}. \
         Scored: held-out layouts {from}..{to} and the paper's trapezoid, never seen by any.",
        req.model_seen,
        model = req.model.display(),
        seed = req.seed,
        from = sites::FINAL_TEST_LAYOUTS_FROM,
        to = sites::FINAL_TEST_LAYOUTS_FROM + sites_request.test,
    );
    Ok(FieldReport {
        sites_data: sites_dir.display().to_string(),
        trapezoid_data: trapezoid_dir.display().to_string(),
        range_target: target,
        seen_in_training,
        preparation,
        held_out,
        trapezoid: trapezoid_group,
        held_out_calibrated,
        trapezoid_calibrated,
    })
}

fn columns() -> Vec<crate::report::Column> {
    COLUMNS.iter().map(|&(h, lower, d)| col(h, lower, d)).collect()
}

fn method_rows(per: &PerMethod) -> Vec<Row> {
    METHODS.iter().filter_map(|(name, _)| per.get(*name).map(|s| (name.to_string(), s.row(), None))).collect()
}

fn calibrated_table(c: &Calibrated, with_paper: bool) -> String {
    let paper = |label: &str| -> Option<Vec<f64>> {
        let p = PAPER_FIELD.iter().find(|(l, _)| *l == label)?.1;
        let nan = f64::NAN;
        Some(vec![p[0], p[1], p[2], nan, nan, p[3], p[4], nan])
    };
    let rows: Vec<Row> =
        c.rows.iter().map(|(l, s)| (l.clone(), s.row(), if with_paper { paper(l) } else { None })).collect();
    format!(
        "{} scored episodes; {} calibration episodes (never scored){}; input fits per site and slot: {} affine, {} offset only, {} none; {} site(s) without a determined output calibration.\n\n{}",
        c.scored_episodes,
        c.calibration_episodes,
        if c.sites_left_out > 0 {
            format!(", {} one-episode site(s) left out", c.sites_left_out)
        } else {
            String::new()
        },
        c.input_fits.affine,
        c.input_fits.offset,
        c.input_fits.none,
        c.output_unfitted,
        table(&columns(), &rows)
    )
}

/// The paper-style claims this section can check, each with its figures.
pub fn claims(r: &FieldReport) -> Vec<(String, bool, String)> {
    let get = |g: &Group, m: &str| g.huber.get(m).copied();
    let mut out = Vec::new();
    let all = &r.held_out[0];
    if let (Some(p), Some(raw)) = (get(all, "proposed"), get(all, "raw")) {
        out.push((
            "held-out layouts: proposed's median cone error at most 0.7x raw's (Huber mapper)".into(),
            p.cone_median_m <= 0.7 * raw.cone_median_m,
            format!(
                "proposed {:.3} m, raw {:.3} m ({:.2}x)",
                p.cone_median_m,
                raw.cone_median_m,
                p.cone_median_m / raw.cone_median_m
            ),
        ));
    }
    let families: Vec<&Group> = r.held_out.iter().filter(|g| FAMILIES.iter().any(|f| f.name() == g.name)).collect();
    let worse: Vec<String> = families
        .iter()
        .filter_map(|g| {
            let (p, raw) = (get(g, "proposed")?, get(g, "raw")?);
            (p.cone_median_m > 1.05 * raw.cone_median_m)
                .then(|| format!("{} {:.3} vs {:.3} m", g.name, p.cone_median_m, raw.cone_median_m))
        })
        .collect();
    out.push((
        "held-out layouts: in no family is proposed's median cone error more than 5 % above raw's".into(),
        worse.is_empty(),
        if worse.is_empty() { "none worse".into() } else { worse.join("; ") },
    ));
    let lower_iou: Vec<String> = families
        .iter()
        .filter_map(|g| {
            let (p, raw) = (get(g, "proposed")?, get(g, "raw")?);
            (p.iou <= raw.iou).then(|| format!("{} {:.3} vs {:.3}", g.name, p.iou, raw.iou))
        })
        .collect();
    out.push((
        "held-out layouts: proposed's IoU above raw's in every family".into(),
        lower_iou.is_empty(),
        if lower_iou.is_empty() { "above in all".into() } else { lower_iou.join("; ") },
    ));
    let t = &r.trapezoid;
    if let (Some(p), Some(raw)) = (get(t, "proposed"), get(t, "raw")) {
        out.push((
            "the paper's trapezoid: proposed beats raw on range MSE and median cone error".into(),
            p.mse_m2 < raw.mse_m2 && p.cone_median_m < raw.cone_median_m,
            format!(
                "MSE {:.3} vs {:.3} m^2, cone median {:.3} vs {:.3} m",
                p.mse_m2, raw.mse_m2, p.cone_median_m, raw.cone_median_m
            ),
        ));
    }
    let find = |c: &Calibrated, label: &str| c.rows.iter().find(|(l, _)| l == label).map(|(_, s)| *s);
    let c = &r.trapezoid_calibrated;
    if let (Some(p), Some(raw)) = (find(c, "Proposed method (field-calibrated)"), find(c, "Raw (calibrated input)")) {
        out.push((
            "the paper's trapezoid, calibrated: the field-calibrated proposed model has the lowest MSE of the calibrated rows".into(),
            c.rows.iter().filter(|(l, _)| l != "Raw (uncalibrated)").all(|(_, s)| p.mse_m2 <= s.mse_m2),
            format!("{:.3} m^2 against calibrated raw's {:.3}", p.mse_m2, raw.mse_m2),
        ));
    }
    out
}

/// The section as Markdown (headings at level 2 and 3).
pub fn markdown(r: &FieldReport, command: &str) -> String {
    let mut out = format!(
        "## Field evaluation (paper section 5.1) on simulated field drives\n\n\
         Written by `{command}`. Every method without NLOS labels, as on field data; range error against the slant \
         reference {}; each 10 s episode mapped on its own by the shared solvers (least squares, the paper's; Huber \
         IRLS, the product's). Data: `{}` (held-out layouts) and `{}` (the paper's trapezoid, all episodes). \
         **Seen in training:** {} Best of ours per column in bold. Full figures: `reports/eval/field/report.json`. \
         A 10 s episode sees a cone from a short stretch of road, so these per-episode maps are far worse than \
         the live pipeline's, which integrates the whole drive: for those, see `reports/eval-drives/report.md`.\n\n",
        match r.range_target {
            formats::RangeTarget::Close => "at the bin's close (every map solved against the tag at the close)",
            formats::RangeTarget::Measured => {
                "where each range was measured, the proposed model's target (every method's ranges solved \
                 against the tag where each was measured, as the live mapper solves raw ranges)"
            }
        },
        r.sites_data,
        r.trapezoid_data,
        r.seen_in_training
    );
    out.push_str("### Claims\n\n| claim | ours | figures |\n|---|---|---|\n");
    for (claim, holds, figures) in claims(r) {
        out.push_str(&format!("| {claim} | {} | {figures} |\n", if holds { "**holds**" } else { "**differs**" }));
    }
    let all = &r.held_out[0];
    for (title, g) in [("Held-out layouts", all), ("The paper's trapezoid (never trained on)", &r.trapezoid)] {
        for (solver, per) in [("least squares", &g.squared), ("Huber IRLS", &g.huber)] {
            out.push_str(&format!("\n### {title}, {} episodes, {solver}\n\n", g.episodes));
            out.push_str(&table(&columns(), &method_rows(per)));
        }
    }
    out.push_str("\n### Per layout family and noise class (held-out layouts, Huber IRLS)\n\n");
    out.push_str("| group | episodes | method | MSE (m^2) | MAE (m) | cone median (m) | cone p90 (m) | IoU | Hausdorff (m) |\n|---|---|---|---|---|---|---|---|---|\n");
    for g in &r.held_out[1..] {
        for (name, _) in METHODS {
            if let Some(s) = g.huber.get(name) {
                out.push_str(&format!(
                    "| {} | {} | {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} |\n",
                    g.name, g.episodes, s.mse_m2, s.mae_m, s.cone_median_m, s.cone_p90_m, s.iou, s.hausdorff_m
                ));
            }
        }
    }
    out.push_str(&format!(
        "\n### The paper's field calibrations (opt-in, least squares)\n\n\
         Fitted on each site's earliest {:.0} % of episodes, scored on the rest: a per-anchor affine input \
         calibration shared by all methods, and a degree-2 output calibration of the proposed model's outputs. \
         Both use the reference ranges, so these rows are calibrated diagnostics, not what a new site gets.\n\n\
         #### The paper's trapezoid (the paper's figures, from its real drives, in parentheses)\n\n{}\n\
         #### Held-out layouts\n\n{}",
        100.0 * crate::field::CALIBRATION_SHARE,
        calibrated_table(&r.trapezoid_calibrated, true),
        calibrated_table(&r.held_out_calibrated, false)
    ));
    out
}
