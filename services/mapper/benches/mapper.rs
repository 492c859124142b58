//! The two costs the pipeline pays: one online update of an anchor holding
//! 1000 observations (per bin, per anchor, on the real-time path), and the
//! batch solve of a whole episode (T = 250, 8 anchors; the offline evaluation).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use mapper::{OnlineAnchor, RangeObservation, SolverOptions, localise_episode};
use ndarray::{Array1, Array2};

/// Tag position at step `t` of `steps`: a gentle S-bend, 100 m long.
fn tag_m(t: usize, steps: usize) -> [f64; 2] {
    let s = t as f64 / steps as f64;
    [-50.0 + 100.0 * s, 6.0 * (4.0 * s).sin()]
}

/// Deterministic bounded range error, metres.
fn wobble_m(t: usize, slot: usize) -> f64 {
    0.3 * (1.3 * t as f64 + slot as f64).sin() * (0.17 * t as f64).cos()
}

fn range_m(tag: [f64; 2], anchor: [f64; 2]) -> f64 {
    (tag[0] - anchor[0]).hypot(tag[1] - anchor[1])
}

fn online_update(c: &mut Criterion) {
    let anchor = [12.0, 9.0];
    let steps = 1000;
    let mut online = OnlineAnchor::with_capacity(steps + 1, SolverOptions::default());
    for t in 0..steps {
        let tag = tag_m(t, steps);
        online
            .push(RangeObservation {
                tag_m: tag,
                range_m: range_m(tag, anchor) + wobble_m(t, 0),
                height_m: 0.0,
                weight: 1.0,
            })
            .unwrap();
    }
    online.update();
    // Steady state: warm from the previous estimate, as after each new bin; the
    // cost is the same passes over 1000 observations whether or not one is new.
    c.bench_function("online_update_1000_obs", |b| {
        b.iter(|| black_box(online.update()));
    });
}

fn episode_batch(c: &mut Criterion) {
    let (steps, slots) = (250, 8);
    let anchors: Vec<[f64; 2]> =
        (0..slots).map(|i| [-40.0 + 11.0 * i as f64, if i % 2 == 0 { 8.0 } else { -7.0 }]).collect();
    let pose = Array2::from_shape_fn((steps, 2), |(t, k)| tag_m(t, steps)[k] as f32);
    let range =
        Array2::from_shape_fn((steps, slots), |(t, i)| (range_m(tag_m(t, steps), anchors[i]) + wobble_m(t, i)) as f32);
    let weight = Array2::from_shape_fn((steps, slots), |(t, i)| if (t + i) % 9 == 0 { 0.0f32 } else { 1.0 });
    let valid = Array1::from_elem(slots, 1u8);
    let heights = Array1::zeros(slots);
    let options = SolverOptions::default();
    c.bench_function("episode_batch_T250_N8", |b| {
        b.iter(|| {
            black_box(
                localise_episode(
                    pose.view(),
                    None,
                    range.view(),
                    weight.view(),
                    valid.view(),
                    heights.view(),
                    &options,
                )
                .unwrap(),
            )
        });
    });
}

criterion_group!(benches, online_update, episode_batch);
criterion_main!(benches);
