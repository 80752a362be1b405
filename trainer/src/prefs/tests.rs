use super::store::{read_prefs, DataInfo, CANDIDATES_FILE};
use super::*;
use crate::dpo::loss::sequence_log_probs;
use crate::test_scenes::{tiny_run_on_scenes, TinyScenes};
use burn::tensor::{Int, Tensor, TensorData};

fn data_info(f: &TinyScenes) -> DataInfo {
    DataInfo {
        dir: f.data.display().to_string(),
        split: "train".into(),
        scenes: f.source.len(),
    }
}

fn opts(samples: usize, limit: usize) -> PrefsOptions {
    PrefsOptions {
        samples,
        limit: Some(limit),
        seed: 5,
        ..Default::default()
    }
}

#[test]
fn candidates_are_scored_reproducible_and_carry_the_reference_log_prob() {
    let f = tiny_run_on_scenes("prefs-gen");
    let out = f.root.join("prefs-a");
    let report = generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &out, &opts(8, 3)).unwrap();
    assert_eq!((report.scenes, report.resumed_at), (3, 0));
    let (meta, records) = read_prefs(&out).unwrap();
    assert_eq!(meta.data.scenes, 3);
    assert_eq!(meta.sampling.samples, 8);
    assert_eq!(records.len(), 3);
    for r in &records {
        assert_eq!(r.actions.len(), 8);
        assert!(r.actions.iter().all(|a| a.len() == 8));
        for s in &r.scores {
            assert!((0.0..=1.0).contains(&s.pdms) && [0.0, 0.5, 1.0].contains(&s.nc));
            assert!(s.log_prob < 0.0);
        }
    }
    // A second run from nothing writes the same bytes; running again finds nothing to do.
    let again = f.root.join("prefs-b");
    generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &again, &opts(8, 3)).unwrap();
    assert_eq!(
        std::fs::read(out.join(CANDIDATES_FILE)).unwrap(),
        std::fs::read(again.join(CANDIDATES_FILE)).unwrap()
    );
    let resumed = generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &again, &opts(8, 3)).unwrap();
    assert_eq!(resumed.resumed_at, 3);
    // Other sampling into the same directory is refused.
    let err = generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &again, &opts(4, 3)).unwrap_err();
    assert!(err.to_string().contains("made differently"), "{err}");

    // The stored log-probability (from the KV-cache rollout) is the teacher-forced one that DPO
    // computes with `decode_full`.
    let (cfg, model) = crate::checkpoint::load_model(&f.run).unwrap();
    let r = &records[1];
    let example = f.source.example(1).unwrap();
    let host = crate::batch::HostBatch::from_examples(&[&example], &cfg).unwrap();
    let batch = host.to_device(0..1, &model.device());
    let enc = model.encode(batch.bev, batch.status, batch.camera);
    let n = r.actions.len();
    let t = cfg.horizon.steps;
    let bins = tisa_core::ActionBins::default();
    let mut states = Vec::new();
    let mut actions = Vec::new();
    for seq in &r.actions {
        let mut s = tisa_core::kinematics::EgoState::initial(r.speed);
        for a in seq {
            states.extend(s.to_input());
            actions.push(a.joint() as i64);
            s = tisa_core::kinematics::step(&s, bins.action(*a), cfg.horizon.dt);
        }
    }
    let device = model.device();
    let index = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64; n], [n]), &device);
    let memory: Vec<_> = enc
        .memory
        .iter()
        .map(|(k, v)| (k.clone().select(0, index.clone()), v.clone().select(0, index.clone())))
        .collect();
    let logits = model.decode_full(
        enc.ego_token.select(0, index),
        Tensor::<3>::from_data(TensorData::new(states, [n, t, 4]), &device),
        &memory,
    );
    let lp = sequence_log_probs(
        logits,
        Tensor::<2, Int>::from_data(TensorData::new(actions, [n, t]), &device),
    )
    .into_data()
    .try_to_vec::<f32>()
    .unwrap();
    for (got, s) in lp.iter().zip(&r.scores) {
        assert!((*got as f64 - s.log_prob).abs() < 1e-3, "{got} vs {}", s.log_prob);
    }
    let summary = PrefsSummary::of(&records, &SelectConfig::default());
    assert_eq!(summary.scenes, 3);
    assert!(summary.best_of_n_pdms >= summary.candidate_pdms);

    // With the greedy plan: it comes first, then the same sampled candidates.
    let with_greedy = f.root.join("prefs-greedy");
    let o = PrefsOptions {
        include_greedy: true,
        ..opts(8, 3)
    };
    generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &with_greedy, &o).unwrap();
    let (_, greedy_records) = read_prefs(&with_greedy).unwrap();
    let example = f.source.example(0).unwrap();
    let host = crate::batch::HostBatch::from_examples(&[&example], &cfg).unwrap();
    let input = crate::infer::encoder_input(&host).unwrap();
    let greedy = crate::infer::plan_greedy(&model, &input, &[example.status.speed()]).unwrap();
    assert_eq!(greedy_records[0].actions.len(), 9);
    assert_eq!(greedy_records[0].actions[0], greedy[0].action_indices);
    assert_eq!(greedy_records[0].actions[1..], records[0].actions[..]);
}
