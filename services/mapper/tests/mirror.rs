//! A cone that the online mapper once put on the mirror side of the pass,
//! 13 m from the truth, although the truth fitted its ranges far better:
//! cone 60302 of held-out site 1000015 (`conemap-lab eval-drives`, seed 1), the
//! default model's ranges exactly as the live mapper took them, one per bin.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use mapper::{Loss, OnlineAnchor, RangeObservation, SolverOptions};

/// The truth `[east, north]`, the height difference and the observations.
fn recorded() -> ([f64; 2], Vec<RangeObservation>) {
    let text = include_str!("data/mirror-site-1000015.csv");
    let mut lines = text.lines().filter(|l| !l.is_empty());
    let numbers =
        |l: &str| l.trim_start_matches("# ").split(',').map(|v| v.parse::<f64>().unwrap()).collect::<Vec<_>>();
    let _about = lines.next();
    let _names = lines.next();
    let head = numbers(lines.next().unwrap());
    let _columns = lines.next();
    let obs = lines
        .map(|l| {
            let v = numbers(l);
            RangeObservation { tag_m: [v[0], v[1]], range_m: v[2], height_m: head[2], weight: 1.0 }
        })
        .collect();
    ([head[0], head[1]], obs)
}

#[test]
fn a_fit_on_the_mirror_side_of_the_pass_crosses_over_when_the_other_side_fits_better() {
    let (truth, obs) = recorded();
    assert_eq!(obs.len(), 474);
    let mut online = OnlineAnchor::with_capacity(obs.len(), SolverOptions::default().with_loss(Loss::Huber));
    for o in &obs {
        online.push(*o).unwrap();
        online.update();
    }
    let at = online.update().position_m().expect("a fit");
    let error = (at[0] - truth[0]).hypot(at[1] - truth[1]);
    assert!(error < 0.5, "the fit is at the truth, not its mirror 13 m away: {at:?}, {error:.3} m off");
}
