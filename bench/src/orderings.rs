//! The orderings the paper reports among the baselines (section 5) and its
//! claims about its own model (section 6: best range MSE and IoU, flat
//! under permutation and dropout, the pose-noise order, the ablation order),
//! checked on our reports: where ours differs, the results page says so.

use serde::Serialize;

use crate::evaluate::WeightGain;
use crate::report::{MethodReport, Report};
use crate::statistics::{Interval, mean_sd};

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

/// What the checks on the proposed model read of one method's evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Figures {
    /// Method name.
    pub name: String,
    /// Overall and NLOS MSE, m^2.
    pub overall_m2: f64,
    /// NLOS MSE, m^2.
    pub nlos_m2: f64,
    /// Polygon IoU, mean over the permutations.
    pub permutation_iou: f64,
    /// Standard deviation of the overall MSE over the permutations, m^2.
    pub permutation_std_m2: f64,
    /// (dropout rate, overall MSE).
    pub dropout: Vec<(f64, f64)>,
    /// (pose-noise sd, overall MSE).
    pub pose_noise: Vec<(f64, f64)>,
}

impl Figures {
    /// Of a method's report entry.
    pub fn of(m: &MethodReport) -> Self {
        Self {
            name: m.name.clone(),
            overall_m2: m.eval.range.overall.mse_m2,
            nlos_m2: m.eval.range.nlos.mse_m2,
            permutation_iou: m.eval.permutation_iou.mean,
            permutation_std_m2: m.eval.permutation_mse.std,
            dropout: m.eval.dropout.iter().map(|p| (p.level, p.mse_m2)).collect(),
            pose_noise: m.eval.pose_noise.iter().map(|p| (p.level, p.mse_m2)).collect(),
        }
    }
}

/// The proposed model's name in reports.
pub const PROPOSED: &str = "proposed";

/// The pose-conditioned baselines the pose-noise claim compares against.
const POSE_CONDITIONED: [&str; 2] = ["posemlp", "posekalman"];

fn best_by(methods: &[Figures], key: impl Fn(&Figures) -> f64, lowest: bool) -> Option<&Figures> {
    methods.iter().filter(|m| key(m).is_finite()).min_by(|a, b| {
        let (a, b) = (key(a), key(b));
        if lowest { a.total_cmp(&b) } else { b.total_cmp(&a) }
    })
}

fn ranking(methods: &[Figures], key: impl Fn(&Figures) -> f64, decimals: usize) -> String {
    methods.iter().map(|m| format!("{} {:.*}", m.name, decimals, key(m))).collect::<Vec<_>>().join(", ")
}

/// `p`'s stress series as text, and the `rivals` at or below it at one of
/// its levels (`none` when no rival is).
fn stressed(
    p: &Figures,
    methods: &[Figures],
    rivals: &[&str],
    series: fn(&Figures) -> &[(f64, f64)],
    unit: &str,
) -> (String, String) {
    let text = series(p).iter().map(|(l, v)| format!("{l}{unit} {v:.4}")).collect::<Vec<_>>().join(", ");
    let beaten: Vec<String> = series(p)
        .iter()
        .flat_map(|&(level, mse)| {
            rivals.iter().filter_map(move |&b| {
                let other = methods.iter().find(|m| m.name == b)?;
                let theirs = series(other).iter().find(|(l, _)| (l - level).abs() < 1e-9)?.1;
                (theirs <= mse).then(|| format!("{b} {theirs:.4} at {level}{unit}"))
            })
        })
        .collect();
    (text, if beaten.is_empty() { "none".to_string() } else { beaten.join(", ") })
}

/// The paper's claims about its own model (sections 6.2-6.4), on the
/// challenging regime's methods and the component ablation (variant name
/// and test overall MSE: the full model, then without pretraining, without
/// context, without pose, in that order).
pub fn proposed_checks(methods: &[Figures], ablation: &[(&str, f64)]) -> Vec<Check> {
    let mut out = Vec::new();
    let proposed = methods.iter().find(|m| m.name == PROPOSED);
    let missing = |claim| Check { claim, verdict: "not evaluated", evidence: "the proposed model is missing".into() };
    let mut best_claim = |claim, key: fn(&Figures) -> f64, lowest: bool, decimals: usize| {
        out.push(match (proposed, best_by(methods, key, lowest)) {
            (Some(_), Some(best)) => {
                Check { claim, verdict: verdict(best.name == PROPOSED), evidence: ranking(methods, key, decimals) }
            }
            _ => missing(claim),
        });
    };
    best_claim("challenging: the proposed model has the lowest overall MSE of all methods", |m| m.overall_m2, true, 4);
    best_claim("challenging: the proposed model has the lowest NLOS MSE of all methods", |m| m.nlos_m2, true, 4);
    best_claim(
        "challenging: the proposed model has the highest polygon IoU of all methods (mean over permutations; IoU, not MSE)",
        |m| m.permutation_iou,
        false,
        3,
    );
    let claim =
        "challenging: the proposed model is flat under permutation and below every baseline at every dropout rate";
    out.push(match proposed {
        Some(p) => {
            let flat = p.permutation_std_m2 <= 1e-4 * p.overall_m2.max(1e-9);
            let (series, rivals) = stressed(p, methods, &BASELINES, |m| &m.dropout, "");
            Check {
                claim,
                verdict: verdict(flat && rivals == "none" && !p.dropout.is_empty()),
                evidence: format!(
                    "permutation std {:.2e}; dropout {series}; at or below it: {rivals}",
                    p.permutation_std_m2
                ),
            }
        }
        None => missing(claim),
    });
    let claim =
        "challenging: the proposed model stays the most accurate pose-conditioned method at every pose-noise level";
    out.push(match proposed {
        Some(p) if !p.pose_noise.is_empty() => {
            let (series, rivals) = stressed(p, methods, &POSE_CONDITIONED, |m| &m.pose_noise, " m");
            Check {
                claim,
                verdict: verdict(rivals == "none"),
                evidence: format!("proposed {series}; at or below it: {rivals}"),
            }
        }
        _ => missing(claim),
    });
    let claim = "challenging ablation: removing pose hurts most, then context, then pretraining (overall MSE)";
    out.push(if ablation.len() == 4 {
        let rising = ablation.windows(2).all(|w| w[0].1 < w[1].1);
        Check {
            claim,
            verdict: verdict(rising),
            evidence: ablation.iter().map(|(v, m)| format!("{v} {m:.4}")).collect::<Vec<_>>().join(" < "),
        }
    } else {
        Check { claim, verdict: "not evaluated", evidence: "the ablation needs four variants".into() }
    });
    out
}

/// The paper's pretraining claim against the training noise: the full
/// model's test MSE over seeds beats the w/o-pretraining one's by more than
/// the two spreads (sample standard deviations) together.
pub fn seeds_check(full: &[f64], without: &[f64]) -> Check {
    spread_check(
        "challenging: pretraining lowers the overall MSE by more than the spread over training seeds",
        ("full", full),
        ("w/o pretraining", without),
    )
}

/// Beyond the paper: the forecast pretext's full model (`forecast`, test
/// MSE per seed) beats the paper's stage 1 (`paper`) by more than the two
/// spreads together.
pub fn forecast_check(paper: &[f64], forecast: &[f64]) -> Check {
    spread_check(
        "challenging, beyond the paper: a stage 1 that forecasts lowers the overall MSE below the paper's stage 1 by more than the spread over training seeds",
        ("forecast pretext", forecast),
        ("paper's stage 1", paper),
    )
}

/// `better`'s mean beats `worse`'s by more than the two sample standard
/// deviations together (each a label and per-seed values).
fn spread_check(claim: &'static str, better: (&str, &[f64]), worse: (&str, &[f64])) -> Check {
    let ((better_label, better), (worse_label, worse)) = (better, worse);
    if better.len() < 2 || worse.len() < 2 {
        return Check { claim, verdict: "not evaluated", evidence: "fewer than two seeds of each".into() };
    }
    let ((f, fs), (w, ws)) = (mean_sd(better), mean_sd(worse));
    Check {
        claim,
        verdict: verdict(w - f > fs + ws),
        evidence: format!(
            "{better_label} {f:.4} ± {fs:.4}, {worse_label} {w:.4} ± {ws:.4} over {} and {} seeds",
            better.len(),
            worse.len()
        ),
    }
}

/// The margins the paper's model keeps over the filters and the raw ranges
/// (its section 6: overall MSE 0.38x PoseKalman's and 0.16x Kalman's, IoU
/// 1.17x PoseKalman's), checked with the proposed model's figures averaged
/// over its training seeds (`seeds_mse`, `seeds_iou`: one per seed, test
/// split): overall MSE at most 0.35x PoseKalman's and 0.16x Kalman's, IoU at
/// least 1.17x PoseKalman's and above the raw ranges' by more than the
/// seeds' spread (sample standard deviation).
pub fn margin_checks(methods: &[Figures], seeds_mse: &[f64], seeds_iou: &[f64]) -> Vec<Check> {
    let of = |name: &str| methods.iter().find(|m| m.name == name);
    let (mse, mse_sd) = mean_sd(seeds_mse);
    let (iou, iou_sd) = mean_sd(seeds_iou);
    let n = seeds_mse.len().min(seeds_iou.len());
    let mut out = Vec::new();
    let mut ratio = |claim: &'static str, rival: &str, bound: f64, key: fn(&Figures) -> f64, ours: f64, below: bool| {
        out.push(match of(rival) {
            Some(r) if n > 0 && key(r) > 0.0 => {
                let x = ours / key(r);
                Check {
                    claim,
                    verdict: verdict(if below { x <= bound } else { x >= bound }),
                    evidence: format!("proposed {ours:.4} (mean of {n} seeds), {rival} {:.4}: {x:.3}x", key(r)),
                }
            }
            _ => Check {
                claim,
                verdict: "not evaluated",
                evidence: format!("needs {rival} and a seed of the proposed model"),
            },
        });
    };
    ratio(
        "challenging: the proposed model's overall MSE is at most 0.35x PoseKalman's (the paper: 0.38x)",
        "posekalman",
        0.35,
        |m| m.overall_m2,
        mse,
        true,
    );
    ratio(
        "challenging: the proposed model's overall MSE is at most 0.16x Kalman's (the paper: 0.16x)",
        "kalman",
        0.16,
        |m| m.overall_m2,
        mse,
        true,
    );
    ratio(
        "challenging: the proposed model's IoU is at least 1.17x PoseKalman's (the paper: 1.17x)",
        "posekalman",
        1.17,
        |m| m.permutation_iou,
        iou,
        false,
    );
    let claim =
        "challenging: the proposed model's IoU is above the raw ranges' by more than the spread over training seeds";
    out.push(match of("raw") {
        Some(raw) if n >= 2 => Check {
            claim,
            verdict: verdict(iou - raw.permutation_iou > iou_sd),
            evidence: format!(
                "proposed {iou:.3} ± {iou_sd:.3} over {n} seeds (MSE {mse:.4} ± {mse_sd:.4}), raw {:.3}",
                raw.permutation_iou
            ),
        },
        _ => {
            Check { claim, verdict: "not evaluated", evidence: "needs raw and two seeds of the proposed model".into() }
        }
    });
    out
}

/// Beyond the paper: mapping with the proposed model's own variances
/// (learned weights) gives an IoU at least as high as the simulator's oracle
/// NLOS labels, and higher than uniform weights.
pub fn weights_check(challenging: &Report) -> Check {
    let ious = method(challenging, "proposed").filter(|_| challenging.oracle).and_then(|m| {
        let learned = m.eval.map_learned.as_ref()?;
        Some((m.eval.map_uniform.iou_mean, m.eval.map.iou_mean, learned.iou_mean))
    });
    let gain = method(challenging, "proposed").and_then(|m| m.eval.learned_iou_gain);
    weights_verdict(ious, gain.as_ref())
}

/// [`weights_check`] on the (uniform, oracle, learned) IoUs; the verdict is
/// on the means, as the issue states it, and the evidence gives the paired
/// intervals of the gains where they were measured.
fn weights_verdict(ious: Option<(f64, f64, f64)>, gain: Option<&WeightGain>) -> Check {
    let claim = "challenging, beyond the paper: the proposed model's learned weights map at least as well as oracle weights and better than uniform (IoU)";
    let interval = |i: &Interval, n: usize| format!("{} over {n} episodes", i.signed());
    match ious {
        Some((u, o, l)) => Check {
            claim,
            verdict: verdict(l >= o && l > u),
            evidence: format!(
                "IoU uniform {u:.3}, oracle {o:.3}, learned {l:.3}{}",
                gain.map_or(String::new(), |g| format!(
                    "; paired gain (95 % bootstrap) over oracle {}, over uniform {}",
                    interval(&g.over_map, g.over_map_pairs),
                    interval(&g.over_uniform, g.over_uniform_pairs)
                ))
            ),
        },
        None => Check {
            claim,
            verdict: "not evaluated",
            evidence: "needs the proposed model with the uncertainty output, and oracle labels".into(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pretraining_must_beat_the_seed_spread() {
        assert_eq!(seeds_check(&[0.66, 0.67, 0.68], &[0.93, 0.94, 0.95]).verdict, "holds");
        // Better on average, but inside the noise.
        assert_eq!(seeds_check(&[1.29, 1.10, 1.45], &[1.28, 1.35, 1.40]).verdict, "differs");
        assert_eq!(seeds_check(&[0.66], &[0.93]).verdict, "not evaluated");
    }

    fn figures(name: &str, overall: f64, nlos: f64, iou: f64, scale: f64) -> Figures {
        Figures {
            name: name.into(),
            overall_m2: overall,
            nlos_m2: nlos,
            permutation_iou: iou,
            permutation_std_m2: if name == PROPOSED || name.contains("kalman") { 0.0 } else { overall },
            dropout: [0.1, 0.5].iter().map(|&l| (l, overall * (1.0 + scale * l))).collect(),
            pose_noise: [0.25, 0.5].iter().map(|&l| (l, overall * (1.0 + scale * l))).collect(),
        }
    }

    fn paper_like() -> Vec<Figures> {
        vec![
            figures("raw", 6.6, 8.1, 0.20, 0.0),
            figures("kalman", 4.1, 4.8, 0.26, 0.0),
            figures("mlp", 3.0, 3.5, 0.25, 60.0),
            figures("posemlp", 2.0, 2.4, 0.22, 90.0),
            figures("posekalman", 1.8, 2.1, 0.29, 0.5),
            figures(PROPOSED, 0.669, 0.707, 0.313, 0.6),
        ]
    }

    const PAPER_ABLATION: [(&str, f64); 4] =
        [("Full model", 0.669), ("w/o pretraining", 0.937), ("w/o context", 1.079), ("w/o pose", 6.810)];

    #[test]
    fn the_papers_own_figures_pass_every_claim() {
        let checks = proposed_checks(&paper_like(), &PAPER_ABLATION);
        assert_eq!(checks.len(), 6);
        for c in &checks {
            assert_eq!(c.verdict, "holds", "{}: {}", c.claim, c.evidence);
        }
    }

    #[test]
    fn the_margins_hold_at_the_papers_ratios_and_fail_past_them() {
        let verdicts = |mse: &[f64], iou: &[f64]| -> Vec<&'static str> {
            margin_checks(&paper_like(), mse, iou).iter().map(|c| c.verdict).collect()
        };
        assert_eq!(verdicts(&[0.60, 0.61, 0.62], &[0.34, 0.345, 0.35]), ["holds", "holds", "holds", "holds"]);
        // The paper's own figures: 0.669 / 1.8 = 0.37x PoseKalman is past 0.35x.
        assert_eq!(verdicts(&[0.669], &[0.313])[..3], ["differs", "differs", "differs"]);
        // One seed has no spread: the raw-IoU claim is not evaluated.
        assert_eq!(verdicts(&[0.5], &[0.4])[3], "not evaluated");
        // Above raw on average, but inside the seeds' spread.
        assert_eq!(verdicts(&[0.5, 0.5, 0.5], &[0.15, 0.35, 0.25])[3], "differs");
        assert!(verdicts(&[], &[]).iter().all(|v| *v == "not evaluated"));
    }

    #[test]
    fn learned_weights_must_reach_the_oracle_and_pass_uniform() {
        assert_eq!(weights_verdict(Some((0.271, 0.274, 0.281)), None).verdict, "holds");
        assert_eq!(weights_verdict(Some((0.260, 0.270, 0.245)), None).verdict, "differs");
        assert_eq!(weights_verdict(Some((0.280, 0.270, 0.275)), None).verdict, "differs");
        assert_eq!(weights_verdict(None, None).verdict, "not evaluated");
        let i = |mean: f64| Interval { mean, lo: mean - 0.002, hi: mean + 0.003, resamples: 1000 };
        let gain =
            WeightGain { over_map: i(0.007), over_map_pairs: 210, over_uniform: i(0.010), over_uniform_pairs: 212 };
        let check = weights_verdict(Some((0.271, 0.274, 0.281)), Some(&gain));
        assert!(
            check.evidence.contains("over oracle +0.0070 [+0.0050, +0.0100] over 210 episodes"),
            "{}",
            check.evidence
        );
    }

    #[test]
    fn each_claim_differs_when_its_figure_says_so() {
        let verdicts = |methods: &[Figures], ablation: &[(&str, f64)]| -> Vec<&'static str> {
            proposed_checks(methods, ablation).iter().map(|c| c.verdict).collect()
        };
        // PoseKalman better on NLOS only.
        let mut m = paper_like();
        m[4].nlos_m2 = 0.5;
        assert_eq!(verdicts(&m, &PAPER_ABLATION), ["holds", "differs", "holds", "holds", "holds", "holds"]);
        // Raw maps better: the IoU claim fails.
        let mut m = paper_like();
        m[0].permutation_iou = 0.4;
        assert_eq!(verdicts(&m, &PAPER_ABLATION)[2], "differs");
        // Not flat under permutation.
        let mut m = paper_like();
        m[5].permutation_std_m2 = 0.01;
        assert_eq!(verdicts(&m, &PAPER_ABLATION)[3], "differs");
        // PoseKalman more accurate at 0.5 m pose noise.
        let mut m = paper_like();
        m[5].pose_noise[1].1 = 2.5;
        let checks = proposed_checks(&m, &PAPER_ABLATION);
        assert_eq!(checks[4].verdict, "differs");
        assert!(checks[4].evidence.contains("posekalman"), "{}", checks[4].evidence);
        // Pretraining that does not help.
        let ablation = [("Full model", 1.291), ("w/o pretraining", 1.276), ("w/o context", 1.320), ("w/o pose", 7.8)];
        assert_eq!(verdicts(&paper_like(), &ablation)[5], "differs");
        // Without the proposed model nothing is evaluated.
        let m: Vec<Figures> = paper_like().into_iter().filter(|f| f.name != PROPOSED).collect();
        assert!(verdicts(&m, &[])[..5].iter().all(|v| *v == "not evaluated"));
    }
}
