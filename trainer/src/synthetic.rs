//! A hand-built miniature world for tests, made from `tisa-core` alone: a road whose edges
//! follow the GT path (LiDAR returns on both kerbs and a few obstacles), the GT from
//! `kinematics::rollout` of a command-dependent manoeuvre, labels from `infer_labels`, the
//! drivable corridor as the segmentation target and the obstacles as detection targets.
//! Nothing here is used to report results.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tisa_core::bev::{build_bev, LidarPoint};
use tisa_core::example::{Example, ObjectBox, SEG_BACKGROUND, SEG_DRIVABLE};
use tisa_core::kinematics::{rollout, Action, EgoState};
use tisa_core::{infer_labels, ActionBins, Command, LabelConfig, ModelConfig, Pose2, StatusVector};

/// Example `index` of the synthetic set with `seed`: the same arguments give the same example.
pub fn example(cfg: &ModelConfig, seed: u64, index: u64) -> Example {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let command = match rng.random_range(0..3) {
        0 => Command::Left,
        1 => Command::Straight,
        _ => Command::Right,
    };
    let v0 = rng.random_range(2.0..10.0);
    let yaw = match command {
        Command::Left => rng.random_range(0.1..0.3),
        Command::Right => -rng.random_range(0.1..0.3),
        _ => rng.random_range(-0.02..0.02),
    };
    let accel = rng.random_range(-1.0..1.0);
    let steps = cfg.horizon.steps;
    let dt = cfg.horizon.dt;
    let initial = EgoState::initial(v0);
    let actions = vec![Action { accel, yaw_rate: yaw }; steps];
    let gt_states = rollout(&initial, &actions, dt);
    let gt_future: Vec<_> = gt_states.iter().map(|s| s.pose()).collect();
    let bins = ActionBins::default();
    let labels = infer_labels(
        &gt_future,
        v0,
        &bins,
        &LabelConfig {
            dt,
            ..LabelConfig::default()
        },
    );

    let (fine, mut points) = kerbs(&initial, yaw);
    let objects = obstacles(&mut rng, cfg, &mut points);
    let bev = build_bev(&points, &cfg.bev);
    let seg = corridor(cfg, &fine);
    let status = StatusVector {
        command,
        velocity: [v0, 0.0],
        acceleration: [accel, v0 * yaw],
    };
    Example {
        bev,
        camera: None,
        status,
        gt_future,
        labels,
        seg_target: Some(seg),
        objects,
    }
}

/// Kerbs 4 m either side of a dense rollout of the manoeuvre (8 s at 0.1 s), continued
/// backwards, and returns along its middle: the rollout and the points.
fn kerbs(initial: &EgoState, yaw: f64) -> (Vec<EgoState>, Vec<LidarPoint>) {
    let fine: Vec<EgoState> = rollout(
        &EgoState::initial(initial.v.max(4.0)),
        &vec![
            Action {
                accel: 0.0,
                yaw_rate: yaw
            };
            80
        ],
        0.1,
    );
    let mut points = Vec::new();
    let back = (0..40).map(|i| EgoState {
        x: -(i as f64) * 0.5,
        ..*initial
    });
    for s in back.chain(fine.iter().copied()) {
        let (sn, cs) = s.heading.sin_cos();
        for side in [-4.0f64, 4.0] {
            points.push(LidarPoint {
                x: (s.x - sn * side) as f32,
                y: (s.y + cs * side) as f32,
                z: 0.5,
                intensity: 0.2,
            });
        }
        points.push(LidarPoint {
            x: s.x as f32,
            y: s.y as f32,
            z: 0.0,
            intensity: 0.8,
        });
    }
    (fine, points)
}

/// Three rows of returns 1.5 m long at random places, and as detection targets those the BEV
/// covers (vehicles, heading 0).
fn obstacles(rng: &mut ChaCha8Rng, cfg: &ModelConfig, points: &mut Vec<LidarPoint>) -> Vec<ObjectBox> {
    let mut objects = Vec::new();
    for _ in 0..3 {
        let (x, y) = (rng.random_range(-20.0..30.0f32), rng.random_range(-20.0..20.0f32));
        // A 1.5 m row of returns along x: a box of that length, heading 0 (class 0, vehicle).
        let center = Pose2::new(x as f64 + 0.75, y as f64, 0.0);
        if cfg.bev.covers(center.x, center.y) {
            objects.push(ObjectBox {
                center,
                length: 1.5,
                width: 0.5,
                class: 0,
            });
        }
        for k in 0..6 {
            points.push(LidarPoint {
                x: x + k as f32 * 0.3,
                y,
                z: 1.0,
                intensity: 0.5,
            });
        }
    }
    objects
}

/// The segmentation target: drivable within 4 m of the rollout and on the road behind.
fn corridor(cfg: &ModelConfig, fine: &[EgoState]) -> Vec<u8> {
    let n = cfg.bev.size;
    let mut seg = vec![SEG_BACKGROUND; n * n];
    for row in 0..n {
        for col in 0..n {
            let (x, y) = cfg.bev.cell_center(row, col);
            let near = fine.iter().any(|s| (s.x - x).powi(2) + (s.y - y).powi(2) < 16.0) || (x < 0.0 && y.abs() < 4.0);
            if near {
                seg[row * n + col] = SEG_DRIVABLE;
            }
        }
    }
    seg
}

/// `count` synthetic examples.
pub fn examples(cfg: &ModelConfig, seed: u64, count: usize) -> Vec<Example> {
    (0..count as u64).map(|i| example(cfg, seed, i)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    #[test]
    fn examples_are_reproducible_and_labelled() {
        let cfg = Preset::builtin("tiny").unwrap().model;
        let a = example(&cfg, 1, 3);
        let b = example(&cfg, 1, 3);
        assert_eq!(a.bev, b.bev);
        assert_eq!(a.labels, b.labels);
        assert!(!a.labels.is_filtered(), "{:?}", a.labels);
        assert_eq!(a.labels.actions.len(), cfg.horizon.steps);
        assert!(a.bev.data.iter().any(|&v| v > 0.0));
        assert!(a.seg_target.as_ref().is_some_and(|s| s.contains(&SEG_DRIVABLE)));
        assert_eq!(a.objects, b.objects);
        assert_eq!(a.objects.len(), 3, "the tiny BEV holds all three obstacles");
    }
}
