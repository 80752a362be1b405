use super::*;
use burn::tensor::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const W: SetLossWeights = SetLossWeights::DETR;
const K: usize = OBJECT_CLASSES + 1;

fn detections(boxes: Vec<f32>, logits: Vec<f32>, b: usize, q: usize) -> Detections {
    let device = Device::flex();
    Detections {
        boxes: Tensor::from_data(TensorData::new(boxes, [b, q, BOX_DIMS]), &device),
        logits: Tensor::from_data(TensorData::new(logits, [b, q, K]), &device),
    }
}

fn random_detections(rng: &mut ChaCha8Rng, b: usize, q: usize) -> Detections {
    let boxes = (0..b * q * BOX_DIMS).map(|_| rng.random_range(-1.0..1.0)).collect();
    let logits = (0..b * q * K).map(|_| rng.random_range(-2.0..2.0)).collect();
    detections(boxes, logits, b, q)
}

fn random_targets(rng: &mut ChaCha8Rng, n: usize) -> Vec<DetTarget> {
    (0..n)
        .map(|_| DetTarget {
            class: rng.random_range(0..OBJECT_CLASSES),
            params: std::array::from_fn(|_| rng.random_range(-1.0..1.0)),
        })
        .collect()
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

fn loss_of(det: &Detections, targets: &[Vec<DetTarget>], q: usize) -> (f64, f64, f64) {
    let l = set_loss(det, targets, SetLossNorm::of(targets, q, &W), &W);
    (scalar(l.total), scalar(l.class), scalar(l.boxes))
}

#[test]
fn the_query_on_the_object_is_matched_and_its_box_costs_nothing() {
    let target = DetTarget {
        class: 1,
        params: [0.5, -0.25, 0.0, 1.0, 0.1, 0.1],
    };
    // Query 0 is far away and unsure; query 1 sits on the target and says "pedestrian".
    let boxes = [[-0.9, 0.9, 1.0, 0.0, 0.8, 0.4], target.params].concat();
    let logits = vec![0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0];
    let det = detections(boxes, logits, 1, 2);
    let targets = vec![vec![target]];
    assert_eq!(match_batch(&det, &targets, &W), vec![vec![(1, 0)]]);
    let (total, class, boxes) = loss_of(&det, &targets, 2);
    assert!(boxes.abs() < 1e-7, "{boxes}");
    // Query 0 → no object at weight 0.1 (uniform logits: ln 4), query 1 → class 1 at weight 1.
    let p1 = (5f64.exp() / (5f64.exp() + 3.0)).ln();
    let expected = (0.1 * 4f64.ln() - p1) / 1.1;
    assert!((class - expected).abs() < 1e-5, "{class} vs {expected}");
    assert!((total - class).abs() < 1e-7);
}

#[test]
fn perfect_predictions_are_found_whatever_the_query_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let targets = random_targets(&mut rng, 4);
    // Queries 5, 2, 0, 3 hold targets 0..4; the others are elsewhere.
    let holders = [5, 2, 0, 3];
    let q = 6;
    let mut boxes = vec![3.0f32; q * BOX_DIMS];
    let mut logits = vec![0.0f32; q * K];
    for (n, &query) in holders.iter().enumerate() {
        boxes[query * BOX_DIMS..(query + 1) * BOX_DIMS].copy_from_slice(&targets[n].params);
        logits[query * K + targets[n].class] = 4.0;
    }
    let det = detections(boxes, logits, 1, q);
    let mut expected: Vec<(usize, usize)> = holders.iter().enumerate().map(|(n, &query)| (query, n)).collect();
    expected.sort_unstable();
    let batch = vec![targets];
    assert_eq!(match_batch(&det, &batch, &W), vec![expected]);
    let (_, _, boxes) = loss_of(&det, &batch, q);
    assert!(boxes.abs() < 1e-7, "{boxes}");
}

#[test]
fn the_loss_does_not_depend_on_the_order_of_the_targets() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..20 {
        let (b, q) = (3, 7);
        let det = random_detections(&mut rng, b, q);
        let targets: Vec<Vec<DetTarget>> = (0..b)
            .map(|_| {
                let n = rng.random_range(0..=5);
                random_targets(&mut rng, n)
            })
            .collect();
        let mut shuffled = targets.clone();
        for t in &mut shuffled {
            // A Fisher–Yates shuffle.
            for i in (1..t.len()).rev() {
                let j = rng.random_range(0..=i);
                t.swap(i, j);
            }
        }
        let a = loss_of(&det, &targets, q);
        let s = loss_of(&det, &shuffled, q);
        for (x, y) in [(a.0, s.0), (a.1, s.1), (a.2, s.2)] {
            assert!((x - y).abs() < 1e-5 * x.abs().max(1.0), "case {case}: {a:?} vs {s:?}");
        }
    }
}

#[test]
fn no_objects_trains_every_query_to_say_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (b, q) = (2, 4);
    let det = random_detections(&mut rng, b, q);
    let targets = vec![Vec::new(); b];
    let norm = SetLossNorm::of(&targets, q, &W);
    assert_eq!(norm.boxes, 0.0);
    assert!((norm.class_weight - 0.1 * (b * q) as f64).abs() < 1e-12);
    let (total, class, boxes) = loss_of(&det, &targets, q);
    assert_eq!(boxes, 0.0);
    // The plain mean of −log p(no object) over the queries.
    let logits = det.logits.clone().into_data().try_to_vec::<f32>().unwrap();
    let probs = softmax_rows(&logits, K);
    let expected: f64 = probs.chunks(K).map(|p| -(p[OBJECT_CLASSES] as f64).ln()).sum::<f64>() / (b * q) as f64;
    assert!((class - expected).abs() < 1e-5, "{class} vs {expected}");
    assert_eq!(total, class);
}

#[test]
fn more_objects_than_queries_matches_as_many_as_there_are_queries() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (b, q) = (2, 3);
    let det = random_detections(&mut rng, b, q);
    // Example 0 has more objects than queries; example 1 has none (a padded, empty slot).
    let targets = vec![random_targets(&mut rng, 5), Vec::new()];
    let matches = match_batch(&det, &targets, &W);
    assert_eq!(matches[0].len(), 3);
    assert!(matches[1].is_empty());
    let norm = SetLossNorm::of(&targets, q, &W);
    assert_eq!(norm.boxes, 3.0);
    assert!((norm.class_weight - (3.0 + 3.0 * 0.1)).abs() < 1e-12);
    let (total, class, boxes) = loss_of(&det, &targets, q);
    assert!(
        total.is_finite() && class > 0.0 && boxes > 0.0,
        "{total} {class} {boxes}"
    );
}

#[test]
fn shares_of_a_batch_add_up_to_the_whole() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (b, q) = (4, 5);
    let det = random_detections(&mut rng, b, q);
    let targets: Vec<Vec<DetTarget>> = (0..b).map(|i| random_targets(&mut rng, i + 1)).collect();
    let norm = SetLossNorm::of(&targets, q, &W);
    let whole = scalar(set_loss(&det, &targets, norm, &W).total);
    let share = |r: std::ops::Range<usize>| {
        let part = Detections {
            boxes: det.boxes.clone().slice([r.clone(), 0..q, 0..BOX_DIMS]),
            logits: det.logits.clone().slice([r.clone(), 0..q, 0..K]),
        };
        scalar(set_loss(&part, &targets[r], norm, &W).total)
    };
    let parts = share(0..1) + share(1..4);
    assert!((whole - parts).abs() < 1e-5, "{whole} vs {parts}");
}
