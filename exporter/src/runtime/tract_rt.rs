//! Running a graph in tract: loaded with its symbolic axes (or with concrete input shapes),
//! optimised, and run with named inputs.

use super::{io_names, ordered, Named, RuntimeError, TensorF32};
use tract_onnx::prelude::*;

fn fail(e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Failed {
        runtime: "tract",
        message: format!("{e:#}"),
    }
}

/// An optimised, runnable tract model.
pub struct TractModel {
    plan: Arc<TypedRunnableModel>,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl TractModel {
    /// Loads with the graph's own (symbolic) input facts.
    pub fn load(bytes: &[u8]) -> Result<TractModel, RuntimeError> {
        Self::load_with(bytes, None)
    }

    /// Loads with every input fixed to the given shape (in the graph's input order).
    pub fn load_concrete(bytes: &[u8], shapes: &[Vec<usize>]) -> Result<TractModel, RuntimeError> {
        Self::load_with(bytes, Some(shapes))
    }

    fn load_with(bytes: &[u8], shapes: Option<&[Vec<usize>]>) -> Result<TractModel, RuntimeError> {
        let (inputs, outputs) = io_names(bytes)?;
        let mut model = tract_onnx::onnx().model_for_read(&mut &bytes[..]).map_err(fail)?;
        if let Some(shapes) = shapes {
            if shapes.len() != inputs.len() {
                return Err(fail(format!("{} shapes for {} inputs", shapes.len(), inputs.len())));
            }
            for (i, s) in shapes.iter().enumerate() {
                model.set_input_fact(i, f32::fact(s).into()).map_err(fail)?;
            }
        }
        let plan = model.into_optimized().map_err(fail)?.into_runnable().map_err(fail)?;
        Ok(TractModel { plan, inputs, outputs })
    }

    pub fn input_names(&self) -> &[String] {
        &self.inputs
    }

    /// Runs with named inputs; returns the outputs in the graph's order.
    pub fn run(&self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        let values = ordered(&self.inputs, given)?
            .into_iter()
            .map(|t| Tensor::from_shape(&t.shape, &t.data).map(|t| t.into_tvalue()))
            .collect::<TractResult<TVec<TValue>>>()
            .map_err(fail)?;
        let out = self.plan.run(values).map_err(fail)?;
        if out.len() != self.outputs.len() {
            return Err(fail(format!(
                "{} outputs for {} declared",
                out.len(),
                self.outputs.len()
            )));
        }
        out.into_iter()
            .zip(&self.outputs)
            .map(|(v, name)| {
                let t = v.into_tensor();
                let t = t.cast_to::<f32>().map_err(fail)?;
                let view = t.to_plain_array_view::<f32>().map_err(fail)?;
                Ok((
                    name.clone(),
                    TensorF32 {
                        shape: view.shape().to_vec(),
                        data: view.iter().copied().collect(),
                    },
                ))
            })
            .collect()
    }
}
