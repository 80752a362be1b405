use super::*;
use crate::config::Preset;
use burn::tensor::{Distribution, Tensor};

fn setup(name: &str) -> (PathBuf, Preset, TisaPlanner) {
    let dir = std::env::temp_dir().join(format!("tisa-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let p = Preset::builtin("tiny").unwrap();
    let model = TisaPlanner::new(&p.model, &Device::flex(), 5).unwrap();
    let run = RunConfig::new(p.model.clone(), p.train.clone(), "synthetic".into());
    write_run_config(&dir, &run).unwrap();
    let state = TrainState {
        step: 3,
        schedule: CosineSchedule::new(1e-3, 1e-6, 10, 0.0, 1.0, 0.0),
        data: DataPosition { epoch: 1, cursor: 2 },
        seed: 0,
        config_hash: run.config_hash.clone(),
        examples_seen: 0,
        filtered_skipped: 0,
        elapsed_s: 0.0,
        files: Default::default(),
    };
    let optimizer = burn::optim::AdamWConfig::new().init();
    save_checkpoint(&dir, &model, &optimizer, &state, 2).unwrap();
    (dir, p, model)
}

#[test]
fn round_trip_gives_the_same_logits() {
    let (dir, p, model) = setup("rt");
    let (cfg, loaded) = load_model(&dir).unwrap();
    assert_eq!(cfg, p.model);
    let device = Device::flex();
    let bev = Tensor::<4>::random([1, 2, 64, 64], Distribution::Uniform(0.0, 1.0), &device);
    let status = Tensor::<2>::random([1, 8], Distribution::Default, &device);
    let states = Tensor::<3>::random([1, 8, 4], Distribution::Default, &device);
    let run = |m: &TisaPlanner| {
        let enc = m.encode(bev.clone(), status.clone(), None);
        m.decode_full(enc.ego_token, states.clone(), &enc.memory).into_data()
    };
    assert_eq!(run(&model), run(&loaded));
    let ckpt = latest_checkpoint(&dir).unwrap().unwrap();
    assert!(ckpt.ends_with("step-00000003"));
    assert_eq!(read_state(&ckpt).unwrap().data, DataPosition { epoch: 1, cursor: 2 });
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_corrupt_file_is_refused() {
    let (dir, _, _) = setup("corrupt");
    let file = latest_checkpoint(&dir).unwrap().unwrap().join(MODEL_FILE);
    let mut bytes = std::fs::read(&file).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&file, bytes).unwrap();
    let err = load_model(&dir).err().unwrap();
    assert!(matches!(err, CheckpointError::Corrupt { .. }), "{err}");
    assert!(err.to_string().contains("model.bpk"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_config_mismatch_says_what_differs() {
    let (dir, p, _) = setup("mismatch");
    let mut other = p.model.clone();
    other.d_model = 64;
    other.tisa = false;
    let diff = config_diff(&p.model, &other);
    assert_eq!(
        diff,
        vec!["d_model: 32 ≠ 64".to_string(), "tisa: true ≠ false".to_string()]
    );
    let ckpt = latest_checkpoint(&dir).unwrap().unwrap();
    let err = load_weights(&ckpt, &other, &Device::flex()).err().unwrap();
    assert!(matches!(err, CheckpointError::ConfigMismatch { .. }), "{err}");
    // A hand-edited config.json is caught by its hash.
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("\"d_model\": 32", "\"d_model\": 64");
    std::fs::write(&path, text).unwrap();
    let err = load_model(&dir).err().unwrap().to_string();
    assert!(err.contains("config_hash"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
