//! One ONNX graph in tract: typed and decluttered once with its symbolic axes, run by plans
//! specialised to the axis sizes of each call ([`SpecialisedPlans`]), with inputs and outputs in
//! the caller's order (the graph contract's), whatever order the graph lists them in.

use super::plans::{SpecialisedPlans, State};
use crate::error::RuntimeError;
use crate::tensor::Tensor as HostTensor;
use tract_onnx::prelude::*;

pub struct TractGraph {
    name: &'static str,
    /// `input_order[k]`: which of the caller's inputs feeds the graph's input k.
    input_order: Vec<usize>,
    /// `output_at[j]`: the graph's output position of the caller's output j.
    output_at: Vec<usize>,
    plans: SpecialisedPlans,
}

/// The graph's output names, in its order.
fn output_names(graph: &TypedModel) -> TractResult<Vec<String>> {
    Ok(graph
        .output_outlets()?
        .iter()
        .map(|o| {
            graph
                .outlet_label(*o)
                .map(str::to_string)
                .unwrap_or_else(|| graph.node(o.node).name.clone())
        })
        .collect())
}

fn input_names(graph: &TypedModel) -> TractResult<Vec<String>> {
    Ok(graph
        .input_outlets()?
        .iter()
        .map(|o| graph.node(o.node).name.clone())
        .collect())
}

impl TractGraph {
    /// Loads `bytes`, whose inputs and outputs must be exactly `inputs` and `outputs` (in any
    /// order); `prepared` states are made per specialised plan.
    pub fn load(
        name: &'static str,
        bytes: &[u8],
        inputs: &[&str],
        outputs: &[&str],
        prepared: usize,
    ) -> Result<TractGraph, RuntimeError> {
        let err = |e: TractError| RuntimeError::new(name, format!("{e:#}"));
        // tract is built without its multithreaded matmul: one graph run uses one thread, and
        // parallelism comes from concurrent plans (`RuntimeOptions::intra_threads` is ORT's).
        let graph = tract_onnx::onnx()
            .model_for_read(&mut std::io::Cursor::new(bytes))
            .and_then(|m| m.into_typed())
            .and_then(|m| m.into_decluttered())
            .map_err(err)?;
        let mut input_order = Vec::new();
        for n in input_names(&graph).map_err(err)? {
            let k = inputs
                .iter()
                .position(|i| *i == n)
                .ok_or_else(|| RuntimeError::new(name, format!("unexpected graph input {n:?}")))?;
            input_order.push(k);
        }
        if input_order.len() != inputs.len() {
            return Err(RuntimeError::new(
                name,
                format!("graph has {} inputs, the contract {}", input_order.len(), inputs.len()),
            ));
        }
        let graph_outputs = output_names(&graph).map_err(err)?;
        let mut output_at = Vec::new();
        for o in outputs {
            let j = graph_outputs.iter().position(|g| g == o).ok_or_else(|| {
                RuntimeError::new(name, format!("graph has no output {o:?} (outputs: {graph_outputs:?})"))
            })?;
            output_at.push(j);
        }
        Ok(TractGraph {
            name,
            input_order,
            output_at,
            plans: SpecialisedPlans::new(name, graph, prepared)?,
        })
    }

    /// Loads any graph with its own inputs and outputs, in its own order (tools that build
    /// graphs of their own, such as the backbone probe). Returns their names too.
    #[allow(clippy::type_complexity)]
    pub fn load_as_is(
        name: &'static str,
        bytes: &[u8],
    ) -> Result<(TractGraph, Vec<String>, Vec<String>), RuntimeError> {
        let err = |e: TractError| RuntimeError::new(name, format!("{e:#}"));
        let graph = tract_onnx::onnx()
            .model_for_read(&mut std::io::Cursor::new(bytes))
            .and_then(|m| m.into_typed())
            .map_err(err)?;
        let (inputs, outputs) = (input_names(&graph).map_err(err)?, output_names(&graph).map_err(err)?);
        let ins: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let outs: Vec<&str> = outputs.iter().map(String::as_str).collect();
        let g = TractGraph::load(name, bytes, &ins, &outs, 1)?;
        Ok((g, inputs, outputs))
    }

    /// How many plans specialised to axis sizes the graph holds at most.
    pub fn plan_capacity(&self) -> usize {
        self.plans.capacity()
    }

    /// Runs on inputs in the caller's order; returns outputs in the caller's order.
    pub fn run(&self, inputs: &[TValue]) -> Result<Vec<TValue>, RuntimeError> {
        let ordered: TVec<TValue> = self.input_order.iter().map(|&k| inputs[k].clone()).collect();
        let shapes: Vec<&[usize]> = ordered.iter().map(|t| t.shape()).collect();
        let plan = self.plans.get(&self.plans.sizes_of(&shapes)?)?;
        let mut state = plan.state()?;
        let mut out = State::run(&mut state, ordered).map_err(|e| RuntimeError::new(self.name, format!("{e:#}")))?;
        let mut taken: Vec<Option<TValue>> = out.drain(..).map(Some).collect();
        self.output_at
            .iter()
            .map(|&j| {
                taken
                    .get_mut(j)
                    .and_then(Option::take)
                    .ok_or_else(|| RuntimeError::new(self.name, "output missing"))
            })
            .collect()
    }

    /// [`TractGraph::run`] on host tensors.
    pub fn run_host(&self, inputs: &[&HostTensor]) -> Result<Vec<HostTensor>, RuntimeError> {
        if inputs.len() != self.input_order.len() {
            return Err(RuntimeError::new(
                self.name,
                format!(
                    "{} inputs given, the graph takes {}",
                    inputs.len(),
                    self.input_order.len()
                ),
            ));
        }
        let values = inputs
            .iter()
            .map(|t| to_tract(self.name, t))
            .collect::<Result<Vec<_>, _>>()?;
        self.run(&values)?.iter().map(|v| from_tract(self.name, v)).collect()
    }
}

pub(super) fn to_tract(name: &'static str, t: &HostTensor) -> Result<TValue, RuntimeError> {
    Tensor::from_shape(&t.shape, &t.data)
        .map(TValue::from)
        .map_err(|e| RuntimeError::new(name, format!("{e:#}")))
}

pub(super) fn from_tract(name: &'static str, t: &TValue) -> Result<HostTensor, RuntimeError> {
    Ok(HostTensor {
        shape: t.shape().to_vec(),
        data: f32_slice(name, t)?.to_vec(),
    })
}

pub(super) fn f32_slice<'t>(name: &'static str, t: &'t TValue) -> Result<&'t [f32], RuntimeError> {
    let view = t
        .try_as_plain_ram()
        .map_err(|e| RuntimeError::new(name, format!("{e:#}")))?;
    view.as_slice::<f32>()
        .map_err(|e| RuntimeError::new(name, format!("{e:#}")))
}
