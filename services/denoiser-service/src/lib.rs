//! The denoiser service: each aligned bin denoised as it arrives by any
//! method of the denoiser interface (default: the shipped model), with
//! per-slot state carried from bin to bin.

use std::path::{Path, PathBuf};

use denoisers::MethodName;
use ipc_types::{AlignedBin, DenoisedBin, MAX_SLOTS, Stage, topics};
use range_filters::{Denoiser, StepInput, StreamingDenoiser};
use runtime::config::CommonConfig;
use runtime::{Flow, RuntimeError, ServiceReport};
use serde::{Deserialize, Serialize};

/// The model `--method proposed` loads unless told otherwise, by directory
/// name: `models/proposed-radio-h64`, trained on 300 randomised simulated
/// work zones whose radios have a bias and scale error of their own (half
/// of the drives calibrated, and the model told which), with a pose
/// encoding that cannot tell one site from another, on the range where each
/// was measured, seeing each range's step from its stream's last, and
/// giving each range's variance for the mapper's weights (its README gives
/// the commands; reports/eval-radio its figures on validation sites, test
/// sites and real recordings). The previous default,
/// `models/proposed-sites-step-h64`, was trained on radios without such
/// errors and passes a radio's bias on; the field model
/// (`models/proposed-field-h64`) learned the one site it was trained on and
/// the challenging-regime model (`models/proposed-h64`) only knows tag
/// positions within 30 m of its origin: each maps a new site worse. It is
/// the live default ([`DEFAULT_METHOD`]).
pub const SHIPPED_MODEL: &str = "proposed-radio-h64";

/// The environment variable naming a model directory.
pub const MODEL_ENV: &str = "CONEMAP_MODEL";

/// No model directory was named and none was found where one is installed.
#[derive(Debug, thiserror::Error)]
#[error(
    "no model directory: pass --model DIR, set `model` in the [denoiser] config, set {MODEL_ENV}, or install the models beside the executable (looked in {})",
    looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
)]
pub struct NoModel {
    /// Every place looked in, in order.
    pub looked: Vec<PathBuf>,
}

/// The tuned filters the live `kalman` and `posekalman` load unless told
/// otherwise: the parameters the field evaluation tuned on the validation
/// layouts of the randomised sites, without NLOS labels
/// (`reproduce --field-only`; `reports/RESULTS.md`, field section).
pub const SHIPPED_KALMAN: &str = "kalman-field";
/// See [`SHIPPED_KALMAN`].
pub const SHIPPED_POSEKALMAN: &str = "posekalman-field";

/// The shipped directory of `method` under `models/`, where it has one.
pub fn shipped(method: MethodName) -> Option<&'static str> {
    match method {
        MethodName::Proposed => Some(SHIPPED_MODEL),
        MethodName::Kalman => Some(SHIPPED_KALMAN),
        MethodName::PoseKalman => Some(SHIPPED_POSEKALMAN),
        MethodName::Raw | MethodName::Mlp | MethodName::PoseMlp => None,
    }
}

/// Where the shipped model is looked for when no model is named, in order:
/// the directory in `$CONEMAP_MODEL`; `<exe dir>/models/<SHIPPED_MODEL>`
/// and `<exe dir>/../share/conemap/models/<SHIPPED_MODEL>` (the install
/// layouts: a copied folder, or a `bin/` + `share/` prefix); last, the
/// `models/` folder of the checkout the binary was built from, so that
/// `cargo run` works with any target directory.
pub fn model_candidates() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(dir) = std::env::var_os(MODEL_ENV).filter(|v| !v.is_empty()) {
        dirs.push(PathBuf::from(dir));
    }
    dirs.extend(installed(SHIPPED_MODEL));
    dirs
}

/// `name` under the install layouts and the checkout's `models/`, in the order of [`model_candidates`].
fn installed(name: &str) -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(exe_dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        dirs.push(exe_dir.join("models").join(name));
        dirs.push(exe_dir.join("../share/conemap/models").join(name));
    }
    dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models").join(name));
    dirs
}

/// The first of `looked` that holds `file`, canonical.
fn first_with(looked: Vec<PathBuf>, file: &str) -> Result<PathBuf, NoModel> {
    match looked.iter().find(|d| d.join(file).is_file()) {
        Some(dir) => Ok(std::fs::canonicalize(dir).unwrap_or_else(|_| dir.clone())),
        None => Err(NoModel { looked }),
    }
}

/// The model directory to use when none is configured: the first of
/// [`model_candidates`] that holds a model (`config.json`). A directory
/// named by `$CONEMAP_MODEL` is taken as it is, so that a wrong one fails
/// loudly when loaded instead of being passed over.
pub fn default_model_dir() -> Result<PathBuf, NoModel> {
    let looked = model_candidates();
    if std::env::var_os(MODEL_ENV).is_some_and(|v| !v.is_empty()) {
        return Ok(looked[0].clone());
    }
    first_with(looked, "config.json")
}

/// The directory `method` loads when none is configured: the shipped model
/// for `proposed` ([`default_model_dir`]), the shipped tuned parameters
/// for `kalman` and `posekalman` ([`SHIPPED_KALMAN`]); `None` for methods
/// without a shipped directory.
pub fn default_dir(method: MethodName) -> Result<Option<PathBuf>, NoModel> {
    match method {
        MethodName::Proposed => default_model_dir().map(Some),
        m => shipped(m).map(|name| first_with(installed(name), denoisers::method::METHOD_FILE)).transpose(),
    }
}

/// The live pipeline's default method: the shipped sites model, whose
/// output the mapper weighs against the raw ranges cone by cone (the
/// mapper's default `best-fit` ranges). On eight real recorded drives of a
/// site none of our models had seen, the first field model mapped the cones
/// to 0.631 m against raw ranges' 0.092 m (issue 13): the default is
/// whatever is best on unseen sites, measured by `conemap-lab eval-drives` on
/// held-out ones (`reports/eval-drives/report.md`). `--method raw` stays one
/// flag away.
pub const DEFAULT_METHOD: MethodName = MethodName::Proposed;

/// What stops the denoiser service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DenoiserServiceError {
    /// No directory was configured and no shipped one was found.
    #[error(transparent)]
    NoModel(#[from] NoModel),
    /// The method's directory could not be loaded.
    #[error(transparent)]
    Method(#[from] denoisers::method::MethodError),
    /// The method loads but gives a non-finite range for plain input.
    #[error(
        "refusing method {method} from {dir}: it gives a non-finite range ({value}) for plain input (slot {slot}, step {step}): are its weights finite?"
    )]
    NotFinite {
        /// The method.
        method: String,
        /// Its directory, or "its shipped directory".
        dir: String,
        /// The range given.
        value: f32,
        /// Its slot.
        slot: usize,
        /// The step of the check.
        step: u8,
    },
    /// The range calibration could not be read.
    #[error(transparent)]
    Calibration(#[from] calibration::CalibrationError),
    /// The runtime failed (a topic, a node, a setting of every stage, the report).
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

/// The denoiser's own flags: which method, from which directory. The
/// denoiser binary and `conemap run` flatten this one struct in, so that
/// both take the same flags, typed and documented once.
#[derive(Debug, Clone, Default, PartialEq, clap::Args, Serialize)]
pub struct DenoiserArgs {
    /// Denoising method (proposed, raw, kalman, posekalman, mlp, posemlp;
    /// default proposed, the shipped model: see docs/models.md for why).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<MethodName>,
    /// Model directory of a learned method (default: the shipped model).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<PathBuf>,
}

/// The denoiser service's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DenoiserServiceConfig {
    /// Instance, subscribers to wait for on the denoised topic, report.
    #[serde(flatten)]
    pub common: CommonConfig,
    /// Method: `proposed` (the default, [`DEFAULT_METHOD`]), `raw`, `kalman`, `posekalman`, `mlp` or `posemlp`.
    pub method: MethodName,
    /// Model directory of a learned method (default for `proposed`: the shipped model).
    pub model: Option<PathBuf>,
    /// The range calibration the ingest service applies (`conemap
    /// calibrate`'s TOML): a model with the calibrated input is told which
    /// slots' ranges it corrected.
    pub calibration: Option<PathBuf>,
}

impl Default for DenoiserServiceConfig {
    fn default() -> Self {
        Self { common: CommonConfig::default(), method: DEFAULT_METHOD, model: None, calibration: None }
    }
}

/// The configured method, loaded from its method directory through the
/// registry the evaluation uses (`denoisers::method`): `kalman` and
/// `posekalman` with the parameters `eval` tuned (`MODELS/<method>/method.json`),
/// the learned methods with their weights; without a directory, each
/// takes its shipped one ([`default_dir`]).
pub fn load_method(config: &DenoiserServiceConfig) -> Result<Box<dyn Denoiser>, DenoiserServiceError> {
    let name = config.method;
    let dir = match &config.model {
        Some(dir) => Some(dir.clone()),
        None => default_dir(name)?,
    };
    Ok(denoisers::method::load(name, dir.as_deref())?)
}

/// `method` gives finite ranges for a few plain bins (four anchors 10-25 m
/// away, the tag moving), or an error: a model whose weights are not
/// finite loads, and would otherwise turn every range into NaN, which the
/// mapper refuses one by one while the run reports success. `dir` names
/// where it came from, for the error.
pub fn check_finite(method: &dyn Denoiser, dir: Option<&Path>) -> Result<(), DenoiserServiceError> {
    let mut stream = method.streaming(MAX_SLOTS);
    let mut out = [0.0f32; MAX_SLOTS];
    for k in 0..10u8 {
        let input = StepInput {
            pose: [f32::from(k), 0.0],
            slots: MAX_SLOTS,
            d_obs: std::array::from_fn(|s| if s < 4 { 10.0 + 5.0 * s as f32 } else { 0.0 }),
            mask: std::array::from_fn(|s| u8::from(s < 4)),
            nlos: None,
            calibrated: [0; MAX_SLOTS],
        };
        stream.step(&input, &mut out);
        if let Some((slot, value)) = out[..4].iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DenoiserServiceError::NotFinite {
                method: method.name().to_string(),
                dir: dir.map_or("its shipped directory".into(), |d| d.display().to_string()),
                value: *value,
                slot,
                step: k,
            });
        }
    }
    Ok(())
}

/// Per-slot bookkeeping between the binner's slots and the denoiser's state.
#[derive(Debug, Clone)]
pub struct SlotOwners {
    owner: [Option<u32>; MAX_SLOTS],
    last_tag_m: [f32; 2],
    calibration: Option<calibration::Calibration>,
}

impl Default for SlotOwners {
    fn default() -> Self {
        Self { owner: [None; MAX_SLOTS], last_tag_m: [0.0; 2], calibration: None }
    }
}

impl SlotOwners {
    /// Owners whose slots are marked calibrated where `calibration` corrects their anchor.
    pub fn with_calibration(calibration: Option<calibration::Calibration>) -> Self {
        Self { calibration, ..Self::default() }
    }

    /// The denoiser's input for `bin`; slots whose owner changed are reset
    /// first (a new anchor gets fresh state). A bin without a pose reuses
    /// the last known one.
    pub fn step_input(&mut self, bin: &AlignedBin, stream: &mut dyn StreamingDenoiser) -> StepInput {
        for s in 0..MAX_SLOTS {
            let owner = (bin.owned[s] == 1).then_some(bin.anchor_id[s]);
            if owner != self.owner[s] {
                stream.reset_slot(s);
                self.owner[s] = owner;
            }
        }
        if bin.has_pose == 1 {
            self.last_tag_m = [bin.tag_m[0] as f32, bin.tag_m[1] as f32];
        }
        StepInput {
            pose: self.last_tag_m,
            // Only the slots up to the highest owned one are stepped: the
            // others hold no anchor (a new owner is reset before its first
            // step), so a site of eight cones costs what eight slots cost.
            slots: self.owner.iter().rposition(Option::is_some).map_or(0, |s| s + 1),
            d_obs: std::array::from_fn(|s| if bin.mask[s] == 1 { bin.range_m[s] } else { 0.0 }),
            mask: bin.mask,
            nlos: (bin.has_labels == 1).then_some(bin.nlos),
            calibrated: std::array::from_fn(|s| {
                let corrects = |id: &u32| self.calibration.as_ref().is_some_and(|c| c.corrects(*id));
                u8::from(self.owner[s].as_ref().is_some_and(corrects))
            }),
        }
    }
}

/// Put the last step's log-variances (where the method estimates them) into `out`.
fn set_variance(out: &mut DenoisedBin, log_variance: Option<&[f32]>) {
    out.has_variance = u8::from(log_variance.is_some());
    out.log_variance = [0.0; MAX_SLOTS];
    if let Some(lv) = log_variance {
        out.log_variance.iter_mut().zip(lv).for_each(|(o, v)| *o = *v);
    }
}

/// Run the denoiser service until its input ends or a signal arrives.
pub fn run(config: &DenoiserServiceConfig) -> Result<ServiceReport, DenoiserServiceError> {
    let method = load_method(config)?;
    check_finite(method.as_ref(), config.model.as_deref())?;
    let mut stream = method.streaming(MAX_SLOTS);
    let service = config.common.service(Stage::Denoiser)?;
    // With the input's history: a denoiser started again mid-run denoises
    // what the binner sent while it was down (the mapper skips the bins it
    // had by their close).
    let bins = service.subscriber_with_history::<AlignedBin>(topics::BINS)?;
    let out = service.publisher::<DenoisedBin>(topics::DENOISED, config.common.wait_for_subscribers)?;
    tracing::info!(method = method.name(), "denoising");
    // Raw ranges pass through: each stays the range measured where the bin's
    // `range_tag_m` says, and the mapper pairs it with that position.
    let passthrough = u8::from(method.name() == MethodName::Raw.as_str());
    let at_measurement = u8::from(method.target() == denoisers::proposed::RangeTarget::Measured);
    let calibration = config.calibration.as_deref().map(calibration::Calibration::load).transpose()?;
    let mut owners = SlotOwners::with_calibration(calibration);
    let mut denoised = [0.0f32; MAX_SLOTS];
    const HOP: &str = "ipc_hop_binner_to_denoiser";
    const STEP: &str = "denoise_step";
    // The close of the last bin denoised: a bin that closes no later was
    // denoised already (a restarted binner re-bins its input's history), and
    // stepping the streams over it again would disturb them.
    let mut last_close: Option<u64> = None;
    let mut resent = 0u64;
    service.run_step(bins, out, &[HOP, STEP], |bins, out, metrics| {
        bins.try_drain(|bin| {
            if last_close.is_some_and(|c| bin.header.t_sensor_nanos <= c) {
                resent += 1;
                return Ok(());
            }
            last_close = Some(bin.header.t_sensor_nanos);
            let received = bin.header.stamp(Stage::Denoiser).received_mono_nanos;
            metrics.histogram(HOP).record_span(bin.header.stamp(Stage::Binner).sent_mono_nanos, received);
            let input = owners.step_input(bin, stream.as_mut());
            stream.step(&input, &mut denoised);
            metrics.histogram(STEP).record_span(received, runtime::clock::mono_nanos());
            out.send_with(|p| {
                p.bin = *bin;
                p.denoised_m = denoised;
                p.passthrough = passthrough;
                p.at_measurement = at_measurement;
                set_variance(p, stream.log_variance());
            })
        })?;
        metrics.set("bins_resent", resent);
        Ok::<_, DenoiserServiceError>(if bins.ended() { Flow::Stop } else { Flow::Continue })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_with_nan_weights_loads_but_is_refused() -> anyhow::Result<()> {
        let shipped = default_dir(MethodName::Proposed)?.expect("the shipped model");
        let config =
            DenoiserServiceConfig { method: MethodName::Proposed, model: Some(shipped.clone()), ..Default::default() };
        check_finite(load_method(&config)?.as_ref(), config.model.as_deref())?;
        // The same model with every weight NaN: the tensors after the
        // safetensors header filled with 0xFF bytes (a NaN in f32).
        let dir = std::env::temp_dir().join(format!("conemap-nan-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        for f in ["config.json", "model.safetensors"] {
            std::fs::copy(shipped.join(f), dir.join(f))?;
        }
        let mut bytes = std::fs::read(dir.join("model.safetensors"))?;
        let header = 8 + u64::from_le_bytes(bytes[..8].try_into()?) as usize;
        bytes[header..].fill(0xFF);
        std::fs::write(dir.join("model.safetensors"), bytes)?;
        let config = DenoiserServiceConfig { model: Some(dir.clone()), ..config };
        let e = check_finite(load_method(&config)?.as_ref(), config.model.as_deref()).expect_err("NaN weights");
        assert!(matches!(e, DenoiserServiceError::NotFinite { .. }), "{e:?}");
        assert!(e.to_string().contains("non-finite") && e.to_string().contains(&dir.display().to_string()), "{e}");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    /// A model with the uncertainty output sends each range's log-variance
    /// with it (the mapper weights by it); one without sends none.
    #[test]
    fn a_model_with_an_uncertainty_output_sends_its_variances() {
        use denoisers::proposed::{ProposedConfig, ProposedDenoiser};
        let plain = ProposedConfig { hidden: 8, decoder_hidden: 8, ..ProposedConfig::small() };
        let config = ProposedConfig { uncertainty: true, ..plain };
        for (model, expected) in [(ProposedDenoiser::seeded(config, 3), 1), (ProposedDenoiser::seeded(plain, 3), 0)] {
            let mut stream = model.streaming(MAX_SLOTS);
            let mut bin = AlignedBin { has_pose: 1, tag_m: [1.0, 2.0], ..AlignedBin::default() };
            bin.owned[..3].fill(1);
            bin.mask[..3].fill(1);
            bin.range_m[..3].copy_from_slice(&[4.0, 7.5, 12.0]);
            let input = SlotOwners::default().step_input(&bin, stream.as_mut());
            let mut denoised = [0.0f32; MAX_SLOTS];
            stream.step(&input, &mut denoised);
            let mut out = DenoisedBin { log_variance: [9.0; MAX_SLOTS], ..DenoisedBin::default() };
            set_variance(&mut out, stream.log_variance());
            assert_eq!(out.has_variance, expected);
            if expected == 1 {
                assert!(out.log_variance[..3].iter().all(|v| v.is_finite() && *v != 0.0), "{:?}", out.log_variance);
                assert!(out.log_variance[3..].iter().all(|v| *v == 0.0), "masked slots: {:?}", out.log_variance);
                assert!(out.map_weight(0).is_some_and(|w| w != 1.0));
            } else {
                assert_eq!(out.log_variance, [0.0; MAX_SLOTS]);
                assert_eq!(out.map_weight(0), Some(1.0));
            }
        }
    }

    /// Slots whose anchor the calibration corrects are marked calibrated,
    /// and a model with the calibrated input denoises them differently.
    #[test]
    fn slots_the_calibration_corrects_are_marked_and_change_a_calibration_aware_model() {
        use calibration::{AnchorFit, Calibration};
        use denoisers::proposed::{ProposedConfig, ProposedDenoiser};
        let fit = |id| AnchorFit {
            id,
            bias_m: 0.1,
            scale: 1.01,
            bias_se_m: 0.01,
            scale_se: 0.001,
            ranges: 500,
            residual_mad_m: 0.02,
        };
        let calibration = Calibration::new(vec!["test".into()], None, vec![fit(11), fit(13)]);
        let mut bin = AlignedBin { has_pose: 1, tag_m: [1.0, 2.0], ..AlignedBin::default() };
        bin.owned[..3].fill(1);
        bin.mask[..3].fill(1);
        bin.anchor_id[..3].copy_from_slice(&[11, 12, 13]);
        bin.range_m[..3].copy_from_slice(&[4.0, 7.5, 12.0]);
        let config =
            ProposedConfig { hidden: 8, decoder_hidden: 8, calibration_input: true, ..ProposedConfig::small() };
        let model = ProposedDenoiser::seeded(config, 3);
        let mut outputs = Vec::new();
        for owners in [SlotOwners::default(), SlotOwners::with_calibration(Some(calibration))] {
            let mut owners = owners;
            let mut stream = model.streaming(MAX_SLOTS);
            let mut denoised = [0.0f32; MAX_SLOTS];
            // Two bins: a step's output comes from the state the earlier ones left.
            let mut input = owners.step_input(&bin, stream.as_mut());
            for _ in 0..2 {
                input = owners.step_input(&bin, stream.as_mut());
                stream.step(&input, &mut denoised);
            }
            outputs.push((input.calibrated, denoised));
        }
        assert_eq!(outputs[0].0, [0; MAX_SLOTS], "no calibration: every slot as measured");
        assert_eq!(outputs[1].0[..4], [1, 0, 1, 0], "anchors 11 and 13 have fits, 12 none");
        assert_ne!(outputs[0].1[0], outputs[1].1[0], "the flag reaches the network");
        assert_eq!(outputs[0].1[3..], outputs[1].1[3..], "masked slots stay 0");
    }

    #[test]
    fn the_method_is_read_typed_and_an_unknown_one_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("conemap-denoiser-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a temp dir");
        let path = dir.join("denoiser.toml");
        std::fs::write(&path, "method = \"posekalman\"\n").expect("written");
        let config: DenoiserServiceConfig = runtime::config::load(Some(&path)).expect("a config");
        assert_eq!(config.method, MethodName::PoseKalman);
        std::fs::write(&path, "method = \"kalmann\"\n").expect("written");
        let e = runtime::config::load::<DenoiserServiceConfig>(Some(&path)).expect_err("refused").to_string();
        assert!(e.contains("kalmann") && e.contains("posekalman") && e.contains("denoiser.toml"), "{e}");
        std::fs::remove_dir_all(&dir).expect("removed");
    }

    #[test]
    fn the_tuned_filters_and_the_model_load_without_a_directory() {
        for (method, dir) in [("kalman", SHIPPED_KALMAN), ("posekalman", SHIPPED_POSEKALMAN)] {
            let name: MethodName = method.parse().expect("a method");
            let found = default_dir(name).expect("shipped").expect("a directory");
            assert!(found.ends_with(dir), "{}", found.display());
            let config = DenoiserServiceConfig { method: name, ..DenoiserServiceConfig::default() };
            assert_eq!(load_method(&config).expect("loads").name(), method);
        }
        assert_eq!(default_dir(MethodName::Raw).expect("raw"), None);
        assert_eq!(default_dir(MethodName::Mlp).expect("mlp"), None, "no shipped MLP");
        // The tuned parameters are the field evaluation's, not the defaults.
        let file = denoisers::MethodFile::load(&default_dir(MethodName::PoseKalman).unwrap().unwrap()).unwrap();
        assert_ne!(file, denoisers::MethodFile::PoseKalman { params: Default::default() });
    }
}
