//! Examples → model inputs and teacher-forcing targets.
//!
//! A [`HostBatch`] is plain vectors (built on a data thread, `Send`); [`HostBatch::to_device`]
//! turns it, or a share of it, into tensors. Teacher forcing (docs/architecture.md): state_0 =
//! (0, 0, v0, 0) with v0 = max(status vx, 0), state_k = the label reconstruction after action
//! k-1; the target of token k is the inferred action k.

use crate::model::detection::DetTarget;
use crate::set_loss::{SetLossNorm, SetLossWeights};
use burn::tensor::{Device, Int, Tensor, TensorData};
use tisa_core::example::{Example, SEG_AGENT};
use tisa_core::kinematics::EgoState;
use tisa_core::ModelConfig;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BatchError {
    #[error("empty batch")]
    Empty,
    #[error("example {index}: {message}")]
    Example { index: usize, message: String },
}

/// A batch on the host, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct HostBatch {
    pub size: usize,
    /// [B, C, H, W].
    pub bev: Vec<f32>,
    pub bev_shape: [usize; 4],
    /// [B, 8].
    pub status: Vec<f32>,
    /// [B, 3, Hc, Wc] with the model's camera.
    pub camera: Option<(Vec<f32>, [usize; 4])>,
    /// [B, T, 4]: the decoder inputs under teacher forcing.
    pub states: Vec<f32>,
    /// [B, T]: joint action indices.
    pub targets: Vec<i64>,
    pub steps: usize,
    /// Map-segmentation targets on the backbone's grid, [B, g, g], with per-cell weights (0 for
    /// examples without a segmentation target).
    pub seg: Option<SegTargets>,
    /// With the detection head: each example's agents at t within the BEV range.
    pub det: Option<Vec<Vec<DetTarget>>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SegTargets {
    pub grid: usize,
    pub classes: Vec<i64>,
    pub weights: Vec<f32>,
}

/// Tensors of a batch (or of one thread's share of it).
#[derive(Debug, Clone)]
pub struct Batch {
    pub bev: Tensor<4>,
    pub status: Tensor<2>,
    pub camera: Option<Tensor<4>>,
    pub states: Tensor<3>,
    /// [B·T].
    pub targets: Tensor<1, Int>,
    /// [B·g·g] classes and weights.
    pub seg: Option<(Tensor<1, Int>, Tensor<1>)>,
    /// Per example (host side: the matching needs them there).
    pub det: Option<Vec<Vec<DetTarget>>>,
    pub size: usize,
}

/// The teacher-forcing inputs of an example: state_0 and the reconstruction shifted by one.
pub fn teacher_states(example: &Example, steps: usize) -> Vec<EgoState> {
    let mut states = Vec::with_capacity(steps);
    states.push(EgoState::initial(example.status.speed()));
    states.extend(
        example
            .labels
            .reconstructed
            .iter()
            .take(steps.saturating_sub(1))
            .copied(),
    );
    states
}

/// How a backbone cell's segmentation class is drawn from the raster's pixels under it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegPooling {
    /// The cell's most common class (ties to the larger class index).
    #[default]
    Majority,
    /// An agent cell wherever an agent covers any of the cell's pixels, else the most common
    /// class. At the `small` preset's stride (16 pixels, 8 m) a car covers a seventh of a cell
    /// and never wins the majority, so under `Majority` no agent reaches the target and the
    /// head supervises nothing but the road.
    AgentsFirst,
}

/// Each `stride`×`stride` block of a [size × size] map reduced to one class by `pooling`
/// (majority ties go to the larger class index).
pub fn downsample_seg(seg: &[u8], size: usize, stride: usize, classes: usize, pooling: SegPooling) -> Vec<i64> {
    let grid = size / stride;
    let mut out = Vec::with_capacity(grid * grid);
    let mut counts = vec![0usize; classes.max(1)];
    for gr in 0..grid {
        for gc in 0..grid {
            counts.iter_mut().for_each(|c| *c = 0);
            for r in gr * stride..(gr + 1) * stride {
                for c in gc * stride..(gc + 1) * stride {
                    let class = seg[r * size + c] as usize;
                    if class < counts.len() {
                        counts[class] += 1;
                    }
                }
            }
            // The classes from SEG_AGENT up are road users (standing, and moving with the
            // head that tells them apart); under agents-first they outvote the map.
            let agents = (SEG_AGENT as usize).min(counts.len());
            let candidates = match pooling {
                SegPooling::AgentsFirst if counts[agents..].iter().any(|&n| n > 0) => agents..counts.len(),
                _ => 0..counts.len(),
            };
            let mut best = candidates.start;
            for k in candidates {
                if counts[k] >= counts[best] {
                    best = k;
                }
            }
            out.push(best as i64);
        }
    }
    out
}

/// Example `i`'s status vector, once its BEV, labels and status are checked against `cfg`.
fn checked_status(ex: &Example, i: usize, cfg: &ModelConfig) -> Result<[f32; tisa_core::STATUS_DIM], BatchError> {
    let (c, size, t) = (cfg.bev.channels(), cfg.bev.size, cfg.horizon.steps);
    check(
        ex.bev.channels == c && ex.bev.size == size && ex.bev.data.len() == c * size * size,
        i,
        || {
            format!(
                "BEV is {}×{}×{} ({} values), the model wants {c}×{size}×{size}",
                ex.bev.channels,
                ex.bev.size,
                ex.bev.size,
                ex.bev.data.len()
            )
        },
    )?;
    check(ex.bev.data.iter().all(|v| v.is_finite()), i, || {
        "BEV has non-finite values".into()
    })?;
    check(
        ex.labels.actions.len() >= t && ex.labels.reconstructed.len() >= t,
        i,
        || format!("{} labels for a horizon of {t}", ex.labels.actions.len()),
    )?;
    let status = ex.status.to_array();
    check(status.iter().all(|v| v.is_finite()), i, || {
        "status has non-finite values".into()
    })?;
    Ok(status)
}

/// Appends example `i`'s camera image to a batch's images of `shape` ([b, 3, h, w]).
fn push_camera(data: &mut Vec<f32>, shape: &[usize; 4], ex: &Example, i: usize) -> Result<(), BatchError> {
    let img = ex.camera.as_ref().ok_or_else(|| BatchError::Example {
        index: i,
        message: "the model takes a camera image, the example has none".into(),
    })?;
    check(
        img.width == shape[3] && img.height == shape[2] && img.data.len() == 3 * img.width * img.height,
        i,
        || {
            format!(
                "camera is {}×{}, the model wants {}×{}",
                img.width, img.height, shape[3], shape[2]
            )
        },
    )?;
    data.extend_from_slice(&img.data);
    Ok(())
}

/// Appends example `i`'s map-segmentation target, pooled to the backbone's grid (weight 0
/// where the example has none).
fn push_seg(
    seg: &mut SegTargets,
    ex: &Example,
    i: usize,
    cfg: &ModelConfig,
    pooling: SegPooling,
) -> Result<(), BatchError> {
    let (size, stride) = (cfg.bev.size, cfg.backbone.stride());
    let cells = seg.grid * seg.grid;
    match &ex.seg_target {
        Some(target) => {
            check(target.len() == size * size, i, || {
                format!("segmentation target has {} cells, not {}", target.len(), size * size)
            })?;
            seg.classes
                .extend(downsample_seg(target, size, stride, cfg.seg_classes, pooling));
            seg.weights.extend(std::iter::repeat_n(1.0, cells));
        }
        None => {
            seg.classes.extend(std::iter::repeat_n(0, cells));
            seg.weights.extend(std::iter::repeat_n(0.0, cells));
        }
    }
    Ok(())
}

/// Example `i`'s object boxes as detection targets within `range`.
fn det_targets(ex: &Example, i: usize, range: f64) -> Result<Vec<DetTarget>, BatchError> {
    ex.objects
        .iter()
        .map(|o| {
            let finite = [o.center.x, o.center.y, o.center.heading, o.length, o.width]
                .iter()
                .all(|v| v.is_finite());
            check(finite, i, || format!("object box {o:?} is not finite"))?;
            DetTarget::new(o, range).ok_or_else(|| BatchError::Example {
                index: i,
                message: format!("object class {} is not one of the detection head's", o.class),
            })
        })
        .collect()
}

fn check(cond: bool, index: usize, message: impl FnOnce() -> String) -> Result<(), BatchError> {
    if cond {
        Ok(())
    } else {
        Err(BatchError::Example {
            index,
            message: message(),
        })
    }
}

impl HostBatch {
    /// Checks every example against the model config and packs them (segmentation targets by
    /// majority).
    pub fn from_examples(examples: &[&Example], cfg: &ModelConfig) -> Result<HostBatch, BatchError> {
        Self::from_examples_pooled(examples, cfg, SegPooling::Majority)
    }

    /// [`HostBatch::from_examples`] with the segmentation targets pooled by `pooling`.
    pub fn from_examples_pooled(
        examples: &[&Example],
        cfg: &ModelConfig,
        pooling: SegPooling,
    ) -> Result<HostBatch, BatchError> {
        if examples.is_empty() {
            return Err(BatchError::Empty);
        }
        let b = examples.len();
        let t = cfg.horizon.steps;
        let (c, size) = (cfg.bev.channels(), cfg.bev.size);
        let stride = cfg.backbone.stride();
        let grid = size / stride;
        let mut out = HostBatch {
            size: b,
            bev: Vec::with_capacity(b * c * size * size),
            bev_shape: [b, c, size, size],
            status: Vec::with_capacity(b * 8),
            camera: None,
            states: Vec::with_capacity(b * t * 4),
            targets: Vec::with_capacity(b * t),
            steps: t,
            seg: None,
            det: cfg.detection.then(|| Vec::with_capacity(b)),
        };
        let mut camera = cfg.camera.as_ref().map(|cam| {
            (
                Vec::with_capacity(b * 3 * cam.width * cam.height),
                [b, 3, cam.height, cam.width],
            )
        });
        let mut seg = cfg.map_segmentation.then(|| SegTargets {
            grid,
            classes: Vec::new(),
            weights: Vec::new(),
        });
        for (i, ex) in examples.iter().enumerate() {
            let status = checked_status(ex, i, cfg)?;
            out.bev.extend_from_slice(&ex.bev.data);
            out.status.extend_from_slice(&status);
            for s in teacher_states(ex, t) {
                out.states.extend_from_slice(&s.to_input());
            }
            check(out.states.iter().all(|v| v.is_finite()), i, || {
                "reconstructed states are not finite".into()
            })?;
            out.targets
                .extend(ex.labels.actions.iter().take(t).map(|a| a.joint() as i64));
            if let Some((data, shape)) = camera.as_mut() {
                push_camera(data, shape, ex, i)?;
            }
            if let Some(seg) = seg.as_mut() {
                push_seg(seg, ex, i, cfg, pooling)?;
            }
            if let Some(det) = out.det.as_mut() {
                det.push(det_targets(ex, i, cfg.bev.range())?);
            }
        }
        out.camera = camera;
        out.seg = seg;
        Ok(out)
    }

    /// Segmentation cells that count (the loss's denominator).
    pub fn seg_cells(&self) -> f64 {
        self.seg
            .as_ref()
            .map(|s| s.weights.iter().map(|&w| w as f64).sum())
            .unwrap_or(0.0)
    }

    /// The set loss's denominators over the whole batch (zero without the detection head).
    pub fn det_norm(&self, queries: usize, weights: &SetLossWeights) -> SetLossNorm {
        self.det
            .as_ref()
            .map(|d| SetLossNorm::of(d, queries, weights))
            .unwrap_or_default()
    }

    /// Examples `range` of the batch as tensors on `device`.
    pub fn to_device(&self, range: std::ops::Range<usize>, device: &Device) -> Batch {
        let n = range.len();
        let [_, c, h, w] = self.bev_shape;
        let rows = |v: &[f32], per: usize| v[range.start * per..range.end * per].to_vec();
        let bev = Tensor::from_data(TensorData::new(rows(&self.bev, c * h * w), [n, c, h, w]), device);
        let status = Tensor::from_data(TensorData::new(rows(&self.status, 8), [n, 8]), device);
        let camera = self.camera.as_ref().map(|(data, [_, cc, ch, cw])| {
            Tensor::from_data(TensorData::new(rows(data, cc * ch * cw), [n, *cc, *ch, *cw]), device)
        });
        let t = self.steps;
        let states = Tensor::from_data(TensorData::new(rows(&self.states, t * 4), [n, t, 4]), device);
        let targets = Tensor::from_data(
            TensorData::new(self.targets[range.start * t..range.end * t].to_vec(), [n * t]),
            device,
        );
        let seg = self.seg.as_ref().map(|s| {
            let per = s.grid * s.grid;
            let classes = Tensor::from_data(
                TensorData::new(s.classes[range.start * per..range.end * per].to_vec(), [n * per]),
                device,
            );
            let weights = Tensor::from_data(TensorData::new(rows(&s.weights, per), [n * per]), device);
            (classes, weights)
        });
        let det = self.det.as_ref().map(|d| d[range.clone()].to_vec());
        Batch {
            bev,
            status,
            camera,
            states,
            targets,
            seg,
            det,
            size: n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn majority_downsampling() {
        // 4×4 map, stride 2: blocks [0 0;0 0]→0, [1 1;1 2]→1, [2 2;3 3]→3 (tie to larger), [3 …]→3.
        #[rustfmt::skip]
        let seg = [
            0, 0, 1, 1,
            0, 0, 1, 2,
            2, 2, 3, 3,
            3, 3, 3, 0,
        ];
        assert_eq!(downsample_seg(&seg, 4, 2, 4, SegPooling::Majority), vec![0, 1, 3, 3]);
    }

    #[test]
    fn agents_first_keeps_a_small_agent() {
        // One agent pixel in a drivable block: lost to the majority, kept by agents-first.
        #[rustfmt::skip]
        let seg = [
            1, 1, 0, 0,
            1, 3, 0, 0,
            2, 2, 0, 0,
            2, 1, 0, 0,
        ];
        assert_eq!(downsample_seg(&seg, 4, 2, 4, SegPooling::Majority), vec![1, 0, 2, 0]);
        assert_eq!(downsample_seg(&seg, 4, 2, 4, SegPooling::AgentsFirst), vec![3, 0, 2, 0]);
    }

    #[test]
    fn camera_images_are_stacked_and_a_missing_or_misshapen_one_is_named() {
        let mut cfg = crate::Preset::builtin("tiny").expect("tiny").model;
        cfg.camera = Some(tisa_core::CameraConfig {
            width: 8,
            height: 4,
            backbone: cfg.backbone.clone(),
        });
        let image = |v: f32, width: usize| tisa_core::example::CameraImage {
            width,
            height: 4,
            data: vec![v; 3 * width * 4],
        };
        let mut examples = crate::synthetic::examples(&cfg, 3, 2);
        examples[0].camera = Some(image(0.25, 8));
        examples[1].camera = Some(image(0.75, 8));
        let refs: Vec<&Example> = examples.iter().collect();
        let batch = HostBatch::from_examples(&refs, &cfg).expect("a batch");
        let (data, shape) = batch.camera.expect("camera images");
        assert_eq!(shape, [2, 3, 4, 8]);
        assert_eq!(data.len(), 2 * 3 * 4 * 8);
        assert!(data[..96].iter().all(|&v| v == 0.25) && data[96..].iter().all(|&v| v == 0.75));
        examples[1].camera = Some(image(0.5, 6));
        let refs: Vec<&Example> = examples.iter().collect();
        let e = HostBatch::from_examples(&refs, &cfg).unwrap_err().to_string();
        assert!(e.contains("camera is 6×4, the model wants 8×4"), "{e}");
        examples[1].camera = None;
        let refs: Vec<&Example> = examples.iter().collect();
        let e = HostBatch::from_examples(&refs, &cfg).unwrap_err().to_string();
        assert!(e.contains("the example has none"), "{e}");
    }

    #[test]
    fn agents_first_picks_the_commoner_road_user_class() {
        // Standing (3) and moving (4) road users in one block: the commoner wins, the map never.
        assert_eq!(downsample_seg(&[3, 4, 4, 1], 2, 2, 5, SegPooling::AgentsFirst), vec![4]);
        assert_eq!(downsample_seg(&[3, 1, 1, 1], 2, 2, 5, SegPooling::AgentsFirst), vec![3]);
        let seg = [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1];
        assert_eq!(downsample_seg(&seg, 4, 2, 5, SegPooling::AgentsFirst), vec![1; 4]);
    }
}
