//! Deterministic parameter initialisation from one seed.
//!
//! burn's initialisers are lazy and draw from a process-wide generator, so two models built in
//! parallel (tests, forked workers) would not get reproducible weights. Every parameter here is
//! drawn eagerly, in construction order, from a ChaCha stream owned by the builder.

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// LayerNorm ε of the model contract (docs/architecture.md).
pub const LAYER_NORM_EPS: f64 = 1e-5;

pub struct Init {
    rng: ChaCha8Rng,
    device: Device,
}

impl Init {
    pub fn new(seed: u64, device: &Device) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            device: device.clone(),
        }
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// A tensor with values uniform in [-bound, bound).
    pub fn uniform<const D: usize>(&mut self, shape: [usize; D], bound: f64) -> Tensor<D> {
        let n: usize = shape.iter().product();
        let values: Vec<f32> = (0..n)
            .map(|_| ((self.rng.random::<f64>() * 2.0 - 1.0) * bound) as f32)
            .collect();
        Tensor::from_data(TensorData::new(values, shape), &self.device)
    }

    pub fn param<const D: usize>(&mut self, shape: [usize; D], bound: f64) -> Param<Tensor<D>> {
        Param::from_tensor(self.uniform(shape, bound))
    }

    /// `y = x W + b`, W: [d_in, d_out], PyTorch's default bound 1/√d_in.
    pub fn linear(&mut self, d_in: usize, d_out: usize) -> Linear {
        self.linear_scaled(d_in, d_out, 1.0)
    }

    /// A linear layer whose weight bound is multiplied by `gain` (the bias keeps 1/√d_in · gain).
    pub fn linear_scaled(&mut self, d_in: usize, d_out: usize, gain: f64) -> Linear {
        let bound = gain / (d_in as f64).sqrt();
        let mut layer = LinearConfig::new(d_in, d_out)
            .with_initializer(Initializer::Zeros)
            .init(&self.device);
        layer.weight = self.param([d_in, d_out], bound);
        layer.bias = Some(self.param([d_out], bound));
        layer
    }

    /// A k×k convolution with symmetric padding; He-uniform weights (the layer feeds a ReLU).
    pub fn conv(&mut self, c_in: usize, c_out: usize, kernel: usize, stride: usize, pad: usize, bias: bool) -> Conv2d {
        let mut conv = Conv2dConfig::new([c_in, c_out], [kernel, kernel])
            .with_stride([stride, stride])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .with_bias(bias)
            .with_initializer(Initializer::Zeros)
            .init(&self.device);
        let fan_in = (c_in * kernel * kernel) as f64;
        conv.weight = self.param([c_out, c_in, kernel, kernel], (6.0 / fan_in).sqrt());
        if bias {
            conv.bias = Some(self.param([c_out], 1.0 / fan_in.sqrt()));
        }
        conv
    }

    pub fn layer_norm(&mut self, d: usize) -> LayerNorm {
        LayerNormConfig::new(d).with_epsilon(LAYER_NORM_EPS).init(&self.device)
    }
}
