//! Whole greedy plans (encoder + 8 cached steps + kinematics, the one plan loop) agree in burn,
//! tract and ONNX Runtime on more than 100 real scenes, and the plans are varied enough to mean
//! something.

mod common;

use std::collections::BTreeSet;
use tisa_exporter::export::graphs_of;
use tisa_exporter::parity::{check, enforce, ParityOptions, ServedRuntimes};
use tisa_exporter::scenes::scene_batches;
use tisa_runtime::GraphBytes;
use tisa_trainer::infer::{plan_greedy, BurnRuntime};

#[test]
fn greedy_plans_agree_on_120_real_scenes() {
    // An untrained model plans the same for every scene; a briefly trained one does not.
    let run = common::scratch("plans-run");
    let t = std::time::Instant::now();
    common::train_run(&run, "tiny", 120);
    eprintln!("trained in {:?}", t.elapsed());
    let (cfg, model) = tisa_trainer::checkpoint::load_model(&run).expect("load");
    let (g, _, _) = graphs_of(&model, 17).expect("graphs");
    let bytes = GraphBytes {
        config: &cfg,
        encoder: &g.encoder.bytes,
        step: &g.step.bytes,
        decoder_full: &g.decoder_full.bytes,
    };
    let served = ServedRuntimes::load(&bytes, None).expect("tract and ort");
    let scenes = scene_batches(&cfg, 120, 3, 40).expect("scenes");
    let opts = ParityOptions {
        random_cases: 0,
        plan_cases: 0,
        batch: 40,
        seed: 3,
    };
    let run = check(&BurnRuntime::new(&model), &served.checked(), &cfg, &opts, &scenes).expect("parity");
    enforce(&run).expect("within tolerance, all plans equal");
    assert_eq!(run.parity.plans_compared, 120);
    assert_eq!(run.parity.plans_agreeing, 120);
    // The plans differ from scene to scene: the agreement is not that of a constant policy.
    let mut plans = BTreeSet::new();
    let mut actions = BTreeSet::new();
    for batch in &scenes {
        let speeds: Vec<f64> = batch.status.data.chunks(8).map(|s| s[4] as f64).collect();
        for p in plan_greedy(&model, batch, &speeds).expect("plans") {
            let indices: Vec<usize> = p.action_indices.iter().map(|a| a.joint()).collect();
            actions.extend(indices.iter().copied());
            plans.insert(indices);
        }
    }
    eprintln!("{} distinct plans, {} distinct actions", plans.len(), actions.len());
    assert!(
        plans.len() >= 5 && actions.len() >= 5,
        "only {} distinct plans, {} actions",
        plans.len(),
        actions.len()
    );
}
