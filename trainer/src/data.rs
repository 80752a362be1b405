//! The training data stream: a deterministic per-epoch order over an [`ExampleSource`], and a
//! loader thread that builds batches ahead of the model (rendering sensors is the data side's
//! cost, so the model never waits on it).
//!
//! The order of epoch e is a Fisher–Yates shuffle driven by the ChaCha8 stream e of the run's
//! seed, so a [`DataPosition`] (epoch, cursor) is all a resumed run needs. Examples whose labels
//! are filtered (label inference could not reproduce the GT) are skipped and counted.

use crate::batch::{BatchError, HostBatch, SegPooling};
use crate::checkpoint::DataPosition;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;
use tisa_core::example::Example;
use tisa_core::ModelConfig;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("example {index}: {message}")]
    Example { index: usize, message: String },
    #[error("the data has no examples")]
    Empty,
    #[error("a whole epoch of {0} examples had no usable (unfiltered) example")]
    AllFiltered(usize),
    #[error(transparent)]
    Batch(#[from] BatchError),
    #[error("{0}")]
    Source(String),
}

/// Random access to examples (a scenes dataset rendered on demand, or examples in memory).
pub trait ExampleSource: Send + Sync {
    fn len(&self) -> usize;
    fn example(&self, index: usize) -> Result<Example, DataError>;
    /// The scene behind example `index`, where the source has one (for scoring and pictures).
    fn scene(&self, _index: usize) -> Result<Option<tisa_scenes::Scene>, DataError> {
        Ok(None)
    }
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Examples already in memory.
pub struct InMemory(pub Vec<Example>);

impl ExampleSource for InMemory {
    fn len(&self) -> usize {
        self.0.len()
    }

    fn example(&self, index: usize) -> Result<Example, DataError> {
        self.0.get(index).cloned().ok_or(DataError::Example {
            index,
            message: "out of range".into(),
        })
    }
}

/// The visiting order of `epoch`.
pub fn epoch_order(seed: u64, epoch: u64, n: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7153_a0d3_e2c1_9b47);
    rng.set_stream(epoch);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
    order
}

/// A batch with the data position after it.
#[derive(Debug)]
pub struct LoadedBatch {
    pub batch: HostBatch,
    pub next: DataPosition,
    /// Filtered examples skipped while filling this batch.
    pub filtered: u64,
}

/// Fills batches in order from `start`; pure, so the loader thread and tests share it.
pub struct BatchStream {
    source: Arc<dyn ExampleSource>,
    config: ModelConfig,
    batch_size: usize,
    seed: u64,
    position: DataPosition,
    order: Vec<usize>,
    status_dropout: f64,
    status_dropout_states: bool,
    seg_pooling: SegPooling,
}

impl BatchStream {
    pub fn new(
        source: Arc<dyn ExampleSource>,
        config: ModelConfig,
        batch_size: usize,
        seed: u64,
        start: DataPosition,
    ) -> Result<Self, DataError> {
        if source.is_empty() {
            return Err(DataError::Empty);
        }
        let order = epoch_order(seed, start.epoch, source.len());
        Ok(Self {
            source,
            config,
            batch_size,
            seed,
            position: start,
            order,
            status_dropout: 0.0,
            status_dropout_states: false,
            seg_pooling: SegPooling::Majority,
        })
    }

    /// Zeroes the ego velocity and acceleration of the encoder's status input of each example
    /// with probability `p`, drawn from the example's place in the data order (so a resumed run
    /// drops the same ones).
    pub fn with_status_dropout(mut self, p: f64) -> Self {
        self.status_dropout = p;
        self
    }

    /// With the status dropout, also zeroes every decoder state input of a dropped example.
    pub fn with_status_dropout_states(mut self, on: bool) -> Self {
        self.status_dropout_states = on;
        self
    }

    /// Pools the segmentation targets to the backbone's grid by `pooling`.
    pub fn with_seg_pooling(mut self, pooling: SegPooling) -> Self {
        self.seg_pooling = pooling;
        self
    }

    fn drops_status(&self, position: DataPosition) -> bool {
        if self.status_dropout <= 0.0 {
            return false;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x57a7_05d2_0f00_0001);
        rng.set_stream(position.epoch);
        rng.set_word_pos(2 * position.cursor as u128);
        rng.random::<f64>() < self.status_dropout
    }

    pub fn next_batch(&mut self) -> Result<LoadedBatch, DataError> {
        let n = self.source.len();
        let mut examples = Vec::with_capacity(self.batch_size);
        let mut dropped = Vec::with_capacity(self.batch_size);
        let mut filtered = 0u64;
        let mut since_usable = 0usize;
        while examples.len() < self.batch_size {
            if self.position.cursor >= n {
                self.position = DataPosition {
                    epoch: self.position.epoch + 1,
                    cursor: 0,
                };
                self.order = epoch_order(self.seed, self.position.epoch, n);
            }
            let index = self.order[self.position.cursor];
            let at = self.position;
            self.position.cursor += 1;
            let ex = self.source.example(index)?;
            if ex.labels.is_filtered() {
                filtered += 1;
                since_usable += 1;
                if since_usable > n {
                    return Err(DataError::AllFiltered(n));
                }
                continue;
            }
            since_usable = 0;
            dropped.push(self.drops_status(at));
            examples.push(ex);
        }
        let refs: Vec<&Example> = examples.iter().collect();
        let mut batch = HostBatch::from_examples_pooled(&refs, &self.config, self.seg_pooling)?;
        for (row, _) in dropped.iter().enumerate().filter(|(_, d)| **d) {
            batch.status[row * 8 + 4..row * 8 + 8].fill(0.0);
            if self.status_dropout_states {
                let per_row = batch.states.len() / dropped.len();
                batch.states[row * per_row..(row + 1) * per_row].fill(0.0);
            }
        }
        Ok(LoadedBatch {
            batch,
            next: self.position,
            filtered,
        })
    }
}

/// A thread that runs a [`BatchStream`] `prefetch` batches ahead. It stops when dropped.
pub struct Loader {
    rx: Receiver<Result<LoadedBatch, DataError>>,
    handle: Option<JoinHandle<()>>,
}

impl Loader {
    pub fn spawn(mut stream: BatchStream, prefetch: usize) -> Loader {
        let (tx, rx) = sync_channel(prefetch.max(1));
        let handle = std::thread::Builder::new()
            .name("tisa-data".into())
            .spawn(move || loop {
                let item = stream.next_batch();
                let failed = item.is_err();
                if tx.send(item).is_err() || failed {
                    break;
                }
            })
            .ok();
        Loader { rx, handle }
    }

    pub fn next(&self) -> Result<LoadedBatch, DataError> {
        self.rx
            .recv()
            .map_err(|_| DataError::Source("the data thread stopped".into()))?
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        // Unblock the thread (its send fails once the receiver is gone), then wait for it.
        let (_, dead) = sync_channel(1);
        let rx = std::mem::replace(&mut self.rx, dead);
        drop(rx);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use crate::synthetic;

    #[test]
    fn orders_are_permutations_and_resumable() {
        let o = epoch_order(3, 0, 50);
        let mut s = o.clone();
        s.sort();
        assert_eq!(s, (0..50).collect::<Vec<_>>());
        assert_ne!(o, epoch_order(3, 1, 50));
        assert_eq!(o, epoch_order(3, 0, 50));

        let cfg = Preset::builtin("tiny").unwrap().model;
        let source: Arc<dyn ExampleSource> = Arc::new(InMemory(synthetic::examples(&cfg, 0, 10)));
        let mut a = BatchStream::new(source.clone(), cfg.clone(), 4, 9, DataPosition::default()).unwrap();
        let first = a.next_batch().unwrap();
        let second = a.next_batch().unwrap();
        let third = a.next_batch().unwrap();
        assert_eq!(third.next.epoch, 1, "the third batch of 4 crosses into epoch 1");
        // Resuming at the position after the first batch replays the same batches.
        let loader = Loader::spawn(BatchStream::new(source, cfg, 4, 9, first.next).unwrap(), 2);
        assert_eq!(loader.next().unwrap().batch, second.batch);
        assert_eq!(loader.next().unwrap().batch, third.batch);
    }

    #[test]
    fn status_dropout_zeroes_the_ego_motion_of_some_rows_the_same_way_on_resume() {
        let cfg = Preset::builtin("tiny").unwrap().model;
        let source: Arc<dyn ExampleSource> = Arc::new(InMemory(synthetic::examples(&cfg, 0, 40)));
        let stream = |start| {
            BatchStream::new(source.clone(), cfg.clone(), 20, 9, start)
                .unwrap()
                .with_status_dropout(0.5)
        };
        let plain = BatchStream::new(source.clone(), cfg.clone(), 20, 9, DataPosition::default())
            .unwrap()
            .next_batch()
            .unwrap();
        let mut a = stream(DataPosition::default());
        let first = a.next_batch().unwrap();
        let second = a.next_batch().unwrap();
        let rows = |b: &HostBatch| b.status.chunks(8).map(|r| r.to_vec()).collect::<Vec<_>>();
        let zeroed = rows(&first.batch)
            .iter()
            .filter(|r| r[4..].iter().all(|v| *v == 0.0))
            .count();
        assert!((4..=16).contains(&zeroed), "{zeroed} of 20 rows dropped at p = 0.5");
        // Only the encoder's status changes: the command and the decoder's states stay.
        for (d, p) in rows(&first.batch).iter().zip(rows(&plain.batch)) {
            assert_eq!(d[..4], p[..4]);
        }
        assert_eq!(first.batch.states, plain.batch.states);
        assert_eq!(stream(first.next).next_batch().unwrap().batch, second.batch);

        // With the states dropped too, the same rows lose every decoder input, the others none.
        let with_states = BatchStream::new(source.clone(), cfg.clone(), 20, 9, DataPosition::default())
            .unwrap()
            .with_status_dropout(0.5)
            .with_status_dropout_states(true)
            .next_batch()
            .unwrap();
        assert_eq!(with_states.batch.status, first.batch.status);
        let per_row = plain.batch.states.len() / 20;
        for (row, status) in rows(&first.batch).iter().enumerate() {
            let got = &with_states.batch.states[row * per_row..(row + 1) * per_row];
            let dropped = status[4..].iter().all(|v| *v == 0.0);
            if dropped {
                assert!(got.iter().all(|v| *v == 0.0), "row {row} kept a state input");
            } else {
                assert_eq!(got, &plain.batch.states[row * per_row..(row + 1) * per_row]);
            }
        }
    }
}
