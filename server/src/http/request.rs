//! The `POST /v1/plan` request: the body deserialised straight into typed structs (serde; an
//! unknown field is refused at every level, the scene's included, and every error carries the
//! full path of its field, such as `scene.agents[3].state.pose.heading`), then checked against
//! the model's shapes and the server's limits (`crate::limits`). The binary fields (tensors,
//! sweeps) are borrowed from the body and decoded once. Nothing here panics on input; every
//! refusal names its field.

use super::error::ApiError;
use super::json_fields::{base64_bytes, base64_f32, base64_f32_admitted};
use crate::inputs::scene::check_scene;
use crate::inputs::Input;
pub use crate::limits::RequestLimits;
use crate::planning::selection::SelectRule;
use serde::de::IgnoredAny;
use serde::{Deserialize, Deserializer};
use std::borrow::Cow;
use tisa_core::bev::{LidarPoint, VALUE_RANGE};
use tisa_core::sampling::Sampling;
use tisa_core::status::{Command, StatusVector};
use tisa_core::JOINT_ACTIONS;
use tisa_runtime::{InputShapes, Tensor};
use tisa_scenes::{integer, Scene};
use utoipa::ToSchema;

#[derive(Debug, Clone)]
pub struct PlanRequest {
    pub input: Input,
    /// The ego status; `None` only with `scene`, which carries its own.
    pub ego: Option<StatusVector>,
    pub samples: usize,
    pub sampling: Sampling,
    pub seed: u64,
    pub select: SelectRule,
    /// A scene given beside `features` or `sensors`, for `"select": "score"` only (with `scene`
    /// as the input, that scene is the one scored).
    pub scene_beside: Option<Box<Scene>>,
}

impl PlanRequest {
    /// The scene the candidates are scored against, when there is one.
    pub fn scoring_scene(&self) -> Option<&Scene> {
        match &self.input {
            Input::Scene(s) => Some(s),
            _ => self.scene_beside.as_deref(),
        }
    }
}

// The body as it arrives, and (through `ToSchema`, its doc comments becoming descriptions) the
// request of the OpenAPI document: what is documented is what is parsed. A field given as `null`
// is refused (`present`), not taken as absent, so no field is nullable in the schema. The limits
// of `RequestLimits` are put into the schema by `super::openapi`.

/// Exactly one of `features`, `sensors`, `scene` as the model's input; with `"select": "score"`,
/// a `scene` may also come beside `features` or `sensors`, as the scene the candidates are
/// scored against (in the same ego frame). `ego` is required with `features` and `sensors`, and
/// refused with `scene` as the input (the scene carries its ego). Unknown fields are refused at
/// every depth; every refusal is a 422 naming the field's path (such as
/// `scene.agents[3].state.pose.heading`).
#[derive(Deserialize, ToSchema)]
#[schema(as = PlanRequest, examples(example_scene, example_scored))]
#[serde(deny_unknown_fields)]
pub(super) struct Body<'a> {
    /// Ready encoder inputs: the BEV raster (and the camera tensor of a model with a camera).
    #[serde(borrow, default)]
    #[schema(nullable = false)]
    features: Option<FeaturesBody<'a>>,
    /// Raw sensors, rendered into the encoder inputs by the training sensor model.
    #[serde(borrow, default)]
    #[schema(nullable = false)]
    sensors: Option<SensorsBody<'a>>,
    /// A structured scene (docs/scene-format.md), rendered with the training sensor model: the
    /// input, or beside `features` or `sensors` the scene a scored selection scores against.
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    scene: Option<Box<Scene>>,
    /// The ego status, with `features` and `sensors` (a scene carries its own).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    ego: Option<EgoBody>,
    /// Trajectories sampled in one batch (default 1).
    #[serde(default, deserialize_with = "present_integer")]
    #[schema(nullable = false)]
    samples: Option<u64>,
    /// Softmax temperature of the sampling; 0: greedy (default 1 when sampling). A single sample
    /// with neither `temperature` nor `top_k` is greedy.
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    temperature: Option<f64>,
    /// Sample among the k most likely joint actions; 0: all (the default).
    #[serde(default, deserialize_with = "present_integer")]
    #[schema(nullable = false)]
    top_k: Option<u64>,
    /// Seed of the sampling (default 0): the same request and seed give the same plan.
    #[serde(default, deserialize_with = "present_integer")]
    #[schema(nullable = false)]
    seed: Option<u64>,
    /// How the plan is chosen among the samples (default `likelihood`).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    select: Option<SelectRule>,
}

/// The smallest request: a scene of the ego alone, at 5 m/s.
pub fn example_scene() -> serde_json::Value {
    serde_json::json!({"scene": {"ego": {"velocity": [5.0, 0.0], "command": "straight"}}})
}

/// A scored selection among 4 candidates, in the minimal scene of docs/scene-format.md (a car
/// 10 m ahead on a straight lane).
pub fn example_scored() -> serde_json::Value {
    serde_json::json!({
        "scene": {
            "ego": {"velocity": [5.0, 0.0], "command": "left"},
            "agents": [{"id": 1, "length": 4.5, "width": 1.9,
                        "state": {"pose": {"x": 10, "y": 0, "heading": 0}, "velocity": [3, 0]}}],
            "map": {"lanes": [{"id": 7, "centerline": [[0, 0], [50, 0]], "width": 3.5, "right_line": "solid"}],
                    "drivable": [[[-5, -2], [60, -2], [60, 2], [-5, 2]]]},
            "route": [7]
        },
        "samples": 4,
        "select": "score"
    })
}

/// The ego status at t, with `features` and `sensors`.
#[derive(Deserialize, ToSchema)]
#[schema(as = Ego)]
#[serde(deny_unknown_fields)]
struct EgoBody {
    /// (vx, vy) in the ego frame (x forward, y left), m/s: `[speed, 0]` driving straight.
    #[schema(min_items = 2, max_items = 2)]
    velocity: [f64; 2],
    /// (ax, ay) in the ego frame, m/s² (default [0, 0]).
    #[serde(default)]
    #[schema(min_items = 2, max_items = 2)]
    acceleration: [f64; 2],
    /// NAVSIM's driving command (default `unknown` here; a scene's ego defaults to `straight`).
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    command: Option<Command>,
}

/// A tensor's element type: f32 is the only one.
#[derive(Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
enum Dtype {
    F32,
    Float32,
}

/// A dense f32 tensor.
#[derive(Deserialize, ToSchema)]
#[schema(as = Tensor)]
#[serde(deny_unknown_fields)]
struct TensorBody<'a> {
    /// [C, H, W] or [1, C, H, W], as the model's manifest gives (`GET /v1/model`); each
    /// dimension in 1..=16,777,216.
    #[serde(deserialize_with = "integer::many")]
    #[schema(min_items = 1, max_items = 8)]
    shape: Vec<u64>,
    /// Base64 of the little-endian f32 values, row-major; every value in [0, 1], the range of the
    /// BEV raster (point counts over the manifest's max_points_per_pixel, mean intensities) and
    /// of a camera image's RGB ÷ 255.
    #[serde(borrow)]
    #[schema(value_type = String, content_encoding = "base64")]
    data: Cow<'a, str>,
    /// Default f32.
    #[serde(default, deserialize_with = "present")]
    #[schema(nullable = false)]
    #[allow(dead_code)] // Checked by its type: nothing but f32 parses.
    dtype: Option<Dtype>,
}

/// Ready encoder inputs, as the model's manifest shapes them.
#[derive(Deserialize, ToSchema)]
#[schema(as = Features)]
#[serde(deny_unknown_fields)]
struct FeaturesBody<'a> {
    /// The LiDAR BEV raster, [C, H, W] of the manifest's `config.bev`.
    #[serde(borrow)]
    lidar_bev: TensorBody<'a>,
    /// The camera image [3, H, W], RGB ÷ 255: required by a model with a camera, refused by
    /// others.
    #[serde(borrow, default)]
    #[schema(nullable = false)]
    camera: Option<TensorBody<'a>>,
    /// Refused with a pointer to `ego`; read without keeping it (not part of the API).
    #[serde(default)]
    #[schema(ignore)]
    status: Option<IgnoredAny>,
}

/// One LiDAR sweep.
#[derive(Deserialize, ToSchema)]
#[schema(as = Sweep)]
#[serde(deny_unknown_fields)]
struct PointsBody<'a> {
    /// [N, 3] (x, y, z) or [N, 4] (x, y, z, intensity).
    #[serde(deserialize_with = "integer::many")]
    #[schema(min_items = 2, max_items = 2)]
    shape: Vec<u64>,
    /// Base64 of the N × 3 or N × 4 little-endian f32 values, row-major: x, y, z in metres in the
    /// ego frame at t (x forward, y left, z up, origin at the rear axle on the ground),
    /// intensity in [0, 1].
    #[serde(borrow)]
    #[schema(value_type = String, content_encoding = "base64")]
    points: Cow<'a, str>,
}

/// Raw sensors in the ego frame at t.
#[derive(Deserialize, ToSchema)]
#[schema(as = Sensors)]
#[serde(deny_unknown_fields)]
struct SensorsBody<'a> {
    /// The sweep at t.
    #[serde(borrow)]
    lidar: PointsBody<'a>,
    /// For models whose BEV has a past-sweep channel (the manifest's `config.bev.past_sweep`,
    /// required there, refused by others): the sweep that many seconds before t, its points
    /// already moved into the ego frame at t.
    #[serde(borrow, default)]
    #[schema(nullable = false)]
    past_lidar: Option<PointsBody<'a>>,
    /// A PNG or JPEG image, base64: required by a model with a camera, refused by others.
    #[serde(borrow, default)]
    #[schema(nullable = false, value_type = String, content_encoding = "base64")]
    camera: Option<Cow<'a, str>>,
}

/// A field that, when given, must hold a value: `null` is a type error rather than absent.
fn present<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<Option<T>, D::Error> {
    T::deserialize(d).map(Some)
}

/// [`present`] for an integer, which may be written `3.0` as JSON Schema allows.
fn present_integer<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u64>, D::Error> {
    integer::one(d).map(Some)
}

/// The body deserialised, or the error with its field's path: 400 for what is not JSON, 422 for
/// JSON that is not a request (not an object, a wrong type, a missing or unknown field, named by
/// its path). The typed pass runs first; only when it fails does a second pass, that only reads
/// the body, tell which of the two it is, so a good request is read once.
fn deserialize(body: &[u8]) -> Result<Body<'_>, ApiError> {
    let not_json = |e: serde_json::Error| ApiError::bad_request("body", format!("is not valid JSON: {e}"));
    let syntax = || serde_json::from_slice::<IgnoredAny>(body).map_err(not_json);
    // serde's derive would take an array as a struct's fields in order.
    if body.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        syntax()?;
        return Err(ApiError::invalid("body", "must be a JSON object"));
    }
    let mut de = serde_json::Deserializer::from_slice(body);
    match serde_path_to_error::deserialize(&mut de) {
        // Anything but whitespace after the object is not JSON.
        Ok(b) => de.end().map(|()| b).map_err(not_json),
        Err(e) => {
            syntax()?;
            let path = e.path().to_string();
            let message = e.into_inner().to_string();
            // serde_json ends its messages with the position; the path says more.
            let message = match message.rfind(" at line ") {
                Some(i) => message[..i].to_string(),
                None => message,
            };
            Err(ApiError::invalid(field_of(&path, &message), message))
        }
    }
}

/// The path of the field an error is about: the path where it arose (an unknown field's path
/// ends with its key), and for a missing field, its key under the object that lacks it.
fn field_of(path: &str, message: &str) -> String {
    let parent = if path == "." { "" } else { path };
    let missing = message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split('`').next());
    match (parent, missing) {
        ("", Some(key)) => key.to_string(),
        (parent, Some(key)) => format!("{parent}.{key}"),
        ("", None) => "body".to_string(),
        (parent, None) => parent.to_string(),
    }
}

/// Which inputs may come together, as [`parse`] checks it, in JSON Schema for the document (one
/// branch for each allowed combination; `false` forbids a field): a scene alone (its ego inside
/// it); features or sensors with `ego`, without a scene and not scored; or with a scene beside
/// them, scored against it.
pub fn input_rules() -> serde_json::Value {
    use serde_json::json;
    let beside = |input: &str, other: &str| {
        [
            json!({"required": [input, "ego"], "properties": {other: false, "scene": false, "select": {"const": "likelihood"}}}),
            json!({"required": [input, "ego", "scene", "select"], "properties": {other: false, "select": {"const": "score"}}}),
        ]
    };
    let mut rules =
        vec![json!({"required": ["scene"], "properties": {"features": false, "sensors": false, "ego": false}})];
    rules.extend(beside("features", "sensors"));
    rules.extend(beside("sensors", "features"));
    json!(rules)
}

/// Parses the body of `POST /v1/plan`.
pub fn parse(body: &[u8], shapes: &InputShapes, limits: &RequestLimits) -> Result<PlanRequest, ApiError> {
    let b = deserialize(body)?;
    let select = b.select.unwrap_or_default();
    let given: Vec<&str> = [
        ("features", b.features.is_some()),
        ("sensors", b.sensors.is_some()),
        ("scene", b.scene.is_some()),
    ]
    .into_iter()
    .filter_map(|(k, present)| present.then_some(k))
    .collect();
    match given.as_slice() {
        [] => return Err(ApiError::invalid("input", "give one of features, sensors or scene")),
        [_] => {}
        // A scene beside the sensor input is what a scored selection scores against.
        [_, "scene"] if select == SelectRule::Score => {}
        [_, second, ..] => {
            return Err(ApiError::invalid(
                *second,
                format!(
                    "give only one of features, sensors or scene (got {}); a scene beside features or \
                     sensors is only for \"select\": \"score\"",
                    given.join(" and ")
                ),
            ))
        }
    }
    if select == SelectRule::Score && b.scene.is_none() {
        return Err(ApiError::invalid(
            "select",
            "score needs the scene to score against: give scene, alone or beside features or sensors",
        ));
    }
    if let Some(scene) = &b.scene {
        check_scene(scene, limits)?;
    }
    let (input, scene_beside) = match (b.features, b.sensors, b.scene) {
        (Some(f), _, scene) => (parse_features(f, shapes)?, scene),
        (None, Some(s), scene) => (parse_sensors(s, shapes, limits)?, scene),
        (None, None, Some(scene)) => (Input::Scene(scene), None),
        (None, None, None) => return Err(ApiError::invalid("input", "give one of features, sensors or scene")),
    };
    let ego = match (b.ego, &input) {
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
    let samples = match b.samples {
        Some(s) => in_range(s, "samples", 1, limits.max_samples as u64)? as usize,
        None => 1,
    };
    let temperature = match b.temperature {
        Some(t) if !(0.0..=limits.max_temperature).contains(&t) => {
            return Err(ApiError::invalid(
                "temperature",
                format!("must be in [0, {}], got {t}", limits.max_temperature),
            ))
        }
        t => t,
    };
    let top_k = b
        .top_k
        .map(|k| in_range(k, "top_k", 0, JOINT_ACTIONS as u64))
        .transpose()?;
    Ok(PlanRequest {
        input,
        ego,
        samples,
        sampling: sampling_mode(samples, temperature, top_k),
        seed: b.seed.unwrap_or(0),
        select,
        scene_beside,
    })
}

fn in_range(n: u64, field: &str, min: u64, max: u64) -> Result<u64, ApiError> {
    if n < min || n > max {
        return Err(ApiError::invalid(field, format!("must be in {min}..={max}, got {n}")));
    }
    Ok(n)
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

fn parse_ego(e: EgoBody, limits: &RequestLimits) -> Result<StatusVector, ApiError> {
    limits.velocity("ego.velocity", e.velocity)?;
    limits.acceleration("ego.acceleration", e.acceleration)?;
    Ok(StatusVector {
        command: e.command.unwrap_or(Command::Unknown),
        velocity: e.velocity,
        acceleration: e.acceleration,
    })
}

/// The largest dimension of a tensor's shape.
pub const MAX_DIMENSION: u64 = 1 << 24;

/// A shape: 1 to 8 positive dimensions.
fn check_shape(shape: &[u64], field: &str) -> Result<Vec<usize>, ApiError> {
    if shape.is_empty() || shape.len() > 8 || shape.iter().any(|&d| d == 0 || d > MAX_DIMENSION) {
        return Err(ApiError::invalid(
            field,
            format!("must be 1 to 8 integers in 1..={MAX_DIMENSION}, got {shape:?}"),
        ));
    }
    Ok(shape.iter().map(|&d| d as usize).collect())
}

/// A tensor matching `want` ([C, H, W], with or without a leading batch of 1), every value in
/// `range`, as a [1, C, H, W] tensor.
fn parse_tensor(
    t: TensorBody<'_>,
    field: &str,
    want: &[usize],
    range: &std::ops::RangeInclusive<f32>,
    what: &str,
) -> Result<Tensor, ApiError> {
    // `dtype`, when given, is f32 by its type.
    let shape_field = format!("{field}.shape");
    let s = check_shape(&t.shape, &shape_field)?;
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
    let data_field = format!("{field}.data");
    // The range check is the finite check too (NaN and ±inf are outside every finite range), in
    // the decode's one pass over the values.
    let data = base64_f32_admitted(
        &t.data,
        &data_field,
        want.iter().product(),
        |x| x.is_finite() && range.contains(&x),
        |i, v| {
            format!(
                "value {i} is {v}, outside [{}, {}], the range of {what}",
                range.start(),
                range.end()
            )
        },
    )?;
    let mut full = vec![1];
    full.extend_from_slice(want);
    Tensor::new(full, data).map_err(|m| ApiError::invalid(data_field, m))
}

fn parse_features(f: FeaturesBody<'_>, shapes: &InputShapes) -> Result<Input, ApiError> {
    if f.status.is_some() {
        return Err(ApiError::invalid(
            "features.status",
            "give the status as `ego` (velocity, acceleration, command)",
        ));
    }
    let lidar_bev = parse_tensor(
        f.lidar_bev,
        "features.lidar_bev",
        &shapes.lidar_bev,
        &VALUE_RANGE,
        "the BEV raster (point counts divided by the manifest's max_points_per_pixel, mean intensities)",
    )?;
    let camera = match (f.camera, &shapes.camera) {
        (Some(c), Some(want)) => Some(parse_tensor(
            c,
            "features.camera",
            want,
            &(0.0..=1.0),
            "the camera image (RGB ÷ 255)",
        )?),
        (Some(_), None) => return Err(ApiError::invalid("features.camera", "this model takes no camera")),
        (None, Some(want)) => {
            return Err(ApiError::invalid(
                "features.camera",
                format!("required by this model: {want:?}"),
            ))
        }
        (None, None) => None,
    };
    Ok(Input::Features { lidar_bev, camera })
}

fn parse_sensors(s: SensorsBody<'_>, shapes: &InputShapes, limits: &RequestLimits) -> Result<Input, ApiError> {
    let points = parse_points(s.lidar, "sensors.lidar", limits)?;
    let past = match (s.past_lidar, shapes.past_sweep) {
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
    let camera = match (s.camera, &shapes.camera) {
        (Some(c), Some(_)) => Some(base64_bytes(&c, "sensors.camera", limits.max_image_bytes)?),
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

/// One sweep's points under `field`: at most `max_points`, each within the position limit,
/// intensities in [0, 1] as the sensor model gives them.
fn parse_points(p: PointsBody<'_>, field: &str, limits: &RequestLimits) -> Result<Vec<LidarPoint>, ApiError> {
    let shape_field = format!("{field}.shape");
    let (n, dims) = match p.shape.as_slice() {
        &[n, d @ (3 | 4)] if n as usize <= limits.max_points => (n as usize, d as usize),
        &[n, 3 | 4] => {
            return Err(ApiError::invalid(
                &shape_field,
                format!("{n} points is more than the limit max_points = {}", limits.max_points),
            ))
        }
        s => {
            return Err(ApiError::invalid(
                &shape_field,
                format!("must be [N, 3] or [N, 4] (x, y, z[, intensity]), got {s:?}"),
            ))
        }
    };
    let points_field = format!("{field}.points");
    let raw = base64_f32(&p.points, &points_field, n * dims)?;
    let points: Vec<LidarPoint> = raw
        .chunks_exact(dims)
        .map(|p| LidarPoint {
            x: p[0],
            y: p[1],
            z: p[2],
            intensity: if dims == 4 { p[3] } else { 0.0 },
        })
        .collect();
    for (i, q) in points.iter().enumerate() {
        let at = || format!("{points_field}[{i}]");
        for (what, v) in [("|x|", q.x), ("|y|", q.y), ("|z|", q.z)] {
            limits.coordinate(&at(), what, v as f64).map_err(ApiError::from)?;
        }
        if !VALUE_RANGE.contains(&q.intensity) {
            return Err(ApiError::invalid(
                at(),
                format!(
                    "intensity is {}, outside [0, 1] (the sensor model's range)",
                    q.intensity
                ),
            ));
        }
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::super::json_fields::encode_f32;
    use super::*;
    use serde_json::{json, Value};

    fn shapes() -> InputShapes {
        InputShapes {
            lidar_bev: vec![2, 4, 4],
            camera: None,
            past_sweep: None,
            bev_resolution: 0.5,
            bev_center_ahead: 0.0,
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

    fn sensors() -> Value {
        json!({"lidar": {"shape": [1, 3], "points": encode_f32(&[1.0, 2.0, 0.5])}})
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
            bev_resolution: 0.5,
            bev_center_ahead: 0.0,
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
        let r = ok(json!({"scene": {"ego": {}}}));
        assert_eq!(r.input.kind(), "scene");
        assert!(r.ego.is_none());
        assert_eq!(err(json!({"scene": {"ego": {}}, "ego": ego()})).field, "ego");
    }

    #[test]
    fn score_selection_takes_its_scene_alone_or_beside_the_sensor_input() {
        let alone = ok(json!({"scene": {"ego": {}}, "select": "score", "samples": 8}));
        assert_eq!(alone.select, SelectRule::Score);
        assert_eq!(alone.scoring_scene(), Some(&Scene::default()));
        let beside = ok(json!({"features": features(), "ego": ego(), "scene": {"ego": {}}, "select": "score"}));
        assert_eq!(beside.input.kind(), "features");
        assert!(beside.ego.is_some(), "the features still need their ego");
        assert_eq!(beside.scoring_scene(), Some(&Scene::default()));
        let default = ok(json!({"scene": {"ego": {}}}));
        assert_eq!(default.select, SelectRule::Likelihood);
        let named = ok(json!({"scene": {"ego": {}}, "select": "likelihood"}));
        assert_eq!(named.select, SelectRule::Likelihood);
        for (body, field) in [
            (
                json!({"features": features(), "ego": ego(), "select": "score"}),
                "select",
            ),
            (json!({"scene": {"ego": {}}, "select": "best"}), "select"),
            (json!({"scene": {"ego": {}}, "select": 1}), "select"),
            (json!({"scene": {"ego": {}}, "select": null}), "select"),
            (
                json!({"features": features(), "ego": ego(), "scene": {"ego": {}}}),
                "scene",
            ),
            (
                json!({"features": features(), "sensors": sensors(), "ego": ego(), "scene": {"ego": {}}, "select": "score"}),
                "sensors",
            ),
        ] {
            assert_eq!(err(body.clone()).field, field, "{body}");
        }
    }

    #[test]
    fn the_shipped_examples_parse_for_the_shipped_model() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let model = tisa_runtime::ModelFiles::load(&root.join("models/default")).expect("models/default");
        let shapes = InputShapes::of(&model.manifest.config);
        for name in [
            "plan_features",
            "plan_sampled",
            "plan_scene",
            "plan_scored",
            "plan_sensors",
        ] {
            let body = std::fs::read(root.join(format!("examples/{name}.json"))).expect("an example");
            if let Err(e) = parse(&body, &shapes, &RequestLimits::default()) {
                panic!("examples/{name}.json: {e}");
            }
        }
    }

    #[test]
    fn the_documented_examples_are_valid_for_the_shipped_model() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let model = tisa_runtime::ModelFiles::load(&root.join("models/default")).expect("models/default");
        let shapes = InputShapes::of(&model.manifest.config);
        for example in [example_scene(), example_scored()] {
            let r = parse(example.to_string().as_bytes(), &shapes, &RequestLimits::default());
            assert!(r.is_ok(), "{example}: {:?}", r.err());
        }
        let scored = parse(
            example_scored().to_string().as_bytes(),
            &shapes,
            &RequestLimits::default(),
        );
        assert_eq!(scored.map(|r| (r.samples, r.select)).ok(), Some((4, SelectRule::Score)));
    }

    /// Whether `body` satisfies one of the branches of [`input_rules`] (they use `required`, and
    /// `false` or `const` under `properties`).
    fn allowed_by_rules(body: &Value) -> bool {
        let rules = input_rules();
        let branches = rules.as_array().cloned().unwrap_or_default();
        branches.iter().any(|branch| {
            let required = branch["required"].as_array().cloned().unwrap_or_default();
            let has_all = required.iter().filter_map(Value::as_str).all(|k| body.get(k).is_some());
            let properties = branch["properties"].as_object().cloned().unwrap_or_default();
            let fits = properties.iter().all(|(k, rule)| match (body.get(k), rule) {
                (None, _) => true,
                (Some(_), Value::Bool(allowed)) => *allowed,
                (Some(v), rule) => rule.get("const").is_none_or(|c| c == v),
            });
            has_all && fits
        })
    }

    #[test]
    fn the_documented_input_rules_are_the_parsers() {
        let parts = [
            ("features", features()),
            ("sensors", sensors()),
            ("scene", json!({"ego": {}})),
            ("ego", ego()),
        ];
        let mut accepted = 0;
        for mask in 0..16u32 {
            for select in [None, Some("likelihood"), Some("score")] {
                let mut body = serde_json::Map::new();
                for (i, (k, v)) in parts.iter().enumerate() {
                    if mask & (1 << i) != 0 {
                        body.insert(k.to_string(), v.clone());
                    }
                }
                if let Some(s) = select {
                    body.insert("select".into(), json!(s));
                }
                let body = Value::Object(body);
                let parsed = parse(body.to_string().as_bytes(), &shapes(), &RequestLimits::default());
                accepted += usize::from(parsed.is_ok());
                assert_eq!(parsed.is_ok(), allowed_by_rules(&body), "{body}: {:?}", parsed.err());
            }
        }
        assert_eq!(
            accepted, 9,
            "scene alone (3 selects), features or sensors with ego (2 each), and scored beside a scene (1 each)"
        );
    }

    #[test]
    fn integers_may_be_written_as_integral_floats_as_json_schema_allows() {
        let r = ok(json!({
            "features": {"lidar_bev": {"shape": [1.0, 2.0, 4.0, 4.0], "data": encode_f32(&[0.5; 32])}},
            "ego": ego(), "samples": 4.0, "top_k": 3.0, "seed": 7.0
        }));
        assert_eq!((r.samples, r.seed), (4, 7));
        assert_eq!(
            r.sampling,
            Sampling::Sample {
                temperature: 1.0,
                top_k: 3
            }
        );
        let r = ok(
            json!({"sensors": {"lidar": {"shape": [1.0, 3.0], "points": encode_f32(&[1.0, 2.0, 0.5])}}, "ego": ego()}),
        );
        assert_eq!(r.input.kind(), "sensors");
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
            (
                json!({"features": f, "sensors": sensors(), "ego": ego()}),
                "sensors",
                422,
            ),
            (json!({"features": f, "ego": ego(), "seed": null}), "seed", 422),
            (
                json!({"features": f, "ego": {"velocity": [1.0, "x"]}}),
                "ego.velocity[1]",
                422,
            ),
            (
                json!({"features": f, "ego": {"velocity": [1e39, 0.0]}}),
                "ego.velocity",
                422,
            ),
            (
                json!({"features": f, "ego": {"velocity": [60.0, 60.0]}}),
                "ego.velocity",
                422,
            ),
            (
                json!({"features": f, "ego": {"velocity": [1.0, 0.0], "acceleration": [3e38, 0.0]}}),
                "ego.acceleration",
                422,
            ),
            (
                json!({"scene": {"ego": {"velocty": [20.0, 0.0]}}}),
                "scene.ego.velocty",
                422,
            ),
            (
                json!({"scene": {"ego": {"velocity": [1000.0, 0.0]}}}),
                "scene.ego.velocity",
                422,
            ),
            (
                json!({"scene": {"ego": {}, "agents": [{"id": 1, "length": 4, "width": 2, "state": {"pose": {"x": 0, "y": 0, "heading": "north"}}}]}}),
                "scene.agents[0].state.pose.heading",
                422,
            ),
            (
                json!({"features": {"lidar_bev": {"shape": [2, 4, 4], "data": encode_f32(&[3e38; 32])}}, "ego": ego()}),
                "features.lidar_bev.data",
                422,
            ),
            (
                json!({"features": {"lidar_bev": {"shape": [2, 4, 4], "data": encode_f32(&[-0.5; 32])}}, "ego": ego()}),
                "features.lidar_bev.data",
                422,
            ),
            (
                json!({"sensors": {"lidar": {"shape": [1, 4], "points": encode_f32(&[1.0, 0.0, 0.5, 3e38])}}, "ego": ego()}),
                "sensors.lidar.points[0]",
                422,
            ),
            (
                json!({"sensors": {"lidar": {"shape": [1, 3], "points": encode_f32(&[1.0, -3e38, 0.5])}}, "ego": ego()}),
                "sensors.lidar.points[0]",
                422,
            ),
            (
                json!({"sensors": {"lidar": {"shape": [600_000, 3], "points": ""}}, "ego": ego()}),
                "sensors.lidar.shape",
                422,
            ),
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
            (json!({"features": f, "ego": ego(), "seed": 2.5}), "seed", 422),
            (
                json!({"features": {"lidar_bev": {"shape": [2, 4.5, 4], "data": ""}}, "ego": ego()}),
                "features.lidar_bev.shape[1]",
                422,
            ),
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
                json!({"features": {"lidar_bev": f["lidar_bev"], "camera": f["lidar_bev"]}, "ego": ego()}),
                "features.camera",
                422,
            ),
            (
                json!({"features": {"lidar_bev": f["lidar_bev"], "camera": {}}, "ego": ego()}),
                "features.camera.shape",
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
        // A good request followed by more than whitespace is not JSON either (the typed pass
        // reads only the object; what follows it is checked apart).
        let good = json!({"features": features(), "ego": ego()}).to_string();
        let good_then_more = format!("{good} {{}}");
        for body in [
            &b"{not json"[..],
            b"{\"seed\": 1} trailing",
            b"",
            good_then_more.as_bytes(),
        ] {
            let e = parse(body, &shapes(), &RequestLimits::default()).unwrap_err();
            assert_eq!((e.field.as_str(), e.status.as_u16()), ("body", 400), "{e}");
        }
        assert!(parse(format!(" {good}\n").as_bytes(), &shapes(), &RequestLimits::default()).is_ok());
        for body in ["[1, 2]", "3"] {
            let e = parse(body.as_bytes(), &shapes(), &RequestLimits::default()).unwrap_err();
            assert_eq!((e.field.as_str(), e.status.as_u16()), ("body", 422), "{body}: {e}");
        }
        let e = parse(b"[1, 2", &shapes(), &RequestLimits::default()).unwrap_err();
        assert_eq!(e.status.as_u16(), 400, "{e}");
    }
}
