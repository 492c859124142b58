//! One streaming step of the paper's model at 12 anchors, H = 64 and 256
//! (the targets: under 40 us and 300 us; PyTorch eager ~135 us and
//! ~500 us on this machine), and of the shipped size (H = 64) at 12, 32 and
//! 64 anchors in range (the live pipeline's slot limit, `formats::MAX_SLOTS`).
//! `cargo bench -p denoisers --bench stream`.

// A benchmark that cannot set up should stop.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use denoisers::proposed::{ProposedConfig, ProposedWeights, StreamNet};

const N: usize = 12;

/// The paper's model at hidden size `hidden`, seeded weights.
fn config(hidden: usize) -> ProposedConfig {
    ProposedConfig {
        hidden,
        decoder_hidden: hidden,
        same_step_feature: true,
        pose_encoding: Default::default(),
        target: Default::default(),
        range_step: false,
        uncertainty: false,
        calibration_input: false,
    }
}

/// Steps of `stream` with `n` anchors in range, `spacing` metres apart in
/// range, the tag moving along a line.
fn bench_steps(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    id: String,
    stream: &StreamNet,
    n: usize,
    spacing: f32,
) {
    let mut state = stream.state(n);
    let d: Vec<f32> = (0..n).map(|s| 5.0 + spacing * s as f32).collect();
    let mask = vec![1.0f32; n];
    let mut out = vec![0.0f32; n];
    let mut t = 0u32;
    group.bench_function(BenchmarkId::from_parameter(id), |b| {
        b.iter(|| {
            t = t.wrapping_add(1);
            let pose = [0.1 * (t % 500) as f32, 2.0];
            stream.step(&mut state, pose, &d, &mask, &mut out);
            std::hint::black_box(&out);
        });
    });
}

fn step(c: &mut Criterion) {
    let mut group = c.benchmark_group("proposed_stream_step_12_anchors");
    for hidden in [64usize, 256] {
        let stream = StreamNet::new(&ProposedWeights::seeded(&config(hidden), 1), &config(hidden));
        bench_steps(&mut group, format!("H={hidden}"), &stream, N, 3.0);
    }
    group.finish();
}

/// The shipped model's size at `n` anchors in range: what a bin costs as a
/// long closure comes into reach.
fn step_by_anchors(c: &mut Criterion) {
    let mut group = c.benchmark_group("proposed_stream_step_H64");
    let stream = StreamNet::new(&ProposedWeights::seeded(&config(64), 1), &config(64));
    for n in [12usize, 32, 64] {
        bench_steps(&mut group, format!("{n}_anchors"), &stream, n, 1.5);
    }
    group.finish();
}

criterion_group!(benches, step, step_by_anchors);
criterion_main!(benches);
