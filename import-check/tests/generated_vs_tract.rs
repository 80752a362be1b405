//! The third reading (docs/design.md, "The graphs and the graph contract"): burn code that
//! burn-onnx generated from the golden tiny export at build time, against tract (the runtime the
//! server runs, `tisa_runtime::tract`) on the same graphs and the same inputs.
//! Logits within 1e-4 absolute, encoder outputs within 1e-4 relative (docs/parity.md).
//!
//! The golden export (`golden/`, `tisa-export-untrained --preset tiny --seed 7`): d = 32, 2 heads
//! of 16, 2 decoder layers, a 2×64×64 BEV raster, 64 environment tokens.

use burn::tensor::{Device, Tensor, TensorData};
use tisa_import_check::{decoder_full, encoder, step, weights};
use tisa_runtime::tract::TractGraph;
use tisa_runtime::Tensor as T;

const D: usize = 32;
const HEADS: usize = 2;
const D_HEAD: usize = 16;
const LAYERS: usize = 2;
const N_ENV: usize = 64;
const BEV: [usize; 3] = [2, 64, 64];
const STEPS: usize = 8;
const ACTIONS: usize = 8192;

/// A small deterministic generator (no extra dependency).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / (1u64 << 24) as f32
    }

    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }
}

fn bev(n: usize, rng: &mut Lcg) -> T {
    let len = n * BEV.iter().product::<usize>();
    let data = (0..len)
        .map(|_| {
            if rng.next() < 0.8 {
                0.0
            } else {
                (1 + (rng.next() * 5.0) as u32).min(5) as f32 / 5.0
            }
        })
        .collect();
    T {
        shape: vec![n, BEV[0], BEV[1], BEV[2]],
        data,
    }
}

fn status(n: usize, rng: &mut Lcg) -> T {
    let mut data = Vec::with_capacity(n * 8);
    for i in 0..n {
        data.extend((0..4).map(|c| if c == i % 4 { 1.0 } else { 0.0 }));
        data.push(rng.range(0.0, 15.0));
        data.push(rng.range(-0.5, 0.5));
        data.push(rng.range(-3.0, 3.0));
        data.push(rng.range(-1.0, 1.0));
    }
    T {
        shape: vec![n, 8],
        data,
    }
}

fn states(n: usize, rng: &mut Lcg) -> T {
    let mut data = Vec::with_capacity(n * STEPS * 4);
    for _ in 0..n * STEPS {
        data.push(rng.range(0.0, 40.0));
        data.push(rng.range(-6.0, 6.0));
        data.push(rng.range(0.0, 15.0));
        data.push(rng.range(-0.6, 0.6));
    }
    T {
        shape: vec![n, STEPS, 4],
        data,
    }
}

/// Step `k` of `states` [n, T, 4] as [n, 4].
fn state_at(s: &T, k: usize) -> T {
    let n = s.shape[0];
    let data = (0..n)
        .flat_map(|i| s.data[(i * STEPS + k) * 4..(i * STEPS + k + 1) * 4].iter().copied())
        .collect();
    T {
        shape: vec![n, 4],
        data,
    }
}

fn golden(file: &str) -> std::path::PathBuf {
    tisa_import_check::golden(file)
}

/// The weights burn-onnx wrote for a graph.
fn bytes(graph: &str) -> burn::tensor::Bytes {
    burn::tensor::Bytes::from_bytes_vec(weights(graph).unwrap_or_else(|e| panic!("{e}")))
}

/// A golden graph in tract, inputs and outputs in the graph's own order.
fn tract_model(file: &str) -> TractGraph {
    let bytes = std::fs::read(golden(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    TractGraph::load_as_is("golden", &bytes)
        .unwrap_or_else(|e| panic!("tract loads {file}: {e}"))
        .0
}

fn tract_run(m: &TractGraph, inputs: &[&T]) -> Vec<T> {
    m.run_host(inputs).expect("tract runs")
}

fn device() -> Device {
    Device::default()
}

fn to_burn<const R: usize>(t: &T) -> Tensor<R> {
    let shape: [usize; R] = t.shape.clone().try_into().expect("rank");
    Tensor::from_data(TensorData::new(t.data.clone(), shape), &device())
}

fn from_burn<const R: usize>(t: Tensor<R>) -> T {
    let shape = t.dims().to_vec();
    T {
        shape,
        data: t.into_data().try_to_vec::<f32>().expect("f32"),
    }
}

fn check(what: &str, reference: &T, other: &T, logits: bool) {
    let abs = reference.max_abs_diff(other);
    let rel = if abs == 0.0 { 0.0 } else { abs / reference.max_abs() };
    eprintln!(
        "{what:<28} max |Δ| {abs:.2e}  max |ref| {:.2e}  rel {rel:.2e}",
        reference.max_abs()
    );
    if logits {
        assert!(abs <= 1e-4, "{what}: max |Δ logits| {abs:e} exceeds 1e-4");
    } else {
        assert!(rel <= 1e-4, "{what}: relative {rel:e} exceeds 1e-4");
    }
}

/// The encoder outputs in both readings (tract's are returned, to feed the decoders).
fn encode(n: usize, seed: u64) -> Vec<T> {
    let mut rng = Lcg(seed);
    let (b, s) = (bev(n, &mut rng), status(n, &mut rng));
    let tract = tract_run(&tract_model("encoder.onnx"), &[&b, &s]);
    let model = encoder::Model::from_bytes(bytes("encoder.onnx"), &device());
    let (ego, k0, v0, k1, v1) = model.forward(to_burn(&b), to_burn(&s));
    let burn = [
        from_burn(ego),
        from_burn(k0),
        from_burn(v0),
        from_burn(k1),
        from_burn(v1),
    ];
    let names = [
        "ego_token",
        "memory.0.key",
        "memory.0.value",
        "memory.1.key",
        "memory.1.value",
    ];
    for ((name, t), g) in names.iter().zip(&tract).zip(&burn) {
        check(&format!("encoder {name} (batch {n})"), t, g, false);
    }
    assert_eq!(tract[0].shape, vec![n, D]);
    assert_eq!(tract[1].shape, vec![n, HEADS, N_ENV, D_HEAD]);
    tract
}

#[test]
fn the_generated_encoder_matches_tract() {
    encode(3, 11);
    encode(1, 12);
}

#[test]
fn the_generated_step_graph_matches_tract_over_eight_cached_steps() {
    let n = 2;
    let enc = encode(n, 21);
    let s = states(n, &mut Lcg(22));
    let tract = tract_model("step.onnx");
    let model = step::Model::from_bytes(bytes("step.onnx"), &device());
    let empty = T {
        shape: vec![n, HEADS, 0, D_HEAD],
        data: Vec::new(),
    };
    // Each reading keeps its own cache, so differences may build up over the steps.
    let mut past_t = vec![empty.clone(); 2 * LAYERS];
    let mut past_b = past_t.clone();
    let mut logits_t = Vec::new();
    for k in 0..STEPS {
        let st = state_at(&s, k);
        let mut inputs = vec![&enc[0], &st];
        inputs.extend(enc[1..].iter());
        inputs.extend(past_t.iter());
        let out_t = tract_run(&tract, &inputs);
        let (logits, p0k, p0v, p1k, p1v) = model.forward(
            to_burn(&enc[0]),
            to_burn(&st),
            to_burn(&enc[1]),
            to_burn(&enc[2]),
            to_burn(&enc[3]),
            to_burn(&enc[4]),
            to_burn(&past_b[0]),
            to_burn(&past_b[1]),
            to_burn(&past_b[2]),
            to_burn(&past_b[3]),
        );
        let logits = from_burn(logits);
        assert_eq!(logits.shape, vec![n, ACTIONS]);
        check(&format!("step {k} logits"), &out_t[0], &logits, true);
        past_b = vec![from_burn(p0k), from_burn(p0v), from_burn(p1k), from_burn(p1v)];
        for (t, b) in out_t[1..].iter().zip(&past_b) {
            assert_eq!(b.shape, vec![n, HEADS, k + 1, D_HEAD], "present = past + 1");
            check(&format!("step {k} present"), t, b, false);
        }
        logits_t.push(out_t[0].clone());
        past_t = out_t[1..].to_vec();
    }

    // decoder_full over the same states: the generated one against tract's, and tract's cached
    // steps against it.
    let full_t = tract_run(
        &tract_model("decoder_full.onnx"),
        &[&enc[0], &s, &enc[1], &enc[2], &enc[3], &enc[4]],
    );
    let full_b = from_burn(
        decoder_full::Model::from_bytes(bytes("decoder_full.onnx"), &device()).forward(
            to_burn(&enc[0]),
            to_burn(&s),
            to_burn(&enc[1]),
            to_burn(&enc[2]),
            to_burn(&enc[3]),
            to_burn(&enc[4]),
        ),
    );
    assert_eq!(full_b.shape, vec![n, STEPS, ACTIONS]);
    check("decoder_full logits", &full_t[0], &full_b, true);
    for (k, l) in logits_t.iter().enumerate() {
        let data = (0..n)
            .flat_map(|i| {
                full_b.data[(i * STEPS + k) * ACTIONS..(i * STEPS + k + 1) * ACTIONS]
                    .iter()
                    .copied()
            })
            .collect();
        let row = T {
            shape: vec![n, ACTIONS],
            data,
        };
        check(&format!("generated decoder_full step {k} vs tract step"), l, &row, true);
    }
}
