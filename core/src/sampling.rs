//! Choosing an action from logits: greedy, or sampled with temperature and top-k from a seeded
//! stream. The trainer's burn inference and the server both call this, so a seed gives the same
//! plan in either.
//!
//! [`Sampler::choose`] is the hot path: one call per row gives the action and its
//! temperature-1 log-probability, with scratch kept between calls (no allocation per row) and
//! top-k by partial selection. [`Sampler::prepare`] does a row's work once for several streams
//! drawing from it (the samples that share a decoder row), each [`Draws::choose`] what
//! `choose` would give that stream. Its arithmetic (the exponential included) is written out here in a
//! fixed order, without fused multiply-adds or libm, and vectorised with AVX2 / AVX-512 where the
//! CPU has them, with the same bits on every path: a seed gives the same indices on every machine
//! (only the final `ln` of the log-probability is libm's). [`choose`] and [`log_prob`] are the
//! one-row conveniences.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Sampling {
    Greedy,
    /// Softmax of logits / temperature over the `top_k` largest (all when 0).
    Sample {
        temperature: f32,
        top_k: usize,
    },
}

/// The random stream of sample `index` of a request with `seed`: independent per sample, and the
/// same whatever the batch size.
pub fn sample_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// log softmax(logits)[index] at temperature 1: the policy's log-probability of the action.
/// The plain two-pass reference (libm `exp`); [`Sampler::choose`] returns the same figure
/// (within 1e-12) for the action it picks.
pub fn log_prob(logits: &[f32], index: usize) -> f64 {
    let max = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum: f64 = logits.iter().map(|&l| (l as f64 - max).exp()).sum();
    logits[index] as f64 - max - sum.ln()
}

/// The index of the largest logit (the first one on ties).
pub fn argmax(logits: &[f32]) -> usize {
    let mut best = 0;
    for (i, &l) in logits.iter().enumerate() {
        if l > logits[best] {
            best = i;
        }
    }
    best
}

/// Chooses an action index from `logits` (one row; for many rows keep a [`Sampler`]).
/// Consumes one `f64` of `rng` when sampling, none when greedy.
pub fn choose(logits: &[f32], mode: Sampling, rng: &mut ChaCha8Rng) -> usize {
    Sampler::new().choose(logits, mode, rng).index
}

/// An action chosen from a row of logits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    pub index: usize,
    /// log softmax(logits)[index] at temperature 1, whatever the sampling temperature and top-k.
    pub log_prob: f64,
}

/// One row of logits made ready for choices ([`Sampler::prepare`]).
#[derive(Debug)]
pub struct Draws<'s> {
    logits: &'s [f32],
    weights: &'s [f64],
    blocks: &'s [f64],
    keys: &'s [u64],
    how: How,
}

#[derive(Debug, Clone, Copy)]
enum How {
    /// An empty row: index 0, a NaN log-probability (a sampled mode still takes its draw).
    Empty { sampled: bool },
    /// The choice is the same whatever the stream.
    Greedy(Choice),
    /// A draw from `weights` (over the `keys` when `top_k`), with ln Σ exp(logits − max).
    Weighted {
        top_k: bool,
        max: f64,
        total: f64,
        ln_sum: f64,
    },
}

impl Draws<'_> {
    /// The choice of one stream: one `f64` of `rng` when sampling, none when greedy.
    pub fn choose(&self, rng: &mut ChaCha8Rng) -> Choice {
        match self.how {
            How::Empty { sampled } => {
                if sampled {
                    rng.random::<f64>();
                }
                Choice {
                    index: 0,
                    log_prob: f64::NAN,
                }
            }
            How::Greedy(choice) => choice,
            How::Weighted {
                top_k,
                max,
                total,
                ln_sum,
            } => {
                let u = rng.random::<f64>();
                let pick = draw(self.weights, self.blocks, u * total);
                let index = if top_k { key_index(self.keys[pick]) } else { pick };
                Choice {
                    index,
                    log_prob: (self.logits[index] as f64 - max) - ln_sum,
                }
            }
        }
    }
}

/// Reusable scratch for choosing actions row after row: keep one per loop (or thread) and call
/// [`Sampler::choose`] for each row. Results do not depend on what the scratch held before.
#[derive(Debug, Clone)]
pub struct Sampler {
    /// The vector extension the passes over a row use (every choice gives the same bits).
    simd: Simd,
    /// Unnormalised probabilities at the sampling temperature, in candidate order.
    weights: Vec<f64>,
    /// Sums of `weights` over consecutive blocks of `BLOCK`, to find a draw without a long scan.
    blocks: Vec<f64>,
    /// Top-k candidates as `sort_key`s: logit order, then index order on ties.
    keys: Vec<u64>,
}

/// Candidates per partial sum in the draw's search.
const BLOCK: usize = 64;
/// Accumulators of the sums: a fixed summation order that vectorises at any SIMD width.
const LANES: usize = 8;

impl Default for Sampler {
    fn default() -> Self {
        Self::with_simd(Simd::detect())
    }
}

impl Sampler {
    pub fn new() -> Self {
        Self::default()
    }

    fn with_simd(simd: Simd) -> Self {
        Sampler {
            simd,
            weights: Vec::new(),
            blocks: Vec::new(),
            keys: Vec::new(),
        }
    }

    /// Chooses an action from `logits` and returns it with its temperature-1 log-probability.
    ///
    /// Greedy: the first maximum (as [`argmax`]). Sampled: one `f64` from `rng` picks from
    /// softmax(logits / temperature) over the `top_k` largest logits (all when 0; equal logits
    /// are kept in index order). Rows are expected finite; an empty row gives index 0 and a NaN
    /// log-probability.
    pub fn choose(&mut self, logits: &[f32], mode: Sampling, rng: &mut ChaCha8Rng) -> Choice {
        self.prepare(logits, mode).choose(rng)
    }

    /// `logits` made ready for any number of choices with `mode`, each from its own stream: the
    /// weights, their block sums and the log-probability's normaliser are computed once. Each
    /// [`Draws::choose`] gives what [`Sampler::choose`] would with that stream, bit for bit.
    pub fn prepare<'s>(&'s mut self, logits: &'s [f32], mode: Sampling) -> Draws<'s> {
        let n = logits.len();
        let how = if n == 0 {
            How::Empty {
                sampled: matches!(mode, Sampling::Sample { .. }),
            }
        } else {
            match mode {
                Sampling::Greedy => {
                    let max = max_of(self.simd, logits);
                    let index = first_index_of(logits, max);
                    let sum = sum_exp(self.simd, logits, max as f64);
                    How::Greedy(Choice {
                        index,
                        log_prob: (logits[index] as f64 - max as f64) - sum.ln(),
                    })
                }
                Sampling::Sample { temperature, top_k } => {
                    let t = temperature.max(1e-6) as f64;
                    let k = if top_k == 0 || top_k > n { n } else { top_k };
                    if k == n {
                        let max = max_of(self.simd, logits) as f64;
                        let total = fill_weights(self.simd, &mut self.weights, &mut self.blocks, logits, max, 1.0 / t);
                        // At T = 1 the weights are the log-probability's terms: one exponential each.
                        let sum = if t == 1.0 {
                            total
                        } else {
                            sum_exp(self.simd, logits, max)
                        };
                        How::Weighted {
                            top_k: false,
                            max,
                            total,
                            ln_sum: sum.ln(),
                        }
                    } else {
                        self.top_k(logits, k);
                        let max = logits[key_index(self.keys[0])] as f64;
                        let inv_t = 1.0 / t;
                        self.weights.clear();
                        self.weights.extend(
                            self.keys
                                .iter()
                                .map(|&key| exp_nonpositive((logits[key_index(key)] as f64 - max) * inv_t)),
                        );
                        let total = block_sums(&self.weights, &mut self.blocks);
                        How::Weighted {
                            top_k: true,
                            max,
                            total,
                            ln_sum: sum_exp(self.simd, logits, max).ln(),
                        }
                    }
                }
            }
        };
        Draws {
            logits,
            weights: &self.weights,
            blocks: &self.blocks,
            keys: &self.keys,
            how,
        }
    }

    /// Leaves the `k` (< len) largest logits in `self.keys`, largest first, equal logits in index
    /// order: a partial selection, then a sort of the `k` kept only.
    fn top_k(&mut self, logits: &[f32], k: usize) {
        self.keys.clear();
        let group = logits.len() / k;
        if group >= 4 {
            // A bound below the k-th largest logit: cut the row into ≥ k groups; each group's
            // maximum is ≥ the smallest of them, so at least k logits are. Only the logits at or
            // above it can be among the k kept (ties with the k-th included).
            let floor = logits
                .chunks(group)
                .map(|g| max_of(self.simd, g))
                .fold(f32::INFINITY, |a, m| if m < a { m } else { a });
            self.keys.extend(
                logits
                    .iter()
                    .enumerate()
                    .filter(|&(_, &l)| l >= floor)
                    .map(|(i, &l)| sort_key(l, i)),
            );
        }
        if self.keys.len() < k {
            // Small rows, large k, or NaNs: every logit is a candidate.
            self.keys.clear();
            self.keys
                .extend(logits.iter().enumerate().map(|(i, &l)| sort_key(l, i)));
        }
        // Keys are distinct (they hold the index), so the unstable algorithms are deterministic.
        if self.keys.len() > k {
            self.keys.select_nth_unstable_by(k - 1, |a, b| b.cmp(a));
            self.keys.truncate(k);
        }
        self.keys.sort_unstable_by(|a, b| b.cmp(a));
    }
}

/// A key whose descending order is logits descending, then indices ascending (`-0.0` as `0.0`,
/// as `>` sees them, so top-1 is the first maximum).
#[inline(always)]
fn sort_key(logit: f32, index: usize) -> u64 {
    let bits = (logit + 0.0).to_bits();
    // total_cmp's order, as unsigned integers.
    let ordered = if bits >> 31 == 1 { !bits } else { bits | 0x8000_0000 };
    ((ordered as u64) << 32) | (u32::MAX - index as u32) as u64
}

#[inline(always)]
fn key_index(key: u64) -> usize {
    (u32::MAX - key as u32) as usize
}

/// The vector extension of the passes over a row. The kernels are written in a fixed order of
/// IEEE operations (no fused multiply-add, no reassociation), so every choice computes the same
/// bits; a wider one only does more lanes at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Simd {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Simd {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Simd::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Simd::Avx2;
            }
        }
        Simd::Portable
    }
}

/// `$name(simd, args…)` runs `$body(args…)` compiled for `simd`'s extension.
macro_rules! dispatch {
    ($(#[$doc:meta])* fn $name:ident = $body:ident($($arg:ident: $ty:ty),*) -> $ret:ty) => {
        $(#[$doc])*
        fn $name(simd: Simd, $($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) -> $ret {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) -> $ret {
                    $body($($arg),*)
                }
                match simd {
                    // SAFETY: `Simd::detect` saw the extension on this CPU.
                    Simd::Avx2 => return unsafe { avx2($($arg),*) },
                    // SAFETY: as above.
                    Simd::Avx512 => return unsafe { avx512($($arg),*) },
                    Simd::Portable => {}
                }
            }
            let _ = simd;
            $body($($arg),*)
        }
    };
}

dispatch! {
    /// The largest logit, NaNs skipped (−∞ when none is a number).
    fn max_of = max_of_body(logits: &[f32]) -> f32
}
dispatch! {
    /// Σ_i exp(logits_i − shift) (shift ≥ every logit), in a fixed order.
    fn sum_exp = sum_exp_body(logits: &[f32], shift: f64) -> f64
}
dispatch! {
    /// `weights` ← exp((logits − shift) · scale), `blocks` ← their sums per block; returns the
    /// total (the same sum, in the same order, as `sum_exp` when `scale` is 1).
    fn fill_weights = fill_weights_body(
        weights: &mut Vec<f64>,
        blocks: &mut Vec<f64>,
        logits: &[f32],
        shift: f64,
        scale: f64
    ) -> f64
}

#[inline(always)]
fn max_of_body(logits: &[f32]) -> f32 {
    const W: usize = 16;
    let mut acc = [f32::NEG_INFINITY; W];
    let chunks = logits.chunks_exact(W);
    let rest = chunks.remainder();
    for c in chunks {
        for j in 0..W {
            acc[j] = if c[j] > acc[j] { c[j] } else { acc[j] };
        }
    }
    let mut m = f32::NEG_INFINITY;
    for &l in acc.iter().chain(rest) {
        if l > m {
            m = l;
        }
    }
    m
}

/// The first index holding `value` (0 when none does).
fn first_index_of(logits: &[f32], value: f32) -> usize {
    const W: usize = 64;
    for (c, chunk) in logits.chunks(W).enumerate() {
        if chunk.iter().fold(false, |hit, &l| hit | (l == value)) {
            let j = chunk.iter().position(|&l| l == value).unwrap_or(0);
            return c * W + j;
        }
    }
    0
}

#[inline(always)]
fn sum_exp_body(logits: &[f32], shift: f64) -> f64 {
    let mut buf = [0.0f64; BLOCK];
    let mut total = 0.0;
    for chunk in logits.chunks(BLOCK) {
        let w = &mut buf[..chunk.len()];
        for (w, &l) in w.iter_mut().zip(chunk) {
            *w = exp_nonpositive(l as f64 - shift);
        }
        total += lane_sum(w);
    }
    total
}

#[inline(always)]
fn fill_weights_body(weights: &mut Vec<f64>, blocks: &mut Vec<f64>, logits: &[f32], shift: f64, scale: f64) -> f64 {
    weights.clear();
    weights.resize(logits.len(), 0.0);
    blocks.clear();
    let mut total = 0.0;
    for (w, chunk) in weights.chunks_mut(BLOCK).zip(logits.chunks(BLOCK)) {
        if scale == 1.0 {
            // The same terms, bit for bit, as `sum_exp`'s.
            for (w, &l) in w.iter_mut().zip(chunk) {
                *w = exp_nonpositive(l as f64 - shift);
            }
        } else {
            for (w, &l) in w.iter_mut().zip(chunk) {
                *w = exp_nonpositive((l as f64 - shift) * scale);
            }
        }
        let s = lane_sum(w);
        blocks.push(s);
        total += s;
    }
    total
}

/// `blocks` ← the sums of `weights` per block; returns the total.
fn block_sums(weights: &[f64], blocks: &mut Vec<f64>) -> f64 {
    blocks.clear();
    blocks.extend(weights.chunks(BLOCK).map(lane_sum));
    blocks.iter().sum()
}

/// The sum of `w` in `LANES` interleaved accumulators, then those in order.
#[inline(always)]
fn lane_sum(w: &[f64]) -> f64 {
    let mut acc = [0.0f64; LANES];
    let chunks = w.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for j in 0..LANES {
            acc[j] += c[j];
        }
    }
    for (j, &x) in rest.iter().enumerate() {
        acc[j] += x;
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
}

/// The candidate that the point `u` ∈ [0, total) of the cumulative weights falls in: the first
/// whose running sum exceeds `u`. A candidate of weight 0 is never chosen; rounding at the very
/// end falls back to the last candidate of positive weight.
fn draw(weights: &[f64], blocks: &[f64], mut u: f64) -> usize {
    for (b, &s) in blocks.iter().enumerate() {
        if u < s {
            let start = b * BLOCK;
            let block = &weights[start..(start + BLOCK).min(weights.len())];
            for (j, &w) in block.iter().enumerate() {
                if u < w {
                    return start + j;
                }
                u -= w;
            }
            // Rounding: u ran past this block's sum; its last positive weight is the pick.
            if let Some(j) = block.iter().rposition(|&w| w > 0.0) {
                return start + j;
            }
        }
        u -= s;
    }
    weights.iter().rposition(|&w| w > 0.0).unwrap_or(0)
}

/// e^x for x ≤ 0 (0 below −708, NaN for NaN), within 2 ulp of libm's; written so the loops
/// that call it vectorise, and without fused operations, so it is bit-identical everywhere.
#[inline(always)]
fn exp_nonpositive(x: f64) -> f64 {
    const LOG2_E: f64 = std::f64::consts::LOG2_E;
    // ln 2 split as fdlibm's (the high part has 21 zero low bits, so k · LN2_HI is exact for
    // |k| < 2^11).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1.5 · 2^52: adding it rounds to an integer, which then sits in the low mantissa bits.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    const LOW: f64 = -708.0;
    let xc = if x < LOW { LOW } else { x };
    let big = xc * LOG2_E + SHIFT;
    let k = big - SHIFT;
    let r = (xc - k * LN2_HI) - k * LN2_LO;
    // Taylor series of e^r to r^13 / 13!: the remainder is < 5e-18 for |r| ≤ ln 2 / 2.
    let mut p = 1.0 / 6_227_020_800.0;
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // 2^k, k ∈ [−1022, 0]: the biased exponent straight from the rounded integer's bits.
    let scale = f64::from_bits(big.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(1023) << 52);
    if x < LOW {
        0.0
    } else {
        p * scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODES: [Sampling; 5] = [
        Sampling::Greedy,
        Sampling::Sample {
            temperature: 1.0,
            top_k: 0,
        },
        Sampling::Sample {
            temperature: 0.7,
            top_k: 0,
        },
        Sampling::Sample {
            temperature: 1.0,
            top_k: 50,
        },
        Sampling::Sample {
            temperature: 1.6,
            top_k: 1000,
        },
    ];

    /// Rows like the model's: 8192 logits of spread `scale`, some of them repeated (ties).
    fn rows(seed: u64, count: usize, len: usize, scale: f32) -> Vec<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                let mut row: Vec<f32> = (0..len).map(|_| rng.random_range(-scale..scale)).collect();
                for _ in 0..len / 16 {
                    let (a, b) = (rng.random_range(0..len), rng.random_range(0..len));
                    row[a] = row[b];
                }
                row
            })
            .collect()
    }

    #[test]
    fn greedy_takes_first_max() {
        let mut rng = sample_rng(0, 0);
        assert_eq!(choose(&[1.0, 3.0, 3.0, 0.0], Sampling::Greedy, &mut rng), 1);
        let mut s = Sampler::new();
        for row in [
            vec![1.0f32, 3.0, 3.0, 0.0],
            vec![-0.0, 0.0, -1.0],
            vec![0.0, -0.0, -1.0],
            vec![-5.0; 70],
            vec![2.0],
        ] {
            assert_eq!(
                s.choose(&row, Sampling::Greedy, &mut rng).index,
                argmax(&row),
                "{row:?}"
            );
        }
        for row in rows(1, 20, 8192, 4.0) {
            assert_eq!(s.choose(&row, Sampling::Greedy, &mut rng).index, argmax(&row));
        }
        // A maximum repeated at the end of a row, and one only in the short last block.
        let mut row = vec![0.5f32; 8200];
        row[8199] = 2.0;
        row[8100] = 2.0;
        assert_eq!(s.choose(&row, Sampling::Greedy, &mut rng).index, 8100);
    }

    #[test]
    fn top_1_is_greedy_and_seeds_reproduce() {
        let logits: Vec<f32> = (0..100).map(|i| ((i * 37) % 17) as f32 * 0.1).collect();
        let mut rng = sample_rng(7, 0);
        let top1 = Sampling::Sample {
            temperature: 1.0,
            top_k: 1,
        };
        assert_eq!(choose(&logits, top1, &mut rng), argmax(&logits));
        let mut s = Sampler::new();
        for row in rows(2, 20, 8192, 3.0).iter().chain(&[vec![0.0f32, -0.0, 1.0, 1.0]]) {
            let greedy = s.choose(row, Sampling::Greedy, &mut rng);
            assert_eq!(s.choose(row, top1, &mut rng), greedy);
        }
        let draw = |seed, idx| {
            let mut r = sample_rng(seed, idx);
            (0..20)
                .map(|_| {
                    choose(
                        &logits,
                        Sampling::Sample {
                            temperature: 1.0,
                            top_k: 10,
                        },
                        &mut r,
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(3, 1), draw(3, 1));
        assert_ne!(draw(3, 1), draw(3, 2));
    }

    #[test]
    fn same_seed_same_draws_at_every_mode_and_streams_differ() {
        let rows = rows(3, 16, 8192, 2.0);
        let run = |seed: u64, stream: u64, mode: Sampling| {
            let mut s = Sampler::new();
            let mut rng = sample_rng(seed, stream);
            rows.iter().map(|r| s.choose(r, mode, &mut rng)).collect::<Vec<_>>()
        };
        for mode in MODES {
            assert_eq!(run(5, 0, mode), run(5, 0, mode), "{mode:?}");
            if mode != Sampling::Greedy {
                let idx = |c: Vec<Choice>| c.into_iter().map(|c| c.index).collect::<Vec<_>>();
                assert_ne!(idx(run(5, 0, mode)), idx(run(5, 1, mode)), "{mode:?}");
                assert_ne!(idx(run(5, 0, mode)), idx(run(6, 0, mode)), "{mode:?}");
            }
        }
    }

    #[test]
    fn scratch_reuse_does_not_change_results() {
        let long = rows(4, 6, 8192, 2.0);
        let short = rows(5, 6, 37, 2.0);
        let mut shared = Sampler::new();
        let mut rng_a = sample_rng(9, 0);
        let mut rng_b = sample_rng(9, 0);
        let mut rng_c = sample_rng(9, 0);
        for (i, row) in long.iter().zip(&short).flat_map(|(a, b)| [a, b]).enumerate() {
            let mode = MODES[i % MODES.len()];
            let a = shared.choose(row, mode, &mut rng_a);
            let b = Sampler::new().choose(row, mode, &mut rng_b);
            assert_eq!(a, b, "row {i} {mode:?}");
            assert_eq!(a.index, choose(row, mode, &mut rng_c), "row {i} {mode:?}");
        }
    }

    #[test]
    fn one_prepared_row_gives_each_stream_what_choose_gives_it() {
        let mut cases = rows(6, 3, 8192, 3.0);
        cases.push(vec![]);
        cases.push(vec![0.5, -1.0, 0.5]);
        let mut prepared = Sampler::new();
        for (r, row) in cases.iter().enumerate() {
            for mode in MODES {
                let draws = prepared.prepare(row, mode);
                for stream in 0..5 {
                    let mut a = sample_rng(11, stream);
                    let mut b = sample_rng(11, stream);
                    let (x, y) = (draws.choose(&mut a), Sampler::new().choose(row, mode, &mut b));
                    assert_eq!(x.index, y.index, "row {r} {mode:?} stream {stream}");
                    assert_eq!(x.log_prob.to_bits(), y.log_prob.to_bits(), "row {r} {mode:?}");
                    // Each took as much of its stream.
                    assert_eq!(a.random::<u64>(), b.random::<u64>(), "row {r} {mode:?}");
                }
            }
        }
    }

    #[test]
    fn top_k_keeps_the_largest_in_order_ties_by_index() {
        let mut s = Sampler::new();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut cases = rows(10, 4, 8192, 3.0);
        // Coarse values: ties straddle every cut.
        cases.push((0..8192).map(|_| rng.random_range(0..40) as f32 * 0.25).collect());
        cases.push((0..8192).map(|i| if i % 3 == 0 { 0.0 } else { -0.0 }).collect());
        cases.push((0..1000).map(|i| -(i as f32)).collect());
        for row in &cases {
            let mut order: Vec<usize> = (0..row.len()).collect();
            order.sort_by(|&a, &b| (row[b] + 0.0).total_cmp(&(row[a] + 0.0)).then(a.cmp(&b)));
            for k in [1, 2, 7, 50, 999, 1000, 2048, 4096, row.len() - 1] {
                if k >= row.len() {
                    continue;
                }
                s.top_k(row, k);
                let kept: Vec<usize> = s.keys.iter().map(|&key| key_index(key)).collect();
                assert_eq!(kept, order[..k], "k = {k}");
            }
        }
    }

    #[test]
    fn every_vector_extension_gives_the_same_bits() {
        let mut all = vec![Simd::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                all.push(Simd::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                all.push(Simd::Avx512);
            }
        }
        let rows: Vec<Vec<f32>> = rows(8, 12, 8192, 5.0).into_iter().chain(rows(9, 4, 77, 5.0)).collect();
        let run = |simd| {
            let mut s = Sampler::with_simd(simd);
            let mut rng = sample_rng(4, 0);
            let mut out = vec![];
            for row in &rows {
                for mode in MODES {
                    let c = s.choose(row, mode, &mut rng);
                    out.push((c.index, c.log_prob.to_bits()));
                }
            }
            out
        };
        let portable = run(Simd::Portable);
        for simd in all {
            assert_eq!(run(simd), portable, "{simd:?}");
        }
    }

    #[test]
    fn one_pass_log_prob_matches_log_prob() {
        let mut s = Sampler::new();
        let mut rng = sample_rng(11, 0);
        for scale in [0.01f32, 1.0, 8.0, 60.0] {
            for row in rows(6, 8, 8192, scale) {
                for mode in MODES {
                    let c = s.choose(&row, mode, &mut rng);
                    let reference = log_prob(&row, c.index);
                    assert!(
                        (c.log_prob - reference).abs() < 1e-12,
                        "{mode:?} scale {scale}: {} vs {reference}",
                        c.log_prob
                    );
                }
            }
        }
    }

    #[test]
    fn log_prob_normalises() {
        let logits = [0.5f32, -1.0, 2.0];
        let total: f64 = (0..3).map(|i| log_prob(&logits, i).exp()).sum();
        assert!((total - 1.0).abs() < 1e-12);
        // The one-pass figures of every action, met by drawing until each has come up.
        let logits = [0.5f32, -1.0, 2.0, 0.0, 1.25];
        let mut seen = [None; 5];
        let mut s = Sampler::new();
        let mut rng = sample_rng(1, 0);
        let mode = Sampling::Sample {
            temperature: 2.0,
            top_k: 0,
        };
        for _ in 0..10_000 {
            let c = s.choose(&logits, mode, &mut rng);
            seen[c.index] = Some(c.log_prob);
        }
        let total: f64 = seen.iter().map(|lp| lp.expect("every action drawn").exp()).sum();
        assert!((total - 1.0).abs() < 1e-12, "{total}");
    }

    /// Σ (observed − expected)² / expected over `draws` draws of `mode` from `logits`; panics on
    /// a draw of an index whose expected probability is 0.
    fn chi_square(logits: &[f32], mode: Sampling, draws: usize, seed: u64, expected: &[f64]) -> f64 {
        let mut counts = vec![0usize; logits.len()];
        let mut s = Sampler::new();
        let mut rng = sample_rng(seed, 0);
        for _ in 0..draws {
            counts[s.choose(logits, mode, &mut rng).index] += 1;
        }
        let mut chi2 = 0.0;
        for (i, (&c, &p)) in counts.iter().zip(expected).enumerate() {
            if p == 0.0 {
                assert_eq!(c, 0, "index {i} is outside the top-k but was drawn");
            } else {
                let e = p * draws as f64;
                chi2 += (c as f64 - e).powi(2) / e;
            }
        }
        chi2
    }

    /// softmax(logits / t) over the `k` largest (index order on ties), 0 elsewhere.
    fn expected(logits: &[f32], t: f64, k: usize) -> Vec<f64> {
        let mut order: Vec<usize> = (0..logits.len()).collect();
        order.sort_by(|&a, &b| logits[b].total_cmp(&logits[a]).then(a.cmp(&b)));
        let mut p = vec![0.0; logits.len()];
        let max = logits[order[0]] as f64;
        for &i in &order[..k] {
            p[i] = ((logits[i] as f64 - max) / t).exp();
        }
        let z: f64 = p.iter().sum();
        p.iter().map(|x| x / z).collect()
    }

    #[test]
    fn draws_follow_the_tempered_top_k_softmax() {
        // 10 logits with a tie across the top-k cut (indices 3 and 7 at 0.4: only 3 is kept).
        let logits = [1.0f32, -0.5, 2.0, 0.4, -2.0, 1.5, 0.9, 0.4, -1.0, 0.1];
        let draws = 200_000;
        // The 1e-6 upper quantiles of χ² with (cells − 1) degrees of freedom.
        for (t, k, bound) in [(0.8, 6, 35.9), (1.0, 0, 44.8), (1.7, 0, 44.8), (1.0, 4, 30.7)] {
            let mode = Sampling::Sample {
                temperature: t,
                top_k: k,
            };
            let kept = if k == 0 { logits.len() } else { k };
            let chi2 = chi_square(&logits, mode, draws, 21, &expected(&logits, t as f64, kept));
            assert!(chi2 < bound, "T {t} top-{k}: χ² = {chi2}");
        }
        // And on a full-size row: the ten largest of 8192, by a wide margin, hold all the mass.
        let mut row = vec![-40.0f32; 8192];
        for (j, &l) in logits.iter().enumerate() {
            row[j * 800 + 13] = l;
        }
        let mode = Sampling::Sample {
            temperature: 1.0,
            top_k: 6,
        };
        let chi2 = chi_square(&row, mode, 50_000, 22, &expected(&row, 1.0, 6));
        assert!(chi2 < 35.9, "χ² = {chi2}");
    }

    #[test]
    fn exp_matches_libm() {
        let mut worst: f64 = 0.0;
        for i in 0..=200_000 {
            let x = -708.0 * i as f64 / 200_000.0;
            for x in [x, x - 1e-3 * (i % 7) as f64, -(i as f64) * 1e-6] {
                if x < -708.0 {
                    continue;
                }
                let (a, b) = (exp_nonpositive(x), x.exp());
                worst = worst.max(((a - b) / b).abs());
            }
        }
        assert!(worst < 5e-16, "relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-709.0), 0.0);
        assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
        assert!(exp_nonpositive(f64::NAN).is_nan());
    }

    #[test]
    fn degenerate_rows() {
        let mut s = Sampler::new();
        let mut rng = sample_rng(0, 0);
        let mode = Sampling::Sample {
            temperature: 1.0,
            top_k: 0,
        };
        let c = s.choose(&[], mode, &mut rng);
        assert_eq!(c.index, 0);
        assert!(c.log_prob.is_nan());
        // A near-zero temperature leaves only the maximum.
        let cold = Sampling::Sample {
            temperature: 0.0,
            top_k: 0,
        };
        for _ in 0..50 {
            assert_eq!(s.choose(&[0.0, 3.0, 1.0, 2.999], cold, &mut rng).index, 1);
        }
        // −∞ logits are never drawn.
        let row = [f32::NEG_INFINITY, 0.0, f32::NEG_INFINITY, 0.0];
        for _ in 0..50 {
            let c = s.choose(&row, mode, &mut rng);
            assert!(c.index == 1 || c.index == 3);
            assert!((c.log_prob - 0.5f64.ln()).abs() < 1e-15);
        }
    }
}
