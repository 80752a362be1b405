//! Batch-norm statistics for models that were never trained.
//!
//! A freshly initialised model holds the running statistics burn starts with (mean 0,
//! variance 1), so at inference its batch norms are the identity and nothing normalises the
//! backbone: every residual block adds a unit-gain branch to its input, and the feature maps of a
//! ResNet-34 grow layer by layer to magnitudes in the thousands. A trained model's running
//! statistics are those of its own activations, which keeps every ConvBn output near zero mean and
//! unit variance. [`calibrate_batch_norm`] gives an untrained model those statistics: layer by
//! layer, each ConvBn's running mean and variance are set to the per-channel mean and variance
//! (population) of its convolution's output on the given inputs, with the layers before it
//! already calibrated, as a trained network's would be. Weights are left as they are.
//!
//! This is for exports whose weights do not matter (latency measurements of the `paper` preset,
//! which this machine cannot train); the parity check then sees activations of a realistic size.

use crate::error::ExportError;
use burn::module::RunningState;
use burn::tensor::activation::relu;
use burn::tensor::{Tensor, TensorData};
use tisa_runtime::{EncoderInput, Tensor as HostTensor};
use tisa_trainer::host_tensor::{to_burn, to_host};
use tisa_trainer::model::backbone::{Backbone, ConvBn};
use tisa_trainer::TisaPlanner;

/// What a calibration did: per backbone, the largest |value| of its output feature map before
/// and after.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub backbone: String,
    pub layers: usize,
    pub max_abs_before: f64,
    pub max_abs_after: f64,
}

/// Per-channel mean and population variance of [B, C, H, W], accumulated in f64.
fn channel_stats(y: &HostTensor) -> (Vec<f32>, Vec<f32>) {
    let (b, c) = (y.shape[0], y.shape[1]);
    let plane: usize = y.shape[2..].iter().product();
    let n = (b * plane) as f64;
    let mut mean = vec![0.0f32; c];
    let mut var = vec![0.0f32; c];
    for ch in 0..c {
        let values = || (0..b).flat_map(move |i| y.data[(i * c + ch) * plane..(i * c + ch + 1) * plane].iter());
        let m = values().map(|&v| v as f64).sum::<f64>() / n;
        let v = values().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n;
        mean[ch] = m as f32;
        var[ch] = v as f32;
    }
    (mean, var)
}

struct Calibrator {
    layers: usize,
}

impl Calibrator {
    fn conv_bn(&mut self, cb: &mut ConvBn, x: Tensor<4>) -> Result<Tensor<4>, ExportError> {
        let y = cb.conv.forward(x);
        let device = y.device();
        let (mean, var) = channel_stats(&to_host(y.clone())?);
        let c = mean.len();
        cb.bn.running_mean = RunningState::new(Tensor::from_data(TensorData::new(mean, [c]), &device));
        cb.bn.running_var = RunningState::new(Tensor::from_data(TensorData::new(var, [c]), &device));
        self.layers += 1;
        Ok(cb.bn.forward(y))
    }

    fn backbone(&mut self, net: &mut Backbone, x: Tensor<4>) -> Result<Tensor<4>, ExportError> {
        let mut x = relu(self.conv_bn(&mut net.stem, x)?);
        if let Some(pool) = &net.stem_pool {
            x = pool.forward(x);
        }
        for block in net.stages.iter_mut().flatten() {
            let skip = match &mut block.downsample {
                Some(d) => self.conv_bn(d, x.clone())?,
                None => x.clone(),
            };
            let h = relu(self.conv_bn(&mut block.conv1, x)?);
            x = relu(self.conv_bn(&mut block.conv2, h)? + skip);
        }
        Ok(x)
    }
}

/// Sets every batch norm's running statistics from the activations of `inputs` (encoder inputs
/// as the graphs name them: `lidar_bev`, and `camera` where the model has one), layer by layer.
pub fn calibrate_batch_norm(model: &mut TisaPlanner, inputs: &EncoderInput) -> Result<Vec<Calibration>, ExportError> {
    let mut out = Vec::new();
    let device = model.device();
    let bev = to_burn::<4>(&inputs.lidar_bev, &device)?;
    let camera = match (&model.camera_backbone, &inputs.camera) {
        (Some(_), Some(c)) => Some(to_burn::<4>(c, &device)?),
        (Some(_), None) => {
            return Err(ExportError::Config(
                "the model takes a camera image; the calibration inputs have none".into(),
            ))
        }
        (None, _) => None,
    };
    let mut jobs: Vec<(&str, &mut Backbone, Tensor<4>)> = vec![("bev_backbone", &mut model.bev_backbone, bev)];
    if let (Some(net), Some(x)) = (model.camera_backbone.as_mut(), camera) {
        jobs.push(("camera_backbone", net, x));
    }
    for (name, net, x) in jobs {
        let before = to_host(net.forward(x.clone()))?.max_abs();
        let mut cal = Calibrator { layers: 0 };
        cal.backbone(net, x.clone())?;
        let after = to_host(net.forward(x))?.max_abs();
        out.push(Calibration {
            backbone: name.to_string(),
            layers: cal.layers,
            max_abs_before: before,
            max_abs_after: after,
        });
    }
    Ok(out)
}

/// Seed of the calibration scenes (a seed of their own: parity's scenes are other scenes).
pub const CALIBRATION_SEED: u64 = 0x0ca1_1b8a;

/// `count` rendered test-split scenes (`tisa-scenes`, the model's own sensor settings) in one
/// batch: what [`calibrate_batch_norm`] sees, as a trained model's batch norms saw scenes.
pub fn calibration_inputs(cfg: &tisa_core::ModelConfig, count: usize) -> Result<EncoderInput, ExportError> {
    let count = count.max(1);
    crate::scenes::scene_batches(cfg, count, CALIBRATION_SEED, count)?
        .pop()
        .ok_or_else(|| ExportError::Config("no calibration scenes".into()))
}
