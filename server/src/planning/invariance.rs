//! Whether batching is exact with a runtime: a request's answer must not depend on the requests
//! planned beside it. That holds only where the runtime computes each row of a batch the same
//! whatever the batch around it. ONNX Runtime's CPU kernels did on the shipped model; tract's did
//! not (a row's logits can differ in their last bits with its position in the batch, from the
//! third step on), so the server probes the runtime it serves before it batches.

use super::requests::{plan_requests, BatchItem, SceneRequest};
use std::sync::Arc;
use tisa_core::sampling::Sampling;
use tisa_runtime::{EncoderInput, InputShapes, MostLikely, PlanSpec, Planner, Runtime, Tensor};

/// A sparse BEV-like pattern (about 5 % of the values set), different for every `k`.
fn pattern(n: usize, k: usize) -> Vec<f32> {
    (0..n)
        .map(|i| if (i * 7 + k * 13).is_multiple_of(19) { 1.0 } else { 0.0 })
        .collect()
}

fn one_scene(shape: &[usize], data: Vec<f32>) -> Tensor {
    let mut full = vec![1];
    full.extend_from_slice(shape);
    Tensor { shape: full, data }
}

/// A mix of requests over different scenes of the model's shapes: greedy ones, and sampled ones
/// with several samples, a temperature or a top-k, so that rows sit at many batch positions.
pub fn probe_requests(shapes: &InputShapes) -> Vec<SceneRequest> {
    let sample = |temperature, top_k| Sampling::Sample { temperature, top_k };
    let asks = [
        (8.0, 1, Sampling::Greedy, 0),
        (3.0, 3, sample(1.0, 0), 11),
        (8.0, 1, Sampling::Greedy, 0),
        (12.0, 4, sample(0.7, 20), 5),
        (0.0, 2, sample(1.5, 0), 5),
    ];
    let lidar: usize = shapes.lidar_bev.iter().product();
    asks.iter()
        .enumerate()
        .map(|(k, &(speed, samples, sampling, seed))| {
            // Status: command straight, velocity (speed, 0), no acceleration.
            let status = vec![0.0, 1.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0];
            SceneRequest {
                input: EncoderInput {
                    lidar_bev: one_scene(&shapes.lidar_bev, pattern(lidar, k)),
                    camera: shapes
                        .camera
                        .as_ref()
                        .map(|c| one_scene(c, pattern(c.iter().product(), k + 100))),
                    status: Tensor {
                        shape: vec![1, tisa_core::STATUS_DIM],
                        data: status,
                    },
                },
                spec: PlanSpec {
                    initial_speed: speed as f64,
                    samples,
                    sampling,
                    seed,
                    greedy_first: false,
                },
                select: Arc::new(MostLikely),
            }
        })
        .collect()
}

fn never() -> bool {
    false
}

/// Plans `requests` one by one and as one batch. `Err` says which request's answer differed (or
/// why a plan failed); `Ok` means they were bit-identical.
pub fn check(planner: &Planner, runtime: &dyn Runtime, requests: &[SceneRequest]) -> Result<(), String> {
    let items: Vec<BatchItem<'_>> = requests
        .iter()
        .map(|request| BatchItem {
            request,
            cancelled: &never,
        })
        .collect();
    let batched = plan_requests(planner, runtime, &items);
    for (i, (item, b)) in items.iter().zip(batched).enumerate() {
        let alone = plan_requests(planner, runtime, std::slice::from_ref(item))
            .pop()
            .unwrap_or_else(|| Err(tisa_runtime::PlanError::BadOutput("no plan".into())))
            .map_err(|e| format!("probe request {i} alone: {e}"))?;
        let b = b.map_err(|e| format!("probe request {i} in a batch: {e}"))?;
        if b.candidates != alone.candidates {
            let worst = b
                .candidates
                .iter()
                .zip(&alone.candidates)
                .map(|(x, y)| (x.log_prob - y.log_prob).abs())
                .fold(0.0, f64::max);
            return Err(format!(
                "probe request {i} ({} samples) differs when batched with {} others (log-probability by up to {worst:.1e})",
                item.request.rows(),
                requests.len() - 1
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_runtime::{ModelFiles, RuntimeKind, RuntimeOptions};

    #[test]
    fn probes_are_scenes_of_the_model() {
        let shapes = InputShapes {
            lidar_bev: vec![2, 4, 4],
            camera: Some(vec![3, 2, 8]),
            past_sweep: None,
            bev_resolution: 0.5,
            bev_center_ahead: 0.0,
        };
        let requests = probe_requests(&shapes);
        assert_eq!(requests.len(), 5);
        assert_ne!(requests[0].input.lidar_bev.data, requests[1].input.lidar_bev.data);
        for s in &requests {
            assert_eq!(s.input.lidar_bev.shape, vec![1, 2, 4, 4]);
            assert_eq!(s.input.lidar_bev.data.len(), 32);
            assert_eq!(s.input.camera.as_ref().map(|c| c.shape.clone()), Some(vec![1, 3, 2, 8]));
            assert_eq!(s.input.status.shape, vec![1, 8]);
        }
    }

    /// The shipped model: ONNX Runtime must batch exactly; tract is reported either way.
    #[test]
    fn the_shipped_model_in_each_runtime() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default");
        let model = ModelFiles::load(&dir).unwrap();
        let planner = Planner::of(&model.manifest);
        let requests = probe_requests(&InputShapes::of(&model.manifest.config));
        for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
            let options = RuntimeOptions {
                kind,
                ..Default::default()
            };
            let rt = match tisa_runtime::load(&model.graphs(), &options) {
                Ok(rt) => rt,
                Err(e) if kind == RuntimeKind::Ort => {
                    eprintln!("skipping ort: {e}");
                    continue;
                }
                Err(e) => panic!("{e}"),
            };
            match (kind, check(&planner, &*rt, &requests)) {
                (RuntimeKind::Ort, r) => r.unwrap(),
                (RuntimeKind::Tract, Ok(())) => eprintln!("tract batches exactly"),
                (RuntimeKind::Tract, Err(e)) => {
                    assert!(e.contains("differs when batched"), "{e}");
                    eprintln!("tract: {e}");
                }
            }
        }
    }
}
