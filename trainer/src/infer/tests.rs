use super::*;
use crate::config::Preset;
use burn::tensor::Distribution;

fn setup() -> (TisaPlanner, Tensor<4>, Tensor<2>) {
    let cfg = Preset::builtin("tiny").unwrap().model;
    let device = inference_device();
    let model = TisaPlanner::new(&cfg, &device, 9).unwrap();
    let bev = Tensor::<4>::random([1, 2, 64, 64], Distribution::Uniform(0.0, 1.0), &device);
    let status = Tensor::<2>::from_floats([[0.0, 1.0, 0.0, 0.0, 6.0, 0.0, 0.5, 0.0]], &device);
    (model, bev, status)
}

#[test]
fn greedy_plans_are_the_argmax_of_decode_full_on_their_own_states() {
    let (model, bev, status) = setup();
    let plans = plan_greedy(
        &model,
        SceneInputs {
            bev: bev.clone(),
            status: status.clone(),
            camera: None,
        },
        &[6.0],
    )
    .unwrap();
    let plan = &plans[0];
    assert_eq!(plan.actions.len(), 8);
    // The decoder inputs the plan produced: state_0 and the states after actions 0..T-2.
    let mut inputs = vec![plan.initial.to_input()];
    inputs.extend(plan.states[..7].iter().map(|s| s.to_input()));
    let flat: Vec<f32> = inputs.into_iter().flatten().collect();
    let states = Tensor::<3>::from_data(TensorData::new(flat, [1, 8, 4]), &inference_device());
    let enc = model.encode(bev, status, None);
    let logits = model.decode_full(enc.ego_token, states, &enc.memory);
    let rows = logits
        .reshape([8, JOINT_ACTIONS])
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let mut lp = 0.0;
    for k in 0..8 {
        let row = &rows[k * JOINT_ACTIONS..(k + 1) * JOINT_ACTIONS];
        assert_eq!(tisa_core::sampling::argmax(row), plan.actions[k].joint(), "step {k}");
        lp += log_prob(row, plan.actions[k].joint());
    }
    assert!((lp - plan.log_prob).abs() < 1e-3, "{lp} vs {}", plan.log_prob);
    // The states follow the kinematic model from the initial speed.
    let mut s = EgoState::initial(6.0);
    for (k, c) in plan.controls.iter().enumerate() {
        s = step(&s, *c, 0.5);
        assert_eq!(s, plan.states[k]);
    }
}

#[test]
fn samples_reproduce_by_seed_and_top_1_is_greedy() {
    let (model, bev, status) = setup();
    let mode = Sampling::Sample {
        temperature: 1.0,
        top_k: 50,
    };
    let inputs = SceneInputs {
        bev: bev.clone(),
        status: status.clone(),
        camera: None,
    };
    let req = SampleRequest {
        sampling: mode,
        samples: 4,
        seed: 17,
    };
    let a = plan_samples(&model, inputs.clone(), 6.0, req).unwrap();
    let b = plan_samples(&model, inputs.clone(), 6.0, req).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.len(), 4);
    assert!(
        a.iter().any(|p| p.actions != a[0].actions),
        "4 samples at T = 1 should not all agree"
    );
    let greedy = plan_greedy(
        &model,
        SceneInputs {
            bev: bev.clone(),
            status: status.clone(),
            camera: None,
        },
        &[6.0],
    )
    .unwrap();
    let top1 = SampleRequest {
        sampling: Sampling::Sample {
            temperature: 1.0,
            top_k: 1,
        },
        samples: 2,
        seed: 3,
    };
    let top1 = plan_samples(&model, inputs, 6.0, top1).unwrap();
    assert_eq!(top1[0].actions, greedy[0].actions);
    assert_eq!(top1[1].actions, greedy[0].actions);
}
