//! Where burn, tract and ONNX Runtime part: a preset's backbone, layer by layer, in f32 (burn,
//! and the exported graph with every block as an output in tract and ONNX Runtime) against an
//! f64 evaluation of the same weights and the same unfolded batch norms, on one random input.
//!
//! `cargo run --release -p tisa-exporter --example backbone_probe -- [PRESET] [bev|camera] [init|calibrated] [SEED]`
//!
//! Each line: the tap (module path), max |x| of the f64 result, then for burn, tract and ORT the
//! max |Δ| against f64 and that divided by max |x|, and max |tract − burn|, |ORT − burn|.

use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use std::time::Instant;
use tisa_core::graph::TensorContract;
use tisa_core::manifest::Dim;
use tisa_core::BackboneConfig;
use tisa_exporter::graphs::backbone::backbone_tapped;
use tisa_exporter::graphs::ctx::Ctx;
use tisa_exporter::onnx::{encode_model, ModelMeta, Opset};
use tisa_exporter::parity::random_encoder_inputs;
use tisa_exporter::weights::from_burn::{batch_norm_eps, weights_of};
use tisa_exporter::weights::Weights;
use tisa_runtime::ort::OrtGraph;
use tisa_runtime::tract::TractGraph;
use tisa_runtime::{RuntimeKind, RuntimeOptions, Tensor as HostTensor};
use tisa_trainer::model::backbone::Backbone;
use tisa_trainer::{Preset, TisaPlanner};

/// [C, H, W] in f64 (batch 1).
#[derive(Clone)]
struct Map {
    c: usize,
    h: usize,
    w: usize,
    data: Vec<f64>,
}

struct ConvBn64 {
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    w: Vec<f64>,
    gamma: Vec<f64>,
    beta: Vec<f64>,
    mean: Vec<f64>,
    var: Vec<f64>,
    eps: f64,
}

impl ConvBn64 {
    fn load(w: &mut Weights, path: &str, c_in: usize, c_out: usize, k: usize, stride: usize, eps: f64) -> ConvBn64 {
        let get = |w: &mut Weights, p: &str, s: &[usize]| -> Vec<f64> {
            w.take(p, s)
                .unwrap_or_else(|e| panic!("{e}"))
                .data
                .iter()
                .map(|&v| v as f64)
                .collect()
        };
        ConvBn64 {
            c_in,
            c_out,
            k,
            stride,
            w: get(w, &format!("{path}.conv.weight"), &[c_out, c_in, k, k]),
            gamma: get(w, &format!("{path}.bn.gamma"), &[c_out]),
            beta: get(w, &format!("{path}.bn.beta"), &[c_out]),
            mean: get(w, &format!("{path}.bn.running_mean"), &[c_out]),
            var: get(w, &format!("{path}.bn.running_var"), &[c_out]),
            eps,
        }
    }

    /// conv (padding k/2, no bias) then batch norm, in f64, output channels over the cores.
    fn forward(&self, x: &Map) -> Map {
        assert_eq!(x.c, self.c_in);
        let (k, s, p) = (self.k, self.stride, self.k / 2);
        let oh = (x.h + 2 * p - k) / s + 1;
        let ow = (x.w + 2 * p - k) / s + 1;
        let mut out = vec![0.0f64; self.c_out * oh * ow];
        let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let per = self.c_out.div_ceil(threads);
        std::thread::scope(|scope| {
            for (t, chunk) in out.chunks_mut(per * oh * ow).enumerate() {
                scope.spawn(move || {
                    for (j, plane) in chunk.chunks_mut(oh * ow).enumerate() {
                        let o = t * per + j;
                        for i in 0..x.c {
                            let src = &x.data[i * x.h * x.w..(i + 1) * x.h * x.w];
                            for ky in 0..k {
                                for kx in 0..k {
                                    let wv = self.w[((o * self.c_in + i) * k + ky) * k + kx];
                                    // ox with 0 <= ox·s + kx − p < x.w
                                    let lo = p.saturating_sub(kx).div_ceil(s);
                                    let hi = ((x.w + p - kx).saturating_sub(1) / s + 1).min(ow);
                                    for oy in 0..oh {
                                        let iy = (oy * s + ky) as isize - p as isize;
                                        if iy < 0 || iy >= x.h as isize {
                                            continue;
                                        }
                                        let row = &src[iy as usize * x.w..(iy as usize + 1) * x.w];
                                        let dst = &mut plane[oy * ow..(oy + 1) * ow];
                                        for ox in lo..hi {
                                            dst[ox] += wv * row[ox * s + kx - p];
                                        }
                                    }
                                }
                            }
                        }
                        let scale = self.gamma[o] / (self.var[o] + self.eps).sqrt();
                        for v in plane.iter_mut() {
                            *v = (*v - self.mean[o]) * scale + self.beta[o];
                        }
                    }
                });
            }
        });
        Map {
            c: self.c_out,
            h: oh,
            w: ow,
            data: out,
        }
    }
}

fn relu64(mut m: Map) -> Map {
    m.data.iter_mut().for_each(|v| *v = v.max(0.0));
    m
}

fn max_pool64(x: &Map) -> Map {
    let (oh, ow) = ((x.h + 2 - 3) / 2 + 1, (x.w + 2 - 3) / 2 + 1);
    let mut data = vec![f64::NEG_INFINITY; x.c * oh * ow];
    for c in 0..x.c {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut m = f64::NEG_INFINITY;
                for ky in 0..3 {
                    for kx in 0..3 {
                        let (iy, ix) = ((oy * 2 + ky) as isize - 1, (ox * 2 + kx) as isize - 1);
                        if iy >= 0 && ix >= 0 && (iy as usize) < x.h && (ix as usize) < x.w {
                            m = m.max(x.data[(c * x.h + iy as usize) * x.w + ix as usize]);
                        }
                    }
                }
                data[(c * oh + oy) * ow + ox] = m;
            }
        }
    }
    Map {
        c: x.c,
        h: oh,
        w: ow,
        data,
    }
}

fn taps64(w: &mut Weights, path: &str, c_in: usize, cfg: &BackboneConfig, eps: f64, x: Map) -> Vec<(String, Map)> {
    let mut taps = Vec::new();
    let stem = ConvBn64::load(
        w,
        &format!("{path}.stem"),
        c_in,
        cfg.stem_channels,
        cfg.stem_kernel,
        2,
        eps,
    );
    let mut x = relu64(stem.forward(&x));
    taps.push((format!("{path}.stem"), x.clone()));
    if cfg.stem_max_pool {
        x = max_pool64(&x);
        taps.push((format!("{path}.stem_pool"), x.clone()));
    }
    let mut ci = cfg.stem_channels;
    for (s, (&co, &blocks)) in cfg.stage_channels.iter().zip(&cfg.blocks_per_stage).enumerate() {
        for b in 0..blocks {
            let stride = if b == 0 { cfg.stage_stride(s) } else { 1 };
            let p = format!("{path}.stages.{s}.{b}");
            let skip = if stride != 1 || ci != co {
                ConvBn64::load(w, &format!("{p}.downsample"), ci, co, 1, stride, eps).forward(&x)
            } else {
                x.clone()
            };
            let h = relu64(ConvBn64::load(w, &format!("{p}.conv1"), ci, co, 3, stride, eps).forward(&x));
            let mut h = ConvBn64::load(w, &format!("{p}.conv2"), co, co, 3, 1, eps).forward(&h);
            h.data.iter_mut().zip(&skip.data).for_each(|(a, b)| *a += b);
            x = relu64(h);
            taps.push((p, x.clone()));
            ci = co;
        }
    }
    taps
}

fn burn_taps(net: &Backbone, path: &str, x: Tensor<4>) -> Vec<(String, HostTensor)> {
    let host = |t: &Tensor<4>| HostTensor {
        shape: t.dims().to_vec(),
        data: t.clone().into_data().try_to_vec::<f32>().expect("f32"),
    };
    let mut taps = Vec::new();
    let mut x = relu(net.stem.forward(x));
    taps.push((format!("{path}.stem"), host(&x)));
    if let Some(pool) = &net.stem_pool {
        x = pool.forward(x);
        taps.push((format!("{path}.stem_pool"), host(&x)));
    }
    for (s, stage) in net.stages.iter().enumerate() {
        for (b, block) in stage.iter().enumerate() {
            x = block.forward(x);
            taps.push((format!("{path}.stages.{s}.{b}"), host(&x)));
        }
    }
    taps
}

fn vs64(a: &HostTensor, r: &Map) -> f64 {
    assert_eq!(a.data.len(), r.data.len());
    a.data
        .iter()
        .zip(&r.data)
        .map(|(&x, &y)| (x as f64 - y).abs())
        .fold(0.0, f64::max)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = args.first().map(String::as_str).unwrap_or("paper");
    let which = args.get(1).map(String::as_str).unwrap_or("bev");
    let calibrated = args.get(2).map(String::as_str) == Some("calibrated");
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    let cfg = Preset::builtin(preset).expect("preset").model;
    let mut model = TisaPlanner::new(&cfg, &Device::flex(), seed).expect("model");
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed + 1);
    if calibrated {
        let t = Instant::now();
        let cal_inputs = random_encoder_inputs(&cfg, 4, &mut rng);
        let r = tisa_exporter::calibrate::calibrate_batch_norm(&mut model, &cal_inputs).expect("calibration");
        eprintln!("calibrated in {:.1} s: {r:?}", t.elapsed().as_secs_f64());
    }
    let inputs = random_encoder_inputs(&cfg, 1, &mut rng);
    let (path, x, c_in, bcfg, net) = match which {
        "camera" => (
            "camera_backbone",
            inputs.camera.clone().expect("the preset has a camera"),
            3,
            cfg.camera.as_ref().expect("camera").backbone.clone(),
            model.camera_backbone.as_ref().expect("camera backbone"),
        ),
        _ => (
            "bev_backbone",
            inputs.lidar_bev.clone(),
            cfg.bev.channels(),
            cfg.backbone.clone(),
            &model.bev_backbone,
        ),
    };
    let eps = batch_norm_eps(&model).expect("eps");
    let weights = weights_of(&model).expect("weights");

    let t = Instant::now();
    let xb = Tensor::<4>::from_data(
        TensorData::new(x.data.clone(), [x.shape[0], x.shape[1], x.shape[2], x.shape[3]]),
        &model.device(),
    );
    let burn = burn_taps(net, path, xb);
    eprintln!("burn: {:.1} s", t.elapsed().as_secs_f64());

    // The backbone graph with every tap as an output.
    let mut w = weights.clone();
    let mut c = Ctx::new("backbone_probe", Opset::default(), &mut w);
    let fixed = |shape: &[usize]| shape.iter().map(|&d| Dim::Fixed(d)).collect::<Vec<_>>();
    let xv = c
        .input(&TensorContract::new("probe_input", fixed(&x.shape), "probe input"))
        .expect("input");
    let mut taps = Vec::new();
    backbone_tapped(&mut c, path, c_in, &bcfg, eps, &xv, &mut taps).expect("graph");
    for ((name, v), (_, b)) in taps.iter().zip(&burn) {
        c.output(v, &TensorContract::new(format!("tap/{name}"), fixed(&b.shape), "tap"))
            .expect("output");
    }
    let bytes = encode_model(&c.b.finish(&ModelMeta::default()));

    let t = Instant::now();
    let (graph, _, _) = TractGraph::load_as_is("backbone_probe", &bytes).expect("tract");
    let tract = graph.run_host(&[&x]).expect("tract run");
    eprintln!("tract: {:.1} s", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let options = RuntimeOptions {
        kind: RuntimeKind::Ort,
        ..RuntimeOptions::default()
    };
    let (graph, _) = OrtGraph::load_as_is("backbone_probe", &bytes, &options).expect("ort");
    let ort = graph.run_host(&[("probe_input", &x)]).expect("ort run");
    eprintln!("ort: {:.1} s", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let x64 = Map {
        c: x.shape[1],
        h: x.shape[2],
        w: x.shape[3],
        data: x.data.iter().map(|&v| v as f64).collect(),
    };
    let mut weights = weights;
    let exact = taps64(&mut weights, path, c_in, &bcfg, eps, x64);
    eprintln!("f64: {:.1} s", t.elapsed().as_secs_f64());

    println!(
        "{:<32} {:>10} | {:>9} {:>9} | {:>9} {:>9} | {:>9} {:>9} | {:>9} {:>9}",
        "tap", "max|x|", "burn Δ", "rel", "tract Δ", "rel", "ort Δ", "rel", "tr−burn", "ort−burn"
    );
    for (((name, b), tr), (o, (_, e))) in burn.iter().zip(&tract).zip(ort.iter().zip(&exact)) {
        let m = e.data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let (db, dt, d_o) = (vs64(b, e), vs64(tr, e), vs64(o, e));
        println!(
            "{name:<32} {m:>10.3e} | {db:>9.2e} {:>9.2e} | {dt:>9.2e} {:>9.2e} | {d_o:>9.2e} {:>9.2e} | {:>9.2e} {:>9.2e}",
            db / m,
            dt / m,
            d_o / m,
            tr.max_abs_diff(b),
            o.max_abs_diff(b)
        );
    }
}
