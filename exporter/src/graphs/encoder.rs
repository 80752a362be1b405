//! `encoder.onnx`: `lidar_bev` [batch, C, H, W] (+ `camera` [batch, 3, Hc, Wc]) and `status`
//! [batch, 8] → `ego_token` [batch, d] and, with cross-attention, `memory.{i}.key/value`
//! [batch, n_heads, n_env, d_head] (the decoder layers' keys/values of Env_t).

use super::backbone::backbone;
use super::blocks::{attend_kv, ffn, key_value, layer_norm, linear, Heads};
use super::ctx::{input_of, output_of, Ctx};
use crate::error::ExportError;
use crate::onnx::{ops, Value};
use tisa_core::graph::{memory_key, memory_value, GraphContract, CAMERA, EGO_TOKEN, LIDAR_BEV, STATUS};
use tisa_core::ModelConfig;

/// A feature map [B, c, h, w] → tokens [B, h·w, d] (row-major) + the positional parameter.
fn tokens(
    c: &mut Ctx,
    proj: &str,
    pos: &str,
    c_in: usize,
    d: usize,
    n: usize,
    features: &Value,
) -> Result<Value, ExportError> {
    let x = c.scoped(proj, |c| {
        let w = c.param(&format!("{proj}.weight"), &[d, c_in, 1, 1])?;
        let bias = c.param(&format!("{proj}.bias"), &[d])?;
        let x = ops::conv2d(&mut c.b, features, &w, Some(&bias), [1, 1], [1, 1], [0, 0])?;
        let x = ops::reshape(&mut c.b, &x, &[0, d as i64, -1])?;
        Ok(ops::transpose(&mut c.b, &x, &[0, 2, 1])?)
    })?;
    let p = c.param(pos, &[n, d])?;
    Ok(ops::add(&mut c.b, &x, &p)?)
}

pub fn build(c: &mut Ctx, cfg: &ModelConfig, contract: &GraphContract, bn_eps: f64) -> Result<(), ExportError> {
    let d = cfg.d_model;
    let h = Heads { d, n: cfg.n_heads };
    let channels = cfg.bev.channels();
    let bev = c.input(input_of(contract, LIDAR_BEV)?)?;
    let camera = match &cfg.camera {
        Some(_) => Some(c.input(input_of(contract, CAMERA)?)?),
        None => None,
    };
    let status = c.input(input_of(contract, STATUS)?)?;

    let features = backbone(c, "bev_backbone", channels, &cfg.backbone, bn_eps, &bev)?;
    let mut env = tokens(
        c,
        "bev_proj",
        "bev_pos",
        cfg.backbone.out_channels(),
        d,
        cfg.bev_tokens(),
        &features,
    )?;
    if let (Some(cam_cfg), Some(cam)) = (&cfg.camera, &camera) {
        let f = backbone(c, "camera_backbone", 3, &cam_cfg.backbone, bn_eps, cam)?;
        let t = tokens(
            c,
            "camera_proj",
            "camera_pos",
            cam_cfg.backbone.out_channels(),
            d,
            cfg.camera_tokens(),
            &f,
        )?;
        env = ops::concat(&mut c.b, &[&env, &t], 1)?;
    }

    let cmd_in = ops::slice(&mut c.b, &status, &[0], &[4], &[1])?;
    let cmd = linear(c, "cmd_embed", 4, d, &cmd_in)?;
    let cmd = ops::unsqueeze(&mut c.b, &cmd, &[1])?;
    let st_in = ops::slice(&mut c.b, &status, &[4], &[8], &[1])?;
    let scale = c.b.const_f32("status_scale", &[4], &cfg.status_scale[4..8])?;
    let st_in = ops::div(&mut c.b, &st_in, &scale)?;
    let st = linear(c, "ego_status_embed", 4, d, &st_in)?;
    let st = ops::unsqueeze(&mut c.b, &st, &[1])?;
    let mem = ops::concat(&mut c.b, &[&env, &cmd, &st], 1)?;

    // Ego_t = QueryBlock(ego_query, [Env_t, Cmd_t, S_t]); the query broadcasts over the batch.
    let q = c.param("ego_query", &[d])?;
    let q = ops::reshape(&mut c.b, &q, &[1, 1, d as i64])?;
    let nq = layer_norm(c, "ego_attn.norm_q", d, &q)?;
    let nkv = layer_norm(c, "ego_attn.norm_kv", d, &mem)?;
    let (k, v) = key_value(c, "ego_attn.attn", &nkv, h)?;
    let a = attend_kv(c, "ego_attn.attn", &nq, &k, &v, None, h)?;
    let hq = ops::add(&mut c.b, &q, &a)?;
    let nf = layer_norm(c, "ego_attn.norm_ffn", d, &hq)?;
    let f = ffn(c, "ego_attn.ffn", d, cfg.d_ffn, &nf)?;
    let ego = ops::add(&mut c.b, &hq, &f)?;
    let ego = ops::reshape(&mut c.b, &ego, &[0, d as i64])?;
    c.output(&ego, output_of(contract, EGO_TOKEN)?)?;

    if cfg.cross_attention {
        for i in 0..cfg.decoder_layers {
            let (k, v) = key_value(c, &format!("decoder.{i}.cross_attn"), &env, h)?;
            c.output(&k, output_of(contract, &memory_key(i))?)?;
            c.output(&v, output_of(contract, &memory_value(i))?)?;
        }
    }
    Ok(())
}
