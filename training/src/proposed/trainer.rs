//! One Adam step at a time over the worker pool, and the trainer's own
//! checkpoint files.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use denoisers::proposed::TrainConfig;
use formats::dataset::Dataset;

use super::TrainError;
use super::batch::{Batch, Sums, batch};
use super::checkpoint::{NET_FILE, OPTIM_FILE, checkpoint_error, checkpoint_file, save_net};
use super::pool::{Job, Pool, merge};
use crate::nets::ProposedNet;

/// The network, its optimiser and the settings: one Adam step at a time.
pub struct Trainer {
    net: Option<ProposedNet>,
    pool: Pool,
    optim: ModuleOptimizer,
    cfg: TrainConfig,
    device: Device,
    /// Keys anchor dropout's draws: the epoch's index + 1, 0 before any.
    epoch_salt: u64,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer").field("cfg", &self.cfg).finish_non_exhaustive()
    }
}

impl Trainer {
    /// A fresh network (weights from `cfg.seed`) and optimiser.
    pub fn new(cfg: &TrainConfig) -> Self {
        let device = Device::flex().autodiff();
        let net = ProposedNet::seeded(&cfg.model, &device, cfg.seed);
        Self {
            net: Some(net),
            pool: Pool::new(cfg.workers),
            optim: AdamConfig::new().init(),
            cfg: *cfg,
            device,
            epoch_salt: 0,
        }
    }

    /// Steps from here on belong to epoch `index` (0-based over both
    /// stages): anchor dropout draws anew for each epoch.
    pub fn start_epoch(&mut self, index: usize) {
        self.epoch_salt = index as u64 + 1;
    }

    /// One Adam step of `stage` (1 or 2) at `learning_rate` on the episodes `chunk` of `data`;
    /// returns the loss before the step, or the non-finite loss untouched
    /// (the network is then left as it was). A chunk without any observed
    /// sample changes nothing and returns 0.
    ///
    /// The chunk is cut into `cfg.workers` parts whose forward and backward
    /// passes run on their own threads; each part's loss is normalised by
    /// the whole chunk's sums, so the summed gradients are the chunk's.
    pub fn step(&mut self, data: &Dataset, chunk: &[usize], stage: u8, learning_rate: f64) -> Result<f32, f32> {
        let cfg = self.cfg;
        let parts: Vec<Batch> = chunk
            .chunks(chunk.len().div_ceil(cfg.workers.max(1)).max(1))
            .map(|part| batch(data, part, &cfg, self.epoch_salt, &self.device))
            .filter(|b| !b.streams.rows.is_empty())
            .collect();
        let Some(net) = self.net.take() else { return Ok(0.0) };
        if parts.is_empty() {
            self.net = Some(net);
            return Ok(0.0);
        }
        let sums = parts.iter().fold(Sums::default(), |acc, b| acc + b.sums);
        // Each part gets its own leaves: parts that shared them would share
        // one autodiff graph, whose lock serialises their backward passes.
        let mut pending = Vec::with_capacity(parts.len());
        for (k, part) in parts.into_iter().enumerate() {
            let job = Job { net: net.clone().fork(&self.device), part, stage, cfg, sums };
            pending.push(self.pool.submit(k, job));
        }
        let results: Vec<(f32, GradientsParams)> =
            pending.into_iter().map(|rx| rx.recv().unwrap_or((f32::NAN, GradientsParams::new()))).collect();
        let value: f32 = results.iter().map(|(v, _)| v).sum();
        if !value.is_finite() {
            self.net = Some(net);
            return Err(value);
        }
        let mut all = results.into_iter().map(|(_, g)| g);
        let mut grads = all.next().unwrap_or_default();
        for mut other in all {
            for (id, rank) in net.param_ids() {
                if rank == 2 {
                    merge::<2>(&mut grads, &mut other, id);
                } else {
                    merge::<1>(&mut grads, &mut other, id);
                }
            }
        }
        self.net = Some(self.optim.step(learning_rate, net, grads));
        Ok(value)
    }

    /// What it trains.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// The current network without autodiff, for evaluation.
    pub fn net(&self) -> Option<ProposedNet> {
        self.net.as_ref().map(Module::valid)
    }
}

impl Trainer {
    pub(super) fn save(&self, dir: &std::path::Path, epochs: usize) -> Result<(), TrainError> {
        if let Some(net) = &self.net {
            save_net(net, &dir.join(checkpoint_file(NET_FILE, epochs)))?;
        }
        let path = dir.join(checkpoint_file(OPTIM_FILE, epochs));
        formats::staged::write_atomically_with(&path, |tmp| self.optim.save(tmp).map_err(|e| e.to_string()))
            .map_err(|e| checkpoint_error(&path, e))
    }

    pub(super) fn load(&mut self, dir: &std::path::Path, epochs: usize) -> Result<(), TrainError> {
        let path = dir.join(checkpoint_file(NET_FILE, epochs));
        let net = self.net.take().ok_or_else(|| checkpoint_error(&path, "no network"))?;
        self.net = Some(net.try_load_file(&path).map_err(|e| checkpoint_error(&path, e))?);
        let path = dir.join(checkpoint_file(OPTIM_FILE, epochs));
        let optim = std::mem::replace(&mut self.optim, AdamConfig::new().init());
        self.optim = optim.load(&path).map_err(|e| checkpoint_error(&path, e))?;
        Ok(())
    }
}
