//! The `POST /v1/plan` request: parsed and validated field by field against the model's shapes
//! and the server's limits. Nothing here panics on input; every refusal names its field.

use super::error::ApiError;
use super::json_fields::{base64_bytes, base64_f32, number, numbers, object, only_keys, shape, string, uint, Obj};
use crate::inputs::Input;
use serde_json::Value;
use tisa_core::bev::LidarPoint;
use tisa_core::sampling::Sampling;
use tisa_core::status::{Command, StatusVector};
use tisa_core::JOINT_ACTIONS;
use tisa_runtime::{InputShapes, Tensor};

/// Bounds on what one request may ask for.
#[derive(Debug, Clone, PartialEq)]
pub struct RequestLimits {
    pub max_samples: usize,
    pub max_points: usize,
    pub max_image_bytes: usize,
    pub max_temperature: f64,
    /// |velocity| bound, m/s.
    pub max_speed: f64,
    /// |acceleration| bound, m/s².
    pub max_accel: f64,
}

impl Default for RequestLimits {
    fn default() -> Self {
        RequestLimits {
            max_samples: 256,
            max_points: 2_000_000,
            max_image_bytes: 16 << 20,
            max_temperature: 100.0,
            max_speed: 70.0,
            max_accel: 30.0,
        }
    }
}

#[derive(Debug, Clone)]
pub struct PlanRequest {
    pub input: Input,
    /// The ego status; `None` only with `scene`, which carries its own.
    pub ego: Option<StatusVector>,
    pub samples: usize,
    pub sampling: Sampling,
    pub seed: u64,
}

const TOP: &[&str] = &[
    "features",
    "sensors",
    "scene",
    "ego",
    "samples",
    "temperature",
    "top_k",
    "seed",
];
const INPUTS: [&str; 3] = ["features", "sensors", "scene"];

/// Parses the body of `POST /v1/plan`.
pub fn parse(body: &[u8], shapes: &InputShapes, limits: &RequestLimits) -> Result<PlanRequest, ApiError> {
    let v: Value =
        serde_json::from_slice(body).map_err(|e| ApiError::bad_request("body", format!("is not valid JSON: {e}")))?;
    let o = object(&v, "body")?;
    only_keys(o, TOP, "")?;
    let given: Vec<&str> = INPUTS.iter().copied().filter(|k| o.contains_key(*k)).collect();
    let input = match given.as_slice() {
        [] => return Err(ApiError::invalid("input", "give one of features, sensors or scene")),
        [one] => match *one {
            "features" => parse_features(&o["features"], shapes)?,
            "sensors" => parse_sensors(&o["sensors"], shapes, limits)?,
            _ => Input::Scene(Box::new(o["scene"].clone())),
        },
        [_, second, ..] => {
            return Err(ApiError::invalid(
                *second,
                format!(
                    "give only one of features, sensors or scene (got {})",
                    given.join(" and ")
                ),
            ))
        }
    };
    let ego = match (o.get("ego"), &input) {
        (Some(_), Input::Scene(_)) => {
            return Err(ApiError::invalid(
                "ego",
                "not allowed with scene: the scene carries the ego state",
            ))
        }
        (Some(e), _) => Some(parse_ego(e, limits)?),
        (None, Input::Scene(_)) => None,
        (None, _) => {
            return Err(ApiError::invalid(
                "ego",
                "required with features and sensors: {velocity, acceleration, command}",
            ))
        }
    };
    let samples = match o.get("samples") {
        Some(s) => uint(s, "samples", 1, limits.max_samples as u64)? as usize,
        None => 1,
    };
    let temperature = o
        .get("temperature")
        .map(|t| number(t, "temperature", 0.0, limits.max_temperature))
        .transpose()?;
    let top_k = o
        .get("top_k")
        .map(|k| uint(k, "top_k", 0, JOINT_ACTIONS as u64))
        .transpose()?;
    let seed = o
        .get("seed")
        .map(|s| uint(s, "seed", 0, u64::MAX))
        .transpose()?
        .unwrap_or(0);
    Ok(PlanRequest {
        input,
        ego,
        samples,
        sampling: sampling_mode(samples, temperature, top_k),
        seed,
    })
}

/// Greedy when the temperature is 0, or when a single sample asks for neither temperature nor
/// top-k; otherwise sampled at the temperature (1 by default) over the top-k (all by default).
pub fn sampling_mode(samples: usize, temperature: Option<f64>, top_k: Option<u64>) -> Sampling {
    match (temperature, top_k) {
        (Some(0.0), _) => Sampling::Greedy,
        (None, None) if samples == 1 => Sampling::Greedy,
        (t, k) => Sampling::Sample {
            temperature: t.unwrap_or(1.0) as f32,
            top_k: k.unwrap_or(0) as usize,
        },
    }
}

fn parse_ego(v: &Value, limits: &RequestLimits) -> Result<StatusVector, ApiError> {
    let o = object(v, "ego")?;
    only_keys(o, &["velocity", "acceleration", "command"], "ego")?;
    let need = |k: &str| {
        o.get(k)
            .ok_or_else(|| ApiError::invalid(format!("ego.{k}"), "required"))
    };
    let velocity = numbers::<2>(need("velocity")?, "ego.velocity", limits.max_speed)?;
    let acceleration = match o.get("acceleration") {
        Some(a) => numbers::<2>(a, "ego.acceleration", limits.max_accel)?,
        None => [0.0, 0.0],
    };
    let command = match o.get("command") {
        Some(c) => parse_command(c)?,
        None => Command::Unknown,
    };
    Ok(StatusVector {
        command,
        velocity,
        acceleration,
    })
}

fn parse_command(v: &Value) -> Result<Command, ApiError> {
    let s = string(v, "ego.command")?;
    Command::ALL.into_iter().find(|c| c.name() == s).ok_or_else(|| {
        ApiError::invalid(
            "ego.command",
            format!("must be left, straight, right or unknown, got {s:?}"),
        )
    })
}

/// `{"shape": [..], "data": base64, "dtype"?: "f32"}` matching `want` ([C, H, W], with or without a
/// leading batch of 1). Returns a [1, C, H, W] tensor.
fn parse_tensor(v: &Value, field: &str, want: &[usize]) -> Result<Tensor, ApiError> {
    let o = object(v, field)?;
    only_keys(o, &["shape", "data", "dtype"], field)?;
    if let Some(d) = o.get("dtype") {
        let d = string(d, &format!("{field}.dtype"))?;
        if d != "f32" && d != "float32" {
            return Err(ApiError::invalid(
                format!("{field}.dtype"),
                format!("must be f32, got {d:?}"),
            ));
        }
    }
    let shape_field = format!("{field}.shape");
    let s = shape(
        o.get("shape")
            .ok_or_else(|| ApiError::invalid(&shape_field, "required"))?,
        &shape_field,
        1 << 16,
    )?;
    let core = if s.len() == want.len() + 1 && s[0] == 1 {
        &s[1..]
    } else {
        &s[..]
    };
    if core != want {
        return Err(ApiError::invalid(
            &shape_field,
            format!("must be {want:?} (or [1, …]) for this model, got {s:?}"),
        ));
    }
    let count = want.iter().product();
    let data_field = format!("{field}.data");
    let data = base64_f32(
        o.get("data")
            .ok_or_else(|| ApiError::invalid(&data_field, "required"))?,
        &data_field,
        count,
    )?;
    let mut full = vec![1];
    full.extend_from_slice(want);
    Tensor::new(full, data).map_err(|m| ApiError::invalid(data_field, m))
}

fn parse_features(v: &Value, shapes: &InputShapes) -> Result<Input, ApiError> {
    let o = object(v, "features")?;
    only_keys(o, &["lidar_bev", "camera", "status"], "features")?;
    if o.contains_key("status") {
        return Err(ApiError::invalid(
            "features.status",
            "give the status as `ego` (velocity, acceleration, command)",
        ));
    }
    let lidar = o
        .get("lidar_bev")
        .ok_or_else(|| ApiError::invalid("features.lidar_bev", "required"))?;
    let lidar_bev = parse_tensor(lidar, "features.lidar_bev", &shapes.lidar_bev)?;
    let camera = camera_tensor(o, shapes)?;
    Ok(Input::Features { lidar_bev, camera })
}

fn camera_tensor(o: &Obj, shapes: &InputShapes) -> Result<Option<Tensor>, ApiError> {
    match (o.get("camera"), &shapes.camera) {
        (Some(c), Some(want)) => Ok(Some(parse_tensor(c, "features.camera", want)?)),
        (Some(_), None) => Err(ApiError::invalid("features.camera", "this model takes no camera")),
        (None, Some(want)) => Err(ApiError::invalid(
            "features.camera",
            format!("required by this model: {want:?}"),
        )),
        (None, None) => Ok(None),
    }
}

fn parse_sensors(v: &Value, shapes: &InputShapes, limits: &RequestLimits) -> Result<Input, ApiError> {
    let o = object(v, "sensors")?;
    only_keys(o, &["lidar", "past_lidar", "camera"], "sensors")?;
    let points = parse_points(
        o.get("lidar")
            .ok_or_else(|| ApiError::invalid("sensors.lidar", "required"))?,
        "sensors.lidar",
        limits,
    )?;
    let past = match (o.get("past_lidar"), shapes.past_sweep) {
        (Some(p), Some(_)) => parse_points(p, "sensors.past_lidar", limits)?,
        (Some(_), None) => {
            return Err(ApiError::invalid(
                "sensors.past_lidar",
                "this model has no past-sweep channel",
            ))
        }
        (None, Some(dt)) => {
            return Err(ApiError::invalid(
                "sensors.past_lidar",
                format!("required by this model: the sweep {dt} s before t, in the ego frame at t"),
            ))
        }
        (None, None) => Vec::new(),
    };
    let camera = match (o.get("camera"), &shapes.camera) {
        (Some(c), Some(_)) => Some(base64_bytes(c, "sensors.camera", limits.max_image_bytes)?),
        (Some(_), None) => return Err(ApiError::invalid("sensors.camera", "this model takes no camera")),
        (None, Some(_)) => {
            return Err(ApiError::invalid(
                "sensors.camera",
                "required by this model: a PNG or JPEG, base64",
            ))
        }
        (None, None) => None,
    };
    Ok(Input::Sensors { points, past, camera })
}

/// One sweep's points `{shape: [N, 3|4], points: base64 f32}` under `field`.
fn parse_points(v: &Value, field: &str, limits: &RequestLimits) -> Result<Vec<LidarPoint>, ApiError> {
    let lidar = object(v, field)?;
    only_keys(lidar, &["points", "shape"], field)?;
    let shape_field = format!("{field}.shape");
    let s = shape(
        lidar
            .get("shape")
            .ok_or_else(|| ApiError::invalid(&shape_field, "required: [N, 3] or [N, 4]"))?,
        &shape_field,
        limits.max_points.max(4) as u64,
    )?;
    let (n, dims) = match s.as_slice() {
        [n, d @ (3 | 4)] if *n <= limits.max_points => (*n, *d),
        [n, 3 | 4] => {
            return Err(ApiError::invalid(
                &shape_field,
                format!("at most {} points, got {n}", limits.max_points),
            ))
        }
        _ => {
            return Err(ApiError::invalid(
                &shape_field,
                format!("must be [N, 3] or [N, 4] (x, y, z[, intensity]), got {s:?}"),
            ))
        }
    };
    let points_field = format!("{field}.points");
    let raw = base64_f32(
        lidar
            .get("points")
            .ok_or_else(|| ApiError::invalid(&points_field, "required"))?,
        &points_field,
        n * dims,
    )?;
    Ok(raw
        .chunks_exact(dims)
        .map(|p| LidarPoint {
            x: p[0],
            y: p[1],
            z: p[2],
            intensity: if dims == 4 { p[3] } else { 0.0 },
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::super::json_fields::encode_f32;
    use super::*;
    use serde_json::json;

    fn shapes() -> InputShapes {
        InputShapes {
            lidar_bev: vec![2, 4, 4],
            camera: None,
            past_sweep: None,
        }
    }

    fn ok(v: Value) -> PlanRequest {
        parse(v.to_string().as_bytes(), &shapes(), &RequestLimits::default()).unwrap()
    }

    fn err(v: Value) -> ApiError {
        parse(v.to_string().as_bytes(), &shapes(), &RequestLimits::default()).unwrap_err()
    }

    fn features() -> Value {
        json!({"lidar_bev": {"shape": [2, 4, 4], "data": encode_f32(&[0.5; 32])}})
    }

    fn ego() -> Value {
        json!({"velocity": [5.0, 0.0], "acceleration": [0.0, 0.0], "command": "left"})
    }

    #[test]
    fn features_request_parses() {
        let r = ok(json!({"features": features(), "ego": ego(), "seed": 7}));
        assert_eq!(r.samples, 1);
        assert_eq!(r.sampling, Sampling::Greedy);
        assert_eq!(r.seed, 7);
        assert_eq!(r.ego.unwrap().command, Command::Left);
        match r.input {
            Input::Features { lidar_bev, camera } => {
                assert_eq!(lidar_bev.shape, vec![1, 2, 4, 4]);
                assert!(camera.is_none());
            }
            other => panic!("{}", other.kind()),
        }
    }

    #[test]
    fn the_past_sweep_is_required_by_a_model_with_its_channel_and_refused_by_others() {
        let pts = encode_f32(&[1.0, 2.0, 0.5, -1.0, 0.0, 1.0]);
        let lidar = json!({"shape": [2, 3], "points": pts});
        let with_past = InputShapes {
            lidar_bev: vec![3, 4, 4],
            camera: None,
            past_sweep: Some(0.5),
        };
        let parse_with =
            |v: Value, shapes: &InputShapes| parse(v.to_string().as_bytes(), shapes, &RequestLimits::default());
        let r = parse_with(
            json!({"sensors": {"lidar": lidar, "past_lidar": lidar}, "ego": ego()}),
            &with_past,
        )
        .expect("both sweeps");
        match r.input {
            Input::Sensors { points, past, .. } => {
                assert_eq!(points.len(), 2);
                assert_eq!(past, points);
            }
            other => panic!("{}", other.kind()),
        }
        let e = parse_with(json!({"sensors": {"lidar": lidar}, "ego": ego()}), &with_past).unwrap_err();
        assert_eq!(e.field, "sensors.past_lidar");
        let e = err(json!({"sensors": {"lidar": lidar, "past_lidar": lidar}, "ego": ego()}));
        assert_eq!(e.field, "sensors.past_lidar");
        let e = parse_with(
            json!({"sensors": {"lidar": lidar, "past_lidar": {"shape": [2, 5], "points": pts}}, "ego": ego()}),
            &with_past,
        )
        .unwrap_err();
        assert_eq!(e.field, "sensors.past_lidar.shape");
    }

    #[test]
    fn sensors_request_parses() {
        let pts = encode_f32(&[1.0, 2.0, 0.5, 1.0, -1.0, 0.0, 0.0, 0.0]);
        let r = ok(json!({"sensors": {"lidar": {"shape": [2, 4], "points": pts}}, "ego": ego(), "samples": 4}));
        assert_eq!(
            r.sampling,
            Sampling::Sample {
                temperature: 1.0,
                top_k: 0
            }
        );
        match r.input {
            Input::Sensors { points, .. } => assert_eq!(
                points[1],
                LidarPoint {
                    x: -1.0,
                    y: 0.0,
                    z: 0.0,
                    intensity: 0.0
                }
            ),
            other => panic!("{}", other.kind()),
        }
    }

    #[test]
    fn scene_needs_no_ego() {
        let r = ok(json!({"scene": {"anything": 1}}));
        assert_eq!(r.input.kind(), "scene");
        assert!(r.ego.is_none());
        assert_eq!(err(json!({"scene": {}, "ego": ego()})).field, "ego");
    }

    #[test]
    fn sampling_modes() {
        assert_eq!(sampling_mode(1, None, None), Sampling::Greedy);
        assert_eq!(sampling_mode(8, Some(0.0), Some(5)), Sampling::Greedy);
        assert_eq!(
            sampling_mode(1, Some(0.7), None),
            Sampling::Sample {
                temperature: 0.7,
                top_k: 0
            }
        );
        assert_eq!(
            sampling_mode(1, None, Some(3)),
            Sampling::Sample {
                temperature: 1.0,
                top_k: 3
            }
        );
    }

    #[test]
    fn bad_fields_are_named() {
        let f = features();
        let cases: Vec<(Value, &str, u16)> = vec![
            (json!([1, 2]), "body", 422),
            (json!({"features": f, "ego": ego(), "bogus": 1}), "bogus", 422),
            (json!({"ego": ego()}), "input", 422),
            (json!({"features": f, "sensors": {}, "ego": ego()}), "sensors", 422),
            (json!({"features": f}), "ego", 422),
            (json!({"features": f, "ego": ego(), "samples": 0}), "samples", 422),
            (json!({"features": f, "ego": ego(), "samples": 100000}), "samples", 422),
            (
                json!({"features": f, "ego": ego(), "temperature": -1}),
                "temperature",
                422,
            ),
            (json!({"features": f, "ego": ego(), "top_k": 9000}), "top_k", 422),
            (json!({"features": f, "ego": ego(), "seed": -3}), "seed", 422),
            (json!({"features": f, "ego": {"velocity": [1.0]}}), "ego.velocity", 422),
            (
                json!({"features": f, "ego": {"velocity": [1.0, 0.0], "command": "up"}}),
                "ego.command",
                422,
            ),
            (
                json!({"features": f, "ego": {"acceleration": [1.0, 0.0]}}),
                "ego.velocity",
                422,
            ),
            (
                json!({"features": {"lidar_bev": {"shape": [2, 4, 5], "data": ""}}, "ego": ego()}),
                "features.lidar_bev.shape",
                422,
            ),
            (
                json!({"features": {"lidar_bev": {"shape": [2, 4, 4], "data": "AAAA"}}, "ego": ego()}),
                "features.lidar_bev.data",
                422,
            ),
            (
                json!({"features": {"lidar_bev": {"shape": [2, 4, 4]}}, "ego": ego()}),
                "features.lidar_bev.data",
                422,
            ),
            (
                json!({"features": {"lidar_bev": f["lidar_bev"], "camera": {}}, "ego": ego()}),
                "features.camera",
                422,
            ),
            (
                json!({"features": {"lidar_bev": f["lidar_bev"], "status": {}}, "ego": ego()}),
                "features.status",
                422,
            ),
            (
                json!({"features": {"lidar_bev": {"shape": [2, 4, 4], "data": "x", "dtype": "f16"}}, "ego": ego()}),
                "features.lidar_bev.dtype",
                422,
            ),
            (
                json!({"sensors": {"lidar": {"shape": [2, 5], "points": ""}}, "ego": ego()}),
                "sensors.lidar.shape",
                422,
            ),
            (
                json!({"sensors": {"lidar": {"shape": [1, 3], "points": "AAAA"}}, "ego": ego()}),
                "sensors.lidar.points",
                422,
            ),
            (
                json!({"sensors": {"lidar": {"shape": [1, 3], "points": encode_f32(&[0.0; 3])}, "camera": "x"}, "ego": ego()}),
                "sensors.camera",
                422,
            ),
            (json!({"sensors": {}, "ego": ego()}), "sensors.lidar", 422),
        ];
        for (body, field, status) in cases {
            let e = err(body.clone());
            assert_eq!((e.field.as_str(), e.status.as_u16()), (field, status), "{body}: {e}");
        }
        let e = parse(b"{not json", &shapes(), &RequestLimits::default()).unwrap_err();
        assert_eq!((e.field.as_str(), e.status.as_u16()), ("body", 400));
    }
}
