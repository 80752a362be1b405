//! What the encoder takes and gives, as host tensors in the graph contract's layout
//! (`tisa_core::graph`): the currency between a runtime's encoder and its decoders, and between
//! runtimes in the parity check.

use crate::tensor::Tensor;
use std::borrow::Cow;
use tisa_core::graph::GraphContract;
use tisa_core::ModelConfig;

/// The encoder's inputs for a batch of scenes: `lidar_bev` [b, C, H, W], `camera` [b, 3, Hc, Wc]
/// where the model takes one, `status` [b, 8].
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderInput {
    pub lidar_bev: Tensor,
    pub camera: Option<Tensor>,
    pub status: Tensor,
}

/// The shapes of the encoder's inputs without their batch axis, from the graph contract.
#[derive(Debug, Clone, PartialEq)]
pub struct InputShapes {
    /// [C, H, W] of `lidar_bev`.
    pub lidar_bev: Vec<usize>,
    /// [3, H, W] of `camera`, where the model takes one.
    pub camera: Option<Vec<usize>>,
    /// How long before t the model's past sweep was taken (s), where its BEV has that channel:
    /// then a sensors input must carry that sweep too.
    pub past_sweep: Option<f64>,
    /// Metres per BEV cell, and how far the raster's centre lies ahead of the ego rear axle
    /// (`BevConfig::center_ahead`): where a caller's own raster must put each cell.
    pub bev_resolution: f64,
    pub bev_center_ahead: f64,
}

impl InputShapes {
    pub fn of(cfg: &ModelConfig) -> InputShapes {
        let contract = GraphContract::encoder(cfg);
        let row = |name| contract.input(name).and_then(|t| t.row_shape());
        InputShapes {
            lidar_bev: row(tisa_core::graph::LIDAR_BEV).unwrap_or_default(),
            camera: row(tisa_core::graph::CAMERA),
            past_sweep: cfg.bev.past_sweep,
            bev_resolution: cfg.bev.resolution,
            bev_center_ahead: cfg.bev.center_ahead,
        }
    }
}

/// `shape` with a batch axis of `batch` in front.
fn batched(batch: usize, shape: &[usize]) -> Vec<usize> {
    let mut s = vec![batch];
    s.extend_from_slice(shape);
    s
}

impl EncoderInput {
    /// All zeros, `batch` scenes of the model's shapes.
    pub fn zeros(cfg: &ModelConfig, batch: usize) -> EncoderInput {
        let shapes = InputShapes::of(cfg);
        EncoderInput {
            lidar_bev: Tensor::zeros(batched(batch, &shapes.lidar_bev)),
            camera: shapes.camera.map(|c| Tensor::zeros(batched(batch, &c))),
            status: Tensor::zeros(vec![batch, tisa_core::STATUS_DIM]),
        }
    }

    /// Scenes in the batch (rows of `status`).
    pub fn batch(&self) -> usize {
        self.status.batch()
    }

    /// The scenes of several inputs in one batch, in order. Every part must have the same shapes
    /// after the batch axis, and either all or none a camera image.
    pub fn stack(parts: &[&EncoderInput]) -> Result<EncoderInput, String> {
        let lidar: Vec<&Tensor> = parts.iter().map(|p| &p.lidar_bev).collect();
        let status: Vec<&Tensor> = parts.iter().map(|p| &p.status).collect();
        let cameras: Vec<&Tensor> = parts.iter().filter_map(|p| p.camera.as_ref()).collect();
        let camera = match cameras.len() {
            0 => None,
            c if c == parts.len() => Some(Tensor::stack(&cameras)?),
            _ => return Err("some scenes have a camera image and some not".into()),
        };
        Ok(EncoderInput {
            lidar_bev: Tensor::stack(&lidar)?,
            camera,
            status: Tensor::stack(&status)?,
        })
    }
}

/// The encoder's outputs: `ego_token` [b, d] and, with cross-attention, the memory key and value
/// [b, heads, n_env, d_head] of every decoder layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    pub ego_token: Tensor,
    pub memory: Vec<(Tensor, Tensor)>,
}

impl Encoded {
    pub fn batch(&self) -> usize {
        self.ego_token.batch()
    }

    /// The encoding whose row i is row `rows[i]` of this one (a scene's samples share its row).
    pub fn select_rows(&self, rows: &[usize]) -> Result<Encoded, String> {
        Ok(Encoded {
            ego_token: self.ego_token.gather_rows(rows)?,
            memory: self
                .memory
                .iter()
                .map(|(k, v)| Ok((k.gather_rows(rows)?, v.gather_rows(rows)?)))
                .collect::<Result<_, String>>()?,
        })
    }

    /// Every tensor in the encoder's output order: the ego token, then key and value per layer.
    pub fn tensors(&self) -> impl Iterator<Item = &Tensor> {
        std::iter::once(&self.ego_token).chain(self.memory.iter().flat_map(|(k, v)| [k, v]))
    }
}

/// A decoder's encoding as its rows are regrouped: the encoder's rows (one per scene) and which
/// of them each decoder row reads. A runtime rebuilds its encoding inputs only when that changes.
#[derive(Debug, Clone)]
pub struct RowEncodings {
    encoded: Encoded,
    rows: Vec<usize>,
}

impl RowEncodings {
    /// Decoder row i reads row `rows[i]` of `encoded`.
    pub fn new(encoded: &Encoded, rows: &[usize]) -> Result<RowEncodings, String> {
        if let Some(&r) = rows.iter().find(|&&r| r >= encoded.batch()) {
            return Err(format!("row {r} of an encoding of {}", encoded.batch()));
        }
        Ok(RowEncodings {
            encoded: encoded.clone(),
            rows: rows.to_vec(),
        })
    }

    /// The encoder's rows.
    pub fn source(&self) -> &Encoded {
        &self.encoded
    }

    /// The encoding row of each decoder row.
    pub fn rows(&self) -> &[usize] {
        &self.rows
    }

    /// The encoding of every decoder row (the encoder's own, not a copy, when that is what they
    /// read).
    pub fn selected(&self) -> Result<Cow<'_, Encoded>, String> {
        if is_identity(&self.rows, self.encoded.batch()) {
            Ok(Cow::Borrowed(&self.encoded))
        } else {
            self.encoded.select_rows(&self.rows).map(Cow::Owned)
        }
    }

    /// Decoder row j now continues row `parents[j]`; whether the rows' encodings changed.
    pub fn regroup(&mut self, parents: &[usize]) -> Result<bool, String> {
        let rows = parents
            .iter()
            .map(|&p| {
                self.rows
                    .get(p)
                    .copied()
                    .ok_or_else(|| format!("row {p} of a decoder of {}", self.rows.len()))
            })
            .collect::<Result<Vec<usize>, String>>()?;
        let changed = rows != self.rows;
        self.rows = rows;
        Ok(changed)
    }
}

/// Whether `rows` picks every row of a batch of `batch` once, in order.
pub fn is_identity(rows: &[usize], batch: usize) -> bool {
    rows.len() == batch && rows.iter().enumerate().all(|(i, &r)| i == r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(bev: f32, speed: f32) -> EncoderInput {
        EncoderInput {
            lidar_bev: Tensor::new(vec![1, 1, 1, 2], vec![bev, bev]).unwrap(),
            camera: None,
            status: Tensor::new(vec![1, 8], vec![0.0, 1.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0]).unwrap(),
        }
    }

    #[test]
    fn scenes_stack_in_order_and_refuse_a_mix_of_cameras() {
        let s = EncoderInput::stack(&[&one(1.0, 3.0), &one(2.0, 4.0)]).unwrap();
        assert_eq!(s.batch(), 2);
        assert_eq!(s.lidar_bev.data, vec![1.0, 1.0, 2.0, 2.0]);
        assert_eq!(s.status.data[12], 4.0);
        let mut cam = one(0.0, 0.0);
        cam.camera = Some(Tensor::zeros(vec![1, 3, 1, 1]));
        let e = EncoderInput::stack(&[&one(1.0, 3.0), &cam]).unwrap_err();
        assert!(e.contains("camera"), "{e}");
    }

    #[test]
    fn selected_rows_repeat_a_scene_for_its_samples() {
        let e = Encoded {
            ego_token: Tensor::new(vec![2, 1], vec![1.0, 2.0]).unwrap(),
            memory: vec![(
                Tensor::new(vec![2, 1], vec![3.0, 4.0]).unwrap(),
                Tensor::zeros(vec![2, 1]),
            )],
        };
        let r = e.select_rows(&[1, 1, 0]).unwrap();
        assert_eq!(r.batch(), 3);
        assert_eq!(r.ego_token.data, vec![2.0, 2.0, 1.0]);
        assert_eq!(r.memory[0].0.data, vec![4.0, 4.0, 3.0]);
        assert_eq!(r.tensors().count(), 3);
        assert!(e.select_rows(&[2]).is_err());
        assert!(is_identity(&[0, 1], 2) && !is_identity(&[0, 0], 2) && !is_identity(&[0], 2));
    }

    #[test]
    fn row_encodings_follow_their_parents_and_say_when_they_change() {
        let encoded = Encoded {
            ego_token: Tensor::new(vec![2, 1], vec![10.0, 20.0]).unwrap(),
            memory: vec![],
        };
        let mut rows = RowEncodings::new(&encoded, &[0, 1]).unwrap();
        assert_eq!(*rows.selected().unwrap(), encoded);
        assert_eq!(rows.regroup(&[0, 1]), Ok(false));
        assert_eq!(rows.regroup(&[1, 1, 0]), Ok(true));
        assert_eq!(rows.rows(), &[1, 1, 0]);
        assert_eq!(rows.selected().unwrap().ego_token.data, vec![20.0, 20.0, 10.0]);
        assert_eq!(rows.regroup(&[2, 0]), Ok(true));
        assert_eq!(rows.rows(), &[0, 1]);
        assert!(rows.regroup(&[3]).unwrap_err().contains("row 3 of a decoder of 2"));
        assert!(RowEncodings::new(&encoded, &[2])
            .unwrap_err()
            .contains("row 2 of an encoding of 2"));
        assert_eq!(rows.source(), &encoded);
    }
}
