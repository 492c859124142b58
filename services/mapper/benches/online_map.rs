//! One bin through the online map (every cone in range updated, the
//! polygon remade) at 12, 32 and 64 anchors in range, after 300 bins of a
//! pass (each cone holding 300 observations): the mapper's real-time cost as
//! a long closure comes into reach, with and without the side gate. And 12
//! anchors in range after a day's drive past 15 zones of 12 cones each, all
//! retired into the store: what the cones mapped before cost a bin in range;
//! and the first of those zones passed again on the way back, its cones
//! resumed with their first pass's observations: what a second pass costs.
//! `cargo bench -p mapper --bench online_map`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use ipc_types::DenoisedBin;
use mapper::SolverOptions;
use mapper::map::{Heights, MapSnapshot, OnlineMap};

/// Bin `k` of a drive past `n` cones 3 m apart along a line 4 m to the side.
fn bin(k: u64, n: usize) -> DenoisedBin {
    zone_bin(k, n, 0)
}

/// Bin `k` of a drive past zone `z`: `n` cones (radio ids of their own) 3 m
/// apart along a line 4 m to the side, 2 km along the road from zone `z - 1`.
fn zone_bin(k: u64, n: usize, z: u32) -> DenoisedBin {
    let mut b = DenoisedBin::default();
    let along = 2000.0 * f64::from(z);
    let tag = [along - 30.0 + 0.5 * k as f64, 0.0];
    b.bin.index = k;
    b.bin.header.t_sensor_nanos = (k + 1) * 100_000_000;
    b.bin.has_pose = 1;
    b.bin.tag_m = tag;
    for s in 0..n {
        let cone = [along + 3.0 * s as f64 - 60.0, 4.0];
        let d = (tag[0] - cone[0]).hypot(tag[1] - cone[1]) + 0.05 * ((k as f64) * 1.3 + s as f64).sin();
        b.bin.owned[s] = 1;
        b.bin.mask[s] = 1;
        b.bin.anchor_id[s] = 100 + 1000 * z + s as u32;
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

/// Bench `label`: the default map restored from `saved` (untimed), then
/// its update by `next`.
fn bench_next(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    label: String,
    saved: &MapSnapshot,
    next: &DenoisedBin,
) {
    group.bench_function(BenchmarkId::from_parameter(label), |b| {
        b.iter_batched(
            || {
                let mut m = OnlineMap::new(SolverOptions::default(), Heights::default());
                m.restore(saved).unwrap();
                m
            },
            |mut m| {
                black_box(m.update(next));
                m
            },
            BatchSize::SmallInput,
        );
    });
}

fn update_after_a_day(c: &mut Criterion) {
    let mut group = c.benchmark_group("online_map_bin");
    // The measured zone comes after `behind` zones, each passed in 300 bins;
    // `again`: the first zone, passed a second time after them.
    for (behind, again) in [(0u32, false), (15, false), (15, true)] {
        let mut map = OnlineMap::new(SolverOptions::default(), Heights::default());
        let mut k = 0;
        let zones: Vec<u32> = (0..=behind).chain(again.then_some(0)).collect();
        for &z in &zones {
            for _ in 0..300 {
                map.update(&zone_bin(k % 300, 12, z));
                k += 1;
            }
        }
        let retired = map.state().cones_retired().len();
        assert_eq!(retired, 12 * behind as usize, "every zone behind is in the store");
        let last = *zones.last().unwrap();
        let saved = map.snapshot();
        let next = zone_bin(300, 12, last);
        let label = if again {
            format!("12_anchors_second_pass_{retired}_retired")
        } else {
            format!("12_anchors_{retired}_retired")
        };
        bench_next(&mut group, label, &saved, &next);
    }
    group.finish();
}

/// A bin's cost beside its solve: one cone 20 bins into its pass (a solve of
/// a few microseconds), with nothing or 180 cones in the retired store.
fn overhead_after_a_day(c: &mut Criterion) {
    let mut group = c.benchmark_group("online_map_bin");
    for behind in [0u32, 15] {
        let mut map = OnlineMap::new(SolverOptions::default(), Heights::default());
        for z in 0..behind {
            for k in 0..300 {
                map.update(&zone_bin(k, 12, z));
            }
        }
        for k in 0..20 {
            map.update(&zone_bin(k, 1, behind));
        }
        let retired = map.state().cones_retired().len();
        assert_eq!(retired, 12 * behind as usize, "every zone behind is in the store");
        let saved = map.snapshot();
        let next = zone_bin(20, 1, behind);
        bench_next(&mut group, format!("1_anchor_{retired}_retired"), &saved, &next);
    }
    group.finish();
}

criterion_group!(benches, update_by_anchors, update_after_a_day, overhead_after_a_day);
criterion_main!(benches);
