//! One episode (T = 250 bins, 12 anchors, the challenging regime) through
//! the paper's model, H = 64 and 256: by the packed kernel that `denoisers`
//! runs (what `eval`, `reproduce` and the live service use), and by the batch
//! pass on burn that training runs (what `eval` used before the denoisers
//! dropped burn). `cargo bench -p training --bench episode`.

// A benchmark that cannot set up should stop.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use burn::tensor::Device;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use denoisers::proposed::{ProposedConfig, ProposedDenoiser};
use ndarray::Axis;
use range_filters::Denoiser;
use training::nets::ProposedNet;

fn episode(c: &mut Criterion) {
    let data = sim_feeder::regime::builtin_sample(sim_feeder::preset::Regime::Challenging, 3, 1).unwrap();
    let input = range_filters::split::episode(&data, 0, false);
    let mut group = c.benchmark_group(format!("proposed_episode_T{}", input.steps()));
    group.sample_size(20);
    for hidden in [64usize, 256] {
        let config = ProposedConfig { hidden, decoder_hidden: hidden, ..ProposedConfig::paper() };
        let device = Device::flex();
        let net = ProposedNet::seeded(&config, &device, 1);
        let model = ProposedDenoiser::new(net.export(), config, None, Vec::new());
        group.bench_function(BenchmarkId::new("kernel", format!("H={hidden}")), |b| {
            b.iter(|| std::hint::black_box(model.denoise(&input)));
        });
        let pose = input.pose.insert_axis(Axis(0));
        let mask = input.mask.mapv(f32::from).insert_axis(Axis(0));
        group.bench_function(BenchmarkId::new("burn_batch", format!("H={hidden}")), |b| {
            b.iter(|| {
                std::hint::black_box(net.denoise(pose, input.d_obs.insert_axis(Axis(0)), mask.view(), None, &device).0)
            });
        });
    }
    group.finish();
}

criterion_group!(benches, episode);
criterion_main!(benches);
