//! The dataset format on simulated episodes: written, read back and
//! validated through `formats`, with the simulator as the source of data.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use formats::dataset::Dataset;
use ndarray::Array3;
use sim_feeder::preset::Regime;

fn small() -> Dataset {
    sim_feeder::regime::builtin_sample(Regime::Challenging, 21, 6).expect("preset")
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("conemap-dataset-{}-{name}", std::process::id()))
}

#[test]
fn npz_round_trip() {
    let data = small();
    let path = temp("rt.npz");
    data.write_npz(&path).expect("write");
    let back = Dataset::read_npz(&path).expect("read");
    assert_eq!(back, data);
    std::fs::remove_file(path).expect("cleanup");
}

#[test]
fn permuted_slots_still_read_correctly() {
    let data = small();
    let perm: Vec<usize> = (0..12).rev().collect();
    let permuted = data.permute_slots(&perm);
    permuted.validate(Path::new("permuted")).expect("valid after permutation");
    // Real anchors now sit in the last slots; slot_valid says so.
    assert_eq!(permuted.slot_valid[[0, 11]], 1);
    assert_eq!(permuted.d_obs[[0, 7, 11]], data.d_obs[[0, 7, 0]]);
    let (a, b) = (sim_feeder::stats::compute(&permuted), sim_feeder::stats::compute(&data));
    assert_eq!(
        (a.nlos_share, a.coverage, a.overall.samples, a.overall.p99_m),
        (b.nlos_share, b.coverage, b.overall.samples, b.overall.p99_m)
    );
    // Only the summation order differs.
    assert!((a.overall.mse_m2 - b.overall.mse_m2).abs() < 1e-9 * b.overall.mse_m2);
}

#[test]
fn broken_data_is_named() {
    let data = small();
    let p = Path::new("broken.npz");
    let mut d = data.clone();
    d.d_obs[[1, 2, 0]] = f32::NAN;
    let err = d.validate(p).expect_err("NaN").to_string();
    assert!(err.contains("broken.npz") && err.contains("d_obs") && err.contains("[1, 2, 0]"), "{err}");

    let mut d = data.clone();
    let (e, t, s) = (0, 3, 1);
    d.mask[[e, t, s]] = 0;
    d.d_obs[[e, t, s]] = 5.0;
    let err = d.validate(p).expect_err("range without mask").to_string();
    assert!(err.contains("where mask is 0"), "{err}");

    let mut d = data.clone();
    d.nlos = Array3::zeros((6, 10, 12));
    let err = d.validate(p).expect_err("shape").to_string();
    assert!(err.contains("`nlos`") && err.contains("[6, 10, 12]"), "{err}");

    let mut d = data.clone();
    d.n_anchors[2] += 1;
    assert!(d.validate(p).expect_err("count").to_string().contains("n_anchors"));

    let mut d = data;
    d.mask[[0, 0, 11]] = 1;
    assert!(d.validate(p).expect_err("padded").to_string().contains("padded slot"));
}

#[test]
fn a_sites_dataset_splits_by_layout_id_and_its_truth_is_the_slant_range() {
    use sim_feeder::generate::{SitesRequest, generate_sites};
    use sim_feeder::sites::{FINAL_TEST_LAYOUTS_FROM, TEST_LAYOUTS_FROM};
    let base = sim_feeder::preset::FieldPreset::builtin().expect("preset");
    let request = SitesRequest { train: 3, val: 1, test: 2, seed: 5, target: formats::RangeTarget::Close };
    let (dir, again) = (temp("sites"), temp("sites-again"));
    let bar = indicatif::ProgressBar::hidden();
    let generated = generate_sites(&base, "built-in", request, &dir, &bar).expect("generate");
    let read = |name: &str| Dataset::read_npz(&dir.join(name)).expect(name);
    let (train, val, test) = (read("train.npz"), read("val.npz"), read("test.npz"));
    assert_eq!(generated.test, test);
    assert_eq!(generated.sizes, [train.shape().episodes, val.shape().episodes, test.shape().episodes]);
    let layouts = |d: &Dataset| d.layout.iter().map(|&l| u64::from(l)).collect::<std::collections::BTreeSet<u64>>();
    assert_eq!(layouts(&train), (0..3).collect(), "every train layout has episodes");
    assert_eq!(layouts(&val), [TEST_LAYOUTS_FROM].into(), "validation from the validation range");
    assert_eq!(
        layouts(&test),
        (FINAL_TEST_LAYOUTS_FROM..FINAL_TEST_LAYOUTS_FROM + 2).collect(),
        "test from the test range"
    );
    // Half the drives are calibrated: their slots say so, the others' do not.
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("meta.json")).expect("meta")).expect("json");
    let calibrated_drives: u64 =
        meta["calibrated_drives"].as_array().expect("counts").iter().filter_map(|v| v.as_u64()).sum();
    let calibrated_layouts: std::collections::BTreeSet<u64> = [&train, &val, &test]
        .iter()
        .flat_map(|d| {
            (0..d.shape().episodes)
                .filter(|&e| d.calibrated.row(e).iter().any(|&c| c == 1))
                .map(|e| u64::from(d.layout[e]))
        })
        .collect();
    assert_eq!(calibrated_layouts.len() as u64, calibrated_drives);
    for d in [&train, &val, &test] {
        for e in 0..d.shape().episodes {
            let drive = sim_feeder::sites::draw(u64::from(d.layout[e]), &base);
            let want =
                if drive.calibrated { d.slot_valid.row(e).to_owned() } else { ndarray::Array1::zeros(d.shape().slots) };
            assert_eq!(d.calibrated.row(e), want, "episode {e} of layout {}", d.layout[e]);
        }
    }
    // Slant truth: d_gt^2 = |pose - anchor|^2 + height^2, and the heights are the drives'.
    let mut heights = std::collections::BTreeSet::new();
    for d in [&train, &val, &test] {
        for ((e, t, s), &gt) in d.d_gt.indexed_iter() {
            if d.slot_valid[[e, s]] == 0 {
                continue;
            }
            let planar = f64::from(d.pose[[e, t, 0]] - d.anchors[[e, s, 0]])
                .hypot(f64::from(d.pose[[e, t, 1]] - d.anchors[[e, s, 1]]));
            let h = f64::from(d.height[[e, s]]);
            assert!((f64::from(gt) - planar.hypot(h)).abs() < 1e-3, "episode {e} step {t} slot {s}");
            heights.insert((h * 1000.0).round() as i64);
        }
    }
    assert!(heights.len() > 5 && heights.iter().any(|&h| h.abs() > 300), "{heights:?}");
    // Episodes where nothing was ranged are left out.
    assert!(train.mask.outer_iter().all(|e| e.iter().any(|&m| m == 1)));
    // The same seed gives the same bytes.
    generate_sites(&base, "built-in", request, &again, &bar).expect("again");
    for name in ["train.npz", "val.npz", "test.npz", "meta.json"] {
        assert_eq!(std::fs::read(dir.join(name)).ok(), std::fs::read(again.join(name)).ok(), "{name}");
    }
    let err = generate_sites(&base, "b", SitesRequest { train: 1_000_001, val: 2, ..request }, &temp("x"), &bar)
        .expect_err("into the validation ids")
        .to_string();
    assert!(err.contains("past their id range"), "{err}");
    for d in [dir, again] {
        std::fs::remove_dir_all(d).expect("cleanup");
    }
}

#[test]
fn concatenated_splits_keep_every_array_and_old_files_read_as_planar() {
    let a = small();
    let mut b = small();
    b.height.fill(0.0);
    b.height[[0, 0]] = 1.25;
    let both = Dataset::concat(&[a.clone(), b.clone()]).expect("same shapes");
    assert_eq!(both.select(&(0..6).collect::<Vec<_>>()), a);
    assert_eq!(both.select(&(6..12).collect::<Vec<_>>()), b);
    assert!(Dataset::concat(&[a.clone(), Dataset::zeros(1, 3, 12)]).is_none(), "steps differ");
    // A file written before `height` existed: every array but it.
    let path = temp("old.npz");
    let mut npz = formats::dataset::npz_writer(&path).expect("writer");
    npz.add_array("pose", &a.pose).unwrap();
    npz.add_array("d_obs", &a.d_obs).unwrap();
    npz.add_array("mask", &a.mask).unwrap();
    npz.add_array("d_gt", &a.d_gt).unwrap();
    npz.add_array("nlos", &a.nlos).unwrap();
    npz.add_array("burst", &a.burst).unwrap();
    npz.add_array("anchors", &a.anchors).unwrap();
    npz.add_array("slot_valid", &a.slot_valid).unwrap();
    npz.add_array("n_anchors", &a.n_anchors).unwrap();
    npz.add_array("layout", &a.layout).unwrap();
    npz.add_array("episode", &a.episode).unwrap();
    npz.finish().unwrap();
    let old = Dataset::read_npz(&path).expect("old file");
    assert_eq!(old, a);
    assert!(old.height.iter().all(|&h| h == 0.0));
    std::fs::remove_file(path).expect("cleanup");
    // A padded slot with a height is named.
    let mut bad = small();
    let padded = (0..12).find(|&s| bad.slot_valid[[0, s]] == 0).expect("a padded slot");
    bad.height[[0, padded]] = 0.5;
    assert!(bad.validate(Path::new("h")).expect_err("padded").to_string().contains("height"));
}
