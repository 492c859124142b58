//! Structural guarantees of the paper's model (SPEC section 3): permutation
//! equivariance, mask gating, non-negative output, and the inference kernel
//! (`denoisers`' `StreamNet`, which the product runs) equal to the batch pass
//! training runs on burn.

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use burn::tensor::Device;
use denoisers::proposed::{ProposedConfig, StreamNet, StreamState};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use training::nets::ProposedNet;

const T: usize = 30;
const N: usize = 12;

/// A random episode: pose [T,2], ranges and mask [T,N], slots 9.. padded.
/// Poses [T,2], ranges [T,N] and mask [T,N], flattened.
type Episode = (Vec<f32>, Vec<f32>, Vec<f32>);

fn episode(seed: u64) -> Episode {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pose: Vec<f32> = (0..T * 2).map(|k| (k / 2) as f32 * 0.1 + rng.random_range(-0.05..0.05)).collect();
    let mut d = vec![0.0; T * N];
    let mut m = vec![0.0; T * N];
    for t in 0..T {
        for s in 0..9 {
            if rng.random_range(0.0..1.0) < 0.85 {
                m[t * N + s] = 1.0;
                d[t * N + s] = rng.random_range(2.0..60.0);
            }
        }
    }
    (pose, d, m)
}

fn net(config: ProposedConfig) -> (ProposedNet, Device) {
    let device = Device::flex();
    (ProposedNet::seeded(&config, &device, 3), device)
}

/// The kernel of `net`'s weights.
fn kernel(net: &ProposedNet, config: &ProposedConfig) -> StreamNet {
    StreamNet::new(&net.export(), config)
}

/// (same-step feature, range step) variants of the network.
const VARIANTS: [(bool, bool); 3] = [(false, false), (true, false), (true, true)];

fn small() -> ProposedConfig {
    // The paper's network (absolute pose, the close as target), tiny.
    ProposedConfig { hidden: 16, decoder_hidden: 16, same_step_feature: true, ..ProposedConfig::paper() }
}

fn batch(net: &ProposedNet, device: &Device, (pose, d, m): &Episode) -> Vec<f32> {
    let a3 = |v: &Vec<f32>, last: usize| ndarray::Array3::from_shape_vec((1, T, last), v.clone()).unwrap();
    let out = net.denoise(a3(pose, 2).view(), a3(d, N).view(), a3(m, N).view(), None, device).0;
    out.into_iter().collect()
}

/// Slot `s` of the result is slot `perm[s]` of the input, at every step.
fn permute(v: &[f32], perm: &[usize]) -> Vec<f32> {
    (0..T).flat_map(|t| perm.iter().map(move |&p| v[t * N + p])).collect()
}

#[test]
fn output_is_equivariant_to_slot_permutations() {
    for (same_step_feature, range_step) in VARIANTS {
        let (net, device) = net(ProposedConfig { same_step_feature, range_step, ..small() });
        let ep = episode(1);
        let base = batch(&net, &device, &ep);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..5 {
            let mut perm: Vec<usize> = (0..N).collect();
            rand::seq::SliceRandom::shuffle(perm.as_mut_slice(), &mut rng);
            let permuted = (ep.0.clone(), permute(&ep.1, &perm), permute(&ep.2, &perm));
            let out = batch(&net, &device, &permuted);
            for (a, b) in out.iter().zip(permute(&base, &perm)) {
                // Only the summation order of the masked mean differs.
                assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{a} vs {b}");
            }
        }
    }
}

#[test]
fn masked_slots_output_zero_and_influence_nothing() {
    for range_step in [false, true] {
        let (net, device) = net(ProposedConfig { range_step, ..small() });
        let ep = episode(2);
        let base = batch(&net, &device, &ep);
        for (o, m) in base.iter().zip(&ep.2) {
            if *m == 0.0 {
                assert_eq!(o.to_bits(), 0f32.to_bits());
            } else {
                assert!(*o >= 0.0 && o.is_finite(), "{o}");
            }
        }
        // Garbage where the mask is 0 changes nothing, bit for bit.
        let mut noisy = ep.clone();
        for (d, m) in noisy.1.iter_mut().zip(&ep.2) {
            if *m == 0.0 {
                *d = 1234.5;
            }
        }
        let out = batch(&net, &device, &noisy);
        assert!(out.iter().zip(&base).all(|(a, b)| a.to_bits() == b.to_bits()), "range step {range_step}");
    }
}

/// Steps `stream` through the episode and checks every output against the batch pass's.
fn assert_stream_matches(stream: &StreamNet, state: &mut StreamState, ep: &Episode, base: &[f32]) {
    let mut out = [0.0f32; N];
    for t in 0..T {
        let pose = [ep.0[t * 2], ep.0[t * 2 + 1]];
        stream.step(state, pose, &ep.1[t * N..(t + 1) * N], &ep.2[t * N..(t + 1) * N], &mut out);
        for (s, o) in out.iter().enumerate() {
            let b = base[t * N + s];
            assert!((o - b).abs() <= 1e-5 * b.abs().max(1.0), "step {t} slot {s}: {o} vs {b}");
        }
    }
}

#[test]
fn streaming_equals_the_batch_pass() {
    for (same_step_feature, range_step) in VARIANTS {
        let config = ProposedConfig { same_step_feature, range_step, ..small() };
        let (net, device) = net(config);
        let ep = episode(3);
        let base = batch(&net, &device, &ep);
        let stream = kernel(&net, &config);
        let mut state = stream.state(N);
        assert_stream_matches(&stream, &mut state, &ep, &base);
    }
}

#[test]
fn streaming_equals_the_batch_pass_with_the_calibrated_input_and_the_flag_matters() {
    let config = ProposedConfig { range_step: true, calibration_input: true, ..small() };
    let (net, device) = net(config);
    let ep = episode(3);
    let a3 = |v: &Vec<f32>, last: usize| ndarray::Array3::from_shape_vec((1, T, last), v.clone()).unwrap();
    let flags: Vec<f32> = (0..N).map(|s| (s % 2) as f32).collect();
    let calibrated = ndarray::Array2::from_shape_vec((1, N), flags.clone()).unwrap();
    let base: Vec<f32> = net
        .denoise(a3(&ep.0, 2).view(), a3(&ep.1, N).view(), a3(&ep.2, N).view(), Some(calibrated.view()), &device)
        .0
        .into_iter()
        .collect();
    let stream = kernel(&net, &config);
    let mut state = stream.state(N);
    for (s, f) in flags.iter().enumerate() {
        stream.set_calibrated(&mut state, s, *f == 1.0);
    }
    assert_stream_matches(&stream, &mut state, &ep, &base);
    // No flags given: every slot as measured, which is not what the flags said.
    let plain = batch(&net, &device, &ep);
    assert!(plain.iter().zip(&base).zip(&ep.2).any(|((a, b), m)| *m == 1.0 && a != b));
}

#[test]
fn a_reset_slot_starts_from_a_fresh_state() {
    let (net, _) = net(small());
    let stream = kernel(&net, &small());
    let ep = episode(4);
    let mut state = stream.state(N);
    let mut out = [0.0f32; N];
    for t in 0..10 {
        stream.step(
            &mut state,
            [ep.0[t * 2], ep.0[t * 2 + 1]],
            &ep.1[t * N..(t + 1) * N],
            &ep.2[t * N..(t + 1) * N],
            &mut out,
        );
    }
    let before: Vec<Vec<f32>> = (0..N).map(|s| state.slot(s).to_vec()).collect();
    assert!(before[0].iter().any(|v| *v != 0.0), "ten steps leave a state");
    stream.reset_slot(&mut state, 0);
    assert!(state.slot(0).iter().all(|v| *v == 0.0));
    for (s, row) in before.iter().enumerate().skip(1) {
        assert_eq!(state.slot(s), row.as_slice(), "slot {s} keeps its state");
    }
}

#[test]
fn an_epoch_record_survives_json_bit_for_bit() {
    // serde_json without `float_roundtrip` reads this value back one ulp off
    // (a resumed run's history then differed from an uninterrupted one's).
    let record = denoisers::proposed::EpochRecord {
        stage: 2,
        epoch: 6,
        train_loss: 0.46193269699338885,
        val_mse_m2: 2.0784197486066542,
        val_iou: Some(0.6419205903658882),
        train_secs: 92.607701687,
        diagnostics: Some(denoisers::proposed::Diagnostics {
            l_pred: 0.0008741209324,
            l_reconstruct: 0.01238888,
            l_forecast: 0.3721,
            feature_std: 0.2571,
            live_dims: 0.984375,
        }),
    };
    let back: denoisers::proposed::EpochRecord =
        serde_json::from_str(&serde_json::to_string(&record).unwrap()).unwrap();
    assert_eq!(back.train_loss.to_bits(), record.train_loss.to_bits());
    assert_eq!(back, record);
}

/// `model`'s output on `input` (its ranges, and their log-variances where it
/// has them), checked against the batch pass of `net` on burn (the network
/// it was exported from) to 1e-5, and against its own streaming form (the
/// trait's, step by step) bit for bit.
fn matches_batch(
    net: &ProposedNet,
    model: &denoisers::proposed::ProposedDenoiser,
    input: &range_filters::EpisodeInput,
    name: &str,
) -> ndarray::Array2<f32> {
    use ndarray::Axis;
    use range_filters::Denoiser;
    let config = model.file().model;
    let pose = config.pose_encoding.encode_episodes(input.pose.insert_axis(Axis(0)));
    let mask = input.mask.mapv(f32::from).insert_axis(Axis(0));
    let (burn, burn_log_var) =
        net.denoise(pose.view(), input.d_obs.insert_axis(Axis(0)), mask.view(), None, &Device::flex());
    let close = |a: &ndarray::Array2<f32>, b: ndarray::ArrayView2<f32>, what: &str| {
        for ((t, s), v) in a.indexed_iter() {
            let b = b[[t, s]];
            assert!((v - b).abs() <= 1e-5 * b.abs().max(1.0), "{name} {what} step {t} slot {s}: {v} vs {b}");
        }
    };
    let out = model.denoise(input);
    close(&out, burn.index_axis(Axis(0), 0), "range");
    match (model.log_variance(input), burn_log_var) {
        (Some(a), Some(b)) => close(&a, b.index_axis(Axis(0), 0), "log-variance"),
        (None, None) => {}
        (a, b) => panic!("{name}: log-variance from the model {}, from burn {}", a.is_some(), b.is_some()),
    }
    let mut stream = model.streaming(12);
    let mut row = [0.0f32; 12];
    for t in 0..input.steps() {
        stream.step(&input.step(t), &mut row);
        assert_eq!(&row[..input.slots()], out.row(t).as_slice().unwrap(), "{name}: streamed step {t}");
    }
    out
}

#[test]
fn the_denoiser_saves_loads_and_streams_like_its_batch_form() {
    use denoisers::proposed::{ModelError, ProposedDenoiser};
    use range_filters::Denoiser;
    let config = small();
    let (net, _) = net(config);
    let model = ProposedDenoiser::new(net.export(), config, None, Vec::new());
    let data = sim_feeder::regime::builtin_sample(sim_feeder::preset::Regime::Challenging, 3, 2).unwrap();
    let input = range_filters::split::episode(&data, 1, false);
    let batch = matches_batch(&net, &model, &input, "H = 16");
    let dir = std::env::temp_dir().join(format!("conemap-proposed-{}", std::process::id()));
    model.save(&dir).unwrap();
    let weights = std::fs::read(dir.join("model.safetensors")).unwrap();
    let loaded = ProposedDenoiser::load(&dir).unwrap();
    assert_eq!(loaded.denoise(&input), batch, "a loaded model gives the same bits");
    for _ in 0..4 {
        loaded.save(&dir).unwrap();
        assert!(std::fs::read(dir.join("model.safetensors")).unwrap() == weights, "saving again gives the same bytes");
    }
    // A config that disagrees with the weights is named.
    let text = std::fs::read_to_string(dir.join("config.json")).unwrap().replace("\"hidden\": 16", "\"hidden\": 8");
    std::fs::write(dir.join("config.json"), text).unwrap();
    match ProposedDenoiser::load(&dir) {
        Err(ModelError::Weights(e @ denoisers::weights_file::WeightsError::TensorShape { .. })) => {
            assert!(e.to_string().contains("phi_in"), "{e}")
        }
        other => panic!("expected a shape error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn every_pose_encoding_streams_like_its_batch_form_and_is_saved_with_the_model() {
    use denoisers::proposed::{POSE_ENCODINGS, ProposedDenoiser};
    use ndarray::Axis;
    use range_filters::{Denoiser, EpisodeInput};
    let data = sim_feeder::regime::builtin_sample(sim_feeder::preset::Regime::Challenging, 4, 1).unwrap();
    // Episodes start at the origin, where `start` and `absolute` agree: move it.
    let pose = data.pose.index_axis(Axis(0), 0).mapv(|v| v + 7.0);
    let input = EpisodeInput {
        calibrated: None,
        pose: pose.view(),
        d_obs: data.d_obs.index_axis(Axis(0), 0),
        mask: data.mask.index_axis(Axis(0), 0),
        slot_valid: data.slot_valid.index_axis(Axis(0), 0),
        nlos: None,
    };
    let mut outputs = Vec::new();
    for (encoding, name) in POSE_ENCODINGS {
        let config = ProposedConfig { pose_encoding: encoding, ..small() };
        let (net, _) = net(config);
        let model = ProposedDenoiser::new(net.export(), config, None, Vec::new());
        let batch = matches_batch(&net, &model, &input, name);
        let dir = std::env::temp_dir().join(format!("conemap-pose-{name}-{}", std::process::id()));
        model.save(&dir).unwrap();
        let loaded = ProposedDenoiser::load(&dir).unwrap();
        assert_eq!(loaded.file().model.pose_encoding, encoding);
        assert_eq!(loaded.denoise(&input), batch, "{name}: a loaded model gives the same bits");
        std::fs::remove_dir_all(&dir).unwrap();
        outputs.push(batch);
    }
    // The same weights with another encoding see another input.
    assert!(outputs.windows(2).all(|w| w[0] != w[1]));
}

#[test]
fn the_uncertainty_output_streams_like_its_batch_form_and_is_saved_with_the_model() {
    use denoisers::proposed::ProposedDenoiser;
    use range_filters::Denoiser;
    let config = ProposedConfig { uncertainty: true, ..small() };
    let (with_head, _) = net(config);
    let model = ProposedDenoiser::new(with_head.export(), config, None, Vec::new());
    let data = sim_feeder::regime::builtin_sample(sim_feeder::preset::Regime::Challenging, 3, 2).unwrap();
    let input = range_filters::split::episode(&data, 1, false);
    matches_batch(&with_head, &model, &input, "with the uncertainty output");
    let batch = model.log_variance(&input).expect("a log-variance per range");
    let mut stream = model.streaming(12);
    let mut row = [0.0f32; 12];
    for t in 0..input.steps() {
        stream.step(&input.step(t), &mut row);
        let streamed = stream.log_variance().expect("the stream's log-variance");
        for s in 0..input.slots() {
            let b = batch[[t, s]];
            assert!((streamed[s] - b).abs() <= 1e-5 * b.abs().max(1.0), "step {t} slot {s}: {} vs {b}", streamed[s]);
            if input.mask[[t, s]] == 0 {
                assert_eq!(b, 0.0, "masked samples carry no variance");
            }
        }
    }
    assert!(batch.iter().any(|&v| v != 0.0));
    let dir = std::env::temp_dir().join(format!("conemap-uncertainty-{}", std::process::id()));
    model.save(&dir).unwrap();
    let loaded = ProposedDenoiser::load(&dir).unwrap();
    assert_eq!(loaded.log_variance(&input), Some(batch));
    // A model without the output has none.
    let (plain, _) = net(small());
    assert!(ProposedDenoiser::new(plain.export(), small(), None, Vec::new()).log_variance(&input).is_none());
    std::fs::remove_dir_all(&dir).unwrap();
}
