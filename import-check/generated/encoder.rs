// Generated from ONNX "import-check/golden/encoder.onnx" by burn-onnx
extern crate alloc;
use burn::prelude::*;
use burn::nn::LayerNorm;
use burn::nn::LayerNormConfig;
use burn::nn::Linear;
use burn::nn::LinearConfig;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::nn::conv::Conv2dConfig;
use burn::tensor::Bytes;
use burn_store::BurnpackStore;
use burn_store::ModuleSnapshot;


#[derive(Module, Debug)]
pub struct Model {
    constant18: burn::module::Param<Tensor<2>>,
    constant28: burn::module::Param<Tensor<1>>,
    constant47: burn::module::Param<Tensor<1>>,
    conv2d1: Conv2d,
    conv2d2: Conv2d,
    conv2d3: Conv2d,
    conv2d4: Conv2d,
    conv2d5: Conv2d,
    conv2d6: Conv2d,
    conv2d7: Conv2d,
    conv2d8: Conv2d,
    linear1: Linear,
    linear2: Linear,
    reshape2: burn::module::Param<Tensor<3>>,
    layernormalization1: LayerNorm,
    layernormalization2: LayerNorm,
    linear3: Linear,
    linear4: Linear,
    linear5: Linear,
    linear6: Linear,
    layernormalization3: LayerNorm,
    linear7: Linear,
    linear8: Linear,
    linear9: Linear,
    linear10: Linear,
    linear11: Linear,
    linear12: Linear,
    #[module(skip)]
    device: Device,
}


impl Model {
    /// Load model weights from in-memory bytes.
    ///
    /// The bytes must be the contents of a `.bpk` file.
    pub fn from_bytes(bytes: Bytes, device: &Device) -> Self {
        let mut model = Self::new(device);
        let mut store = BurnpackStore::from_bytes(Some(bytes));
        model
            .load_from(&mut store)
            .unwrap_or_else(|e| panic!("Failed to load burnpack bytes: {e}"));
        model
    }
}

impl Model {
    #[allow(unused_variables)]
    pub fn new(device: &Device) -> Self {
        let constant18: burn::module::Param<Tensor<2>> = burn::module::Param::uninitialized(
            burn::module::ParamId::new(),
            move |device, _require_grad| Tensor::<
                2,
            >::zeros([64, 32], (device, burn::tensor::DType::F32)),
            device.clone(),
            false,
            [64, 32].into(),
        );
        let constant28: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
            burn::module::ParamId::new(),
            move |device, _require_grad| Tensor::<
                1,
            >::zeros([4], (device, burn::tensor::DType::F32)),
            device.clone(),
            false,
            [4].into(),
        );
        let constant47: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
            burn::module::ParamId::new(),
            move |device, _require_grad| Tensor::<
                1,
            >::from_data(
                burn::tensor::TensorData::from([0.25f64]),
                (device, burn::tensor::DType::F32),
            ),
            device.clone(),
            false,
            [1].into(),
        );
        let conv2d1 = Conv2dConfig::new([2, 8], [3, 3])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let conv2d2 = Conv2dConfig::new([8, 16], [1, 1])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Valid)
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let conv2d3 = Conv2dConfig::new([8, 16], [3, 3])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let conv2d4 = Conv2dConfig::new([16, 16], [3, 3])
            .with_stride([1, 1])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let conv2d5 = Conv2dConfig::new([16, 32], [1, 1])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Valid)
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let conv2d6 = Conv2dConfig::new([16, 32], [3, 3])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let conv2d7 = Conv2dConfig::new([32, 32], [3, 3])
            .with_stride([1, 1])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let conv2d8 = Conv2dConfig::new([32, 32], [1, 1])
            .with_stride([1, 1])
            .with_padding(PaddingConfig2d::Valid)
            .with_dilation([1, 1])
            .with_groups(1)
            .with_bias(true)
            .init(device);
        let linear1 = LinearConfig::new(4, 32).with_bias(true).init(device);
        let linear2 = LinearConfig::new(4, 32).with_bias(true).init(device);
        let reshape2: burn::module::Param<Tensor<3>> = burn::module::Param::uninitialized(
            burn::module::ParamId::new(),
            move |device, _require_grad| Tensor::<
                3,
            >::zeros([1, 1, 32], (device, burn::tensor::DType::F32)),
            device.clone(),
            false,
            [1, 1, 32].into(),
        );
        let layernormalization1 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let layernormalization2 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear3 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear4 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear5 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear6 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let layernormalization3 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear7 = LinearConfig::new(32, 64).with_bias(true).init(device);
        let linear8 = LinearConfig::new(64, 32).with_bias(true).init(device);
        let linear9 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear10 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear11 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear12 = LinearConfig::new(32, 32).with_bias(true).init(device);
        Self {
            constant18,
            constant28,
            constant47,
            conv2d1,
            conv2d2,
            conv2d3,
            conv2d4,
            conv2d5,
            conv2d6,
            conv2d7,
            conv2d8,
            linear1,
            linear2,
            reshape2,
            layernormalization1,
            layernormalization2,
            linear3,
            linear4,
            linear5,
            linear6,
            layernormalization3,
            linear7,
            linear8,
            linear9,
            linear10,
            linear11,
            linear12,
            device: device.clone(),
        }
    }

    #[allow(clippy::let_and_return, clippy::approx_constant)]
    pub fn forward(
        &self,
        lidar_bev: Tensor<4>,
        status: Tensor<2>,
    ) -> (Tensor<2>, Tensor<4>, Tensor<4>, Tensor<4>, Tensor<4>) {
        let constant18_out1 = self.constant18.val();
        let constant28_out1 = self.constant28.val();
        let constant47_out1 = self.constant47.val();
        let conv2d1_out1 = self.conv2d1.forward(lidar_bev);
        let relu1_out1 = burn::tensor::activation::relu(conv2d1_out1);
        let conv2d2_out1 = self.conv2d2.forward(relu1_out1.clone());
        let conv2d3_out1 = self.conv2d3.forward(relu1_out1);
        let relu2_out1 = burn::tensor::activation::relu(conv2d3_out1);
        let conv2d4_out1 = self.conv2d4.forward(relu2_out1);
        let add1_out1 = conv2d4_out1.add(conv2d2_out1);
        let relu3_out1 = burn::tensor::activation::relu(add1_out1);
        let conv2d5_out1 = self.conv2d5.forward(relu3_out1.clone());
        let conv2d6_out1 = self.conv2d6.forward(relu3_out1);
        let relu4_out1 = burn::tensor::activation::relu(conv2d6_out1);
        let conv2d7_out1 = self.conv2d7.forward(relu4_out1);
        let add2_out1 = conv2d7_out1.add(conv2d5_out1);
        let relu5_out1 = burn::tensor::activation::relu(add2_out1);
        let conv2d8_out1 = self.conv2d8.forward(relu5_out1);
        let reshape1_out1 = conv2d8_out1.reshape([0, 32, -1]);
        let transpose1_out1 = reshape1_out1.permute([0, 2, 1]);
        let add3_out1 = transpose1_out1.add((constant18_out1).unsqueeze_dims(&[0isize]));
        let slice1_out1 = status.clone().slice(s![.., 0..4]);
        let linear1_out1 = self.linear1.forward(slice1_out1);
        let unsqueeze1_out1: Tensor<3> = linear1_out1.unsqueeze_dims::<3>(&[1]);
        let slice2_out1 = status.slice(s![.., 4..8]);
        let div1_out1 = slice2_out1.div((constant28_out1).unsqueeze_dims(&[0isize]));
        let linear2_out1 = self.linear2.forward(div1_out1);
        let unsqueeze2_out1: Tensor<3> = linear2_out1.unsqueeze_dims::<3>(&[1]);
        let concat1_out1 = burn::tensor::Tensor::cat(
            [add3_out1.clone(), unsqueeze1_out1, unsqueeze2_out1].into(),
            1,
        );
        let reshape2_out1 = self.reshape2.val();
        let layernormalization1_out1 = {
            let dtype = reshape2_out1.clone().dtype();
            self.layernormalization1
                .forward(reshape2_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let layernormalization2_out1 = {
            let dtype = concat1_out1.dtype();
            self.layernormalization2
                .forward(concat1_out1.cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear3_out1 = self.linear3.forward(layernormalization2_out1.clone());
        let reshape3_out1 = linear3_out1.reshape([0, -1, 2, 16]);
        let transpose2_out1 = reshape3_out1.permute([0, 2, 1, 3]);
        let linear4_out1 = self.linear4.forward(layernormalization2_out1);
        let reshape4_out1 = linear4_out1.reshape([0, -1, 2, 16]);
        let transpose3_out1 = reshape4_out1.permute([0, 2, 1, 3]);
        let linear5_out1 = self.linear5.forward(layernormalization1_out1);
        let reshape5_out1 = linear5_out1.reshape([0, -1, 2, 16]);
        let transpose4_out1 = reshape5_out1.permute([0, 2, 1, 3]);
        let transpose5_out1 = transpose2_out1.permute([0, 1, 3, 2]);
        let matmul6_out1 = transpose4_out1.matmul(transpose5_out1);
        let mul1_out1 = matmul6_out1
            .mul((constant47_out1).unsqueeze_dims(&[0isize, 1isize, 2isize]));
        let softmax1_out1 = burn::tensor::activation::softmax(mul1_out1, 3);
        let matmul7_out1 = softmax1_out1.matmul(transpose3_out1);
        let transpose6_out1 = matmul7_out1.permute([0, 2, 1, 3]);
        let reshape6_out1 = transpose6_out1.reshape([0, -1, 32]);
        let linear6_out1 = self.linear6.forward(reshape6_out1);
        let add4_out1 = reshape2_out1.add(linear6_out1);
        let layernormalization3_out1 = {
            let dtype = add4_out1.clone().dtype();
            self.layernormalization3
                .forward(add4_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear7_out1 = self.linear7.forward(layernormalization3_out1);
        let relu6_out1 = burn::tensor::activation::relu(linear7_out1);
        let linear8_out1 = self.linear8.forward(relu6_out1);
        let add5_out1 = add4_out1.add(linear8_out1);
        let reshape7_out1 = add5_out1.reshape([0, 32]);
        let linear9_out1 = self.linear9.forward(add3_out1.clone());
        let reshape8_out1 = linear9_out1.reshape([0, -1, 2, 16]);
        let transpose7_out1 = reshape8_out1.permute([0, 2, 1, 3]);
        let linear10_out1 = self.linear10.forward(add3_out1.clone());
        let reshape9_out1 = linear10_out1.reshape([0, -1, 2, 16]);
        let transpose8_out1 = reshape9_out1.permute([0, 2, 1, 3]);
        let linear11_out1 = self.linear11.forward(add3_out1.clone());
        let reshape10_out1 = linear11_out1.reshape([0, -1, 2, 16]);
        let transpose9_out1 = reshape10_out1.permute([0, 2, 1, 3]);
        let linear12_out1 = self.linear12.forward(add3_out1);
        let reshape11_out1 = linear12_out1.reshape([0, -1, 2, 16]);
        let transpose10_out1 = reshape11_out1.permute([0, 2, 1, 3]);
        (
            reshape7_out1,
            transpose7_out1,
            transpose8_out1,
            transpose9_out1,
            transpose10_out1,
        )
    }
}
