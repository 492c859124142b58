//! Data-parallel workers: each part of a batch runs forward and backward on
//! its own long-lived thread; the gradients are summed.

use burn::optim::GradientsParams;
use denoisers::proposed::TrainConfig;

use super::batch::{Batch, Sums};
use super::loss::part_loss;
use crate::nets::ProposedNet;

/// One part's forward and backward pass.
pub(super) struct Job {
    pub(super) net: ProposedNet,
    pub(super) part: Batch,
    pub(super) stage: u8,
    pub(super) cfg: TrainConfig,
    pub(super) sums: Sums,
}

impl Job {
    fn run(self) -> (f32, GradientsParams) {
        let loss = part_loss(&self.net, &self.part, self.stage, &self.cfg, self.sums);
        let value = loss.clone().into_scalar::<f32>();
        let grads = if value.is_finite() {
            GradientsParams::from_grads(loss.backward(), &self.net)
        } else {
            GradientsParams::new()
        };
        (value, grads)
    }
}

type Reply = std::sync::mpsc::Sender<(f32, GradientsParams)>;
type Request = Box<(Job, Reply)>;

/// Long-lived worker threads (fresh threads every step would start from cold
/// allocator heaps and page-fault their memory back in).
pub(super) struct Pool {
    senders: Vec<std::sync::mpsc::Sender<Request>>,
}

impl Pool {
    pub(super) fn new(workers: usize) -> Self {
        let senders = (0..workers.max(1))
            .map(|_| {
                let (tx, rx) = std::sync::mpsc::channel::<Request>();
                std::thread::spawn(move || {
                    for request in rx {
                        let (job, reply) = *request;
                        // The trainer may have gone; then nobody needs the answer.
                        let _ = reply.send(job.run());
                    }
                });
                tx
            })
            .collect();
        Self { senders }
    }

    /// Run `job` on worker `k` (mod the pool size); the answer comes on the receiver.
    pub(super) fn submit(&self, k: usize, job: Job) -> std::sync::mpsc::Receiver<(f32, GradientsParams)> {
        let (tx, rx) = std::sync::mpsc::channel();
        let sent = self.senders.get(k % self.senders.len().max(1)).map(|s| s.send(Box::new((job, tx))));
        if let Some(Err(std::sync::mpsc::SendError(request))) = sent {
            // A dead worker: run the part here.
            let (job, tx) = *request;
            let _ = tx.send(job.run());
        }
        rx
    }
}

/// Add `other`'s gradient of `id` into `into`'s.
pub(super) fn merge<const D: usize>(
    into: &mut GradientsParams,
    other: &mut GradientsParams,
    id: burn::module::ParamId,
) {
    if let Some(g) = other.remove::<D>(id) {
        let sum = match into.remove::<D>(id) {
            Some(mine) => mine + g,
            None => g,
        };
        into.register(id, sum);
    }
}
