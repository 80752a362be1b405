use super::batches::ShareHost;
use super::gradients::share_forward;
use super::gradients::to_vec;
use super::pairs::{PreferenceItem, Sequence};
use super::*;
use crate::checkpoint::load_model;
use crate::prefs::store::DataInfo;
use crate::prefs::{generate_prefs, PrefsOptions};
use crate::test_scenes::{tiny_run_on_scenes, weights, TinyScenes};
use crate::train::train;

/// The fixture run and 16 candidates for each of its 12 scenes.
fn fixture(tag: &str) -> (TinyScenes, std::path::PathBuf) {
    fixture_with(
        tag,
        &PrefsOptions {
            samples: 16,
            seed: 1,
            ..Default::default()
        },
    )
}

/// The fixture run and its preferences sampled with `opts`.
fn fixture_with(tag: &str, opts: &PrefsOptions) -> (TinyScenes, std::path::PathBuf) {
    let f = tiny_run_on_scenes(tag);
    let prefs = f.root.join("prefs");
    let data = DataInfo {
        dir: f.data.display().to_string(),
        split: "train".into(),
        scenes: f.source.len(),
    };
    generate_prefs(&f.run, f.source.as_ref(), data, &prefs, opts).unwrap();
    (f, prefs)
}

fn config(pairing: Pairing, steps: usize) -> DpoConfig {
    DpoConfig {
        pairing,
        steps,
        batch_scenes: 4,
        checkpoint_every: 2,
        log_every: 1,
        val_every: 2,
        val_scenes: 4,
        lr: 1e-3,
        ..Default::default()
    }
}

/// The mean margin of every preference scene under the latest weights of `run`.
fn mean_margin(run: &Path, prefs: &Path, source: &dyn ExampleSource, pairing: &Pairing) -> (f64, f64) {
    let (cfg, model) = load_model(run).unwrap();
    let (_, records) = read_prefs(prefs).unwrap();
    let (items, _) = preference_items(&records, pairing, None, cfg.horizon.dt);
    let refs: Vec<&PreferenceItem> = items.iter().collect();
    let share = ShareHost::build(&refs, source, &cfg).unwrap();
    let (l, _) = share_forward(&model, &share, 0.1, 0.0, refs.len() as f64, &model.device());
    let margins = to_vec(l.margins);
    let loss: f32 = l.loss.into_scalar();
    (
        margins.iter().map(|m| *m as f64).sum::<f64>() / margins.len() as f64,
        loss as f64,
    )
}

#[test]
fn dpo_starts_at_ln2_prefers_the_winners_freezes_the_backbone_and_resumes_exactly() {
    let (f, prefs) = fixture("dpo");
    let multi = Pairing::MultiObjective {
        winners: 5,
        ep_fail: 0.5,
        expert_wins: false,
    };
    // At the reference weights the loss is ln 2: the stored rollout log-probs are the policy's.
    let (margin0, loss0) = mean_margin(&f.run, &prefs, f.source.as_ref(), &multi);
    assert!(margin0.abs() < 1e-3, "margin at the reference {margin0}");
    assert!(
        (loss0 - std::f64::consts::LN_2).abs() < 1e-4,
        "loss at the reference {loss0}"
    );

    let val: Arc<dyn ExampleSource> = f.source.clone();
    let watch = Arc::new(crate::watch::Recorded::default());
    let opts = DpoOptions {
        val: Some(("test scenes".into(), val)),
        watch: crate::watch::Watcher(watch.clone()),
        ..Default::default()
    };
    let a = f.root.join("dpo-a");
    let report = train_dpo(&a, &f.run, &prefs, f.source.clone(), &config(multi, 6), &opts).unwrap();
    assert_eq!(report.steps_done, 6);
    assert!(report.pairing.used > 0, "{:?}", report.pairing);
    let records = read_dpo_metrics(&a).unwrap();
    assert_eq!(records[0].step, 0);
    assert!(records[0].val.is_some() && records[0].loss.is_none());
    assert_eq!(
        records.iter().filter(|r| r.val.is_some()).count(),
        4,
        "steps 0, 2, 4, 6"
    );
    let checkpoints = watch.checkpoints.lock().unwrap().clone();
    assert!(
        !checkpoints.is_empty()
            && checkpoints
                .iter()
                .all(|c| *c == (a.clone(), crate::watch::RunKind::Dpo)),
        "{checkpoints:?}"
    );

    // Trained on these preferences, the policy now prefers the winners.
    let (margin, loss) = mean_margin(&a, &prefs, f.source.as_ref(), &multi);
    assert!(
        margin > 0.05 && loss < loss0,
        "margin {margin0} → {margin}, loss {loss0} → {loss}"
    );

    // The backbone is the imitation run's, bit for bit; the decoder moved.
    let base = weights(&f.run);
    let tuned = weights(&a);
    for ((name, w0), (name1, w1)) in base.iter().zip(&tuned) {
        assert_eq!(name, name1);
        if name.starts_with("bev_backbone") {
            assert_eq!(w0, w1, "{name} changed under freeze_backbone");
        }
    }
    assert!(base
        .iter()
        .zip(&tuned)
        .any(|((n, w0), (_, w1))| n.starts_with("decoder") && w0 != w1));

    // Killed after 3 steps and resumed: the same weights as uninterrupted.
    let b = f.root.join("dpo-b");
    let cfg = config(multi, 6);
    let stopped = DpoOptions {
        stop_after: Some(3),
        ..opts.clone()
    };
    train_dpo(&b, &f.run, &prefs, f.source.clone(), &cfg, &stopped).unwrap();
    let resumed = train_dpo(&b, &f.run, &prefs, f.source.clone(), &cfg, &opts).unwrap();
    assert_eq!(resumed.resumed_from, Some(2), "the last checkpoint before the kill");
    assert_eq!(weights(&a), weights(&b));
    let steps: Vec<usize> = read_dpo_metrics(&b).unwrap().iter().map(|r| r.step).collect();
    assert_eq!(steps, vec![0, 1, 2, 3, 4, 5, 6], "no step logged twice");

    // Another config for the same run directory is refused, naming the file.
    let err = train_dpo(&b, &f.run, &prefs, f.source.clone(), &config(Pairing::Naive, 6), &opts).unwrap_err();
    assert!(err.to_string().contains(DPO_FILE), "{err}");
    let _ = std::fs::remove_dir_all(&f.root);
}

#[test]
fn naive_pairs_one_per_scene_and_foreign_preferences_are_refused() {
    let (f, prefs) = fixture("dpo-naive");
    let (_, records) = read_prefs(&prefs).unwrap();
    let (items, stats) = preference_items(&records, &Pairing::Naive, None, 0.5);
    assert_eq!(stats.used, items.len());
    for item in &items {
        assert_eq!(item.sequences.len(), 2);
        assert_eq!(item.sequences[0].weight, 1.0);
        assert_eq!(item.sequences[1].weight, -1.0);
    }
    let run = f.root.join("naive");
    let report = train_dpo(
        &run,
        &f.run,
        &prefs,
        f.source.clone(),
        &config(Pairing::Naive, 2),
        &DpoOptions::default(),
    )
    .unwrap();
    assert_eq!(report.steps_done, 2);
    // The imitation run trained further is no longer the reference of these preferences.
    let mut p = f.preset.clone();
    p.train.steps = 8;
    let other = f.root.join("other");
    train(&other, &p, "test scenes", f.source.clone(), &Default::default()).unwrap();
    let err = train_dpo(
        &f.root.join("refused"),
        &other,
        &prefs,
        f.source.clone(),
        &config(Pairing::Naive, 2),
        &DpoOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("reference policy"), "{err}");
    // An expert-anchored pairing needs preferences that store the expert's plan.
    let anchored = Pairing::MultiObjective {
        winners: 5,
        ep_fail: 0.5,
        expert_wins: true,
    };
    let err = train_dpo(
        &f.root.join("no-expert"),
        &f.run,
        &prefs,
        f.source.clone(),
        &config(anchored, 2),
        &DpoOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("--include-expert"), "{err}");
    let _ = std::fs::remove_dir_all(&f.root);
}

#[test]
fn an_expert_anchored_pairing_makes_the_stored_expert_a_winner_of_every_scene_it_scores_in() {
    let opts = PrefsOptions {
        samples: 16,
        include_greedy: true,
        include_expert: true,
        ..Default::default()
    };
    let (f, prefs) = fixture_with("dpo-expert-pairs", &opts);
    let (_, records) = read_prefs(&prefs).unwrap();
    let anchored = Pairing::MultiObjective {
        winners: 5,
        ep_fail: 0.5,
        expert_wins: true,
    };
    let (items, stats) = preference_items(&records, &anchored, Some(1), 0.5);
    assert!(stats.used > 0);
    for item in &items {
        let r = records.iter().find(|r| r.scene == item.scene).unwrap();
        let expert: Vec<i64> = r.actions[1].iter().map(|a| a.joint() as i64).collect();
        let winners: Vec<&Sequence> = item.sequences.iter().filter(|s| s.winner).collect();
        if r.scores[1].pdms > 0.0 {
            assert_eq!(winners[0].actions, expert, "scene {}", item.scene);
            assert_eq!(winners[0].reference_log_prob, r.scores[1].log_prob);
        }
        assert!(winners.len() <= 5);
    }
    let _ = std::fs::remove_dir_all(&f.root);
}

#[test]
fn the_shipped_dpo_config_parses_and_is_the_papers() {
    let cfg: DpoConfig = serde_json::from_str(include_str!("../../presets/dpo.json")).unwrap();
    cfg.validate().unwrap();
    assert_eq!(cfg.lr, 6e-5, "paper §IV-B");
    assert_eq!(cfg.lr_floor, 1e-6);
    assert_eq!(cfg.weight_decay, 1e-2);
    assert_eq!(
        cfg.pairing,
        Pairing::MultiObjective {
            winners: 5,
            ep_fail: 0.5,
            expert_wins: false,
        }
    );
    // The shipped model's config is the paper's plus the winners' NLL, nothing else.
    let nll: DpoConfig = serde_json::from_str(include_str!("../../presets/dpo-nll.json")).unwrap();
    nll.validate().unwrap();
    assert_eq!(
        nll,
        DpoConfig {
            winner_nll_weight: 1.0,
            ..cfg.clone()
        }
    );
    // The expert-anchored variant is the same config with the expert always a winner.
    let anchored: DpoConfig = serde_json::from_str(include_str!("../../presets/dpo-nll-expert.json")).unwrap();
    assert!(anchored.pairing.needs_expert() && !nll.pairing.needs_expert());
    assert_eq!(
        anchored,
        DpoConfig {
            pairing: Pairing::MultiObjective {
                winners: 5,
                ep_fail: 0.5,
                expert_wins: true,
            },
            ..nll.clone()
        }
    );
    let bad = DpoConfig {
        beta: 0.0,
        ..cfg.clone()
    };
    assert!(bad.validate().unwrap_err().contains("beta"));
}
