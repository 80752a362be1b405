//! The graphs of fresh (untrained) models of several configurations: weight transfer refuses
//! what it must, every ablation switch exports with parity, and the graphs load in tract with
//! symbolic axes and with concrete shapes.

mod common;

use burn::tensor::Device;
use common::scratch;
use tisa_core::ModelConfig;
use tisa_exporter::export::graphs_of;
use tisa_exporter::graphs::build_graphs;
use tisa_exporter::onnx::{ModelMeta, Opset};
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::runtime::{TensorF32, TractModel};
use tisa_exporter::weights::from_burn::{batch_norm_eps, weights_of};
use tisa_exporter::{export_model, ExportError, ExportOptions};
use tisa_trainer::{Preset, TisaPlanner};

fn tiny() -> ModelConfig {
    Preset::builtin("tiny").expect("tiny").model
}

fn build(cfg: &ModelConfig, w: &mut tisa_exporter::weights::Weights) -> Result<(), ExportError> {
    build_graphs(cfg, w, Opset::default(), 1e-5, &ModelMeta::default()).map(|_| ())
}

#[test]
fn weight_transfer_refuses_missing_extra_misshapen_and_non_finite_parameters() {
    let cfg = tiny();
    let model = TisaPlanner::new(&cfg, &Device::flex(), 1).expect("model");
    let good = weights_of(&model).expect("weights");
    build(&cfg, &mut good.clone()).expect("the untouched weights build");

    let mut w = good.clone();
    w.remove("decoder.1.ffn.fc2.bias");
    let e = build(&cfg, &mut w).unwrap_err();
    assert!(
        matches!(&e, ExportError::MissingParameter { path, .. } if path == "decoder.1.ffn.fc2.bias"),
        "{e}"
    );

    let mut w = good.clone();
    w.insert("decoder.0.extra.weight", vec![2], vec![0.0, 1.0])
        .expect("insert");
    let e = build(&cfg, &mut w).unwrap_err();
    assert!(
        matches!(&e, ExportError::UnusedParameters { paths } if paths == &["decoder.0.extra.weight".to_string()]),
        "{e}"
    );

    let mut w = good.clone();
    w.insert("tisa.keys", vec![8, 64], vec![0.0; 512]).expect("insert");
    let e = build(&cfg, &mut w).unwrap_err().to_string();
    assert!(
        e.contains("tisa.keys") && e.contains("[8, 64]") && e.contains("[16, 32]"),
        "{e}"
    );

    let mut w = good.clone();
    if let Some(p) = w.get_mut("bev_backbone.stem.bn.running_var") {
        p.data[0] = f32::NAN;
    }
    assert!(matches!(build(&cfg, &mut w), Err(ExportError::NonFinite { .. })));

    // The segmentation head is training-only: present, not in any graph, and not an error.
    assert!(good.paths().any(|p| p.starts_with("seg_head.")));
}

fn quick() -> ExportOptions {
    ExportOptions {
        opset: 17,
        parity: ParityOptions {
            random_cases: 3,
            plan_cases: 6,
            batch: 6,
            seed: 9,
        },
        scene_cases: 2,
        progress: false,
    }
}

fn export_variant(name: &str, cfg: &ModelConfig, opset: i64) {
    let model = TisaPlanner::new(cfg, &Device::flex(), 4).expect("model");
    let out = scratch(name);
    let r = export_model(&model, &out, &ExportOptions { opset, ..quick() }).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(r.manifest.parity.plans_agreeing, r.manifest.parity.plans_compared);
}

#[test]
fn ablation_switches_export_with_parity() {
    let mut c = tiny();
    c.tisa = false;
    export_variant("no-tisa", &c, 17);
    let mut c = tiny();
    c.cross_attention = false;
    c.map_segmentation = false;
    export_variant("no-cross", &c, 14);
    let mut c = tiny();
    c.backbone.stem_max_pool = true;
    c.backbone.stem_kernel = 5;
    c.decoder_layers = 1;
    c.n_heads = 4;
    export_variant("pool-stem", &c, 21);
}

#[test]
fn a_camera_exports_with_parity() {
    let mut c = tiny();
    c.camera = Some(tisa_core::CameraConfig {
        width: 64,
        height: 16,
        backbone: c.backbone.clone(),
    });
    export_variant("camera", &c, 17);
}

#[test]
fn step_graph_loads_in_tract_with_symbolic_and_concrete_shapes() {
    let cfg = tiny();
    let model = TisaPlanner::new(&cfg, &Device::flex(), 2).expect("model");
    let _ = batch_norm_eps(&model).expect("eps");
    let (g, _, _) = graphs_of(&model, 17).expect("graphs");
    let sym = TractModel::load(&g.step.bytes).expect("symbolic load");
    let (b, past) = (3, 2);
    let (h, dh, n_env) = (cfg.n_heads, cfg.d_head(), cfg.env_tokens());
    let mut shapes = Vec::new();
    let mut inputs = Vec::new();
    for (k, name) in sym.input_names().iter().enumerate() {
        let shape = if name == "ego_token" {
            vec![b, cfg.d_model]
        } else if name == "state" {
            vec![b, 4]
        } else if name.starts_with("memory.") {
            vec![b, h, n_env, dh]
        } else {
            vec![b, h, past, dh]
        };
        let n: usize = shape.iter().product();
        let data = (0..n).map(|i| ((i * 7 + k * 13) % 17) as f32 / 17.0 - 0.5).collect();
        inputs.push((name.clone(), TensorF32::new(shape.clone(), data).expect("tensor")));
        shapes.push(shape);
    }
    let concrete = TractModel::load_concrete(&g.step.bytes, &shapes).expect("concrete load");
    let a = sym.run(&inputs).expect("symbolic run");
    let c = concrete.run(&inputs).expect("concrete run");
    for ((na, ta), (_, tc)) in a.iter().zip(&c) {
        assert!(ta.max_abs_diff(tc) <= 1e-6, "{na}");
    }
    assert_eq!(a[1].1.shape, vec![b, h, past + 1, dh], "present = past + 1");
    // Batch 1, past 0 (the first step) through the same symbolic plan.
    let first: Vec<(String, TensorF32)> = inputs
        .iter()
        .map(|(n, t)| {
            let mut s = t.shape.clone();
            s[0] = 1;
            if n.starts_with("past_key_values.") {
                s[2] = 0;
            }
            let len = s.iter().product();
            (n.clone(), TensorF32::new(s, t.data[..len].to_vec()).expect("tensor"))
        })
        .collect();
    let out = sym.run(&first).expect("first step");
    assert_eq!(out[0].1.shape, vec![1, 8192]);
    assert_eq!(out[1].1.shape, vec![1, h, 1, dh]);
}
