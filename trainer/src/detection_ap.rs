//! How well the training-only detection head finds the objects: average precision by centre
//! distance, as nuScenes' detection AP (a prediction, taken in descending score order, matches
//! the nearest unmatched ground-truth box of its class within a distance threshold), averaged
//! over the thresholds 0.5, 1, 2 and 4 m and then over the classes that have ground truth; and
//! the errors of the matches at 2 m: translation (m), orientation (rad) and size (1 − IoU of the
//! two boxes centred and aligned).
//!
//! AP is the 101-point interpolated area under the precision–recall curve (COCO's), without
//! nuScenes' clipping of the lowest recall and precision.

use crate::model::detection::{Detections, BOX_DIMS, OBJECT_CLASSES, SIZE_SCALE};
use crate::set_loss::softmax_rows;
use serde::Serialize;

/// Centre-distance thresholds (m) of a match.
pub const DISTANCE_THRESHOLDS_M: [f64; 4] = [0.5, 1.0, 2.0, 4.0];
/// The threshold whose matches the box errors are measured on.
pub const ERROR_THRESHOLD_M: f64 = 2.0;

/// A box in the ego frame: centre (m), heading (rad), length and width (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundBox {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub length: f64,
    pub width: f64,
}

impl GroundBox {
    /// A box from the head's parameterisation (`model::detection::DetTarget::params`): positions
    /// ÷ `range`, sin θ, cos θ, sizes ÷ `SIZE_SCALE`.
    pub fn from_params(p: &[f32], range: f64) -> GroundBox {
        GroundBox {
            x: p[0] as f64 * range,
            y: p[1] as f64 * range,
            heading: (p[2] as f64).atan2(p[3] as f64),
            length: p[4] as f64 * SIZE_SCALE,
            width: p[5] as f64 * SIZE_SCALE,
        }
    }

    fn distance(&self, other: &GroundBox) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// |Δ heading| wrapped to [0, π].
    fn heading_error(&self, other: &GroundBox) -> f64 {
        let d = (self.heading - other.heading).rem_euclid(std::f64::consts::TAU);
        d.min(std::f64::consts::TAU - d)
    }

    /// 1 − IoU of the two boxes with the same centre and heading (nuScenes' scale error).
    fn size_error(&self, other: &GroundBox) -> f64 {
        let (l, w) = (
            self.length.min(other.length).max(0.0),
            self.width.min(other.width).max(0.0),
        );
        let inter = l * w;
        let union = self.length.max(0.0) * self.width.max(0.0) + other.length.max(0.0) * other.width.max(0.0) - inter;
        if union <= 0.0 {
            return 1.0;
        }
        1.0 - inter / union
    }
}

/// One predicted object: its most likely object class, that class's probability, its box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    pub class: usize,
    pub score: f64,
    pub bbox: GroundBox,
}

/// A ground-truth object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub class: usize,
    pub bbox: GroundBox,
}

/// Every query of every example of `det` as a prediction (DETR's reading: the class is the
/// arg-max over the object classes, the score its probability, whatever "no object" gets).
pub fn predictions(det: &Detections, range: f64) -> Result<Vec<Vec<Prediction>>, String> {
    let [b, q, _] = det.boxes.dims();
    let read = |t: burn::tensor::Tensor<3>| t.into_data().try_to_vec::<f32>().map_err(|e| format!("{e:?}"));
    let boxes = read(det.boxes.clone())?;
    let width = OBJECT_CLASSES + 1;
    let probs = softmax_rows(&read(det.logits.clone())?, width);
    let mut out = Vec::with_capacity(b);
    for i in 0..b {
        let mut scene = Vec::with_capacity(q);
        for j in 0..q {
            let row = &probs[(i * q + j) * width..(i * q + j + 1) * width];
            let (class, p) = row[..OBJECT_CLASSES]
                .iter()
                .enumerate()
                .fold(
                    (0, f32::NEG_INFINITY),
                    |best, (c, &p)| if p > best.1 { (c, p) } else { best },
                );
            let at = (i * q + j) * BOX_DIMS;
            scene.push(Prediction {
                class,
                score: p as f64,
                bbox: GroundBox::from_params(&boxes[at..at + BOX_DIMS], range),
            });
        }
        out.push(scene);
    }
    Ok(out)
}

/// The figures of a split.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DetectionSummary {
    /// Mean over the classes with ground truth of each class's AP (itself the mean over
    /// [`DISTANCE_THRESHOLDS_M`]).
    pub map: f64,
    /// Per object class (vehicle, pedestrian, cyclist); `None` where the split has none.
    pub ap_per_class: Vec<Option<f64>>,
    /// Means over the matches at [`ERROR_THRESHOLD_M`], averaged over the classes that have any;
    /// `None` when nothing matched.
    pub translation_error_m: Option<f64>,
    pub orientation_error_rad: Option<f64>,
    pub size_error: Option<f64>,
    pub ground_truth: usize,
    pub predictions: usize,
}

/// Collects predictions and ground truth scene by scene.
#[derive(Debug, Clone, Default)]
pub struct ApAccumulator {
    scenes: usize,
    /// Per class: (score, scene, box).
    predicted: Vec<Vec<(f64, usize, GroundBox)>>,
    /// Per class: (scene, box).
    truth: Vec<Vec<(usize, GroundBox)>>,
}

/// The outcome of matching one class at one threshold.
struct Matched {
    ap: f64,
    /// (translation, orientation, size) error of each match.
    errors: Vec<(f64, f64, f64)>,
}

impl ApAccumulator {
    pub fn new() -> ApAccumulator {
        ApAccumulator {
            scenes: 0,
            predicted: vec![Vec::new(); OBJECT_CLASSES],
            truth: vec![Vec::new(); OBJECT_CLASSES],
        }
    }

    /// One scene's predictions and ground truth (classes beyond the head's are ignored).
    pub fn add_scene(&mut self, predictions: &[Prediction], truth: &[Truth]) {
        let scene = self.scenes;
        self.scenes += 1;
        for p in predictions
            .iter()
            .filter(|p| p.class < OBJECT_CLASSES && p.score.is_finite())
        {
            self.predicted[p.class].push((p.score, scene, p.bbox));
        }
        for t in truth.iter().filter(|t| t.class < OBJECT_CLASSES) {
            self.truth[t.class].push((scene, t.bbox));
        }
    }

    fn match_class(&self, class: usize, threshold: f64) -> Matched {
        let truth = &self.truth[class];
        let mut order: Vec<&(f64, usize, GroundBox)> = self.predicted[class].iter().collect();
        // Descending score; ties in the order the scenes came.
        order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut per_scene: Vec<Vec<usize>> = vec![Vec::new(); self.scenes];
        for (k, (scene, _)) in truth.iter().enumerate() {
            per_scene[*scene].push(k);
        }
        let mut taken = vec![false; truth.len()];
        let mut errors = Vec::new();
        let (mut tp, mut fp) = (0usize, 0usize);
        let mut curve: Vec<(f64, f64)> = Vec::with_capacity(order.len());
        for (_, scene, bbox) in order {
            let nearest = per_scene[*scene]
                .iter()
                .filter(|&&k| !taken[k])
                .map(|&k| (k, bbox.distance(&truth[k].1)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match nearest {
                Some((k, d)) if d < threshold => {
                    taken[k] = true;
                    tp += 1;
                    let t = &truth[k].1;
                    errors.push((d, bbox.heading_error(t), bbox.size_error(t)));
                }
                _ => fp += 1,
            }
            curve.push((tp as f64 / truth.len().max(1) as f64, tp as f64 / (tp + fp) as f64));
        }
        Matched {
            ap: interpolated_ap(&curve),
            errors,
        }
    }

    pub fn summary(&self) -> DetectionSummary {
        let mut ap_per_class = Vec::with_capacity(OBJECT_CLASSES);
        let mut class_errors: Vec<(f64, f64, f64)> = Vec::new();
        for class in 0..OBJECT_CLASSES {
            if self.truth[class].is_empty() {
                ap_per_class.push(None);
                continue;
            }
            let mut sum = 0.0;
            for &threshold in &DISTANCE_THRESHOLDS_M {
                let m = self.match_class(class, threshold);
                sum += m.ap;
                if threshold == ERROR_THRESHOLD_M && !m.errors.is_empty() {
                    let n = m.errors.len() as f64;
                    let mean = m
                        .errors
                        .iter()
                        .fold((0.0, 0.0, 0.0), |a, e| (a.0 + e.0, a.1 + e.1, a.2 + e.2));
                    class_errors.push((mean.0 / n, mean.1 / n, mean.2 / n));
                }
            }
            ap_per_class.push(Some(sum / DISTANCE_THRESHOLDS_M.len() as f64));
        }
        let present: Vec<f64> = ap_per_class.iter().flatten().copied().collect();
        let mean_error = |f: fn(&(f64, f64, f64)) -> f64| {
            (!class_errors.is_empty()).then(|| class_errors.iter().map(f).sum::<f64>() / class_errors.len() as f64)
        };
        DetectionSummary {
            map: present.iter().sum::<f64>() / present.len().max(1) as f64,
            ap_per_class,
            translation_error_m: mean_error(|e| e.0),
            orientation_error_rad: mean_error(|e| e.1),
            size_error: mean_error(|e| e.2),
            ground_truth: self.truth.iter().map(Vec::len).sum(),
            predictions: self.predicted.iter().map(Vec::len).sum(),
        }
    }
}

/// The mean over recall r = 0, 0.01, …, 1 of the best precision at recall ≥ r (0 where the
/// curve never reaches r). `curve` is (recall, precision) in score order.
fn interpolated_ap(curve: &[(f64, f64)]) -> f64 {
    // Best precision at or beyond each point, from the right.
    let mut best_after = vec![0.0; curve.len()];
    let mut best = 0.0f64;
    for (i, &(_, p)) in curve.iter().enumerate().rev() {
        best = best.max(p);
        best_after[i] = best;
    }
    let mut sum = 0.0;
    let mut at = 0;
    for step in 0..=100 {
        let r = step as f64 / 100.0;
        while at < curve.len() && curve[at].0 < r - 1e-12 {
            at += 1;
        }
        if at < curve.len() {
            sum += best_after[at];
        }
    }
    sum / 101.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f64, y: f64) -> GroundBox {
        GroundBox {
            x,
            y,
            heading: 0.3,
            length: 4.5,
            width: 2.0,
        }
    }

    fn p(class: usize, score: f64, bbox: GroundBox) -> Prediction {
        Prediction { class, score, bbox }
    }

    fn t(class: usize, bbox: GroundBox) -> Truth {
        Truth { class, bbox }
    }

    #[test]
    fn perfect_predictions_score_one_with_no_error() {
        let mut acc = ApAccumulator::new();
        acc.add_scene(
            &[p(0, 0.9, b(10.0, 2.0)), p(1, 0.8, b(-5.0, 1.0))],
            &[t(0, b(10.0, 2.0)), t(1, b(-5.0, 1.0))],
        );
        acc.add_scene(&[p(0, 0.7, b(3.0, -4.0))], &[t(0, b(3.0, -4.0))]);
        let s = acc.summary();
        assert_eq!(s.ap_per_class, vec![Some(1.0), Some(1.0), None]);
        assert_eq!(s.map, 1.0);
        assert_eq!(s.translation_error_m, Some(0.0));
        assert_eq!(s.orientation_error_rad, Some(0.0));
        assert_eq!(s.size_error, Some(0.0));
        assert_eq!((s.ground_truth, s.predictions), (3, 3));
    }

    #[test]
    fn an_offset_box_matches_only_at_the_wider_thresholds() {
        let mut acc = ApAccumulator::new();
        acc.add_scene(&[p(0, 0.9, b(11.5, 2.0))], &[t(0, b(10.0, 2.0))]);
        let s = acc.summary();
        // Misses at 0.5 and 1 m, hits at 2 and 4 m.
        assert!((s.map - 0.5).abs() < 1e-12, "{s:?}");
        assert!((s.translation_error_m.unwrap() - 1.5).abs() < 1e-12);
    }

    #[test]
    fn a_confident_false_positive_halves_the_precision() {
        let mut acc = ApAccumulator::new();
        acc.add_scene(
            &[p(0, 0.9, b(30.0, 0.0)), p(0, 0.5, b(10.0, 2.0))],
            &[t(0, b(10.0, 2.0))],
        );
        let s = acc.summary();
        assert!((s.map - 0.5).abs() < 1e-12, "{s:?}");
        // Ranked the other way round, the false positive comes after full recall: AP 1.
        let mut acc = ApAccumulator::new();
        acc.add_scene(
            &[p(0, 0.2, b(30.0, 0.0)), p(0, 0.5, b(10.0, 2.0))],
            &[t(0, b(10.0, 2.0))],
        );
        assert_eq!(acc.summary().map, 1.0);
    }

    #[test]
    fn classes_and_scenes_never_match_across() {
        let mut acc = ApAccumulator::new();
        // Right place, wrong class; and right class, but in the other scene.
        acc.add_scene(&[p(1, 0.9, b(10.0, 2.0))], &[t(0, b(10.0, 2.0))]);
        acc.add_scene(&[p(0, 0.9, b(10.0, 2.0))], &[]);
        let s = acc.summary();
        assert_eq!(s.ap_per_class, vec![Some(0.0), None, None]);
        assert_eq!(s.map, 0.0);
        assert_eq!(s.translation_error_m, None);
    }

    #[test]
    fn each_truth_is_matched_once_and_half_recall_is_half_the_area() {
        let mut acc = ApAccumulator::new();
        // Two predictions on one of two objects: one match, one false positive.
        acc.add_scene(
            &[p(0, 0.9, b(10.0, 2.0)), p(0, 0.8, b(10.1, 2.0))],
            &[t(0, b(10.0, 2.0)), t(0, b(-20.0, 0.0))],
        );
        // Recall 0.5 at precision 1: points r = 0 … 0.5 (51 of 101) at 1.
        assert!((acc.summary().map - 51.0 / 101.0).abs() < 1e-12);
    }

    #[test]
    fn box_errors_wrap_headings_and_compare_sizes() {
        let a = GroundBox {
            heading: 3.1,
            ..b(0.0, 0.0)
        };
        let c = GroundBox {
            heading: -3.1,
            length: 2.25,
            ..b(0.0, 0.0)
        };
        assert!((a.heading_error(&c) - (std::f64::consts::TAU - 6.2)).abs() < 1e-12);
        assert!((a.size_error(&c) - 0.5).abs() < 1e-12);
        let params = [0.5f32, -0.25, 1.0, 0.0, 0.9, 0.4];
        let g = GroundBox::from_params(&params, 32.0);
        assert!((g.x - 16.0).abs() < 1e-6 && (g.y + 8.0).abs() < 1e-6);
        assert!((g.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((g.length - 4.5).abs() < 1e-6 && (g.width - 2.0).abs() < 1e-6);
    }
}
