//! The evaluation report: `report.json` (every figure) and `report.md` (the
//! paper's tables, best of ours per column in bold, the paper's figure
//! beside ours where it has one).

use serde::Serialize;
use serde_json::Value;

use crate::downstream::MapSummary;
use crate::evaluate::Evaluation;
use crate::paper;

/// One method's entry.
#[derive(Debug, Clone, Serialize)]
pub struct MethodReport {
    /// Method name.
    pub name: String,
    /// How it was tuned or trained.
    pub preparation: Value,
    /// Every figure.
    pub eval: Evaluation,
    /// Wall time of preparing and evaluating it, seconds.
    pub seconds: f64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Tool and version.
    pub tool: String,
    /// Dataset directory.
    pub data: String,
    /// Regime from the dataset's meta.json.
    pub regime: String,
    /// Seed of the stress tests and bootstrap.
    pub seed: u64,
    /// Whether the oracle NLOS labels were given to the methods that use them.
    pub oracle: bool,
    /// Test episodes.
    pub test_episodes: usize,
    /// Per method, in the order asked.
    pub methods: Vec<MethodReport>,
}

/// A column: header, whether lower is better, decimals.
pub(crate) struct Column {
    header: &'static str,
    lower_better: bool,
    decimals: usize,
}

pub(crate) fn col(header: &'static str, lower_better: bool, decimals: usize) -> Column {
    Column { header, lower_better, decimals }
}

/// One table row: method, our figures, the paper's (NaN where it has none).
pub(crate) type Row = (String, Vec<f64>, Option<Vec<f64>>);

/// A Markdown table of rows, the best of ours per column in bold.
pub(crate) fn table(columns: &[Column], rows: &[Row]) -> String {
    let mut out = String::from("| method |");
    for c in columns {
        out.push_str(&format!(" {} |", c.header));
    }
    out.push_str("\n|---|");
    out.push_str(&"---|".repeat(columns.len()));
    out.push('\n');
    let best: Vec<f64> = (0..columns.len())
        .map(|j| {
            let vals = rows.iter().map(|r| r.1[j]).filter(|v| v.is_finite());
            if columns[j].lower_better {
                vals.fold(f64::INFINITY, f64::min)
            } else {
                vals.fold(f64::NEG_INFINITY, f64::max)
            }
        })
        .collect();
    for (name, ours, paper) in rows {
        out.push_str(&format!("| {name} |"));
        for (j, c) in columns.iter().enumerate() {
            let v = format!("{:.*}", c.decimals, ours[j]);
            let v = if rows.len() > 1 && ours[j] == best[j] { format!("**{v}**") } else { v };
            match paper.as_ref().map(|p| p[j]) {
                Some(p) if p.is_finite() => out.push_str(&format!(" {v} ({:.*}) |", c.decimals, p)),
                _ => out.push_str(&format!(" {v} |")),
            }
        }
        out.push('\n');
    }
    out
}

/// A table with one row per method: `ours` gives our figures, `paper` the
/// paper's (NaN where it has none).
fn method_table(
    r: &Report,
    columns: &[Column],
    ours: impl Fn(&MethodReport) -> Vec<f64>,
    paper: impl Fn(&paper::PaperRow) -> Option<Vec<f64>>,
) -> String {
    let rows: Vec<Row> =
        r.methods.iter().map(|m| (m.name.clone(), ours(m), paper(&paper::row(&r.regime, &m.name)))).collect();
    table(columns, &rows)
}

/// The report as Markdown.
pub fn markdown(r: &Report) -> String {
    let mut out = format!(
        "# Evaluation: {} regime\n\nWritten by `eval` ({}) on `{}`, {} test episodes, seed {}, oracle NLOS labels {}. \
         Figures in parentheses are the paper's (section 5) for the same method and regime; our simulator is not \
         the paper's, so compare orderings and ratios, not absolute values. Best of ours per column in bold.\n\n",
        r.regime,
        r.tool,
        r.data,
        r.test_episodes,
        r.seed,
        if r.oracle { "given to the methods that use them" } else { "withheld" }
    );
    let nan = f64::NAN;
    out.push_str("## Range MSE (table sim_mse)\n\n");
    out.push_str(&method_table(
        r,
        &[col("MSE LOS", true, 4), col("MSE NLOS", true, 4), col("MSE overall", true, 4), col("MAE", true, 4)],
        |m| {
            let g = &m.eval.range;
            vec![g.los.mse_m2, g.nlos.mse_m2, g.overall.mse_m2, g.overall.mae_m]
        },
        |p| p.mse.map(|p| vec![p[0], p[1], p[2], nan]),
    ));

    out.push_str("\n## Tail and burst segments (table tail_burst)\n\n");
    out.push_str(&method_table(
        r,
        &[
            col("p50", true, 3),
            col("p90", true, 3),
            col("p95", true, 3),
            col("p99", true, 3),
            col("burst max mean", true, 3),
            col("burst max p95", true, 3),
            col("recovery p95 (steps)", true, 0),
        ],
        |m| {
            let g = &m.eval.range;
            let (o, b) = (&g.overall, &g.burst);
            vec![o.p50_m, o.p90_m, o.p95_m, o.p99_m, b.max_error_mean_m, b.max_error_p95_m, b.recovery_p95_steps]
        },
        |p| p.tail_burst.map(|p| vec![nan, nan, p[0], p[1], p[2], p[3], p[4]]),
    ));

    out.push_str("\n## Anchor stress (table stress): overall MSE under dropout, and over 20 permutations\n\n");
    out.push_str(&method_table(
        r,
        &[
            col("drop 0.0", true, 3),
            col("drop 0.1", true, 3),
            col("drop 0.3", true, 3),
            col("drop 0.5", true, 3),
            col("perm mean", true, 3),
            col("perm std", true, 3),
        ],
        |m| {
            let s = &m.eval;
            let mut v = vec![s.range.overall.mse_m2];
            v.extend(s.dropout.iter().map(|p| p.mse_m2));
            v.extend([s.permutation_mse.mean, s.permutation_mse.std]);
            v
        },
        |p| p.stress.map(|p| vec![p[0], p[1], p[2], p[3], p[4], nan]),
    ));

    out.push_str(
        "\n## Episode bootstrap (table bootstrap_main): episode-weighted MSE and polygon IoU [95 % CI]\n\n\
         | method | MSE, ours | MSE, paper | IoU, ours (non-degenerate episodes) |\n|---|---|---|---|\n",
    );
    for m in &r.methods {
        let (i, u) = (&m.eval.episode_mse, &m.eval.episode_iou);
        let paper = paper::row(&r.regime, &m.name)
            .bootstrap
            .map_or("-".into(), |p| format!("{:.4} [{:.4}, {:.4}]", p[0], p[1], p[2]));
        out.push_str(&format!(
            "| {} | {:.4} [{:.4}, {:.4}] | {paper} | {:.3} [{:.3}, {:.3}] |\n",
            m.name, i.mean, i.lo, i.hi, u.mean, u.lo, u.hi
        ));
    }

    out.push_str("\n## Cone localisation and work-zone shape (tables downstream, dropout_downstream, polygon)\n\n");
    out.push_str(&method_table(
        r,
        &[
            col("Anchor Error_w (m)", true, 2),
            col("IoU", false, 3),
            col("Hausdorff (m)", true, 2),
            col("IoU perm mean", false, 3),
            col("IoU perm std", true, 3),
            col("IoU@drop 0.3", false, 3),
            col("IoU@drop 0.5", false, 3),
        ],
        |m| {
            let e = &m.eval;
            let iou_at = |k: usize| e.dropout.get(k).and_then(|p| p.map).map_or(f64::NAN, |s| s.iou_mean);
            let map = &e.map;
            let perm = &e.permutation_iou;
            vec![map.anchor_error_mean_m, map.iou_mean, map.hausdorff_mean_m, perm.mean, perm.std, iou_at(1), iou_at(2)]
        },
        |p| p.downstream.map(|p| vec![p[0], nan, nan, p[1], p[2], nan, nan]),
    ));
    out.push_str(
        "\n### With a robust mapper (Huber IRLS, scale from the residuals; no labels)\n\n\
         | method | Anchor Error_w (m) | IoU | Hausdorff (m) | least squares: Anchor Error_w (m) | IoU |\n|---|---|---|---|---|---|\n",
    );
    for m in &r.methods {
        let (a, b) = (&m.eval.map_robust, &m.eval.map);
        out.push_str(&format!(
            "| {} | {:.2} | {:.3} | {:.2} | {:.2} | {:.3} |\n",
            m.name, a.anchor_error_mean_m, a.iou_mean, a.hausdorff_mean_m, b.anchor_error_mean_m, b.iou_mean
        ));
    }
    out.push_str(&format!(
        "\n### Map weights: uniform, the simulator's oracle NLOS labels{}, and each method's own variances\n\n\
         Least squares; IoU / Anchor Error_w (m) / Hausdorff (m). Learned: each range weighted by the inverse \
         of the variance the method predicts for it (only models with the uncertainty output); coverage: the \
         share of test ranges within one and two predicted standard deviations of the truth (calibrated: 0.683, 0.954); \
         gain: learned weights' IoU minus the oracle's and minus uniform's, mean over the episodes both map, with a paired \
         bootstrap 95 % interval.\n\n\
         | method | uniform | oracle | learned | IoU gain over oracle | IoU gain over uniform | coverage 1 sd / 2 sd |\n|---|---|---|---|---|---|---|\n",
        if r.oracle { "" } else { " (not given in this run)" },
    ));
    let cell = |m: &MapSummary| format!("{:.3} / {:.2} / {:.2}", m.iou_mean, m.anchor_error_mean_m, m.hausdorff_mean_m);
    for m in &r.methods {
        let e = &m.eval;
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            m.name,
            cell(&e.map_uniform),
            if r.oracle { cell(&e.map) } else { "-".into() },
            e.map_learned.as_ref().map_or("-".into(), cell),
            e.learned_iou_gain.filter(|_| r.oracle).map_or("-".into(), |g| g.over_map.signed()),
            e.learned_iou_gain.map_or("-".into(), |g| g.over_uniform.signed()),
            e.coverage.map_or("-".into(), |c| format!("{:.3} / {:.3}", c.within_1sd, c.within_2sd))
        ));
    }
    out.push_str("\n| method | non-degenerate episodes | degenerate | anchors mapped | Spearman(MSE, IoU) | Spearman(MSE, Hausdorff) |\n|---|---|---|---|---|---|\n");
    for m in &r.methods {
        let e = &m.eval;
        let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
        out.push_str(&format!(
            "| {} | {} | {} | {:.1} % | {} | {} |\n",
            m.name,
            e.map.non_degenerate,
            e.map.degenerate,
            100.0 * e.map.mapped_share,
            f(e.spearman_mse_iou),
            f(e.spearman_mse_hausdorff)
        ));
    }

    out.push_str("\n## Pose noise on the denoiser's input (table pose_noise): overall MSE\n\n");
    out.push_str(&method_table(
        r,
        &[col("0 m", true, 4), col("0.25 m", true, 4), col("0.5 m", true, 4), col("1.0 m", true, 4)],
        |m| m.eval.pose_noise.iter().map(|p| p.mse_m2).collect(),
        |_| None,
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn best_per_column_is_bold_and_paper_figures_ride_along() {
        let rows =
            vec![("a".to_string(), vec![1.0, 5.0], Some(vec![2.0, f64::NAN])), ("b".to_string(), vec![3.0, 4.0], None)];
        let t = table(&[col("x", true, 1), col("y", false, 1)], &rows);
        assert!(t.contains("| a | **1.0** (2.0) | **5.0** |"), "{t}");
        assert!(t.contains("| b | 3.0 | 4.0 |"), "{t}");
    }
}
