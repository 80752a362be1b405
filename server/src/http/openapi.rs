//! The OpenAPI 3.1 description of the API, served at `GET /openapi.json`. Nothing of it is
//! written by hand: the schemas are derived from the types the server parses and answers
//! (`utoipa::ToSchema` on the request, the reply and the scene types, their doc comments the
//! descriptions), the paths from the handlers as `app::routes` registers them, and the limits
//! from the server's own [`RequestLimits`], put into the schemas as `maximum`, `maxItems`, …
//! (with the limit's name, which refusals quote) by [`document`].

use super::error;
use super::response::PlanReply;
pub use crate::limits::RequestLimits;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use tisa_core::JOINT_ACTIONS;
use tisa_runtime::InputShapes;
use utoipa::openapi::{ContentBuilder, OpenApi, RefOr, Response, ResponseBuilder};
use utoipa::ToSchema;

/// What the document says before the routes add their paths.
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "TISA planner",
        description = "Autoregressive end-to-end planning with time-invariant spatial alignment. \
            Frames: a scene's world frame is right-handed (x and y in metres, y 90° counter-clockwise \
            from x, headings in radians counter-clockwise from +x), and the world drives on the right; \
            the ego frame at t has its origin at the ego's rear axle, x forward, y left, z up. A \
            simulator whose y axis points down or right must mirror (negate y, headings, lateral \
            velocities, accelerations and yaw rates) going in and coming back. Units: metres, \
            seconds, radians, m/s, m/s². Every refusal is a 4xx with {\"error\": {\"field\", \
            \"message\"}} naming the field's path."
    ),
    components(schemas(PlanReply, error::Body))
)]
struct Base;

pub fn base() -> OpenApi {
    <Base as utoipa::OpenApi>::openapi()
}

/// The answers of `POST /v1/plan` besides the plan: each status and when it is given.
pub const PLAN_REFUSALS: [(u16, &str); 10] = [
    (400, "Not JSON"),
    (405, "Not POST"),
    (
        413,
        "Body over the size limit (refused by its Content-Length before it is read)",
    ),
    (414, "URI over 8 KiB"),
    (415, "Content-Type is not application/json"),
    (
        422,
        "A field is missing, unknown, of the wrong type, shape or range, or over a limit (named in the message, as in this document)",
    ),
    (431, "More than 64 headers, or over 16 KiB of them"),
    (500, "The model failed"),
    (503, "Too many requests in flight; see Retry-After"),
    (504, "The plan took longer than the request timeout"),
];

/// The responses of the plan routes: the plan, and [`PLAN_REFUSALS`] as errors.
pub struct PlanResponses;

impl utoipa::IntoResponses for PlanResponses {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        let json = |name: &str| {
            ContentBuilder::new()
                .schema(Some(RefOr::Ref(utoipa::openapi::Ref::from_schema_name(name))))
                .build()
        };
        let mut out = BTreeMap::new();
        out.insert(
            "200".to_string(),
            ResponseBuilder::new()
                .description("The plan")
                .content("application/json", json(&PlanReply::name()))
                .build()
                .into(),
        );
        for (status, description) in PLAN_REFUSALS {
            out.insert(
                status.to_string(),
                ResponseBuilder::new()
                    .description(description)
                    .content("application/json", json(&error::Body::name()))
                    .build()
                    .into(),
            );
        }
        out
    }
}

/// The responses of `POST /v1/render`: the PNG, and the refusals of the plan routes.
pub struct RenderResponses;

impl utoipa::IntoResponses for RenderResponses {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        let mut out = PlanResponses::responses();
        out.insert(
            "200".to_string(),
            ResponseBuilder::new()
                .description(
                    "The encoder's inputs of the request as the plan route would build them: one grey panel \
                     per BEV channel from left to right (obstacle returns, ground returns, then the ground \
                     intensity and the past sweep's obstacle returns where the model has them), each pixel \
                     the value × 255, 4 white pixels apart, row 0 the far front; the camera image below \
                     them where the model takes one. The plan fields (samples, sampling, select) are \
                     accepted and not used.",
                )
                .content("image/png", ContentBuilder::new().build())
                .build()
                .into(),
        );
        out
    }
}

/// The document of `api` (the routes' paths and schemas) with the limits and what the loaded
/// model asks of its inputs (`shapes`) put in.
pub fn document(api: OpenApi, limits: &RequestLimits, shapes: &InputShapes) -> Value {
    let mut doc = serde_json::to_value(&api).unwrap_or_else(|e| json!({"error": e.to_string()}));
    for c in constraints(limits).into_iter().chain(model_constraints(shapes)) {
        if let Some(target) = doc.pointer_mut(&c.pointer()) {
            c.apply(target);
        }
    }
    doc
}

/// One constraint on a value of the document: the schema, the JSON pointer of the value within
/// it, the keywords, and the limit's name (added to the description, as refusals name it).
struct Constraint {
    schema: &'static str,
    at: &'static str,
    keywords: Value,
    note: Option<String>,
}

impl Constraint {
    fn pointer(&self) -> String {
        format!("/components/schemas/{}{}", self.schema, self.at)
    }

    fn apply(&self, target: &mut Value) {
        let Some(object) = target.as_object_mut() else {
            return;
        };
        merge(object, &self.keywords);
        if let Some(note) = &self.note {
            let described = match object.get("description").and_then(Value::as_str) {
                Some(d) => format!("{d} {note}"),
                None => note.clone(),
            };
            object.insert("description".into(), Value::String(described));
        }
    }
}

/// `keywords` into `object`, objects within merged rather than replaced (`items` keeps its type).
fn merge(object: &mut serde_json::Map<String, Value>, keywords: &Value) {
    let Value::Object(keywords) = keywords else {
        return;
    };
    for (k, v) in keywords {
        match (object.get_mut(k), v) {
            (Some(Value::Object(inner)), Value::Object(_)) => merge(inner, v),
            _ => {
                object.insert(k.clone(), v.clone());
            }
        }
    }
}

fn c(schema: &'static str, at: &'static str, keywords: Value) -> Constraint {
    Constraint {
        schema,
        at,
        keywords,
        note: None,
    }
}

/// [`c`] with the limit's name and value in the description.
fn limit(schema: &'static str, at: &'static str, keywords: Value, note: String) -> Constraint {
    Constraint {
        note: Some(note),
        ..c(schema, at, keywords)
    }
}

/// What the loaded model asks, so that a caller reads it here rather than in a refusal: the BEV
/// raster's shape, and whether the past sweep and a camera image are required or refused.
fn model_constraints(s: &InputShapes) -> Vec<Constraint> {
    let mut out = vec![limit(
        "Features",
        "/properties/lidar_bev",
        json!({}),
        format!(
            "This model's raster is [C, H, W] = {:?} ([1, C, H, W] is accepted too). {}",
            s.lidar_bev,
            bev_area(s)
        ),
    )];
    let mut features_required = vec!["lidar_bev"];
    let mut sensors_required = vec!["lidar"];
    let mut sensors_refused = Vec::new();
    match s.past_sweep {
        Some(dt) => {
            sensors_required.push("past_lidar");
            out.push(limit(
                "Sensors",
                "/properties/past_lidar",
                json!({}),
                format!("Required by this model: the sweep {dt} s before t, in the ego frame at t."),
            ));
        }
        None => {
            sensors_refused.push("past_lidar");
            out.push(limit(
                "Sensors",
                "/properties/past_lidar",
                json!({}),
                "Refused by this model: its BEV has no past-sweep channel.".into(),
            ));
        }
    }
    let (camera_features, camera_sensors) = match &s.camera {
        Some(shape) => {
            features_required.push("camera");
            sensors_required.push("camera");
            (
                format!("Required by this model: [3, H, W] = {shape:?}."),
                format!("Required by this model: a PNG or JPEG of {shape:?} ([3, H, W]), base64."),
            )
        }
        None => {
            sensors_refused.push("camera");
            let refused = "Refused by this model: it takes no camera.".to_string();
            (refused.clone(), refused)
        }
    };
    out.push(limit("Features", "/properties/camera", json!({}), camera_features));
    out.push(limit("Sensors", "/properties/camera", json!({}), camera_sensors));
    let mut features = json!({"required": features_required});
    if s.camera.is_none() {
        features["not"] = json!({"required": ["camera"]});
    }
    out.push(c("Features", "", features));
    let mut sensors = json!({"required": sensors_required});
    if !sensors_refused.is_empty() {
        let any: Vec<Value> = sensors_refused.iter().map(|f| json!({"required": [f]})).collect();
        sensors["not"] = json!({"anyOf": any});
    }
    out.push(c("Sensors", "", sensors));
    out
}

/// Where the raster's cells lie in the ego frame (x forward from the rear axle, y left).
fn bev_area(s: &InputShapes) -> String {
    let cells = s.lidar_bev.last().copied().unwrap_or(0) as f64;
    let half = cells * s.bev_resolution / 2.0;
    format!(
        "Its cells are {res} m; row 0 is the far front, {front} m ahead of the ego rear axle, the last row {back} m behind it; column 0 is {half} m to the left, the last column {half} m to the right.",
        res = s.bev_resolution,
        front = s.bev_center_ahead + half,
        back = half - s.bev_center_ahead,
    )
}

/// Bounds of a number in [−max, max].
fn symmetric(max: f64) -> Value {
    json!({"minimum": -max, "maximum": max})
}

/// Bounds of a number in (0, max].
fn positive(max: f64) -> Value {
    json!({"exclusiveMinimum": 0, "maximum": max})
}

/// An [x, y] point of the world frame.
fn point(schema: &'static str, at: &'static str, l: &RequestLimits) -> Constraint {
    c(
        schema,
        at,
        json!({"minItems": 2, "maxItems": 2, "items": symmetric(l.max_coordinate)}),
    )
}

/// Every limit of `l`, and the fixed shapes the parser requires (points, vectors), where they
/// apply in the document.
fn constraints(l: &RequestLimits) -> Vec<Constraint> {
    let speed = format!("|velocity| ≤ max_speed = {} m/s.", l.max_speed);
    let accel = format!("|acceleration| ≤ max_accel = {} m/s².", l.max_accel);
    let states = || format!("At most max_track_states = {}.", l.max_track_states);
    let size = || format!("In (0, max_object_size = {}] m.", l.max_object_size);
    let coordinate = format!("|x|, |y| ≤ max_coordinate = {} m.", l.max_coordinate);
    let polygons = format!(
        "At most max_polygons = {} polygons in drivable, crosswalks and intersections together.",
        l.max_polygons
    );
    let polygon = |at: &'static str, point_at: &'static str| {
        [
            limit("Map", at, json!({"maxItems": l.max_polygons}), polygons.clone()),
            c("Map", point_at, json!({"minItems": 3})),
        ]
    };
    let mut out = vec![
        c("PlanRequest", "", json!({"anyOf": super::request::input_rules()})),
        limit(
            "PlanRequest",
            "/properties/samples",
            json!({"minimum": 1, "maximum": l.max_samples}),
            format!("In 1..=max_samples = {}.", l.max_samples),
        ),
        limit(
            "PlanRequest",
            "/properties/temperature",
            json!({"minimum": 0, "maximum": l.max_temperature}),
            format!("In [0, max_temperature = {}].", l.max_temperature),
        ),
        limit(
            "PlanRequest",
            "/properties/top_k",
            json!({"maximum": JOINT_ACTIONS}),
            format!("In 0..={JOINT_ACTIONS}, the joint actions."),
        ),
        limit(
            "Ego",
            "/properties/velocity",
            json!({"items": symmetric(l.max_speed)}),
            speed.clone(),
        ),
        limit(
            "Ego",
            "/properties/acceleration",
            json!({"items": symmetric(l.max_accel)}),
            accel.clone(),
        ),
        c(
            "Tensor",
            "/properties/shape",
            json!({"items": {"minimum": 1, "maximum": super::request::MAX_DIMENSION}}),
        ),
        limit(
            "Sweep",
            "/properties/shape",
            json!({"prefixItems": [
                {"type": "integer", "minimum": 0, "maximum": l.max_points},
                {"type": "integer", "enum": [3, 4]}
            ]}),
            format!("N ≤ max_points = {}.", l.max_points),
        ),
        limit(
            "Sweep",
            "/properties/points",
            json!({}),
            format!("|x|, |y|, |z| ≤ max_coordinate = {} m.", l.max_coordinate),
        ),
        limit(
            "Sensors",
            "/properties/camera",
            json!({}),
            format!("At most max_image_bytes = {} bytes decoded.", l.max_image_bytes),
        ),
        limit(
            "Pose2",
            "/properties/x",
            symmetric(l.max_coordinate),
            coordinate.clone(),
        ),
        limit(
            "Pose2",
            "/properties/y",
            symmetric(l.max_coordinate),
            coordinate.clone(),
        ),
        limit(
            "Pose2",
            "/properties/heading",
            symmetric(l.max_heading),
            format!("|heading| ≤ max_heading = {} rad.", l.max_heading),
        ),
        limit(
            "TrackState",
            "/properties/velocity",
            json!({"items": symmetric(l.max_speed)}),
            speed.clone(),
        ),
        limit(
            "SceneEgo",
            "/properties/velocity",
            json!({"items": symmetric(l.max_speed)}),
            speed,
        ),
        limit(
            "SceneEgo",
            "/properties/acceleration",
            json!({"items": symmetric(l.max_accel)}),
            accel,
        ),
        limit(
            "SceneEgo",
            "/properties/history",
            json!({"maxItems": l.max_track_states}),
            states(),
        ),
        limit(
            "SceneEgo",
            "/properties/future",
            json!({"maxItems": l.max_track_states}),
            states(),
        ),
        limit(
            "VehicleParams",
            "/properties/wheelbase",
            positive(l.max_object_size),
            size(),
        ),
        limit(
            "VehicleParams",
            "/properties/width",
            positive(l.max_object_size),
            size(),
        ),
        limit(
            "VehicleParams",
            "/properties/front_length",
            positive(l.max_object_size),
            size(),
        ),
        limit(
            "VehicleParams",
            "/properties/rear_length",
            json!({"minimum": 0, "maximum": l.max_object_size}),
            format!("In [0, max_object_size = {}] m.", l.max_object_size),
        ),
        limit("Agent", "/properties/length", positive(l.max_object_size), size()),
        limit("Agent", "/properties/width", positive(l.max_object_size), size()),
        limit("Agent", "/properties/height", positive(l.max_object_size), size()),
        limit(
            "Agent",
            "/properties/history",
            json!({"maxItems": l.max_track_states}),
            states(),
        ),
        limit(
            "Agent",
            "/properties/future",
            json!({"maxItems": l.max_track_states}),
            states(),
        ),
        limit(
            "Scene",
            "/properties/agents",
            json!({"maxItems": l.max_agents}),
            format!("At most max_agents = {}.", l.max_agents),
        ),
        limit(
            "Scene",
            "/properties/route",
            json!({"maxItems": l.max_lanes}),
            format!("At most max_lanes = {}.", l.max_lanes),
        ),
        limit(
            "Map",
            "",
            json!({}),
            format!(
                "At most max_vertices = {} points in all lane centrelines and polygons together.",
                l.max_vertices
            ),
        ),
        limit(
            "Map",
            "/properties/lanes",
            json!({"maxItems": l.max_lanes}),
            format!("At most max_lanes = {}.", l.max_lanes),
        ),
        c("Lane", "/properties/centerline", json!({"minItems": 2})),
        limit(
            "Lane",
            "/properties/width",
            positive(l.max_lane_width),
            format!("In (0, max_lane_width = {}] m.", l.max_lane_width),
        ),
        limit(
            "Lane",
            "/properties/speed_limit",
            positive(l.max_speed),
            format!("In (0, max_speed = {}] m/s.", l.max_speed),
        ),
    ];
    out.push(point("Lane", "/properties/centerline/items", l));
    for (at, point_at, xy) in [
        (
            "/properties/drivable",
            "/properties/drivable/items",
            "/properties/drivable/items/items",
        ),
        (
            "/properties/crosswalks",
            "/properties/crosswalks/items",
            "/properties/crosswalks/items/items",
        ),
        (
            "/properties/intersections",
            "/properties/intersections/items",
            "/properties/intersections/items/items",
        ),
    ] {
        out.extend(polygon(at, point_at));
        out.push(point("Map", xy, l));
    }
    for (schema, at) in [
        ("Trajectory", "/properties/poses/items"),
        ("Trajectory", "/properties/actions/items"),
    ] {
        let n = if at.contains("poses") { 3 } else { 2 };
        out.push(c(schema, at, json!({"minItems": n, "maxItems": n})));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shapes of `models/default`: a 4-channel BEV with the past sweep, no camera.
    fn default_shapes() -> InputShapes {
        InputShapes {
            lidar_bev: vec![4, 128, 128],
            camera: None,
            past_sweep: Some(0.5),
            bev_resolution: 0.5,
            bev_center_ahead: 0.0,
        }
    }

    fn doc() -> Value {
        doc_for(&default_shapes())
    }

    fn doc_for(shapes: &InputShapes) -> Value {
        let (_, api) = super::super::app::routes().split_for_parts();
        document(api, &RequestLimits::default(), shapes)
    }

    #[test]
    fn the_document_says_what_the_loaded_model_requires_and_refuses() {
        let schemas = |d: &Value| d["components"]["schemas"].clone();
        let required = |v: &Value| -> Vec<String> {
            v["required"]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_str().map(String::from)).collect())
                .unwrap_or_default()
        };
        // models/default: the past sweep required, no camera.
        let d = schemas(&doc());
        assert_eq!(required(&d["Sensors"]), vec!["lidar", "past_lidar"]);
        assert_eq!(d["Sensors"]["not"], json!({"anyOf": [{"required": ["camera"]}]}));
        assert_eq!(d["Features"]["not"], json!({"required": ["camera"]}));
        let bev = d["Features"]["properties"]["lidar_bev"]["description"]
            .as_str()
            .unwrap_or("");
        assert!(bev.contains("[4, 128, 128]"), "{bev}");
        assert!(bev.contains("32 m ahead") && bev.contains("32 m behind"), "{bev}");
        let ahead = InputShapes {
            bev_center_ahead: 16.0,
            ..default_shapes()
        };
        let d = schemas(&doc_for(&ahead));
        let bev = d["Features"]["properties"]["lidar_bev"]["description"]
            .as_str()
            .unwrap_or("");
        assert!(bev.contains("48 m ahead") && bev.contains("16 m behind"), "{bev}");
        let past = d["Sensors"]["properties"]["past_lidar"]["description"]
            .as_str()
            .unwrap_or("");
        assert!(
            past.contains("Required by this model") && past.contains("0.5 s"),
            "{past}"
        );
        // A camera model without the past sweep: the other way round.
        let camera = InputShapes {
            lidar_bev: vec![2, 64, 64],
            camera: Some(vec![3, 96, 288]),
            past_sweep: None,
            bev_resolution: 0.5,
            bev_center_ahead: 0.0,
        };
        let d = schemas(&doc_for(&camera));
        assert_eq!(required(&d["Sensors"]), vec!["lidar", "camera"]);
        assert_eq!(d["Sensors"]["not"], json!({"anyOf": [{"required": ["past_lidar"]}]}));
        assert_eq!(required(&d["Features"]), vec!["lidar_bev", "camera"]);
        assert!(d["Features"]["not"].is_null());
        let cam = d["Features"]["properties"]["camera"]["description"]
            .as_str()
            .unwrap_or("");
        assert!(cam.contains("[3, 96, 288]"), "{cam}");
    }

    #[test]
    fn lists_every_route() {
        let d = doc();
        for (p, method) in [
            ("/v1/plan", "post"),
            ("/plan", "post"),
            ("/v1/render", "post"),
            ("/healthz", "get"),
            ("/v1/model", "get"),
            ("/metrics", "get"),
            ("/openapi.json", "get"),
        ] {
            assert!(d["paths"][p][method].is_object(), "{method} {p}");
        }
        assert_eq!(d["paths"].as_object().map(|p| p.len()), Some(7));
        assert!(d["openapi"].as_str().unwrap_or("").starts_with("3.1"));
        for status in PLAN_REFUSALS.map(|(s, _)| s.to_string()) {
            for p in ["/v1/plan", "/v1/render"] {
                assert!(d["paths"][p]["post"]["responses"][&status].is_object(), "{p} {status}");
            }
        }
    }

    #[test]
    fn every_constraint_lands_on_a_schema() {
        let d = doc();
        let limits = RequestLimits::default();
        for c in constraints(&limits) {
            assert!(d.pointer(&c.pointer()).is_some_and(Value::is_object), "{}", c.pointer());
        }
        assert_eq!(
            d.pointer("/components/schemas/Scene/properties/agents/maxItems"),
            Some(&json!(256))
        );
        assert_eq!(
            d.pointer("/components/schemas/Pose2/properties/x/maximum"),
            Some(&json!(limits.max_coordinate))
        );
        // The limits are the server's, not the defaults.
        let fewer = RequestLimits {
            max_agents: 3,
            ..RequestLimits::default()
        };
        let (_, api) = super::super::app::routes().split_for_parts();
        let d = document(api, &fewer, &default_shapes());
        assert_eq!(
            d.pointer("/components/schemas/Scene/properties/agents/maxItems"),
            Some(&json!(3))
        );
        let described = d.pointer("/components/schemas/Scene/properties/agents/description");
        assert!(described
            .and_then(Value::as_str)
            .is_some_and(|s| s.contains("max_agents = 3")));
    }

    #[test]
    fn the_scene_is_described_field_by_field() {
        let d = doc();
        let names: Vec<&String> = d["components"]["schemas"]
            .as_object()
            .map(|s| s.keys().collect())
            .unwrap_or_default();
        for name in [
            "PlanRequest",
            "Ego",
            "Features",
            "Sensors",
            "Tensor",
            "Sweep",
            "Scene",
            "SceneEgo",
            "Agent",
            "TrackState",
            "Pose2",
            "VehicleParams",
            "Map",
            "Lane",
            "LineType",
            "PlanReply",
            "Error",
        ] {
            assert!(names.iter().any(|n| *n == name), "{name} in {names:?}");
        }
        let schemas = &d["components"]["schemas"];
        assert_eq!(schemas["Scene"]["additionalProperties"], json!(false));
        for (schema, field) in [
            ("SceneEgo", "pose"),
            ("SceneEgo", "velocity"),
            ("SceneEgo", "history"),
            ("Agent", "state"),
            ("Agent", "future"),
            ("Lane", "successors"),
            ("Scene", "route"),
            ("Ego", "velocity"),
        ] {
            let property = &schemas[schema]["properties"][field];
            assert!(property.is_object(), "{schema}.{field}");
        }
        let examples = schemas["PlanRequest"]["examples"].as_array().map(Vec::len);
        assert_eq!(examples, Some(2), "the request's examples");
        let text = d.to_string();
        for needle in [
            "rear axle",
            "box centre",
            "world frame",
            "ego frame",
            "unused by the server",
            "3 m in every 9 m",
        ] {
            assert!(text.contains(needle), "{needle}");
        }
    }
}
