use super::store::{read_prefs, DataInfo, CANDIDATES_FILE};
use super::*;
use crate::likelihood::scene_log_probs;
use crate::test_scenes::{tiny_run_on_scenes, TinyScenes};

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
    let lp = scene_log_probs(&model, &host, r.speed, &r.actions).unwrap();
    for (got, s) in lp.iter().zip(&r.scores) {
        assert!((got - s.log_prob).abs() < 1e-3, "{got} vs {}", s.log_prob);
    }
    let summary = PrefsSummary::of(&records, &SelectConfig::default(), None);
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

#[test]
fn the_expert_is_stored_after_the_greedy_plan_with_its_labels_score_and_teacher_forced_log_prob() {
    let f = tiny_run_on_scenes("prefs-expert");
    let plain = f.root.join("prefs-plain");
    generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &plain, &opts(4, 2)).unwrap();
    let with_expert = f.root.join("prefs-expert");
    let o = PrefsOptions {
        include_greedy: true,
        include_expert: true,
        ..opts(4, 2)
    };
    generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &with_expert, &o).unwrap();
    let (meta, records) = read_prefs(&with_expert).unwrap();
    assert!(meta.sampling.include_expert && meta.sampling.include_greedy);
    let (_, plain_records) = read_prefs(&plain).unwrap();
    let (cfg, model) = crate::checkpoint::load_model(&f.run).unwrap();
    let scorer = tisa_scenes::PdmScorer::default();
    for (r, p) in records.iter().zip(&plain_records) {
        assert_eq!(r.actions.len(), 6);
        // Greedy, expert, then the same samples as without them.
        assert_eq!(r.actions[2..], p.actions[..]);
        let example = f.source.example(r.scene).unwrap();
        assert_eq!(r.actions[1], example.labels.actions);
        let host = crate::batch::HostBatch::from_examples(&[&example], &cfg).unwrap();
        let lp = scene_log_probs(&model, &host, r.speed, &r.actions[1..2]).unwrap()[0];
        assert!(lp < 0.0 && (lp - r.scores[1].log_prob).abs() < 1e-9);
        // Its score is the scorer's on the reconstruction of its labels.
        let scene = f.source.scene(r.scene).unwrap().unwrap();
        let bins = tisa_core::ActionBins::default();
        let initial = tisa_core::EgoState::initial(r.speed);
        let actions: Vec<_> = r.actions[1].iter().map(|a| bins.action(*a)).collect();
        let states = tisa_core::rollout(&initial, &actions, cfg.horizon.dt);
        let trajectory = tisa_core::Trajectory::from_states(&initial, &states, cfg.horizon.dt, actions);
        let expected = scorer.prepare(&scene).unwrap().score(&trajectory).unwrap();
        assert_eq!(r.scores[1].pdms, expected.pdms as f32);
    }
    // The same directory with the expert left out is refused rather than mixed.
    let err = generate_prefs(&f.run, f.source.as_ref(), data_info(&f), &with_expert, &opts(4, 2)).unwrap_err();
    assert!(err.to_string().contains("made differently"), "{err}");
}

#[test]
fn the_summary_counts_the_scenes_where_the_expert_wins_by_pdms_alone() {
    let c = |nc: f32, ttc: f32, pdms: f32| super::select::CandidateScore {
        nc,
        dac: 1.0,
        ttc,
        comfort: 1.0,
        ep: 1.0,
        pdms,
        log_prob: -5.0,
    };
    let scene = |scene, scores| SceneCandidates {
        scene,
        seed: 0,
        speed: 5.0,
        actions: vec![vec![]; 4],
        scores,
    };
    // The expert at index 1: outranked by two candidates in scene 0, the best of scene 1.
    let records = [
        scene(
            0,
            vec![
                c(1.0, 1.0, 0.95),
                c(1.0, 1.0, 0.90),
                c(1.0, 1.0, 0.92),
                c(0.0, 0.0, 0.0),
            ],
        ),
        scene(
            1,
            vec![
                c(1.0, 1.0, 0.95),
                c(1.0, 1.0, 0.99),
                c(1.0, 0.0, 0.30),
                c(0.0, 0.0, 0.0),
            ],
        ),
    ];
    let cfg = SelectConfig {
        winners: 2,
        // The anchor puts the expert into every pool; the share is counted without it.
        anchor: Some(1),
        ..SelectConfig::default()
    };
    let e = PrefsSummary::of(&records, &cfg, Some(1)).expert.unwrap();
    assert_eq!((e.winner_scenes, e.best_scenes), (1, 1));
    assert!((e.pdms - 0.945).abs() < 1e-6, "{}", e.pdms);
    assert!(PrefsSummary::of(&records, &cfg, Some(1))
        .table()
        .contains("| 1 / 1 of 2 |"));
    assert!(PrefsSummary::of(&records, &cfg, None).expert.is_none());
}
