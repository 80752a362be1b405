//! The physical floor of a step: FLOPs and bytes from the model config (the step graph's
//! matmuls and the weights and cache it must read), and this machine's measured memory
//! bandwidth and f32 multiply-add rate (one thread, as a step runs in tract).

use std::time::Instant;
use tisa_core::ModelConfig;
use tisa_core::JOINT_ACTIONS;

/// Work of one decoder step for `batch` rows with a past of `past` steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCost {
    pub flops: f64,
    /// Weights read once per step, plus the KV cache and the cross-attention memory per row.
    pub bytes: f64,
}

/// FLOPs (2 per multiply-add) and bytes of `step.onnx`, per the layer list of
/// `docs/architecture.md`: state MLP, TISA, decoder layers (self-attention over past + 1,
/// cross-attention over the encoder tokens when on, FFN), head.
pub fn step_cost(cfg: &ModelConfig, batch: usize, past: usize) -> StepCost {
    let (d, f, m, b) = (
        cfg.d_model as f64,
        cfg.d_ffn as f64,
        cfg.tisa_slots as f64,
        batch as f64,
    );
    let n_env = cfg.env_tokens() as f64;
    let seq = past as f64 + 1.0;
    let state_w = 4.0 * d + d * d;
    let tisa_w = if cfg.tisa { 2.0 * d * d + 2.0 * m * d } else { 0.0 };
    let tisa_att = if cfg.tisa { 2.0 * m * d } else { 0.0 };
    let cross_w = if cfg.cross_attention { 2.0 * d * d } else { 0.0 };
    let cross_att = if cfg.cross_attention { 2.0 * n_env * d } else { 0.0 };
    let layer_w = 4.0 * d * d + cross_w + 2.0 * d * f;
    let head_w = d * JOINT_ACTIONS as f64;
    let weights = state_w + tisa_w + cfg.decoder_layers as f64 * layer_w + head_w;
    let per_row_att = tisa_att + cfg.decoder_layers as f64 * (2.0 * seq * d + cross_att);
    let flops = 2.0 * b * (weights + per_row_att);
    let cache = cfg.decoder_layers as f64 * b * 2.0 * (seq * d + if cfg.cross_attention { n_env * d } else { 0.0 });
    StepCost {
        flops,
        bytes: 4.0 * (weights + cache),
    }
}

/// Bytes per second of a streaming read of a buffer far larger than the caches.
pub fn memory_bandwidth() -> f64 {
    let n = 64 << 20; // 256 MiB of f32
    let v: Vec<f32> = (0..n).map(|i| (i % 7) as f32).collect();
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let s: f32 = v.chunks(1 << 16).map(|c| c.iter().sum::<f32>()).sum();
        std::hint::black_box(s);
        best = best.min(t.elapsed().as_secs_f64());
    }
    (n * 4) as f64 / best
}

/// Multiply-adds per second ×2 of a cache-resident, vectorisable f32 kernel on one thread
/// (a lower bound of the core's peak: built for the baseline target, without FMA dispatch).
pub fn matmul_rate() -> f64 {
    let (m, k, n) = (64, 256, 256);
    let a: Vec<f32> = (0..m * k).map(|i| (i % 13) as f32 * 0.01).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 11) as f32 * 0.01).collect();
    let mut c = vec![0f32; m * n];
    let mut best = f64::INFINITY;
    for _ in 0..20 {
        c.iter_mut().for_each(|x| *x = 0.0);
        let t = Instant::now();
        for i in 0..m {
            let row = &mut c[i * n..(i + 1) * n];
            for p in 0..k {
                let aip = a[i * k + p];
                let brow = &b[p * n..(p + 1) * n];
                for (cj, bj) in row.iter_mut().zip(brow) {
                    *cj += aip * bj;
                }
            }
        }
        std::hint::black_box(&c);
        best = best.min(t.elapsed().as_secs_f64());
    }
    2.0 * (m * k * n) as f64 / best
}

/// The floor of a step: the slower of computing its FLOPs and reading its bytes.
pub fn floor_seconds(cost: StepCost, flops_per_s: f64, bytes_per_s: f64) -> f64 {
    (cost.flops / flops_per_s).max(cost.bytes / bytes_per_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_core::{BackboneConfig, BevConfig, Horizon};

    fn cfg() -> ModelConfig {
        ModelConfig {
            preset: "t".into(),
            d_model: 32,
            n_heads: 2,
            d_ffn: 64,
            bev: BevConfig {
                size: 64,
                resolution: 1.0,
                ..Default::default()
            },
            backbone: BackboneConfig {
                stem_channels: 8,
                stem_kernel: 3,
                stem_max_pool: false,
                stage_channels: vec![16, 32],
                blocks_per_stage: vec![1, 1],
            },
            camera: None,
            tisa: true,
            tisa_slots: 16,
            tisa_residual: true,
            decoder_layers: 2,
            cross_attention: true,
            map_segmentation: false,
            seg_classes: 4,
            detection: false,
            detection_queries: 0,
            horizon: Horizon::default(),
            state_scale: [1.0; 4],
            status_scale: [1.0; 8],
        }
    }

    #[test]
    fn the_head_dominates_a_small_step_and_cost_grows_with_batch_and_past() {
        let c = cfg();
        let one = step_cost(&c, 1, 0);
        let head = 2.0 * 32.0 * 8192.0;
        assert!(one.flops > head && one.flops < 1.5 * head, "{one:?}");
        assert!(step_cost(&c, 16, 0).flops > 15.9 * one.flops);
        assert!(step_cost(&c, 1, 7).bytes > one.bytes);
        assert_eq!(floor_seconds(StepCost { flops: 2.0, bytes: 1.0 }, 1.0, 1.0), 2.0);
    }
}
