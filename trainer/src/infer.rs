//! The burn model as a `tisa-runtime` [`Runtime`]: the encoder once, then decoder steps with the
//! model's own KV cache, driven by the one plan loop (`tisa_runtime::Planner`) that also drives
//! tract and ONNX Runtime. So evaluation, preference mining and serving choose actions with the
//! same sampling (`tisa_core::sampling`) and the same kinematics, and a seed gives the same plan
//! wherever the logits agree.

use crate::batch::HostBatch;
use crate::host_tensor::{burn_error, to_burn, to_host};
use crate::model::{KvCache, TisaPlanner};
use burn::tensor::{Device, Int, Tensor, TensorData};
use tisa_core::ActionBins;
use tisa_runtime::encoding::is_identity;
use tisa_runtime::{
    Candidate, Encoded, EncoderInput, PlanError, PlanSpec, Planner, Runtime, RuntimeError, SceneTask, StepDecoder,
    Tensor as HostTensor,
};

/// The device inference runs on (no autodiff).
pub fn inference_device() -> Device {
    Device::flex()
}

/// The trainer's model behind the runtime traits.
pub struct BurnRuntime<'m> {
    model: &'m TisaPlanner,
    device: Device,
}

impl<'m> BurnRuntime<'m> {
    pub fn new(model: &'m TisaPlanner) -> BurnRuntime<'m> {
        BurnRuntime {
            model,
            device: model.device(),
        }
    }

    /// The plan loop with the bins and horizon the model was trained for.
    pub fn planner(&self) -> Planner {
        Planner {
            bins: ActionBins::default(),
            horizon: self.model.config().horizon,
        }
    }

    fn memory(&self, encoded: &Encoded) -> Result<Vec<(Tensor<4>, Tensor<4>)>, RuntimeError> {
        encoded
            .memory
            .iter()
            .map(|(k, v)| Ok((to_burn::<4>(k, &self.device)?, to_burn::<4>(v, &self.device)?)))
            .collect()
    }
}

/// Rows `rows` of `t` along axis 0: the tensor itself when that is every row in order, a
/// broadcast view when one scene feeds all rows (its samples), a gather otherwise.
fn pick_rows<const D: usize>(t: Tensor<D>, rows: &[usize], device: &Device) -> Tensor<D> {
    let batch = t.dims()[0];
    if is_identity(rows, batch) {
        return t;
    }
    if batch == 1 {
        let mut shape = [-1i64; D];
        shape[0] = rows.len() as i64;
        return t.expand(shape);
    }
    let index: Vec<i64> = rows.iter().map(|&r| r as i64).collect();
    let index = Tensor::<1, Int>::from_data(TensorData::new(index, [rows.len()]), device);
    t.select(0, index)
}

impl Runtime for BurnRuntime<'_> {
    fn name(&self) -> &'static str {
        "burn"
    }

    fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError> {
        let bev = to_burn::<4>(&input.lidar_bev, &self.device)?;
        let status = to_burn::<2>(&input.status, &self.device)?;
        let camera = match (&self.model.config().camera, &input.camera) {
            (Some(_), Some(c)) => Some(to_burn::<4>(c, &self.device)?),
            (Some(_), None) => return Err(burn_error("the model takes a camera image")),
            (None, _) => None,
        };
        let enc = self.model.encode(bev, status, camera);
        Ok(Encoded {
            ego_token: to_host(enc.ego_token)?,
            memory: enc
                .memory
                .into_iter()
                .map(|(k, v)| Ok((to_host(k)?, to_host(v)?)))
                .collect::<Result<_, RuntimeError>>()?,
        })
    }

    fn decoder<'a>(&'a self, encoded: &Encoded, rows: &[usize]) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError> {
        if let Some(&r) = rows.iter().find(|&&r| r >= encoded.batch()) {
            return Err(burn_error(format!("row {r} of an encoding of {}", encoded.batch())));
        }
        let source_ego = to_burn::<2>(&encoded.ego_token, &self.device)?;
        let source_memory = self.memory(encoded)?;
        let mut decoder = BurnDecoder {
            model: self.model,
            device: self.device.clone(),
            ego_token: source_ego.clone(),
            memory: source_memory.clone(),
            source_ego,
            source_memory,
            encoding_rows: rows.to_vec(),
            cache: KvCache::new(),
            rows: rows.len(),
            past_len: 0,
            logits: Vec::new(),
        };
        decoder.bind_encodings();
        Ok(Box::new(decoder))
    }

    fn decode_full(&self, encoded: &Encoded, states: &HostTensor) -> Result<HostTensor, RuntimeError> {
        let ego = to_burn::<2>(&encoded.ego_token, &self.device)?;
        let states = to_burn::<3>(states, &self.device)?;
        let logits = self.model.decode_full(ego, states, &self.memory(encoded)?);
        to_host(logits)
    }
}

struct BurnDecoder<'m> {
    model: &'m TisaPlanner,
    device: Device,
    /// The rows' encodings (picked from the encoder's by `encoding_rows`).
    ego_token: Tensor<2>,
    memory: Vec<(Tensor<4>, Tensor<4>)>,
    source_ego: Tensor<2>,
    source_memory: Vec<(Tensor<4>, Tensor<4>)>,
    /// The encoder row each decoder row reads.
    encoding_rows: Vec<usize>,
    cache: KvCache,
    rows: usize,
    past_len: usize,
    logits: Vec<f32>,
}

impl BurnDecoder<'_> {
    fn bind_encodings(&mut self) {
        let (rows, device) = (&self.encoding_rows, &self.device);
        self.ego_token = pick_rows(self.source_ego.clone(), rows, device);
        self.memory = self
            .source_memory
            .iter()
            .map(|(k, v)| (pick_rows(k.clone(), rows, device), pick_rows(v.clone(), rows, device)))
            .collect();
    }
}

impl StepDecoder for BurnDecoder<'_> {
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
        if states.len() != self.rows {
            return Err(burn_error(format!("{} states for {} rows", states.len(), self.rows)));
        }
        let flat: Vec<f32> = states.iter().flatten().copied().collect();
        let state = Tensor::<2>::from_data(TensorData::new(flat, [self.rows, 4]), &self.device);
        let (logits, present) = self
            .model
            .step(self.ego_token.clone(), &self.memory, state, &self.cache);
        self.cache = present;
        self.past_len += 1;
        self.logits = logits
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| burn_error(format!("reading logits: {e:?}")))?;
        Ok(&self.logits)
    }

    fn regroup(&mut self, parents: &[usize]) -> Result<(), RuntimeError> {
        if let Some(&p) = parents.iter().find(|&&p| p >= self.rows) {
            return Err(burn_error(format!("row {p} of a decoder of {}", self.rows)));
        }
        let device = &self.device;
        for (k, v) in &mut self.cache.layers {
            *k = pick_rows(k.clone(), parents, device);
            *v = pick_rows(v.clone(), parents, device);
        }
        let encoding_rows: Vec<usize> = parents.iter().map(|&p| self.encoding_rows[p]).collect();
        if encoding_rows != self.encoding_rows {
            self.encoding_rows = encoding_rows;
            self.bind_encodings();
        }
        self.rows = parents.len();
        Ok(())
    }

    fn past_len(&self) -> usize {
        self.past_len
    }
}

/// The encoder inputs of a host batch (`bev`, `status`, `camera`).
pub fn encoder_input(host: &HostBatch) -> Result<EncoderInput, PlanError> {
    let tensor = |shape: Vec<usize>, data: &[f32]| HostTensor::new(shape, data.to_vec()).map_err(PlanError::Input);
    Ok(EncoderInput {
        lidar_bev: tensor(host.bev_shape.to_vec(), &host.bev)?,
        camera: host
            .camera
            .as_ref()
            .map(|(data, shape)| tensor(shape.to_vec(), data))
            .transpose()?,
        status: tensor(vec![host.size, tisa_core::STATUS_DIM], &host.status)?,
    })
}

/// The plans of `specs[b]` for scene b of `input`, all in one batch; the first scene that fails
/// fails them all.
pub fn plan_scenes(
    model: &TisaPlanner,
    input: &EncoderInput,
    specs: &[PlanSpec],
) -> Result<Vec<Vec<Candidate>>, PlanError> {
    let rt = BurnRuntime::new(model);
    let tasks: Vec<SceneTask<'_>> = specs.iter().map(SceneTask::new).collect();
    rt.planner()
        .plan_scenes(&rt, input, &tasks)?
        .into_iter()
        .map(|r| r.map(|out| out.candidates))
        .collect()
}

/// One greedy plan per scene of `input`, from `speeds[b]`.
pub fn plan_greedy(model: &TisaPlanner, input: &EncoderInput, speeds: &[f64]) -> Result<Vec<Candidate>, PlanError> {
    let specs: Vec<PlanSpec> = speeds.iter().map(|&v| PlanSpec::greedy(v)).collect();
    Ok(plan_scenes(model, input, &specs)?.into_iter().flatten().collect())
}

/// The candidates of one scene (`input` of batch 1): `spec.samples` of them, sample i drawing
/// from `sample_rng(spec.seed, i)`.
pub fn plan_samples(model: &TisaPlanner, input: &EncoderInput, spec: &PlanSpec) -> Result<Vec<Candidate>, PlanError> {
    Ok(plan_scenes(model, input, std::slice::from_ref(spec))?
        .into_iter()
        .flatten()
        .collect())
}

#[cfg(test)]
mod tests;
