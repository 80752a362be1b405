//! A step's preference scenes on the host, split into thread shares, and the loader that builds
//! the next steps while the current one runs.

use super::pairs::PreferenceItem;
use crate::batch::HostBatch;
use crate::checkpoint::DataPosition;
use crate::data::{epoch_order, DataError, ExampleSource};
use crate::train::shares;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

/// One thread's share of a step, on the host.
pub(super) struct ShareHost {
    pub(super) scenes: HostBatch,
    pub(super) sequence_scene: Vec<i64>,
    pub(super) states: Vec<f32>,
    pub(super) actions: Vec<i64>,
    pub(super) reference: Vec<f32>,
    pub(super) weights: Vec<f32>,
    pub(super) winner: Vec<bool>,
    pub(super) steps: usize,
}

impl ShareHost {
    pub(super) fn build(
        items: &[&PreferenceItem],
        source: &dyn ExampleSource,
        model: &tisa_core::ModelConfig,
    ) -> Result<ShareHost, DataError> {
        let examples: Vec<_> = items
            .iter()
            .map(|it| source.example(it.scene))
            .collect::<Result<_, _>>()?;
        let refs: Vec<_> = examples.iter().collect();
        let scenes = HostBatch::from_examples(&refs, model)?;
        let n: usize = items.iter().map(|it| it.sequences.len()).sum();
        let s = items.len();
        let t = model.horizon.steps;
        let mut share = ShareHost {
            scenes,
            sequence_scene: Vec::with_capacity(n),
            states: Vec::with_capacity(n * t * 4),
            actions: Vec::with_capacity(n * t),
            reference: Vec::with_capacity(n),
            weights: vec![0.0; s * n],
            winner: Vec::with_capacity(n),
            steps: t,
        };
        let mut j = 0;
        for (si, item) in items.iter().enumerate() {
            for seq in &item.sequences {
                share.sequence_scene.push(si as i64);
                share.states.extend(seq.states.iter().flatten());
                share.actions.extend(&seq.actions);
                share.reference.push(seq.reference_log_prob as f32);
                share.weights[si * n + j] = seq.weight;
                share.winner.push(seq.winner);
                j += 1;
            }
        }
        Ok(share)
    }

    pub(super) fn sequences(&self) -> usize {
        self.sequence_scene.len()
    }
}

/// Where a step's scenes come from: a per-epoch permutation of the preference items.
pub(super) struct StepStream {
    pub(super) items: Arc<Vec<PreferenceItem>>,
    pub(super) source: Arc<dyn ExampleSource>,
    pub(super) model: tisa_core::ModelConfig,
    pub(super) batch: usize,
    pub(super) threads: usize,
    pub(super) seed: u64,
    pub(super) position: DataPosition,
    pub(super) order: Vec<usize>,
}

pub(super) struct LoadedStep {
    pub(super) shares: Vec<ShareHost>,
    pub(super) next: DataPosition,
    pub(super) scenes: usize,
}

impl StepStream {
    pub(super) fn next_step(&mut self) -> Result<LoadedStep, DataError> {
        let n = self.items.len();
        let mut picked = Vec::with_capacity(self.batch);
        while picked.len() < self.batch.min(n) {
            if self.position.cursor >= n {
                self.position = DataPosition {
                    epoch: self.position.epoch + 1,
                    cursor: 0,
                };
            }
            if self.order.len() != n || self.position.cursor == 0 {
                self.order = epoch_order(self.seed, self.position.epoch, n);
            }
            picked.push(self.order[self.position.cursor]);
            self.position.cursor += 1;
        }
        let items: Vec<&PreferenceItem> = picked.iter().map(|&i| &self.items[i]).collect();
        let shares = shares(items.len(), self.threads)
            .into_iter()
            .map(|r| ShareHost::build(&items[r], self.source.as_ref(), &self.model))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(LoadedStep {
            shares,
            next: self.position,
            scenes: items.len(),
        })
    }
}

/// Builds steps on a thread ahead of the model.
pub(super) struct StepLoader {
    pub(super) rx: Option<Receiver<Result<LoadedStep, DataError>>>,
    pub(super) handle: Option<std::thread::JoinHandle<()>>,
}

impl StepLoader {
    pub(super) fn spawn(mut stream: StepStream, prefetch: usize) -> StepLoader {
        let (tx, rx) = sync_channel(prefetch.max(1));
        let handle = std::thread::Builder::new()
            .name("tisa-dpo-data".into())
            .spawn(move || loop {
                let item = stream.next_step();
                let failed = item.is_err();
                if tx.send(item).is_err() || failed {
                    break;
                }
            })
            .ok();
        StepLoader { rx: Some(rx), handle }
    }

    pub(super) fn next(&self) -> Result<LoadedStep, DataError> {
        self.rx
            .as_ref()
            .ok_or_else(|| DataError::Source("the data thread stopped".into()))?
            .recv()
            .map_err(|_| DataError::Source("the data thread stopped".into()))?
    }
}

impl Drop for StepLoader {
    fn drop(&mut self) {
        drop(self.rx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
