use super::*;
use crate::config::Preset;
use crate::model::attention::{attend, merge_heads, split_heads};
use crate::test_scenes::model_values;
use burn::store::ModuleSnapshot;
use burn::tensor::{Distribution, Tolerance};

fn tiny() -> ModelConfig {
    Preset::builtin("tiny").unwrap().model
}

fn inputs(cfg: &ModelConfig, b: usize, device: &Device) -> (Tensor<4>, Tensor<2>, Tensor<3>) {
    let c = cfg.bev.channels();
    let bev = Tensor::<4>::random(
        [b, c, cfg.bev.size, cfg.bev.size],
        Distribution::Uniform(0.0, 1.0),
        device,
    );
    let status = Tensor::<2>::random([b, 8], Distribution::Uniform(-2.0, 8.0), device);
    let states = Tensor::<3>::random([b, cfg.horizon.steps, 4], Distribution::Uniform(-3.0, 20.0), device);
    (bev, status, states)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn shapes() {
    let cfg = tiny();
    let device = Device::flex();
    let model = TisaPlanner::new(&cfg, &device, 1).unwrap();
    let (b, t, d, h) = (3, cfg.horizon.steps, cfg.d_model, cfg.n_heads);
    let (bev, status, states) = inputs(&cfg, b, &device);
    let (enc, features) = model.encode_with_features(bev, status, None);
    assert_eq!(enc.ego_token.dims(), [b, d]);
    assert_eq!(enc.env.dims(), [b, cfg.env_tokens(), d]);
    assert_eq!(enc.memory.len(), cfg.decoder_layers);
    for (k, v) in &enc.memory {
        assert_eq!(k.dims(), [b, h, cfg.env_tokens(), d / h]);
        assert_eq!(v.dims(), [b, h, cfg.env_tokens(), d / h]);
    }
    assert_eq!(
        model.segmentation(features).map(|s| s.dims()),
        Some([b, cfg.seg_classes, 8, 8])
    );
    let logits = model.decode_full(enc.ego_token.clone(), states.clone(), &enc.memory);
    assert_eq!(logits.dims(), [b, t, JOINT_ACTIONS]);
    let state0 = states.slice([0..b, 0..1, 0..4]).reshape([b, 4]);
    let (step, cache) = model.step(enc.ego_token, &enc.memory, state0, &KvCache::new());
    assert_eq!(step.dims(), [b, JOINT_ACTIONS]);
    assert_eq!(cache.layers.len(), cfg.decoder_layers);
    assert_eq!(cache.len(), 1);
    assert_eq!(cache.layers[0].0.dims(), [b, h, 1, d / h]);
}

#[test]
fn the_causal_mask_hides_later_steps_bit_for_bit() {
    let cfg = tiny();
    let device = Device::flex();
    let model = TisaPlanner::new(&cfg, &device, 2).unwrap();
    let (b, t) = (2, cfg.horizon.steps);
    let (bev, status, states) = inputs(&cfg, b, &device);
    let enc = model.encode(bev, status, None);
    let base = model.decode_full(enc.ego_token.clone(), states.clone(), &enc.memory);
    for k in 0..t - 1 {
        // Change every step after k.
        let noise = Tensor::<3>::random([b, t - k - 1, 4], Distribution::Uniform(1.0, 5.0), &device);
        let changed = states.clone().slice_assign(
            [0..b, k + 1..t, 0..4],
            states.clone().slice([0..b, k + 1..t, 0..4]) + noise,
        );
        let other = model.decode_full(enc.ego_token.clone(), changed, &enc.memory);
        let a = to_vec(base.clone().slice([0..b, 0..k + 1, 0..JOINT_ACTIONS]));
        let c = to_vec(other.clone().slice([0..b, 0..k + 1, 0..JOINT_ACTIONS]));
        assert!(
            a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()),
            "steps ≤ {k} changed"
        );
        let later_a = to_vec(base.clone().slice([0..b, k + 1..k + 2, 0..JOINT_ACTIONS]));
        let later_c = to_vec(other.slice([0..b, k + 1..k + 2, 0..JOINT_ACTIONS]));
        assert_ne!(later_a, later_c, "step {} must see its own input", k + 1);
    }
}

#[test]
fn stepping_with_the_cache_equals_decode_full() {
    for cross in [true, false] {
        let mut cfg = tiny();
        cfg.cross_attention = cross;
        let device = Device::flex();
        let model = TisaPlanner::new(&cfg, &device, 3).unwrap();
        let (b, t) = (2, cfg.horizon.steps);
        let (bev, status, states) = inputs(&cfg, b, &device);
        let enc = model.encode(bev, status, None);
        assert_eq!(enc.memory.len(), if cross { cfg.decoder_layers } else { 0 });
        let full = model.decode_full(enc.ego_token.clone(), states.clone(), &enc.memory);
        let mut cache = KvCache::new();
        for k in 0..t {
            let state = states.clone().slice([0..b, k..k + 1, 0..4]).reshape([b, 4]);
            let (logits, present) = model.step(enc.ego_token.clone(), &enc.memory, state, &cache);
            assert_eq!(present.len(), k + 1);
            cache = present;
            let expected = full
                .clone()
                .slice([0..b, k..k + 1, 0..JOINT_ACTIONS])
                .reshape([b, JOINT_ACTIONS]);
            logits
                .into_data()
                .assert_approx_eq::<f32>(&expected.into_data(), Tolerance::absolute(1e-5));
        }
    }
}

#[test]
fn tisa_off_is_exactly_the_prospective_token() {
    let mut cfg = tiny();
    cfg.tisa = false;
    let device = Device::flex();
    let model = TisaPlanner::new(&cfg, &device, 4).unwrap();
    assert!(model.tisa.is_none());
    let (b, t, d) = (2, cfg.horizon.steps, cfg.d_model);
    let (bev, status, states) = inputs(&cfg, b, &device);
    let enc = model.encode(bev, status, None);
    let aligned = model.aligned_tokens(enc.ego_token.clone(), states.clone());
    // p_k = Ego_t + S_{t+k}, computed here without the model's helper.
    let scale = Tensor::<3>::from_data(TensorData::new(cfg.state_scale.to_vec(), [1, 1, 4]), &device);
    let s = model.state_embed.forward(states.clone().div(scale));
    let p = enc.ego_token.clone().reshape([b, 1, d]).expand([b, t, d]) + s;
    assert_eq!(to_vec(aligned), to_vec(p.clone()));
    // With TISA on (same weights elsewhere) the tokens are the slot attention's output instead.
    cfg.tisa = true;
    let with = TisaPlanner::new(&cfg, &device, 4).unwrap();
    let aligned_on = with.aligned_tokens(enc.ego_token, states);
    let direct = with.tisa.as_ref().unwrap().forward(p.clone());
    assert_eq!(to_vec(aligned_on), to_vec(direct.clone()));
    // The residual reading adds the prospective token back; the literal one does not.
    let tisa = with.tisa.as_ref().unwrap();
    assert!(tisa.residual, "the tiny preset uses the residual TISA");
    let q = split_heads(tisa.query.forward(tisa.norm.forward(p.clone())), tisa.n_heads);
    let slots = |t: Tensor<2>| {
        let [m, d] = t.dims();
        split_heads(t.reshape([1, m, d]), tisa.n_heads).expand([b as i64, -1, -1, -1])
    };
    let attended = tisa.out.forward(merge_heads(attend(
        q,
        slots(tisa.keys.val()),
        slots(tisa.values.val()),
        None,
    )));
    assert_eq!(to_vec(direct), to_vec(p.clone() + attended.clone()));
    cfg.tisa_residual = false;
    let literal = TisaPlanner::new(&cfg, &device, 4).unwrap();
    assert_eq!(to_vec(literal.tisa.as_ref().unwrap().forward(p)), to_vec(attended));
}

#[test]
fn same_seed_same_weights_and_the_contract_paths() {
    let cfg = tiny();
    let device = Device::flex();
    let a = TisaPlanner::new(&cfg, &device, 7).unwrap();
    let b = TisaPlanner::new(&cfg, &device, 7).unwrap();
    let c = TisaPlanner::new(&cfg, &device, 8).unwrap();
    let flat = |m: &TisaPlanner| to_vec(m.head.weight.val());
    assert_eq!(flat(&a), flat(&b));
    assert_ne!(flat(&a), flat(&c));
    let names: Vec<String> = a
        .collect(None, None, false)
        .into_iter()
        .map(|t| t.name.clone())
        .collect();
    for expected in [
        "bev_backbone.stem.conv.weight",
        "bev_backbone.stem.bn.gamma",
        "bev_backbone.stem.bn.running_var",
        "bev_backbone.stages.0.0.conv1.conv.weight",
        "bev_backbone.stages.1.0.downsample.conv.weight",
        "bev_proj.weight",
        "bev_proj.bias",
        "bev_pos",
        "cmd_embed.weight",
        "ego_status_embed.bias",
        "ego_query",
        "ego_attn.norm_q.gamma",
        "ego_attn.attn.query.weight",
        "ego_attn.ffn.fc1.weight",
        "state_embed.fc2.weight",
        "tisa.norm.beta",
        "tisa.query.weight",
        "tisa.out.bias",
        "tisa.keys",
        "tisa.values",
        "decoder.0.norm_self.gamma",
        "decoder.1.self_attn.value.weight",
        "decoder.1.cross_attn.key.bias",
        "decoder.0.norm_cross.gamma",
        "decoder.1.ffn.fc2.bias",
        "final_norm.gamma",
        "head.weight",
        "seg_head.weight",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "missing parameter path {expected}; have {names:?}"
        );
    }
    assert!(!names.iter().any(|n| n.starts_with("camera")));
}

#[test]
fn a_camera_appends_its_tokens_and_bad_configs_are_refused() {
    let mut cfg = tiny();
    cfg.camera = Some(tisa_core::CameraConfig {
        width: 64,
        height: 16,
        backbone: cfg.backbone.clone(),
    });
    let device = Device::flex();
    let model = TisaPlanner::new(&cfg, &device, 5).unwrap();
    let (bev, status, _) = inputs(&cfg, 2, &device);
    let cam = Tensor::<4>::random([2, 3, 16, 64], Distribution::Uniform(0.0, 1.0), &device);
    let enc = model.encode(bev, status, Some(cam));
    assert_eq!(enc.env.dims(), [2, 64 + 8 * 2, cfg.d_model]);
    cfg.detection = true;
    cfg.detection_queries = 0;
    assert!(matches!(TisaPlanner::new(&cfg, &device, 5), Err(ModelError::Config(_))));
    cfg.detection = false;
    cfg.n_heads = 3;
    assert!(matches!(TisaPlanner::new(&cfg, &device, 5), Err(ModelError::Config(_))));
}

#[test]
fn detection_off_is_the_model_without_the_head_and_on_adds_only_det_head() {
    let device = Device::flex();
    let off = tiny();
    assert!(!off.detection);
    let plain = TisaPlanner::new(&off, &device, 9).unwrap();
    assert!(plain.det_head.is_none());
    let plain_values = model_values(&plain);
    assert!(!plain_values.iter().any(|(n, _)| n.starts_with("det_head")));
    // Queries configured but the head off: still no parameter more.
    let mut queries_only = off.clone();
    queries_only.detection_queries = 30;
    let same = TisaPlanner::new(&queries_only, &device, 9).unwrap();
    assert_eq!(plain.num_params(), same.num_params());

    let mut on = off.clone();
    on.detection = true;
    on.detection_queries = 5;
    let det = TisaPlanner::new(&on, &device, 9).unwrap();
    let det_values = model_values(&det);
    // The head is drawn last: every other weight is the one of the model without it.
    let rest: Vec<_> = det_values
        .iter()
        .filter(|(n, _)| !n.starts_with("det_head."))
        .cloned()
        .collect();
    assert!(rest == plain_values, "switching detection on changed other weights");
    assert!(det_values.iter().any(|(n, _)| n == "det_head.queries"));
    assert!(det.num_params() > plain.num_params());
}

#[test]
fn the_detection_head_gives_a_box_and_class_logits_per_query() {
    let mut cfg = tiny();
    cfg.detection = true;
    cfg.detection_queries = 7;
    let device = Device::flex();
    let model = TisaPlanner::new(&cfg, &device, 4).unwrap();
    let (bev, status, _) = inputs(&cfg, 3, &device);
    let enc = model.encode(bev, status, None);
    let det = model.detections(enc.env).expect("the head is on");
    assert_eq!(det.boxes.dims(), [3, 7, detection::BOX_DIMS]);
    assert_eq!(det.logits.dims(), [3, 7, detection::OBJECT_CLASSES + 1]);
    assert!(to_vec(det.boxes).iter().all(|v| v.is_finite()));
}

#[test]
fn a_status_only_model_plans_the_same_whatever_its_sensors_show() {
    let mut cfg = tiny();
    cfg.status_only = true;
    cfg.map_segmentation = false;
    let device = Device::flex();
    let model = TisaPlanner::new(&cfg, &device, 3).unwrap();
    let (bev, status, states) = inputs(&cfg, 2, &device);
    let (enc, features) = model.encode_with_features(bev.clone(), status.clone(), None);
    assert!(features.is_none());
    assert_eq!(enc.env.dims(), [2, cfg.env_tokens(), cfg.d_model]);
    let other = model.encode(bev.ones_like(), status.clone(), None);
    let a = to_vec(model.decode_full(enc.ego_token, states.clone(), &enc.memory));
    let b = to_vec(model.decode_full(other.ego_token, states.clone(), &other.memory));
    assert_eq!(a, b, "the BEV does not reach a status-only model");
    // The status does.
    let moved = model.encode(bev, status.add_scalar(1.0), None);
    assert_ne!(a, to_vec(model.decode_full(moved.ego_token, states, &moved.memory)));
    // No sensor heads on a model without sensors.
    cfg.map_segmentation = true;
    assert!(cfg.validate().is_err());
}
