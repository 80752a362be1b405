//! The physical floor of a step: FLOPs and bytes from the model config (the step graph's
//! matmuls and the weights and cache it must read), and this machine's measured f32 FMA peak and
//! read bandwidth at the step's working-set size (one thread, as a step runs here). Both probes
//! are upper bounds of what a kernel can reach, so the floor is a lower bound of a step's time.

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

/// Bytes per second of reading a working set of `bytes` over and over (resident in the caches
/// when it fits, as a step's weights are in steady state; from memory when it does not), with 64
/// independent sums the compiler vectorises (16-byte loads on the baseline target: about 32 bytes
/// a cycle, more than any level past L1 delivers here, so beyond L1 the figure is the cache's or
/// memory's own rate, which a kernel reading that much cannot beat).
pub fn read_bandwidth(bytes: usize) -> f64 {
    let n = (bytes / 4).max(1 << 14).next_multiple_of(64);
    let v: Vec<f32> = (0..n).map(|i| (i % 7) as f32).collect();
    let passes = ((256usize << 20) / (n * 4)).clamp(1, 4096);
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..passes {
            std::hint::black_box(sum_lanes(std::hint::black_box(&v)));
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    (passes * n * 4) as f64 / best
}

/// A sum in 64 independent lanes, which the compiler turns into wide loads and adds.
fn sum_lanes(v: &[f32]) -> f32 {
    let mut acc = [0f32; 64];
    for c in v.chunks_exact(64) {
        for (a, x) in acc.iter_mut().zip(c) {
            *a += x;
        }
    }
    acc.iter().sum()
}

/// This core's f32 fused multiply-add peak, FLOPs per second: registers only, 12 independent
/// accumulator vectors, the widest vectors the CPU has (AVX-512, else AVX2 + FMA, else the
/// baseline). An upper bound of any matmul kernel's rate on one thread.
pub fn peak_flops() -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the feature was detected at run time.
            return best_rate(|iters| unsafe { fma::avx512(iters) });
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected at run time.
            return best_rate(|iters| unsafe { fma::avx2(iters) });
        }
    }
    best_rate(scalar_fma)
}

/// FLOPs per second of the best of 5 runs of `kernel` (which returns the FLOPs it did).
fn best_rate(kernel: impl Fn(usize) -> f64) -> f64 {
    let iters = 2_000_000;
    kernel(iters / 10);
    (0..5)
        .map(|_| {
            let t = Instant::now();
            let flops = kernel(iters);
            flops / t.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max)
}

fn scalar_fma(iters: usize) -> f64 {
    let mut acc = [1f32; 32];
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = a.mul_add(0.999_999, 1e-7);
        }
    }
    std::hint::black_box(acc);
    (iters * 32 * 2) as f64
}

#[cfg(target_arch = "x86_64")]
mod fma {
    use std::arch::x86_64::*;

    /// 12 accumulators of 16 lanes: enough independent chains to hide the FMA latency.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn avx512(iters: usize) -> f64 {
        let m = _mm512_set1_ps(0.999_999);
        let c = _mm512_set1_ps(1e-7);
        let mut acc = [_mm512_set1_ps(1.0); 12];
        for _ in 0..iters {
            for a in acc.iter_mut() {
                *a = _mm512_fmadd_ps(*a, m, c);
            }
        }
        std::hint::black_box(acc);
        (iters * 12 * 16 * 2) as f64
    }

    /// 12 accumulators of 8 lanes.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn avx2(iters: usize) -> f64 {
        let m = _mm256_set1_ps(0.999_999);
        let c = _mm256_set1_ps(1e-7);
        let mut acc = [_mm256_set1_ps(1.0); 12];
        for _ in 0..iters {
            for a in acc.iter_mut() {
                *a = _mm256_fmadd_ps(*a, m, c);
            }
        }
        std::hint::black_box(acc);
        (iters * 12 * 8 * 2) as f64
    }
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
            status_only: false,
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

    #[test]
    fn the_probes_measure_positive_finite_rates() {
        let peak = peak_flops();
        assert!(peak.is_finite() && peak > 1e8, "{peak}");
        for bytes in [16 << 10, 64 << 20] {
            let bw = read_bandwidth(bytes);
            assert!(bw.is_finite() && bw > 1e8, "{bytes} B: {bw}");
        }
    }
}
