//! The denoiser interface: what every range denoiser offers, so that batch
//! evaluation and the live denoiser service call the same code.
//!
//! A denoiser maps one episode's tag poses, observed ranges and mask to
//! denoised ranges ([`Denoiser::denoise`]), and also runs one bin at a time
//! with its state carried across bins ([`Denoiser::streaming`] and
//! [`StreamingDenoiser::step`]). Outputs are gated by the mask: a slot with
//! no observation in a step gets 0, exactly as `d_obs` does.
//!
//! Implementations here are the classical baselines of paper section 4.3:
//! [`Raw`] (identity), [`kalman::Kalman`] and [`posekalman::PoseKalman`]. The
//! learned ones (MLP, PoseMLP and the paper's model) live in the `denoisers`
//! crate, on plain arrays; they are trained on burn in the `training` crate.

use formats::MAX_SLOTS;
use formats::dataset::Dataset;
use formats::stats::SquaredError;
use ndarray::{Array2, ArrayView1, ArrayView2, Axis};

pub mod kalman;
pub mod posekalman;
pub mod split;

/// One episode as a denoiser sees it. Slots follow the dataset: real anchors
/// are where `slot_valid` says, not necessarily first.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeInput<'a> {
    /// Tag position [T,2], metres.
    pub pose: ArrayView2<'a, f32>,
    /// Observed ranges [T,N], 0 where `mask` is 0.
    pub d_obs: ArrayView2<'a, f32>,
    /// Observation mask [T,N].
    pub mask: ArrayView2<'a, u8>,
    /// Real-anchor slots [N].
    pub slot_valid: ArrayView1<'a, u8>,
    /// Oracle NLOS indicator [T,N], in simulation only; methods that use it
    /// say so and fall back to their label-free form when it is `None`.
    pub nlos: Option<ArrayView2<'a, u8>>,
    /// 1 where the slot's ranges were corrected by a range calibration [N]
    /// (`None`: every slot as measured).
    pub calibrated: Option<ArrayView1<'a, u8>>,
}

impl<'a> EpisodeInput<'a> {
    /// An episode as measured: no NLOS labels, no slot calibrated.
    pub fn new(
        pose: ArrayView2<'a, f32>,
        d_obs: ArrayView2<'a, f32>,
        mask: ArrayView2<'a, u8>,
        slot_valid: ArrayView1<'a, u8>,
    ) -> Self {
        Self { pose, d_obs, mask, slot_valid, nlos: None, calibrated: None }
    }

    /// Steps in the episode.
    pub fn steps(&self) -> usize {
        self.d_obs.nrows()
    }

    /// Slots per step.
    pub fn slots(&self) -> usize {
        self.d_obs.ncols()
    }

    /// Step `t` as a streaming denoiser sees it (copied, whatever the views' memory layout).
    pub fn step(&self, t: usize) -> StepInput {
        let mut step = StepInput {
            pose: [self.pose[[t, 0]], self.pose[[t, 1]]],
            slots: self.slots().min(MAX_SLOTS),
            d_obs: [0.0; MAX_SLOTS],
            mask: [0; MAX_SLOTS],
            nlos: None,
            calibrated: [0; MAX_SLOTS],
        };
        for s in 0..step.slots {
            step.d_obs[s] = self.d_obs[[t, s]];
            step.mask[s] = self.mask[[t, s]];
            step.calibrated[s] = self.calibrated.map_or(0, |c| c[s]);
        }
        if let Some(n) = &self.nlos {
            let mut labels = [0; MAX_SLOTS];
            for (s, l) in labels.iter_mut().enumerate().take(step.slots) {
                *l = n[[t, s]];
            }
            step.nlos = Some(labels);
        }
        step
    }
}

/// One bin as a streaming denoiser sees it: fixed-capacity arrays of which
/// the first `slots` entries are in use (no allocation per bin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInput {
    /// Tag position, metres.
    pub pose: [f32; 2],
    /// Slots in use.
    pub slots: usize,
    /// Observed range per slot, 0 where masked.
    pub d_obs: [f32; MAX_SLOTS],
    /// Observation mask per slot.
    pub mask: [u8; MAX_SLOTS],
    /// Oracle NLOS indicator per slot, simulation only.
    pub nlos: Option<[u8; MAX_SLOTS]>,
    /// 1 where the slot's ranges were corrected by a range calibration.
    pub calibrated: [u8; MAX_SLOTS],
}

/// A range denoiser.
pub trait Denoiser: Send + Sync {
    /// The method's name as the evaluation command knows it (`raw`, `kalman`, ...).
    fn name(&self) -> &str;

    /// Denoised ranges [T,N] for a whole episode, 0 where `mask` is 0.
    ///
    /// The default runs [`Self::streaming`] step by step; smoothers that look
    /// ahead, and models with a faster batch form, override it.
    fn denoise(&self, input: &EpisodeInput) -> Array2<f32> {
        let mut stream = self.streaming(input.slots());
        let mut out = Array2::zeros((input.steps(), input.slots()));
        let mut row = [0.0f32; MAX_SLOTS];
        for t in 0..input.steps() {
            let n = input.slots();
            stream.step(&input.step(t), &mut row[..n]);
            out.row_mut(t).iter_mut().zip(&row[..n]).for_each(|(o, r)| *o = *r);
        }
        out
    }

    /// A fresh streaming state for `slots` slots.
    fn streaming(&self, slots: usize) -> Box<dyn StreamingDenoiser + '_>;

    /// The log-variance [T,N] (log m^2) of each range [`Self::denoise`]
    /// returns, where the method estimates one (the default: none); the
    /// mapper can weight each range by its inverse.
    fn log_variance(&self, _input: &EpisodeInput) -> Option<Array2<f32>> {
        None
    }

    /// The instant each output is the range at (the default: the bin's close).
    fn target(&self) -> formats::RangeTarget {
        formats::RangeTarget::Close
    }
}

/// A denoiser run one bin at a time.
pub trait StreamingDenoiser: Send {
    /// Forget slot `slot`'s state (its anchor left, or a new one took the slot).
    fn reset_slot(&mut self, slot: usize);

    /// Denoise one bin into `out` (one value per slot, 0 where masked).
    fn step(&mut self, input: &StepInput, out: &mut [f32]);

    /// The last step's log-variance per slot (log m^2, 0 where masked),
    /// where the method estimates one (the default: none).
    fn log_variance(&self) -> Option<&[f32]> {
        None
    }
}

/// The identity: observed ranges as they are.
#[derive(Debug, Clone, Copy, Default)]
pub struct Raw;

impl Denoiser for Raw {
    fn name(&self) -> &str {
        "raw"
    }

    fn streaming(&self, _slots: usize) -> Box<dyn StreamingDenoiser + '_> {
        Box::new(RawStream)
    }
}

#[derive(Debug)]
struct RawStream;

impl StreamingDenoiser for RawStream {
    fn reset_slot(&mut self, _slot: usize) {}

    fn step(&mut self, input: &StepInput, out: &mut [f32]) {
        for ((o, d), m) in out.iter_mut().zip(input.d_obs).zip(input.mask) {
            *o = if m == 1 { d } else { 0.0 };
        }
    }
}

/// Masked MSE of `denoiser` over every episode of `data`, m^2 (oracle NLOS
/// labels given to methods that use them); `None` when nothing is observed.
pub fn dataset_mse(denoiser: &dyn Denoiser, data: &Dataset) -> Option<f64> {
    let mut acc = SquaredError::default();
    for e in 0..data.shape().episodes {
        let input = split::episode(data, e, true);
        acc.add_masked(&denoiser.denoise(&input), data.d_gt.index_axis(Axis(0), e), input.mask);
    }
    acc.mean()
}
