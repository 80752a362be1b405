//! The ResNet-style backbone: `stem` (ConvBn k×k stride 2, ReLU, optional 3×3 max-pool) and
//! `stages.{s}.{b}` of basic blocks (docs/architecture.md, "bev_backbone").

use super::init::Init;
use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::Tensor;
use tisa_core::BackboneConfig;

/// A convolution without bias followed by batch norm (folded into the conv at export).
#[derive(Module, Debug)]
pub struct ConvBn {
    pub conv: Conv2d,
    pub bn: BatchNorm,
}

impl ConvBn {
    pub fn new(init: &mut Init, c_in: usize, c_out: usize, kernel: usize, stride: usize) -> Self {
        let conv = init.conv(c_in, c_out, kernel, stride, kernel / 2, false);
        let bn = BatchNormConfig::new(c_out).init(init.device());
        Self { conv, bn }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.bn.forward(self.conv.forward(x))
    }
}

/// `out = ReLU(conv2(ReLU(conv1(x))) + skip)`, skip = `downsample(x)` when the shape changes.
#[derive(Module, Debug)]
pub struct BasicBlock {
    pub conv1: ConvBn,
    pub conv2: ConvBn,
    pub downsample: Option<ConvBn>,
}

impl BasicBlock {
    pub fn new(init: &mut Init, c_in: usize, c_out: usize, stride: usize) -> Self {
        let conv1 = ConvBn::new(init, c_in, c_out, 3, stride);
        let conv2 = ConvBn::new(init, c_out, c_out, 3, 1);
        let downsample = (stride != 1 || c_in != c_out).then(|| ConvBn::new(init, c_in, c_out, 1, stride));
        Self {
            conv1,
            conv2,
            downsample,
        }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let skip = match &self.downsample {
            Some(d) => d.forward(x.clone()),
            None => x.clone(),
        };
        let h = relu(self.conv1.forward(x));
        relu(self.conv2.forward(h) + skip)
    }
}

#[derive(Module, Debug)]
pub struct Backbone {
    pub stem: ConvBn,
    pub stem_pool: Option<MaxPool2d>,
    pub stages: Vec<Vec<BasicBlock>>,
}

impl Backbone {
    pub fn new(init: &mut Init, in_channels: usize, cfg: &BackboneConfig) -> Self {
        let stem = ConvBn::new(init, in_channels, cfg.stem_channels, cfg.stem_kernel, 2);
        let stem_pool = cfg.stem_max_pool.then(|| {
            MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init()
        });
        let mut c_in = cfg.stem_channels;
        let mut stages = Vec::with_capacity(cfg.stage_channels.len());
        for (s, (&c_out, &blocks)) in cfg.stage_channels.iter().zip(&cfg.blocks_per_stage).enumerate() {
            let mut stage = Vec::with_capacity(blocks);
            for b in 0..blocks {
                let stride = if b == 0 { cfg.stage_stride(s) } else { 1 };
                stage.push(BasicBlock::new(init, c_in, c_out, stride));
                c_in = c_out;
            }
            stages.push(stage);
        }
        Self {
            stem,
            stem_pool,
            stages,
        }
    }

    /// [B, C, H, W] → [B, c_last, H / stride, W / stride].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut x = relu(self.stem.forward(x));
        if let Some(pool) = &self.stem_pool {
            x = pool.forward(x);
        }
        for stage in &self.stages {
            for block in stage {
                x = block.forward(x);
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution};

    #[test]
    fn resnet34_shapes_and_stride() {
        let cfg = BackboneConfig::resnet34_layout([8, 16, 16, 32]);
        let device = Device::flex();
        let mut init = Init::new(0, &device);
        let net = Backbone::new(&mut init, 2, &cfg);
        assert_eq!(net.stages.iter().map(Vec::len).collect::<Vec<_>>(), vec![3, 4, 6, 3]);
        assert!(
            net.stages[0][0].downsample.is_none(),
            "stage 0 keeps stride 1 after the pool"
        );
        assert!(net.stages[1][0].downsample.is_some());
        let x = Tensor::<4>::random([1, 2, 64, 64], Distribution::Default, &device);
        assert_eq!(net.forward(x).dims(), [1, 32, 2, 2]);
        assert_eq!(cfg.stride(), 32);
    }
}
