//! One bin through the online map (every cone in range updated, the
//! polygon remade) at 12, 32 and 64 anchors in range, after 300 bins of a
//! pass (each cone holding 300 observations): the mapper's real-time cost as
//! a long closure comes into reach, with and without the side gate.
//! `cargo bench -p mapper-service --bench online_map`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use ipc_types::DenoisedBin;
use mapper::SolverOptions;
use mapper_service::online::{Heights, OnlineMap};

/// Bin `k` of a drive past `n` cones 3 m apart along a line 4 m to the side.
fn bin(k: u64, n: usize) -> DenoisedBin {
    let mut b = DenoisedBin::default();
    let tag = [-30.0 + 0.5 * k as f64, 0.0];
    b.bin.index = k;
    b.bin.header.t_sensor_nanos = (k + 1) * 100_000_000;
    b.bin.has_pose = 1;
    b.bin.tag_m = tag;
    for s in 0..n {
        let cone = [3.0 * s as f64 - 60.0, 4.0];
        let d = (tag[0] - cone[0]).hypot(tag[1] - cone[1]) + 0.05 * ((k as f64) * 1.3 + s as f64).sin();
        b.bin.owned[s] = 1;
        b.bin.mask[s] = 1;
        b.bin.anchor_id[s] = 100 + s as u32;
        b.bin.range_m[s] = d as f32;
        b.bin.range_tag_m[s] = tag;
        b.denoised_m[s] = d as f32;
    }
    b.passthrough = 1;
    b
}

fn update_by_anchors(c: &mut Criterion) {
    let mut group = c.benchmark_group("online_map_bin");
    // The default map, and the same without the side gate (its cost: a
    // mirror test of every cone at every update).
    for (gate, label) in [(None, ""), (Some(0.0), "_ungated")] {
        for n in [12usize, 32, 64] {
            let fresh = || {
                let m = OnlineMap::new(SolverOptions::default(), Heights::default());
                match gate {
                    Some(g) => m.with_side_gate(g),
                    None => m,
                }
            };
            let mut map = fresh();
            for k in 0..300 {
                map.update(&bin(k, n));
            }
            // Every measured update starts from the same 300 bins (restored, untimed).
            let saved = map.snapshot();
            let next = bin(300, n);
            group.bench_function(BenchmarkId::from_parameter(format!("{n}_anchors{label}")), |b| {
                b.iter_batched(
                    || {
                        let mut m = fresh();
                        m.restore(&saved).unwrap();
                        m
                    },
                    |mut m| {
                        black_box(m.update(&next));
                        m
                    },
                    BatchSize::SmallInput,
                );
            });
        }
    }
    group.finish();
}

criterion_group!(benches, update_by_anchors);
criterion_main!(benches);
