//! The graphs of fresh (untrained) models of several configurations: weight transfer refuses
//! what it must, every ablation switch exports with parity, and the step graph runs at any batch
//! and past length in tract and ONNX Runtime alike.

mod common;

use burn::tensor::Device;
use common::scratch;
use tisa_core::graph::GraphContract;
use tisa_core::ModelConfig;
use tisa_exporter::export::graphs_of;
use tisa_exporter::graphs::build_graphs;
use tisa_exporter::onnx::{ModelMeta, Opset};
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::weights::from_burn::weights_of;
use tisa_exporter::{export_model, ExportError, ExportOptions};
use tisa_runtime::ort::OrtGraph;
use tisa_runtime::tract::TractGraph;
use tisa_runtime::{RuntimeKind, RuntimeOptions, Tensor};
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
        ort_lib: None,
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

/// Inputs of the step graph at `batch` and `past`, in the contract's order.
fn step_inputs(cfg: &ModelConfig, contract: &GraphContract, batch: usize, past: usize) -> Vec<Tensor> {
    let (h, dh, n_env) = (cfg.n_heads, cfg.d_head(), cfg.env_tokens());
    contract
        .inputs
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let shape = if t.name == "ego_token" {
                vec![batch, cfg.d_model]
            } else if t.name == "state" {
                vec![batch, 4]
            } else if t.name.starts_with("memory.") {
                vec![batch, h, n_env, dh]
            } else {
                vec![batch, h, past, dh]
            };
            let n: usize = shape.iter().product();
            let data = (0..n).map(|i| ((i * 7 + k * 13) % 17) as f32 / 17.0 - 0.5).collect();
            Tensor::new(shape, data).expect("tensor")
        })
        .collect()
}

#[test]
fn the_step_graph_runs_at_any_batch_and_past_in_tract_and_ort() {
    let cfg = tiny();
    let model = TisaPlanner::new(&cfg, &Device::flex(), 2).expect("model");
    let (g, _, _) = graphs_of(&model, 17).expect("graphs");
    let contract = GraphContract::step(&cfg);
    let tract = TractGraph::load(
        contract.file,
        &g.step.bytes,
        &contract.input_names(),
        &contract.output_names(),
        1,
    )
    .expect("tract");
    let options = RuntimeOptions {
        kind: RuntimeKind::Ort,
        ..RuntimeOptions::default()
    };
    let ort = OrtGraph::load(contract.file, &g.step.bytes, &contract.output_names(), &options, 1).expect("ort");
    let (h, dh) = (cfg.n_heads, cfg.d_head());
    // Batch 3 with a past of 2, then the first step (batch 1, past 0): each size its own plan.
    for (batch, past) in [(3, 2), (1, 0)] {
        let inputs = step_inputs(&cfg, &contract, batch, past);
        let a = tract.run_host(&inputs.iter().collect::<Vec<_>>()).expect("tract run");
        let named: Vec<(&str, &Tensor)> = contract.input_names().into_iter().zip(&inputs).collect();
        let b = ort.run_host(&named).expect("ort run");
        assert_eq!(a[0].shape, vec![batch, 8192]);
        assert_eq!(a[1].shape, vec![batch, h, past + 1, dh], "present = past + 1");
        for ((name, ta), tb) in contract.output_names().iter().zip(&a).zip(&b) {
            assert!(ta.max_abs_diff(tb) <= 1e-5, "{name} at batch {batch}, past {past}");
        }
    }
}
