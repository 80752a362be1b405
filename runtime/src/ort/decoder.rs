//! ONNX Runtime's step decoder: the encoding read in place from host buffers, the KV cache passed
//! from output to input as ORT values, rows regrouped between steps.

use super::graph::{f32_view, OrtGraph};
use crate::encoding::{Encoded, RowEncodings};
use crate::error::RuntimeError;
use crate::pool::PoolGuard;
use crate::runtime::StepDecoder;
use crate::tensor::{gather_rows, Tensor as HostTensor};
use ort::session::{Session, SessionInputValue};
use ort::value::{DynValue, Tensor, TensorRef};
use tisa_core::graph::{self as contract, STEP_FILE};

pub(super) struct OrtDecoder<'a> {
    pub(super) graph: &'a OrtGraph,
    pub(super) session: PoolGuard<'a, Session, RuntimeError>,
    pub(super) memory_names: &'a [String],
    pub(super) past_names: &'a [String],
    pub(super) encodings: RowEncodings,
    pub(super) bound: BoundEncoding,
    /// The previous step's presents, fed back as they are.
    pub(super) past: Vec<DynValue>,
    pub(super) rows: usize,
    /// The most rows later regroups ask for ([`StepDecoder::reserve`]).
    pub(super) reserved: usize,
    pub(super) past_len: usize,
    pub(super) logits: Option<DynValue>,
}

/// The ego token and memory tensors the rows read, in host buffers that each step's inputs view.
/// When every row reads one scene's encoding (a request's samples), that row is repeated to a
/// capacity that grows by doubling and the first `rows` are viewed, so regrouping copies nothing
/// until the rows outgrow it.
pub(super) struct BoundEncoding {
    /// Ego token first, then key and value of each layer; the rows `0..rows` are the ones read.
    tensors: Vec<HostTensor>,
    /// The one encoding row repeated, when that is what `tensors` hold.
    repeated: Option<usize>,
}

impl BoundEncoding {
    pub(super) fn new(encodings: &RowEncodings) -> Result<BoundEncoding, RuntimeError> {
        let mut bound = BoundEncoding {
            tensors: Vec::new(),
            repeated: None,
        };
        bound.rebind(encodings, 0)?;
        Ok(bound)
    }

    /// Makes the buffers hold the rows' encodings (a no-op when the repeated row already covers
    /// them), a repeated row for at least `reserve` rows.
    pub(super) fn rebind(&mut self, encodings: &RowEncodings, reserve: usize) -> Result<(), RuntimeError> {
        let err = |m: String| RuntimeError::new(STEP_FILE, m);
        let rows = encodings.rows();
        let one = rows.first().copied().filter(|&r| rows.iter().all(|&x| x == r));
        let encoded: Encoded = match one {
            Some(r) => {
                let capacity = self.tensors.first().map_or(0, HostTensor::batch);
                if self.repeated == Some(r) && capacity >= rows.len().max(reserve) {
                    return Ok(());
                }
                let repeat = vec![r; rows.len().next_power_of_two().max(reserve)];
                encodings.source().select_rows(&repeat).map_err(err)?
            }
            None => encodings.selected().map_err(err)?.into_owned(),
        };
        self.repeated = one;
        self.tensors = std::iter::once(encoded.ego_token)
            .chain(encoded.memory.into_iter().flat_map(|(k, v)| [k, v]))
            .collect();
        Ok(())
    }

    /// Views of the first `rows` rows of each tensor: the ego token, then the memory.
    fn views(&self, rows: usize) -> Result<Vec<TensorRef<'_, f32>>, RuntimeError> {
        self.tensors
            .iter()
            .map(|t| {
                let mut shape = t.shape.clone();
                let width = t.data.len().checked_div(t.batch()).unwrap_or(0);
                if let Some(b) = shape.first_mut() {
                    *b = rows;
                }
                let data = t
                    .data
                    .get(..rows * width)
                    .ok_or_else(|| RuntimeError::new(STEP_FILE, format!("{rows} rows of {:?}", t.shape)))?;
                TensorRef::from_array_view((shape, data)).map_err(|e| RuntimeError::new(STEP_FILE, e.to_string()))
            })
            .collect()
    }
}

impl StepDecoder for OrtDecoder<'_> {
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
        let g = STEP_FILE;
        if states.len() != self.rows {
            return Err(RuntimeError::new(
                g,
                format!("{} states for a batch of {}", states.len(), self.rows),
            ));
        }
        let flat: Vec<f32> = states.iter().flatten().copied().collect();
        let st = Tensor::from_array((vec![self.rows, 4], flat))
            .map_err(|e| RuntimeError::new(g, e.to_string()))?
            .into_dyn();
        let views = self.bound.views(self.rows)?;
        let mut views = views.into_iter();
        let ego = views.next().ok_or_else(|| RuntimeError::new(g, "no ego token"))?;
        let mut inputs: Vec<(&str, SessionInputValue<'_>)> =
            Vec::with_capacity(2 + self.memory_names.len() + self.past.len());
        inputs.push((contract::EGO_TOKEN, ego.into()));
        inputs.push((contract::STATE, (&st).into()));
        inputs.extend(self.memory_names.iter().map(String::as_str).zip(views.map(Into::into)));
        inputs.extend(
            self.past_names
                .iter()
                .zip(&self.past)
                .map(|(n, v)| (n.as_str(), v.into())),
        );
        let mut out = self.graph.run_with(&mut self.session, inputs)?;
        self.past = out.split_off(1);
        self.past_len += 1;
        self.logits = out.pop();
        match &self.logits {
            Some(l) => Ok(f32_view(g, l)?.1),
            None => Err(RuntimeError::new(g, "no logits")),
        }
    }

    fn regroup(&mut self, parents: &[usize]) -> Result<(), RuntimeError> {
        let g = STEP_FILE;
        if let Some(&p) = parents.iter().find(|&&p| p >= self.rows) {
            return Err(RuntimeError::new(g, format!("row {p} of a decoder of {}", self.rows)));
        }
        self.past = self
            .past
            .iter()
            .map(|v| {
                let (mut shape, data) = f32_view(g, v)?;
                let batch = shape.first().copied().unwrap_or(1);
                let data = gather_rows(data, batch, parents).map_err(|m| RuntimeError::new(g, m))?;
                if let Some(b) = shape.first_mut() {
                    *b = parents.len();
                }
                Tensor::from_array((shape, data))
                    .map(|t| t.into_dyn())
                    .map_err(|e| RuntimeError::new(g, e.to_string()))
            })
            .collect::<Result<_, _>>()?;
        if self.encodings.regroup(parents).map_err(|m| RuntimeError::new(g, m))? {
            self.bound.rebind(&self.encodings, self.reserved)?;
        }
        self.rows = parents.len();
        Ok(())
    }

    fn reserve(&mut self, rows: usize) -> Result<(), RuntimeError> {
        self.reserved = rows;
        self.bound.rebind(&self.encodings, rows)
    }

    fn past_len(&self) -> usize {
        self.past_len
    }
}
