//! The orderings the paper reports among the baselines (section 5), checked
//! on our reports: where ours differs, the results page says so.

use serde::Serialize;

use crate::report::{MethodReport, Report};

/// One check.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// What the paper reports.
    pub claim: &'static str,
    /// `holds`, `differs` or `not evaluated` (a method it needs is missing).
    pub verdict: &'static str,
    /// The figures behind the verdict.
    pub evidence: String,
}

fn method<'a>(r: &'a Report, name: &str) -> Option<&'a MethodReport> {
    r.methods.iter().find(|m| m.name == name)
}

fn mse(m: &MethodReport) -> f64 {
    m.eval.range.overall.mse_m2
}

fn verdict(ok: bool) -> &'static str {
    if ok { "holds" } else { "differs" }
}

const BASELINES: [&str; 4] = ["kalman", "mlp", "posemlp", "posekalman"];

fn baselines(r: &Report) -> Vec<&MethodReport> {
    BASELINES.iter().filter_map(|b| method(r, b)).collect()
}

fn listing(ms: &[&MethodReport]) -> String {
    ms.iter().map(|m| format!("{} {:.4}", m.name, mse(m))).collect::<Vec<_>>().join(", ")
}

/// Every check on a challenging and a clean report.
pub fn checks(challenging: &Report, clean: &Report) -> Vec<Check> {
    let mut out = Vec::new();
    let b = baselines(challenging);
    let missing = |claim| Check { claim, verdict: "not evaluated", evidence: "a method it compares is missing".into() };
    let worst = b.iter().copied().max_by(|x, y| mse(x).total_cmp(&mse(y)));
    let best = b.iter().copied().min_by(|x, y| mse(x).total_cmp(&mse(y)));
    let claim = "challenging: Kalman (1D) has the highest overall MSE of the baselines";
    out.push(match (b.len() == BASELINES.len(), worst) {
        (true, Some(w)) => Check { claim, verdict: verdict(w.name == "kalman"), evidence: listing(&b) },
        _ => missing(claim),
    });
    let claim = "challenging: PoseKalman has the lowest overall MSE of the baselines";
    out.push(match (b.len() == BASELINES.len(), best) {
        (true, Some(w)) => Check { claim, verdict: verdict(w.name == "posekalman"), evidence: listing(&b) },
        _ => missing(claim),
    });
    let claim = "clean: Kalman (1D) has the lowest overall MSE of the baselines";
    let bc = baselines(clean);
    let best_clean = bc.iter().copied().min_by(|x, y| mse(x).total_cmp(&mse(y)));
    out.push(match (bc.len() == BASELINES.len(), best_clean) {
        (true, Some(w)) => Check { claim, verdict: verdict(w.name == "kalman"), evidence: listing(&bc) },
        _ => missing(claim),
    });
    for name in ["mlp", "posemlp"] {
        let claim = if name == "mlp" {
            "challenging: MLP collapses under permutation and dropout 0.5 (MSE at least doubles)"
        } else {
            "challenging: PoseMLP collapses under permutation and dropout 0.5 (MSE at least doubles)"
        };
        out.push(match method(challenging, name) {
            Some(m) => {
                let perm = m.eval.permutation_mse.mean;
                let drop = m.eval.dropout.last().map_or(f64::NAN, |p| p.mse_m2);
                Check {
                    claim,
                    verdict: verdict(perm >= 2.0 * mse(m) && drop >= 2.0 * mse(m)),
                    evidence: format!("nominal {:.4}, permuted {perm:.4}, dropout 0.5 {drop:.4}", mse(m)),
                }
            }
            None => missing(claim),
        });
    }
    for name in ["kalman", "posekalman"] {
        let claim = if name == "kalman" {
            "challenging: Kalman stays flat under permutation (std 0) and dropout (within 10 % at 0.5)"
        } else {
            "challenging: PoseKalman stays flat under permutation (std 0) and dropout (within 10 % at 0.5)"
        };
        out.push(match method(challenging, name) {
            Some(m) => {
                let drop = m.eval.dropout.last().map_or(f64::NAN, |p| p.mse_m2);
                let std = m.eval.permutation_mse.std;
                Check {
                    claim,
                    verdict: verdict(std < 1e-9 && (drop / mse(m) - 1.0).abs() <= 0.10),
                    evidence: format!("nominal {:.4}, permutation std {std:.2e}, dropout 0.5 {drop:.4}", mse(m)),
                }
            }
            None => missing(claim),
        });
    }
    out
}

/// The checks as a Markdown table.
pub fn markdown(checks: &[Check]) -> String {
    let mut out = String::from("| the paper reports | ours | figures (overall MSE, m^2) |\n|---|---|---|\n");
    for c in checks {
        out.push_str(&format!("| {} | **{}** | {} |\n", c.claim, c.verdict, c.evidence));
    }
    out
}
