//! Whole greedy plans (encoder + 8 cached steps + kinematics) agree in burn, tract and ONNX
//! Runtime on more than 100 real scenes, and the plans are varied enough to mean something.

mod common;

use std::collections::BTreeSet;
use tisa_exporter::export::graphs_of;
use tisa_exporter::parity::{check, enforce, ParityOptions};
use tisa_exporter::plan::greedy_plans;
use tisa_exporter::runtime::{BurnModel, Engine};
use tisa_exporter::scenes::scene_batches;

#[test]
fn greedy_plans_agree_on_120_real_scenes() {
    // An untrained model plans the same for every scene; a briefly trained one does not.
    let run = common::scratch("plans-run");
    let t = std::time::Instant::now();
    common::train_run(&run, "tiny", 120);
    eprintln!("trained in {:?}", t.elapsed());
    let (cfg, model) = tisa_trainer::checkpoint::load_model(&run).expect("load");
    let (g, _, _) = graphs_of(&model, 17).expect("graphs");
    let mut engines = vec![
        Engine::Burn(BurnModel::new(&model)),
        Engine::tract(&g.encoder.bytes, &g.step.bytes, &g.decoder_full.bytes).expect("tract"),
        Engine::ort(&g.encoder.bytes, &g.step.bytes, &g.decoder_full.bytes).expect("ort"),
    ];
    let scenes = scene_batches(&cfg, 120, 3, 40).expect("scenes");
    let opts = ParityOptions {
        random_cases: 0,
        plan_cases: 0,
        batch: 40,
        seed: 3,
    };
    let run = check(&mut engines, &cfg, &opts, &scenes).expect("parity");
    enforce(&run).expect("within tolerance, all plans equal");
    assert_eq!(run.parity.plans_compared, 120);
    assert_eq!(run.parity.plans_agreeing, 120);
    // The plans differ from scene to scene: the agreement is not that of a constant policy.
    let mut plans = BTreeSet::new();
    let mut actions = BTreeSet::new();
    for batch in &scenes {
        let p = greedy_plans(&mut engines[0], &cfg, batch).expect("plans");
        actions.extend(p.actions.iter().flatten().copied());
        plans.extend(p.actions);
    }
    eprintln!("{} distinct plans, {} distinct actions", plans.len(), actions.len());
    assert!(
        plans.len() >= 5 && actions.len() >= 5,
        "only {} distinct plans, {} actions",
        plans.len(),
        actions.len()
    );
}
