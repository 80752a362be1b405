//! The decoder graphs: `step.onnx` (one step, self-attention keys/values cached) and
//! `decoder_full.onnx` (the whole sequence, causal, no cache). Both share the aligned-token
//! pipeline (state embedding + TISA) and the pre-LN layers.

use super::blocks::{attend, attend_kv, ffn, layer_norm, linear, merge_heads, split_heads, Heads};
use super::ctx::{input_of, output_of, Ctx};
use crate::error::ExportError;
use crate::onnx::{ops, Value};
use tisa_core::actions::JOINT_ACTIONS;
use tisa_core::graph::{
    memory_key, memory_value, past_key, past_value, present_key, present_value, GraphContract, EGO_TOKEN, LOGITS,
    STATE, STATES,
};
use tisa_core::ModelConfig;

/// `ego` [B, d] and `states` [B, L, 4] → the aligned tokens Ego_{t+k} [B, L, d].
fn aligned_tokens(c: &mut Ctx, cfg: &ModelConfig, ego: &Value, states: &Value) -> Result<Value, ExportError> {
    let d = cfg.d_model;
    let scale = c.b.const_f32("state_scale", &[4], &cfg.state_scale)?;
    let scaled = ops::div(&mut c.b, states, &scale)?;
    let s = linear(c, "state_embed.fc1", 4, d, &scaled)?;
    let s = ops::relu(&mut c.b, &s)?;
    let s = linear(c, "state_embed.fc2", d, d, &s)?;
    let e = ops::unsqueeze(&mut c.b, ego, &[1])?;
    let p = ops::add(&mut c.b, &e, &s)?;
    if !cfg.tisa {
        return Ok(p);
    }
    let h = Heads { d, n: cfg.n_heads };
    let m = cfg.tisa_slots;
    let n = layer_norm(c, "tisa.norm", d, &p)?;
    let q = linear(c, "tisa.query", d, d, &n)?;
    let q = split_heads(c, &q, h)?;
    let mut slots = Vec::new();
    for which in ["keys", "values"] {
        let t = c.param(&format!("tisa.{which}"), &[m, d])?;
        let t = ops::reshape(&mut c.b, &t, &[1, m as i64, h.n as i64, h.d_head() as i64])?;
        slots.push(ops::transpose(&mut c.b, &t, &[0, 2, 1, 3])?);
    }
    let a = c.scoped("tisa", |c| attend(c, &q, &slots[0], &slots[1], None, h))?;
    let a = merge_heads(c, &a, h)?;
    let aligned = linear(c, "tisa.out", d, d, &a)?;
    if cfg.tisa_residual {
        Ok(ops::add(&mut c.b, &p, &aligned)?)
    } else {
        Ok(aligned)
    }
}

/// Cross-attention (when on) and the FFN of layer `i`.
fn cross_and_ffn(
    c: &mut Ctx,
    cfg: &ModelConfig,
    i: usize,
    x: Value,
    memory: Option<&(Value, Value)>,
) -> Result<Value, ExportError> {
    let d = cfg.d_model;
    let h = Heads { d, n: cfg.n_heads };
    let mut x = x;
    if let Some((k, v)) = memory {
        let n = layer_norm(c, &format!("decoder.{i}.norm_cross"), d, &x)?;
        let a = attend_kv(c, &format!("decoder.{i}.cross_attn"), &n, k, v, None, h)?;
        x = ops::add(&mut c.b, &x, &a)?;
    }
    let n = layer_norm(c, &format!("decoder.{i}.norm_ffn"), d, &x)?;
    let f = ffn(c, &format!("decoder.{i}.ffn"), d, cfg.d_ffn, &n)?;
    Ok(ops::add(&mut c.b, &x, &f)?)
}

/// The self-attention keys/values of `normed` for layer `i`.
fn self_kv(c: &mut Ctx, cfg: &ModelConfig, i: usize, normed: &Value) -> Result<(Value, Value), ExportError> {
    let h = Heads {
        d: cfg.d_model,
        n: cfg.n_heads,
    };
    super::blocks::key_value(c, &format!("decoder.{i}.self_attn"), normed, h)
}

fn memory_inputs(c: &mut Ctx, cfg: &ModelConfig, contract: &GraphContract) -> Result<Vec<(Value, Value)>, ExportError> {
    let mut out = Vec::new();
    if !cfg.cross_attention {
        return Ok(out);
    }
    for i in 0..cfg.decoder_layers {
        let k = c.input(input_of(contract, &memory_key(i))?)?;
        let v = c.input(input_of(contract, &memory_value(i))?)?;
        out.push((k, v));
    }
    Ok(out)
}

fn head(c: &mut Ctx, cfg: &ModelConfig, x: &Value) -> Result<Value, ExportError> {
    let n = layer_norm(c, "final_norm", cfg.d_model, x)?;
    linear(c, "head", cfg.d_model, JOINT_ACTIONS, &n)
}

/// `step.onnx`.
pub fn build_step(c: &mut Ctx, cfg: &ModelConfig, contract: &GraphContract) -> Result<(), ExportError> {
    let d = cfg.d_model;
    let h = Heads { d, n: cfg.n_heads };
    let ego = c.input(input_of(contract, EGO_TOKEN)?)?;
    let state = c.input(input_of(contract, STATE)?)?;
    let memory = memory_inputs(c, cfg, contract)?;
    let mut past = Vec::new();
    for i in 0..cfg.decoder_layers {
        let k = c.input(input_of(contract, &past_key(i))?)?;
        let v = c.input(input_of(contract, &past_value(i))?)?;
        past.push((k, v));
    }
    let states = ops::unsqueeze(&mut c.b, &state, &[1])?;
    let mut x = aligned_tokens(c, cfg, &ego, &states)?;
    let mut present = Vec::new();
    for (i, (pk, pv)) in past.iter().enumerate() {
        let n = layer_norm(c, &format!("decoder.{i}.norm_self"), d, &x)?;
        let (k_new, v_new) = self_kv(c, cfg, i, &n)?;
        let k = ops::concat(&mut c.b, &[pk, &k_new], 2)?;
        let v = ops::concat(&mut c.b, &[pv, &v_new], 2)?;
        // The newest token sees every cached step and itself: no mask.
        let a = attend_kv(c, &format!("decoder.{i}.self_attn"), &n, &k, &v, None, h)?;
        x = ops::add(&mut c.b, &x, &a)?;
        x = cross_and_ffn(c, cfg, i, x, memory.get(i))?;
        present.push((k, v));
    }
    let logits = head(c, cfg, &x)?;
    let logits = ops::reshape(&mut c.b, &logits, &[0, JOINT_ACTIONS as i64])?;
    c.output(&logits, output_of(contract, LOGITS)?)?;
    for (i, (k, v)) in present.iter().enumerate() {
        c.output(k, output_of(contract, &present_key(i))?)?;
        c.output(v, output_of(contract, &present_value(i))?)?;
    }
    Ok(())
}

/// `decoder_full.onnx`.
pub fn build_full(c: &mut Ctx, cfg: &ModelConfig, contract: &GraphContract) -> Result<(), ExportError> {
    let d = cfg.d_model;
    let h = Heads { d, n: cfg.n_heads };
    let ego = c.input(input_of(contract, EGO_TOKEN)?)?;
    let states = c.input(input_of(contract, STATES)?)?;
    let memory = memory_inputs(c, cfg, contract)?;

    // Causal mask [L, L]: true above the diagonal (key j > query i), from the runtime length.
    let mask = c.scoped("causal_mask", |c| {
        let b = &mut c.b;
        let shape = ops::shape_of(b, &states)?;
        let one = b.scalar_i64("one", 1)?;
        let len = ops::gather(b, &shape, &one, 0)?;
        let zero = b.scalar_i64("zero", 0)?;
        let pos = ops::range(b, &zero, &len, &one)?;
        let rows = ops::unsqueeze(b, &pos, &[1])?;
        let cols = ops::unsqueeze(b, &pos, &[0])?;
        Ok(ops::greater(b, &cols, &rows)?)
    })?;

    let mut x = aligned_tokens(c, cfg, &ego, &states)?;
    for i in 0..cfg.decoder_layers {
        let n = layer_norm(c, &format!("decoder.{i}.norm_self"), d, &x)?;
        let (k, v) = self_kv(c, cfg, i, &n)?;
        let a = attend_kv(c, &format!("decoder.{i}.self_attn"), &n, &k, &v, Some(&mask), h)?;
        x = ops::add(&mut c.b, &x, &a)?;
        x = cross_and_ffn(c, cfg, i, x, memory.get(i))?;
    }
    let logits = head(c, cfg, &x)?;
    c.output(&logits, output_of(contract, LOGITS)?)?;
    Ok(())
}
