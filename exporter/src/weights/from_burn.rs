//! Reading the parameters out of the trainer's burn model, by their module paths.

use super::Weights;
use crate::error::ExportError;
use burn::store::ModuleSnapshot;
use tisa_trainer::TisaPlanner;

/// Every tensor of the model (parameters and batch-norm running statistics) by module path.
pub fn weights_of(model: &TisaPlanner) -> Result<Weights, ExportError> {
    let mut w = Weights::new();
    for t in model.collect(None, None, false) {
        let name = t.name.clone();
        let (_, dtype, shape, _, bytes) = t.into_parts().map_err(|e| ExportError::Checkpoint {
            path: name.clone(),
            message: format!("cannot read tensor data: {e:?}"),
        })?;
        if dtype != burn::tensor::DType::F32 {
            return Err(ExportError::DType {
                path: name,
                dtype: format!("{dtype:?}"),
            });
        }
        let raw: &[u8] = &bytes;
        if !raw.len().is_multiple_of(4) {
            return Err(ExportError::Checkpoint {
                path: name,
                message: format!("{} bytes is not a whole number of f32", raw.len()),
            });
        }
        let data = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        w.insert(&name, shape.to_vec(), data)?;
    }
    Ok(w)
}

/// The ε of the model's batch norms (one value; an error if they differ).
pub fn batch_norm_eps(model: &TisaPlanner) -> Result<f64, ExportError> {
    use tisa_trainer::model::backbone::{Backbone, ConvBn};
    fn visit<'a>(b: &'a Backbone, out: &mut Vec<&'a ConvBn>) {
        out.push(&b.stem);
        for block in b.stages.iter().flatten() {
            out.push(&block.conv1);
            out.push(&block.conv2);
            if let Some(d) = &block.downsample {
                out.push(d);
            }
        }
    }
    let mut all = Vec::new();
    visit(&model.bev_backbone, &mut all);
    if let Some(cam) = &model.camera_backbone {
        visit(cam, &mut all);
    }
    let eps = all.first().map(|c| c.bn.epsilon).unwrap_or(1e-5);
    if all.iter().any(|c| c.bn.epsilon != eps) {
        return Err(ExportError::Config(
            "the batch norms use different ε; the exporter folds with one".into(),
        ));
    }
    Ok(eps)
}
