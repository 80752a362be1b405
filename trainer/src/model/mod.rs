//! `TisaPlanner`: the model of docs/architecture.md, field by field (the field names are the
//! parameter paths the exporter maps to ONNX).
//!
//! burn 0.22 tensors carry their backend in their `Device`, so the model has no backend type
//! parameter: build it on `Device::flex().autodiff()` to train, `Device::flex()` to infer.

pub mod attention;
pub mod backbone;
pub mod decoder;
pub mod detection;
pub mod init;
pub mod tisa;

use attention::QueryBlock;
use backbone::Backbone;
use burn::module::{Module, Param};
use burn::nn::conv::Conv2d;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Tensor, TensorData};
pub use decoder::{DecoderLayer, KeyValue};
use detection::DetectionHead;
use init::Init;
use tisa::{StateMlp, Tisa};
use tisa_core::actions::JOINT_ACTIONS;
use tisa_core::ModelConfig;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    #[error("invalid model config: {0}")]
    Config(String),
}

/// What the encoder hands the decoder: `ego_token` Ego_t [B, d], the BEV (+ camera) tokens Env_t
/// [B, n_env, d] and, with cross-attention, each decoder layer's keys/values of Env_t
/// `memory[i] = (key, value)` [B, n_heads, n_env, d_head].
#[derive(Debug, Clone)]
pub struct EncoderOut {
    pub ego_token: Tensor<2>,
    pub env: Tensor<3>,
    pub memory: Vec<KeyValue>,
}

/// The decoder self-attention keys/values of the steps so far, per layer, [B, h, past, d_head].
/// Empty (no layers) before the first step: a past of length 0.
#[derive(Debug, Clone, Default)]
pub struct KvCache {
    pub layers: Vec<KeyValue>,
}

impl KvCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// past_sequence_length.
    pub fn len(&self) -> usize {
        self.layers.first().map(|(k, _)| k.dims()[2]).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[derive(Module, Debug)]
pub struct TisaPlanner {
    pub bev_backbone: Backbone,
    pub bev_proj: Conv2d,
    pub bev_pos: Param<Tensor<2>>,
    pub camera_backbone: Option<Backbone>,
    pub camera_proj: Option<Conv2d>,
    pub camera_pos: Option<Param<Tensor<2>>>,
    pub cmd_embed: Linear,
    pub ego_status_embed: Linear,
    pub ego_query: Param<Tensor<1>>,
    pub ego_attn: QueryBlock,
    pub state_embed: StateMlp,
    pub tisa: Option<Tisa>,
    pub decoder: Vec<DecoderLayer>,
    pub final_norm: LayerNorm,
    pub head: Linear,
    pub seg_head: Option<Conv2d>,
    /// Training only (the exporter leaves `det_head.*` out of the graphs).
    pub det_head: Option<DetectionHead>,
    #[module(skip)]
    pub config: ModelConfig,
}

/// Scale of the learnable positional and query parameters (≈ N(0, 0.02²)).
const TOKEN_INIT: f64 = 0.035;

impl TisaPlanner {
    /// A freshly initialised model; the same `seed` gives bit-identical weights.
    pub fn new(config: &ModelConfig, device: &Device, seed: u64) -> Result<Self, ModelError> {
        config.validate().map_err(ModelError::Config)?;
        if config.detection && config.detection_queries == 0 {
            return Err(ModelError::Config("detection needs detection_queries > 0".into()));
        }
        let d = config.d_model;
        let h = config.n_heads;
        let mut init = Init::new(seed, device);
        let bev_backbone = Backbone::new(&mut init, config.bev.channels(), &config.backbone);
        let bev_proj = init.conv(config.backbone.out_channels(), d, 1, 1, 0, true);
        let bev_pos = init.param([config.bev_tokens(), d], TOKEN_INIT);
        let (camera_backbone, camera_proj, camera_pos) = match &config.camera {
            Some(cam) => {
                if cam.width % cam.backbone.stride() != 0 || cam.height % cam.backbone.stride() != 0 {
                    return Err(ModelError::Config(format!(
                        "camera {}×{} is not a multiple of its backbone stride {}",
                        cam.width,
                        cam.height,
                        cam.backbone.stride()
                    )));
                }
                let bb = Backbone::new(&mut init, 3, &cam.backbone);
                let proj = init.conv(cam.backbone.out_channels(), d, 1, 1, 0, true);
                let pos = init.param([config.camera_tokens(), d], TOKEN_INIT);
                (Some(bb), Some(proj), Some(pos))
            }
            None => (None, None, None),
        };
        let cmd_embed = init.linear(4, d);
        let ego_status_embed = init.linear(4, d);
        let ego_query = init.param([d], TOKEN_INIT);
        let ego_attn = QueryBlock::new(&mut init, d, h, config.d_ffn);
        let state_embed = StateMlp::new(&mut init, d);
        let tisa = config
            .tisa
            .then(|| Tisa::new(&mut init, d, h, config.tisa_slots, config.tisa_residual));
        let decoder = (0..config.decoder_layers)
            .map(|_| DecoderLayer::new(&mut init, d, h, config.d_ffn, config.cross_attention))
            .collect();
        let final_norm = init.layer_norm(d);
        let head = init.linear(d, JOINT_ACTIONS);
        let seg_head = config
            .map_segmentation
            .then(|| init.conv(config.backbone.out_channels(), config.seg_classes, 1, 1, 0, true));
        // Drawn last, so that switching detection on leaves every other initial weight as it was.
        let det_head = config
            .detection
            .then(|| DetectionHead::new(&mut init, d, h, config.d_ffn, config.detection_queries, TOKEN_INIT));
        Ok(Self {
            bev_backbone,
            bev_proj,
            bev_pos,
            camera_backbone,
            camera_proj,
            camera_pos,
            cmd_embed,
            ego_status_embed,
            ego_query,
            ego_attn,
            state_embed,
            tisa,
            decoder,
            final_norm,
            head,
            seg_head,
            det_head,
            config: config.clone(),
        })
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    pub fn device(&self) -> Device {
        self.ego_query.val().device()
    }

    fn constant<const D: usize>(&self, values: &[f32], shape: [usize; D]) -> Tensor<D> {
        Tensor::from_data(TensorData::new(values.to_vec(), shape), &self.device())
    }

    /// Feature map [B, c, h, w] → tokens [B, h·w, d] (row-major) + positional parameter.
    fn tokens(proj: &Conv2d, pos: &Param<Tensor<2>>, features: Tensor<4>) -> Tensor<3> {
        let x = proj.forward(features);
        let [b, d, h, w] = x.dims();
        x.reshape([b, d, h * w]).swap_dims(1, 2) + pos.val().unsqueeze_dim(0)
    }

    /// Env_t of `bev` (+ `camera`): the sensor tokens, and the BEV feature map for the
    /// auxiliary heads; for a status-only model, the learned positional tokens alone (no
    /// sensor reaches it) and no feature map.
    fn environment(&self, bev: Tensor<4>, camera: Option<Tensor<4>>) -> (Tensor<3>, Option<Tensor<4>>) {
        if self.config.status_only {
            let [b, ..] = bev.dims();
            return (
                self.bev_pos.val().unsqueeze_dim::<3>(0).expand([b as i64, -1, -1]),
                None,
            );
        }
        let features = self.bev_backbone.forward(bev);
        let mut env = Self::tokens(&self.bev_proj, &self.bev_pos, features.clone());
        if let (Some(bb), Some(proj), Some(pos), Some(cam)) =
            (&self.camera_backbone, &self.camera_proj, &self.camera_pos, camera)
        {
            let cam_tokens = Self::tokens(proj, pos, bb.forward(cam));
            env = Tensor::cat(vec![env, cam_tokens], 1);
        }
        (env, Some(features))
    }

    /// The encoder and the BEV feature map (for the auxiliary heads; `None` without sensors).
    pub fn encode_with_features(
        &self,
        bev: Tensor<4>,
        status: Tensor<2>,
        camera: Option<Tensor<4>>,
    ) -> (EncoderOut, Option<Tensor<4>>) {
        let [b, _] = status.dims();
        let (env, features) = self.environment(bev, camera);
        let cmd = self
            .cmd_embed
            .forward(status.clone().slice([0..b, 0..4]))
            .unsqueeze_dim::<3>(1);
        let scale = self.constant(&self.config.status_scale[4..8], [1, 4]);
        let ego_status = self
            .ego_status_embed
            .forward(status.slice([0..b, 4..8]).div(scale))
            .unsqueeze_dim::<3>(1);
        let d = self.config.d_model;
        let query = self.ego_query.val().reshape([1, 1, d]).expand([b as i64, -1, -1]);
        let mem = Tensor::cat(vec![env.clone(), cmd, ego_status], 1);
        let ego_token = self.ego_attn.forward(query, mem).reshape([b, d]);
        let memory = self
            .decoder
            .iter()
            .filter_map(|layer| layer.memory(env.clone()))
            .collect();
        (EncoderOut { ego_token, env, memory }, features)
    }

    /// `lidar_bev` [B, C, H, W], `status` [B, 8] (+ `camera` [B, 3, Hc, Wc]) → Ego_t, Env_t, memory.
    pub fn encode(&self, bev: Tensor<4>, status: Tensor<2>, camera: Option<Tensor<4>>) -> EncoderOut {
        self.encode_with_features(bev, status, camera).0
    }

    /// The aligned tokens Ego_{t+k} [B, T, d] of `states` [B, T, 4] (x, y, v, θ in the frame of t).
    pub fn aligned_tokens(&self, ego_token: Tensor<2>, states: Tensor<3>) -> Tensor<3> {
        let scale = self.constant(&self.config.state_scale, [1, 1, 4]);
        let prospective = ego_token.unsqueeze_dim::<3>(1) + self.state_embed.forward(states.div(scale));
        match &self.tisa {
            Some(tisa) => tisa.forward(prospective),
            None => prospective,
        }
    }

    fn head_logits(&self, x: Tensor<3>) -> Tensor<3> {
        self.head.forward(self.final_norm.forward(x))
    }

    /// The decoder over the whole sequence, causal, no cache: logits [B, T, 8192].
    pub fn decode_full(&self, ego_token: Tensor<2>, states: Tensor<3>, memory: &[KeyValue]) -> Tensor<3> {
        let mut x = self.aligned_tokens(ego_token, states);
        for (i, layer) in self.decoder.iter().enumerate() {
            x = layer.forward_full(x, memory.get(i)).0;
        }
        self.head_logits(x)
    }

    /// One decoder step: `state` [B, 4] with the cache of the earlier steps → logits [B, 8192]
    /// and the present cache (one step longer).
    pub fn step(
        &self,
        ego_token: Tensor<2>,
        memory: &[KeyValue],
        state: Tensor<2>,
        cache: &KvCache,
    ) -> (Tensor<2>, KvCache) {
        let [b, _] = state.dims();
        let mut x = self.aligned_tokens(ego_token, state.unsqueeze_dim::<3>(1));
        let mut present = Vec::with_capacity(self.decoder.len());
        for (i, layer) in self.decoder.iter().enumerate() {
            let (y, kv) = layer.forward_step(x, memory.get(i), cache.layers.get(i));
            x = y;
            present.push(kv);
        }
        let logits = self.head_logits(x).reshape([b, JOINT_ACTIONS]);
        (logits, KvCache { layers: present })
    }

    /// The map-segmentation logits [B, seg_classes, h, w] of the BEV feature map, if the head is on.
    pub fn segmentation(&self, features: Option<Tensor<4>>) -> Option<Tensor<4>> {
        self.seg_head.as_ref().zip(features).map(|(head, f)| head.forward(f))
    }

    /// The detection head's boxes and class logits over Env_t, if the head is on.
    pub fn detections(&self, env: Tensor<3>) -> Option<detection::Detections> {
        self.det_head.as_ref().map(|head| head.forward(env))
    }
}

#[cfg(test)]
mod tests;
