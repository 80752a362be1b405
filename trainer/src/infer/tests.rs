use super::*;
use crate::config::Preset;
use burn::tensor::Distribution;
use tisa_core::actions::JOINT_ACTIONS;
use tisa_core::kinematics::{step, EgoState};
use tisa_core::sampling::{log_prob, Sampling};

fn setup() -> (TisaPlanner, EncoderInput) {
    let cfg = Preset::builtin("tiny").unwrap().model;
    let device = inference_device();
    let model = TisaPlanner::new(&cfg, &device, 9).unwrap();
    let bev = Tensor::<4>::random([1, 2, 64, 64], Distribution::Uniform(0.0, 1.0), &device);
    let input = EncoderInput {
        lidar_bev: to_host(bev).unwrap(),
        camera: None,
        status: HostTensor::new(vec![1, 8], vec![0.0, 1.0, 0.0, 0.0, 6.0, 0.0, 0.5, 0.0]).unwrap(),
    };
    (model, input)
}

#[test]
fn greedy_plans_are_the_argmax_of_decode_full_on_their_own_states() {
    let (model, input) = setup();
    let plan = plan_greedy(&model, &input, &[6.0]).unwrap().remove(0);
    assert_eq!(plan.action_indices.len(), 8);
    // The decoder inputs the plan produced: state_0 and the states after actions 0..T-2.
    let mut inputs = vec![plan.initial.to_input()];
    inputs.extend(plan.states[..7].iter().map(|s| s.to_input()));
    let states = HostTensor::new(vec![1, 8, 4], inputs.into_iter().flatten().collect()).unwrap();
    let rt = BurnRuntime::new(&model);
    let logits = rt.decode_full(&rt.encode(&input).unwrap(), &states).unwrap();
    let mut lp = 0.0;
    for k in 0..8 {
        let row = &logits.data[k * JOINT_ACTIONS..(k + 1) * JOINT_ACTIONS];
        assert_eq!(
            tisa_core::sampling::argmax(row),
            plan.action_indices[k].joint(),
            "step {k}"
        );
        lp += log_prob(row, plan.action_indices[k].joint());
    }
    assert!((lp - plan.log_prob).abs() < 1e-3, "{lp} vs {}", plan.log_prob);
    // The states follow the kinematic model from the initial speed.
    let mut s = EgoState::initial(6.0);
    for (k, c) in plan.actions.iter().enumerate() {
        s = step(&s, *c, 0.5);
        assert_eq!(s, plan.states[k]);
    }
}

#[test]
fn samples_reproduce_by_seed_and_top_1_is_greedy() {
    let (model, input) = setup();
    let spec = PlanSpec {
        initial_speed: 6.0,
        samples: 4,
        sampling: Sampling::Sample {
            temperature: 1.0,
            top_k: 50,
        },
        seed: 17,
    };
    let a = plan_samples(&model, &input, &spec).unwrap();
    let b = plan_samples(&model, &input, &spec).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.len(), 4);
    assert!(
        a.iter().any(|p| p.action_indices != a[0].action_indices),
        "4 samples at T = 1 should not all agree"
    );
    let greedy = plan_greedy(&model, &input, &[6.0]).unwrap();
    let top1 = PlanSpec {
        samples: 2,
        sampling: Sampling::Sample {
            temperature: 1.0,
            top_k: 1,
        },
        seed: 3,
        ..spec
    };
    let top1 = plan_samples(&model, &input, &top1).unwrap();
    assert_eq!(top1[0].action_indices, greedy[0].action_indices);
    assert_eq!(top1[1].action_indices, greedy[0].action_indices);
}

#[test]
fn a_scenes_samples_decode_as_the_scene_repeated() {
    // The broadcast view of one scene's encoding and a gather of its rows give the same logits.
    let (model, input) = setup();
    let rt = BurnRuntime::new(&model);
    let encoded = rt.encode(&input).unwrap();
    let states = [[0.0, 0.0, 6.0, 0.0]; 3];
    let mut broadcast = rt.decoder(&encoded, &[0, 0, 0]).unwrap();
    let a = broadcast.step(&states).unwrap().to_vec();
    let repeated = encoded.select_rows(&[0, 0, 0]).unwrap();
    let mut copied = rt.decoder(&repeated, &[0, 1, 2]).unwrap();
    assert_eq!(copied.step(&states).unwrap(), &a[..]);
    assert_eq!(broadcast.past_len(), 1);
    assert!(rt.decoder(&encoded, &[1]).is_err());
}
