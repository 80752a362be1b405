//! The paper's decoder by name: the `small-paper` preset (no cross-attention to Env_t, TISA on,
//! its residual reading) trains, exports with parity in tract and ONNX Runtime, and is served
//! like `small`, the same greedy plan in both runtimes.

use std::path::Path;
use tisa_core::manifest::Manifest;
use tisa_e2e::fixture;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::requests::{features_request, scene_request};
use tisa_runtime::{ModelFiles, RuntimeKind};
use tisa_server::http::response::PlanReply;
use tisa_trainer::Preset;

fn reply(r: &tisa_server::http::client::HttpResponse) -> PlanReply {
    assert_eq!(r.status, 200, "{}", r.text());
    serde_json::from_slice(&r.body).unwrap_or_else(|e| panic!("{e}: {}", r.text()))
}

#[test]
fn the_small_paper_preset_trains_exports_with_parity_and_serves_in_tract_and_ort() {
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("tisa-small-paper-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let mut preset = Preset::builtin("small-paper").expect("small-paper preset");
    preset.train.batch_size = 8; // a few fixture scenes, a few steps: the weights leave their init
    let out = root.join("model");
    fixture::train_and_export(&preset, &root.join("run"), &out);

    let manifest = Manifest::load(&out.join("manifest.json")).expect("manifest");
    assert!(!manifest.config.cross_attention && manifest.config.tisa && manifest.config.tisa_residual);
    assert_eq!(manifest.config.preset, "small-paper");
    assert!(manifest.parity.plans_compared > 0);
    assert_eq!(manifest.parity.plans_agreeing, manifest.parity.plans_compared);
    for runtime in ["tract", "onnxruntime"] {
        assert!(
            manifest
                .parity
                .records
                .iter()
                .any(|r| r.runtime == runtime && r.graph == "step"),
            "no step parity in {runtime}"
        );
    }
    // Without cross-attention the step graph reads no encoder memory.
    let files = ModelFiles::load(&out).expect("the export loads");
    assert!(!files
        .manifest
        .graphs
        .step
        .inputs
        .iter()
        .any(|s| s.name.starts_with("memory.")));

    let tract = TestServer::start(&out, RuntimeKind::Tract, test_config());
    let ort = TestServer::start(&out, RuntimeKind::Ort, test_config());
    for seed in [2u64, 5] {
        let scene = tisa_scenes::generate(seed);
        for body in [scene_request(&scene), features_request(&scene, &files)] {
            let (a, b) = (reply(&tract.post(&body)), reply(&ort.post(&body)));
            assert_eq!(a.plan.poses.len(), manifest.horizon.steps);
            assert_eq!(a.model_id, manifest.model_id);
            assert_eq!(
                a.plan.action_indices, b.plan.action_indices,
                "scene {seed}, {}",
                a.input
            );
        }
    }
    tract.shutdown().expect("tract server stops");
    ort.shutdown().expect("ort server stops");
    let _ = std::fs::remove_dir_all(&root);
}
