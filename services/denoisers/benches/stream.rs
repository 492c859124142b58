//! One streaming step of the paper's model at 12 anchors, H = 64 and 256
//! (the targets: under 40 us and 300 us; PyTorch eager ~135 us and
//! ~500 us on this machine). `cargo bench -p denoisers --bench stream`.

// A benchmark that cannot set up should stop.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use burn::tensor::Device;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use denoisers::proposed::{ProposedConfig, ProposedNet, StreamNet};

const N: usize = 12;

fn step(c: &mut Criterion) {
    let mut group = c.benchmark_group("proposed_stream_step_12_anchors");
    for hidden in [64usize, 256] {
        let config = ProposedConfig {
            hidden,
            decoder_hidden: hidden,
            same_step_feature: true,
            pose_encoding: Default::default(),
            target: Default::default(),
            range_step: false,
            uncertainty: false,
            calibration_input: false,
        };
        let net = ProposedNet::seeded(&config, &Device::flex(), 1);
        let stream = StreamNet::from_net(&net);
        let mut state = stream.state(N);
        let d: Vec<f32> = (0..N).map(|s| 5.0 + 3.0 * s as f32).collect();
        let mask = [1.0f32; N];
        let mut out = [0.0f32; N];
        let mut t = 0u32;
        group.bench_function(BenchmarkId::from_parameter(format!("H={hidden}")), |b| {
            b.iter(|| {
                t = t.wrapping_add(1);
                let pose = [0.1 * (t % 500) as f32, 2.0];
                stream.step(&mut state, pose, &d, &mask, &mut out);
                std::hint::black_box(&out);
            });
        });
    }
    group.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
