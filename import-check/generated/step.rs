// Generated from ONNX "import-check/golden/step.onnx" by burn-onnx
extern crate alloc;
use burn::prelude::*;
use burn::nn::LayerNorm;
use burn::nn::LayerNormConfig;
use burn::nn::Linear;
use burn::nn::LinearConfig;
use burn::tensor::Bytes;
use burn_store::BurnpackStore;
use burn_store::ModuleSnapshot;


#[derive(Module, Debug)]
pub struct Model {
    constant2: burn::module::Param<Tensor<1>>,
    constant17: burn::module::Param<Tensor<1>>,
    constant32: burn::module::Param<Tensor<1>>,
    constant41: burn::module::Param<Tensor<1>>,
    constant62: burn::module::Param<Tensor<1>>,
    constant71: burn::module::Param<Tensor<1>>,
    linear1: Linear,
    linear2: Linear,
    layernormalization1: LayerNorm,
    linear3: Linear,
    reshape2: burn::module::Param<Tensor<4>>,
    reshape3: burn::module::Param<Tensor<4>>,
    linear4: Linear,
    layernormalization2: LayerNorm,
    linear5: Linear,
    linear6: Linear,
    linear7: Linear,
    linear8: Linear,
    layernormalization3: LayerNorm,
    linear9: Linear,
    linear10: Linear,
    layernormalization4: LayerNorm,
    linear11: Linear,
    linear12: Linear,
    layernormalization5: LayerNorm,
    linear13: Linear,
    linear14: Linear,
    linear15: Linear,
    linear16: Linear,
    layernormalization6: LayerNorm,
    linear17: Linear,
    linear18: Linear,
    layernormalization7: LayerNorm,
    linear19: Linear,
    linear20: Linear,
    layernormalization8: LayerNorm,
    linear21: Linear,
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
        let constant2: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
            burn::module::ParamId::new(),
            move |device, _require_grad| Tensor::<
                1,
            >::zeros([4], (device, burn::tensor::DType::F32)),
            device.clone(),
            false,
            [4].into(),
        );
        let constant17: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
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
        let constant32: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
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
        let constant41: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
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
        let constant62: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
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
        let constant71: burn::module::Param<Tensor<1>> = burn::module::Param::uninitialized(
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
        let linear1 = LinearConfig::new(4, 32).with_bias(true).init(device);
        let linear2 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let layernormalization1 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear3 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let reshape2: burn::module::Param<Tensor<4>> = burn::module::Param::uninitialized(
            burn::module::ParamId::new(),
            move |device, _require_grad| Tensor::<
                4,
            >::zeros([1, 16, 2, 16], (device, burn::tensor::DType::F32)),
            device.clone(),
            false,
            [1, 16, 2, 16].into(),
        );
        let reshape3: burn::module::Param<Tensor<4>> = burn::module::Param::uninitialized(
            burn::module::ParamId::new(),
            move |device, _require_grad| Tensor::<
                4,
            >::zeros([1, 16, 2, 16], (device, burn::tensor::DType::F32)),
            device.clone(),
            false,
            [1, 16, 2, 16].into(),
        );
        let linear4 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let layernormalization2 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear5 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear6 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear7 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear8 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let layernormalization3 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear9 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear10 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let layernormalization4 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear11 = LinearConfig::new(32, 64).with_bias(true).init(device);
        let linear12 = LinearConfig::new(64, 32).with_bias(true).init(device);
        let layernormalization5 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear13 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear14 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear15 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear16 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let layernormalization6 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear17 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let linear18 = LinearConfig::new(32, 32).with_bias(true).init(device);
        let layernormalization7 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear19 = LinearConfig::new(32, 64).with_bias(true).init(device);
        let linear20 = LinearConfig::new(64, 32).with_bias(true).init(device);
        let layernormalization8 = LayerNormConfig::new(32)
            .with_epsilon(0.000009999999747378752f64)
            .with_bias(true)
            .init(device);
        let linear21 = LinearConfig::new(32, 8192).with_bias(true).init(device);
        Self {
            constant2,
            constant17,
            constant32,
            constant41,
            constant62,
            constant71,
            linear1,
            linear2,
            layernormalization1,
            linear3,
            reshape2,
            reshape3,
            linear4,
            layernormalization2,
            linear5,
            linear6,
            linear7,
            linear8,
            layernormalization3,
            linear9,
            linear10,
            layernormalization4,
            linear11,
            linear12,
            layernormalization5,
            linear13,
            linear14,
            linear15,
            linear16,
            layernormalization6,
            linear17,
            linear18,
            layernormalization7,
            linear19,
            linear20,
            layernormalization8,
            linear21,
            device: device.clone(),
        }
    }

    #[allow(clippy::let_and_return, clippy::approx_constant)]
    pub fn forward(
        &self,
        ego_token: Tensor<2>,
        state: Tensor<2>,
        memory_0_key: Tensor<4>,
        memory_0_value: Tensor<4>,
        memory_1_key: Tensor<4>,
        memory_1_value: Tensor<4>,
        past_key_values_0_key: Tensor<4>,
        past_key_values_0_value: Tensor<4>,
        past_key_values_1_key: Tensor<4>,
        past_key_values_1_value: Tensor<4>,
    ) -> (Tensor<2>, Tensor<4>, Tensor<4>, Tensor<4>, Tensor<4>) {
        let constant2_out1 = self.constant2.val();
        let constant17_out1 = self.constant17.val();
        let constant32_out1 = self.constant32.val();
        let constant41_out1 = self.constant41.val();
        let constant62_out1 = self.constant62.val();
        let constant71_out1 = self.constant71.val();
        let unsqueeze1_out1: Tensor<3> = state.unsqueeze_dims::<3>(&[1]);
        let div1_out1 = unsqueeze1_out1
            .div((constant2_out1).unsqueeze_dims(&[0isize, 1isize]));
        let linear1_out1 = self.linear1.forward(div1_out1);
        let relu1_out1 = burn::tensor::activation::relu(linear1_out1);
        let linear2_out1 = self.linear2.forward(relu1_out1);
        let unsqueeze2_out1: Tensor<3> = ego_token.unsqueeze_dims::<3>(&[1]);
        let add1_out1 = unsqueeze2_out1.add(linear2_out1);
        let layernormalization1_out1 = {
            let dtype = add1_out1.clone().dtype();
            self.layernormalization1
                .forward(add1_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear3_out1 = self.linear3.forward(layernormalization1_out1);
        let reshape1_out1 = linear3_out1.reshape([0, -1, 2, 16]);
        let transpose1_out1 = reshape1_out1.permute([0, 2, 1, 3]);
        let reshape2_out1 = self.reshape2.val();
        let transpose2_out1 = reshape2_out1.permute([0, 2, 1, 3]);
        let reshape3_out1 = self.reshape3.val();
        let transpose3_out1 = reshape3_out1.permute([0, 2, 1, 3]);
        let transpose4_out1 = transpose2_out1.permute([0, 1, 3, 2]);
        let matmul4_out1 = transpose1_out1.matmul(transpose4_out1);
        let mul1_out1 = matmul4_out1
            .mul((constant17_out1).unsqueeze_dims(&[0isize, 1isize, 2isize]));
        let softmax1_out1 = burn::tensor::activation::softmax(mul1_out1, 3);
        let matmul5_out1 = softmax1_out1.matmul(transpose3_out1);
        let transpose5_out1 = matmul5_out1.permute([0, 2, 1, 3]);
        let reshape4_out1 = transpose5_out1.reshape([0, -1, 32]);
        let linear4_out1 = self.linear4.forward(reshape4_out1);
        let add2_out1 = add1_out1.add(linear4_out1);
        let layernormalization2_out1 = {
            let dtype = add2_out1.clone().dtype();
            self.layernormalization2
                .forward(add2_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear5_out1 = self.linear5.forward(layernormalization2_out1.clone());
        let reshape5_out1 = linear5_out1.reshape([0, -1, 2, 16]);
        let transpose6_out1 = reshape5_out1.permute([0, 2, 1, 3]);
        let linear6_out1 = self.linear6.forward(layernormalization2_out1.clone());
        let reshape6_out1 = linear6_out1.reshape([0, -1, 2, 16]);
        let transpose7_out1 = reshape6_out1.permute([0, 2, 1, 3]);
        let concat1_out1 = burn::tensor::Tensor::cat(
            [past_key_values_0_key, transpose6_out1].into(),
            2,
        );
        let concat2_out1 = burn::tensor::Tensor::cat(
            [past_key_values_0_value, transpose7_out1].into(),
            2,
        );
        let linear7_out1 = self.linear7.forward(layernormalization2_out1);
        let reshape7_out1 = linear7_out1.reshape([0, -1, 2, 16]);
        let transpose8_out1 = reshape7_out1.permute([0, 2, 1, 3]);
        let transpose9_out1 = concat1_out1.clone().permute([0, 1, 3, 2]);
        let matmul10_out1 = transpose8_out1.matmul(transpose9_out1);
        let mul2_out1 = matmul10_out1
            .mul((constant32_out1).unsqueeze_dims(&[0isize, 1isize, 2isize]));
        let softmax2_out1 = burn::tensor::activation::softmax(mul2_out1, 3);
        let matmul11_out1 = softmax2_out1.matmul(concat2_out1.clone());
        let transpose10_out1 = matmul11_out1.permute([0, 2, 1, 3]);
        let reshape8_out1 = transpose10_out1.reshape([0, -1, 32]);
        let linear8_out1 = self.linear8.forward(reshape8_out1);
        let add3_out1 = add2_out1.add(linear8_out1);
        let layernormalization3_out1 = {
            let dtype = add3_out1.clone().dtype();
            self.layernormalization3
                .forward(add3_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear9_out1 = self.linear9.forward(layernormalization3_out1);
        let reshape9_out1 = linear9_out1.reshape([0, -1, 2, 16]);
        let transpose11_out1 = reshape9_out1.permute([0, 2, 1, 3]);
        let transpose12_out1 = memory_0_key.permute([0, 1, 3, 2]);
        let matmul14_out1 = transpose11_out1.matmul(transpose12_out1);
        let mul3_out1 = matmul14_out1
            .mul((constant41_out1).unsqueeze_dims(&[0isize, 1isize, 2isize]));
        let softmax3_out1 = burn::tensor::activation::softmax(mul3_out1, 3);
        let matmul15_out1 = softmax3_out1.matmul(memory_0_value);
        let transpose13_out1 = matmul15_out1.permute([0, 2, 1, 3]);
        let reshape10_out1 = transpose13_out1.reshape([0, -1, 32]);
        let linear10_out1 = self.linear10.forward(reshape10_out1);
        let add4_out1 = add3_out1.add(linear10_out1);
        let layernormalization4_out1 = {
            let dtype = add4_out1.clone().dtype();
            self.layernormalization4
                .forward(add4_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear11_out1 = self.linear11.forward(layernormalization4_out1);
        let relu2_out1 = burn::tensor::activation::relu(linear11_out1);
        let linear12_out1 = self.linear12.forward(relu2_out1);
        let add5_out1 = add4_out1.add(linear12_out1);
        let layernormalization5_out1 = {
            let dtype = add5_out1.clone().dtype();
            self.layernormalization5
                .forward(add5_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear13_out1 = self.linear13.forward(layernormalization5_out1.clone());
        let reshape11_out1 = linear13_out1.reshape([0, -1, 2, 16]);
        let transpose14_out1 = reshape11_out1.permute([0, 2, 1, 3]);
        let linear14_out1 = self.linear14.forward(layernormalization5_out1.clone());
        let reshape12_out1 = linear14_out1.reshape([0, -1, 2, 16]);
        let transpose15_out1 = reshape12_out1.permute([0, 2, 1, 3]);
        let concat3_out1 = burn::tensor::Tensor::cat(
            [past_key_values_1_key, transpose14_out1].into(),
            2,
        );
        let concat4_out1 = burn::tensor::Tensor::cat(
            [past_key_values_1_value, transpose15_out1].into(),
            2,
        );
        let linear15_out1 = self.linear15.forward(layernormalization5_out1);
        let reshape13_out1 = linear15_out1.reshape([0, -1, 2, 16]);
        let transpose16_out1 = reshape13_out1.permute([0, 2, 1, 3]);
        let transpose17_out1 = concat3_out1.clone().permute([0, 1, 3, 2]);
        let matmul22_out1 = transpose16_out1.matmul(transpose17_out1);
        let mul4_out1 = matmul22_out1
            .mul((constant62_out1).unsqueeze_dims(&[0isize, 1isize, 2isize]));
        let softmax4_out1 = burn::tensor::activation::softmax(mul4_out1, 3);
        let matmul23_out1 = softmax4_out1.matmul(concat4_out1.clone());
        let transpose18_out1 = matmul23_out1.permute([0, 2, 1, 3]);
        let reshape14_out1 = transpose18_out1.reshape([0, -1, 32]);
        let linear16_out1 = self.linear16.forward(reshape14_out1);
        let add6_out1 = add5_out1.add(linear16_out1);
        let layernormalization6_out1 = {
            let dtype = add6_out1.clone().dtype();
            self.layernormalization6
                .forward(add6_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear17_out1 = self.linear17.forward(layernormalization6_out1);
        let reshape15_out1 = linear17_out1.reshape([0, -1, 2, 16]);
        let transpose19_out1 = reshape15_out1.permute([0, 2, 1, 3]);
        let transpose20_out1 = memory_1_key.permute([0, 1, 3, 2]);
        let matmul26_out1 = transpose19_out1.matmul(transpose20_out1);
        let mul5_out1 = matmul26_out1
            .mul((constant71_out1).unsqueeze_dims(&[0isize, 1isize, 2isize]));
        let softmax5_out1 = burn::tensor::activation::softmax(mul5_out1, 3);
        let matmul27_out1 = softmax5_out1.matmul(memory_1_value);
        let transpose21_out1 = matmul27_out1.permute([0, 2, 1, 3]);
        let reshape16_out1 = transpose21_out1.reshape([0, -1, 32]);
        let linear18_out1 = self.linear18.forward(reshape16_out1);
        let add7_out1 = add6_out1.add(linear18_out1);
        let layernormalization7_out1 = {
            let dtype = add7_out1.clone().dtype();
            self.layernormalization7
                .forward(add7_out1.clone().cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear19_out1 = self.linear19.forward(layernormalization7_out1);
        let relu3_out1 = burn::tensor::activation::relu(linear19_out1);
        let linear20_out1 = self.linear20.forward(relu3_out1);
        let add8_out1 = add7_out1.add(linear20_out1);
        let layernormalization8_out1 = {
            let dtype = add8_out1.dtype();
            self.layernormalization8
                .forward(add8_out1.cast(burn::tensor::DType::F32))
                .cast(dtype)
        };
        let linear21_out1 = self.linear21.forward(layernormalization8_out1);
        let reshape17_out1 = linear21_out1.reshape([0, 8192]);
        (reshape17_out1, concat1_out1, concat2_out1, concat3_out1, concat4_out1)
    }
}
