//! The burn model behind the same named-tensor interface as the ONNX graphs, so that parity and
//! the plan loop treat burn, tract and ONNX Runtime alike.

use super::{Named, RuntimeError, TensorF32};
use burn::tensor::{Device, Tensor, TensorData};
use tisa_trainer::{KvCache, TisaPlanner};

fn fail(e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Failed {
        runtime: "burn",
        message: e.to_string(),
    }
}

fn get<'a>(given: &'a [(String, TensorF32)], name: &str) -> Result<&'a TensorF32, RuntimeError> {
    given
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, t)| t)
        .ok_or_else(|| RuntimeError::MissingInput(name.to_string()))
}

fn to_burn<const D: usize>(t: &TensorF32, device: &Device) -> Result<Tensor<D>, RuntimeError> {
    let shape: [usize; D] = t
        .shape
        .clone()
        .try_into()
        .map_err(|_| fail(format!("expected rank {D}, got shape {:?}", t.shape)))?;
    Ok(Tensor::from_data(TensorData::new(t.data.clone(), shape), device))
}

fn from_burn<const D: usize>(t: Tensor<D>) -> Result<TensorF32, RuntimeError> {
    let shape = t.dims().to_vec();
    let data = t.into_data().try_to_vec::<f32>().map_err(|e| fail(format!("{e:?}")))?;
    TensorF32::new(shape, data).map_err(fail)
}

/// The trainer's model, run through `encode`, `step` and `decode_full`.
pub struct BurnModel<'m> {
    model: &'m TisaPlanner,
    device: Device,
}

impl<'m> BurnModel<'m> {
    pub fn new(model: &'m TisaPlanner) -> Self {
        BurnModel {
            model,
            device: model.device(),
        }
    }

    fn layers(&self) -> usize {
        self.model.config().decoder_layers
    }

    fn memory(&self, given: &[(String, TensorF32)]) -> Result<Vec<(Tensor<4>, Tensor<4>)>, RuntimeError> {
        if !self.model.config().cross_attention {
            return Ok(Vec::new());
        }
        (0..self.layers())
            .map(|i| {
                let k = to_burn::<4>(get(given, &format!("memory.{i}.key"))?, &self.device)?;
                let v = to_burn::<4>(get(given, &format!("memory.{i}.value"))?, &self.device)?;
                Ok((k, v))
            })
            .collect()
    }

    /// `lidar_bev`, `status` (+ `camera`) → `ego_token`, `memory.{i}.key/value`.
    pub fn encode(&self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        let bev = to_burn::<4>(get(given, "lidar_bev")?, &self.device)?;
        let status = to_burn::<2>(get(given, "status")?, &self.device)?;
        let camera = match self.model.config().camera {
            Some(_) => Some(to_burn::<4>(get(given, "camera")?, &self.device)?),
            None => None,
        };
        let enc = self.model.encode(bev, status, camera);
        let mut out = vec![("ego_token".to_string(), from_burn(enc.ego_token)?)];
        for (i, (k, v)) in enc.memory.into_iter().enumerate() {
            out.push((format!("memory.{i}.key"), from_burn(k)?));
            out.push((format!("memory.{i}.value"), from_burn(v)?));
        }
        Ok(out)
    }

    /// `ego_token`, `state`, memory, `past_key_values.{i}.*` → `logits`, `present.{i}.*`.
    pub fn step(&self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        let ego = to_burn::<2>(get(given, "ego_token")?, &self.device)?;
        let state = to_burn::<2>(get(given, "state")?, &self.device)?;
        let memory = self.memory(given)?;
        let mut cache = KvCache::new();
        for i in 0..self.layers() {
            let k = get(given, &format!("past_key_values.{i}.key"))?;
            let v = get(given, &format!("past_key_values.{i}.value"))?;
            if k.shape.get(2).copied().unwrap_or(0) > 0 {
                cache
                    .layers
                    .push((to_burn::<4>(k, &self.device)?, to_burn::<4>(v, &self.device)?));
            }
        }
        if !cache.layers.is_empty() && cache.layers.len() != self.layers() {
            return Err(fail("some layers have a past and others none"));
        }
        let (logits, present) = self.model.step(ego, &memory, state, &cache);
        let mut out = vec![("logits".to_string(), from_burn(logits)?)];
        for (i, (k, v)) in present.layers.into_iter().enumerate() {
            out.push((format!("present.{i}.key"), from_burn(k)?));
            out.push((format!("present.{i}.value"), from_burn(v)?));
        }
        Ok(out)
    }

    /// `ego_token`, `states`, memory → `logits` [B, L, 8192].
    pub fn decode_full(&self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        let ego = to_burn::<2>(get(given, "ego_token")?, &self.device)?;
        let states = to_burn::<3>(get(given, "states")?, &self.device)?;
        let memory = self.memory(given)?;
        let logits = self.model.decode_full(ego, states, &memory);
        Ok(vec![("logits".to_string(), from_burn(logits)?)])
    }
}
