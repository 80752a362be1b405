//! burn's own decoder step, timed like the graphs: the trainer's model with its KV cache (the
//! reference every export is checked against), at the preset's initial weights (latency does not
//! depend on the weights), on burn's `flex` CPU backend.

use burn::tensor::{Tensor, TensorData};
use std::time::{Duration, Instant};
use tisa_core::ModelConfig;
use tisa_server::runtime::EncoderInput;
use tisa_trainer::{EncoderOut, KvCache, TisaPlanner};

pub struct BurnStep {
    model: TisaPlanner,
    encoded: EncoderOut,
}

fn tensor4(t: &tisa_server::tensor::Tensor, device: &burn::tensor::Device) -> Result<Tensor<4>, String> {
    let shape: [usize; 4] = t
        .shape
        .clone()
        .try_into()
        .map_err(|s| format!("expected a rank-4 input, got shape {s:?}"))?;
    Ok(Tensor::from_data(TensorData::new(t.data.clone(), shape), device))
}

impl BurnStep {
    /// The model of `config` at its initial weights, and the encoding of `input` (batch 1).
    pub fn new(config: &ModelConfig, input: &EncoderInput) -> Result<BurnStep, String> {
        let device = tisa_trainer::infer::inference_device();
        let model = TisaPlanner::new(config, &device, 0).map_err(|e| e.to_string())?;
        let bev = tensor4(&input.lidar_bev, &device)?;
        let camera = input.camera.as_ref().map(|c| tensor4(c, &device)).transpose()?;
        let status = Tensor::<2>::from_data(
            TensorData::new(input.status.data.clone(), [1, input.status.data.len()]),
            &device,
        );
        let encoded = model.encode(bev, status, camera);
        Ok(BurnStep { model, encoded })
    }

    /// The batch-1 encoding repeated to `batch` rows.
    pub fn encoding(&self, batch: usize) -> EncoderOut {
        let e = &self.encoded;
        EncoderOut {
            ego_token: e.ego_token.clone().repeat_dim(0, batch),
            env: e.env.clone().repeat_dim(0, batch),
            memory: e
                .memory
                .iter()
                .map(|(k, v)| (k.clone().repeat_dim(0, batch), v.clone().repeat_dim(0, batch)))
                .collect(),
        }
    }

    fn state(&self, batch: usize, k: usize) -> Tensor<2> {
        let data: Vec<f32> = crate::latency::straight(batch, k).into_iter().flatten().collect();
        Tensor::from_data(TensorData::new(data, [batch, 4]), &self.model.device())
    }

    /// The time of the step that sees a past of `past_len`, logits read back to the host (as the
    /// runtimes return them).
    pub fn one_step(&self, encoded: &EncoderOut, past_len: usize) -> Result<Duration, String> {
        let [batch, _] = encoded.ego_token.dims();
        let mut cache = KvCache::new();
        for k in 0..past_len {
            let (_, present) =
                self.model
                    .step(encoded.ego_token.clone(), &encoded.memory, self.state(batch, k), &cache);
            cache = present;
        }
        let state = self.state(batch, past_len);
        let t = Instant::now();
        let (logits, _) = self
            .model
            .step(encoded.ego_token.clone(), &encoded.memory, state, &cache);
        let rows = logits.into_data().try_into_vec::<f32>().map_err(|e| format!("{e:?}"))?;
        let d = t.elapsed();
        std::hint::black_box(rows);
        Ok(d)
    }
}
