//! The server under hostile input, in tract and ONNX Runtime alike: a battery of bad requests
//! (every one refused with its 4xx and a JSON error naming the field, never an answer ≥ 500,
//! the same on both runtimes), values that overflow f32 or leave the BEV raster's range, the
//! HTTP layer's own refusals, and the cost of a scene at the size limits (rendering counts
//! against `max_in_flight` and stops at the deadline).

use serde_json::{json, Value};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::time::{Duration, Instant};
use tisa_bench::inputs::largest_scene_request;
use tisa_e2e::fixture;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::requests::{features_request, scene_request, sensors_request, with};
use tisa_runtime::{ModelFiles, RuntimeKind};
use tisa_server::config::ServerConfig;
use tisa_server::http::client::{parse_response, HttpResponse};
use tisa_server::http::json_fields::encode_f32;
use tisa_server::http::response::PlanReply;
use tisa_server::limits::RequestLimits;

fn model() -> &'static Path {
    fixture::model_dir(Path::new(env!("CARGO_TARGET_TMPDIR")))
}

fn files() -> ModelFiles {
    ModelFiles::load(model()).expect("fixture model loads")
}

/// One bad request: what it is, its body, the status and the field its refusal names.
struct Case {
    name: String,
    body: Vec<u8>,
    status: u16,
    field: String,
}

fn case(name: impl Into<String>, body: Value, status: u16, field: &str) -> Case {
    Case {
        name: name.into(),
        body: body.to_string().into_bytes(),
        status,
        field: field.to_string(),
    }
}

fn pose(x: f64, y: f64, heading: f64) -> Value {
    json!({"x": x, "y": y, "heading": heading})
}

fn state(x: f64, v: f64) -> Value {
    json!({"pose": pose(x, 0.0, 0.0), "velocity": [v, 0.0]})
}

fn agent(id: u32, length: f64, s: Value) -> Value {
    json!({"id": id, "length": length, "width": 2.0, "state": s})
}

fn lane(id: u32, centerline: Value) -> Value {
    json!({"id": id, "centerline": centerline, "width": 3.5})
}

/// `scene` with `key` (a top-level field of the scene) set to `value`.
fn scene_with(base: &Value, key: &str, value: Value) -> Value {
    let mut s = base.clone();
    s[key] = value;
    json!({ "scene": s })
}

/// Every class of bad input, several members each, for the fixture model (2 BEV channels, no
/// camera, no past sweep).
fn battery(m: &ModelFiles) -> Vec<Case> {
    let sc = tisa_scenes::generate(3);
    let good = features_request(&sc, m);
    let ego = good["ego"].clone();
    let lidar = good["features"]["lidar_bev"].clone();
    let shape = lidar["shape"].clone();
    let n: usize = shape
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_u64).product::<u64>() as usize)
        .unwrap_or(0);
    let scene = scene_request(&sc)["scene"].clone();
    let feats = |l: Value| json!({"features": {"lidar_bev": l}, "ego": ego});
    let data = |v: f32| feats(json!({"shape": shape, "data": encode_f32(&vec![v; n])}));
    let with_ego = |e: Value| with(good.clone(), "ego", e);
    let sweep =
        |shape: Value, points: Value| json!({"sensors": {"lidar": {"shape": shape, "points": points}}, "ego": ego});
    let point = |p: &[f32]| sweep(json!([1, p.len()]), json!(encode_f32(p)));
    let mut cases = Vec::new();

    // The body itself.
    for (name, body, status) in [
        ("not JSON", &b"{\"features\": "[..], 400),
        ("empty body", b"", 400),
        ("trailing garbage", b"{\"seed\": 1} {}", 400),
        ("a bare word", b"plan", 400),
    ] {
        cases.push(Case {
            name: name.into(),
            body: body.to_vec(),
            status,
            field: "body".into(),
        });
    }
    cases.push(Case {
        name: "invalid UTF-8 in a string".into(),
        body: b"{\"select\": \"\xff\xfe\"}".to_vec(),
        status: 422,
        field: "select".into(),
    });
    cases.push(Case {
        name: "a number too large for f64".into(),
        body: b"{\"seed\": 1e400}".to_vec(),
        status: 422,
        field: "seed".into(),
    });
    // Nesting where nothing is kept is read without recursion (no stack to overflow); the
    // request is then refused for what it lacks.
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    cases.push(Case {
        name: "nested 100,000 deep".into(),
        body: format!("{{\"features\": {{\"status\": {deep}}}}}").into_bytes(),
        status: 422,
        field: "features.lidar_bev".into(),
    });
    for (name, body) in [
        ("array body", json!([1, 2])),
        ("string body", json!("plan")),
        ("number body", json!(3)),
        ("null body", Value::Null),
    ] {
        cases.push(case(name, body, 422, "body"));
    }
    cases.push(case(
        "unknown top-level field",
        with(good.clone(), "colour", json!(1)),
        422,
        "colour",
    ));
    cases.push(case(
        "misspelled samples",
        with(good.clone(), "sample", json!(2)),
        422,
        "sample",
    ));
    cases.push(case("no input", json!({"ego": ego}), 422, "input"));
    cases.push(case(
        "two inputs",
        with(good.clone(), "scene", json!({"ego": {}})),
        422,
        "scene",
    ));

    // Every scalar of the top level, each with values of the wrong type and out of range.
    let wrong = [
        json!("4"),
        json!(-1),
        json!(1.5),
        Value::Null,
        json!([1]),
        json!({"n": 1}),
        json!(true),
    ];
    for key in ["samples", "top_k", "seed"] {
        for v in &wrong {
            cases.push(case(
                format!("{key} = {v}"),
                with(good.clone(), key, v.clone()),
                422,
                key,
            ));
        }
    }
    for v in [json!(0), json!(100_000), json!(1e20)] {
        cases.push(case(
            format!("samples = {v}"),
            with(good.clone(), "samples", v),
            422,
            "samples",
        ));
    }
    cases.push(case(
        "top_k beyond the vocabulary",
        with(good.clone(), "top_k", json!(8193)),
        422,
        "top_k",
    ));
    for v in [json!(-0.5), json!(1e9), json!("hot"), Value::Null, json!([1.0])] {
        cases.push(case(
            format!("temperature = {v}"),
            with(good.clone(), "temperature", v),
            422,
            "temperature",
        ));
    }
    for v in [json!("best"), json!(1), Value::Null, json!("Score")] {
        cases.push(case(
            format!("select = {v}"),
            with(good.clone(), "select", v),
            422,
            "select",
        ));
    }
    cases.push(case(
        "score without a scene",
        with(good.clone(), "select", json!("score")),
        422,
        "select",
    ));

    // The plain ego.
    cases.push(case("ego missing", json!({"features": good["features"]}), 422, "ego"));
    for (name, e, field) in [
        // serde reads an array as a struct's fields in order: the first is no velocity.
        ("ego an array", json!([5, 0]), "ego[0]"),
        ("ego a string", json!("fast"), "ego"),
        ("ego null", Value::Null, "ego"),
        ("ego velocity missing", json!({"command": "left"}), "ego.velocity"),
        (
            "ego velocity of 3",
            json!({"velocity": [1.0, 2.0, 3.0]}),
            "ego.velocity",
        ),
        ("ego velocity of 1", json!({"velocity": [1.0]}), "ego.velocity"),
        (
            "ego velocity a string",
            json!({"velocity": ["a", 0]}),
            "ego.velocity[0]",
        ),
        ("ego speed 500", json!({"velocity": [500.0, 0.0]}), "ego.velocity"),
        ("ego speed 1e39", json!({"velocity": [1e39, 0.0]}), "ego.velocity"),
        ("ego speed -3e38", json!({"velocity": [0.0, -3e38]}), "ego.velocity"),
        ("ego speed 60, 60", json!({"velocity": [60.0, 60.0]}), "ego.velocity"),
        (
            "ego acceleration 1e39",
            json!({"velocity": [1.0, 0.0], "acceleration": [1e39, 0.0]}),
            "ego.acceleration",
        ),
        (
            "ego acceleration 31",
            json!({"velocity": [1.0, 0.0], "acceleration": [0.0, 31.0]}),
            "ego.acceleration",
        ),
        (
            "ego acceleration of 1",
            json!({"velocity": [1.0, 0.0], "acceleration": [1.0]}),
            "ego.acceleration",
        ),
        (
            "ego command",
            json!({"velocity": [1.0, 0.0], "command": "backwards"}),
            "ego.command",
        ),
        (
            "ego command a number",
            json!({"velocity": [1.0, 0.0], "command": 2}),
            "ego.command",
        ),
        (
            "ego unknown field",
            json!({"velocity": [1.0, 0.0], "yaw": 1}),
            "ego.yaw",
        ),
        ("ego misspelled", json!({"velocty": [1.0, 0.0]}), "ego.velocty"),
    ] {
        cases.push(case(name, with_ego(e), 422, field));
    }

    // Features: the tensor's form, then its values against the raster's range.
    for (name, body, field) in [
        ("features not an object", json!({"features": 3, "ego": ego}), "features"),
        (
            "features without lidar",
            json!({"features": {}, "ego": ego}),
            "features.lidar_bev",
        ),
        (
            "features unknown tensor",
            json!({"features": {"lidar_bev": lidar, "radar": {}}, "ego": ego}),
            "features.radar",
        ),
        (
            "features camera, no camera model",
            json!({"features": {"lidar_bev": lidar, "camera": lidar}, "ego": ego}),
            "features.camera",
        ),
        (
            "features status",
            json!({"features": {"lidar_bev": lidar, "status": {}}, "ego": ego}),
            "features.status",
        ),
        (
            "lidar_bev wrong shape",
            feats(json!({"shape": [1, 2, 3], "data": ""})),
            "features.lidar_bev.shape",
        ),
        (
            "lidar_bev shape missing",
            feats(json!({"data": ""})),
            "features.lidar_bev.shape",
        ),
        (
            "lidar_bev zero dim",
            feats(json!({"shape": [0, 64, 64], "data": ""})),
            "features.lidar_bev.shape",
        ),
        (
            "lidar_bev 9 dims",
            feats(json!({"shape": [1, 1, 1, 1, 1, 1, 1, 1, 1], "data": ""})),
            "features.lidar_bev.shape",
        ),
        (
            "lidar_bev shape of strings",
            feats(json!({"shape": ["2"], "data": ""})),
            "features.lidar_bev.shape[0]",
        ),
        (
            "lidar_bev not base64",
            feats(json!({"shape": shape, "data": "%%%"})),
            "features.lidar_bev.data",
        ),
        (
            "lidar_bev short data",
            feats(json!({"shape": shape, "data": "AAAAAA=="})),
            "features.lidar_bev.data",
        ),
        (
            "lidar_bev data a number",
            feats(json!({"shape": shape, "data": 5})),
            "features.lidar_bev.data",
        ),
        (
            "lidar_bev dtype",
            feats(json!({"shape": shape, "data": lidar["data"], "dtype": "f64"})),
            "features.lidar_bev.dtype",
        ),
        (
            "lidar_bev unknown key",
            feats(json!({"shape": shape, "data": lidar["data"], "order": "C"})),
            "features.lidar_bev.order",
        ),
        ("lidar_bev NaN", data(f32::NAN), "features.lidar_bev.data"),
        ("lidar_bev infinity", data(f32::INFINITY), "features.lidar_bev.data"),
        ("lidar_bev 3e38", data(3e38), "features.lidar_bev.data"),
        ("lidar_bev -3e38", data(-3e38), "features.lidar_bev.data"),
        ("lidar_bev 1.5", data(1.5), "features.lidar_bev.data"),
        ("lidar_bev -0.01", data(-0.01), "features.lidar_bev.data"),
        ("lidar_bev 1e6", data(1e6), "features.lidar_bev.data"),
    ] {
        cases.push(case(name, body, 422, field));
    }

    // Sensors: the sweep's form, then every point against the limits.
    for (name, body, field) in [
        (
            "sensors without lidar",
            json!({"sensors": {}, "ego": ego}),
            "sensors.lidar",
        ),
        (
            "sensors unknown key",
            json!({"sensors": {"lidar": {"shape": [1, 3], "points": encode_f32(&[1.0, 0.0, 0.0])}, "radar": 1}, "ego": ego}),
            "sensors.radar",
        ),
        (
            "lidar 5 columns",
            sweep(json!([1, 5]), json!("")),
            "sensors.lidar.shape",
        ),
        (
            "lidar 3-d shape",
            sweep(json!([1, 3, 1]), json!("")),
            "sensors.lidar.shape",
        ),
        (
            "lidar over max_points",
            sweep(json!([600_000, 4]), json!("")),
            "sensors.lidar.shape",
        ),
        (
            "lidar points mismatch",
            sweep(json!([2, 3]), json!(encode_f32(&[1.0, 2.0, 0.5]))),
            "sensors.lidar.points",
        ),
        (
            "lidar points not a string",
            sweep(json!([1, 3]), json!([1, 2, 3])),
            "sensors.lidar.points",
        ),
        (
            "lidar points missing",
            json!({"sensors": {"lidar": {"shape": [1, 3]}}, "ego": ego}),
            "sensors.lidar.points",
        ),
        ("lidar point NaN", point(&[f32::NAN, 0.0, 0.0]), "sensors.lidar.points"),
        (
            "lidar point x 3e38",
            point(&[3e38, 0.0, 0.5]),
            "sensors.lidar.points[0]",
        ),
        (
            "lidar point y -1e6",
            point(&[0.0, -1e6, 0.5]),
            "sensors.lidar.points[0]",
        ),
        (
            "lidar point z 1e30",
            point(&[0.0, 0.0, 1e30]),
            "sensors.lidar.points[0]",
        ),
        (
            "lidar intensity 3e38",
            point(&[1.0, 0.0, 0.1, 3e38]),
            "sensors.lidar.points[0]",
        ),
        (
            "lidar intensity -1",
            point(&[1.0, 0.0, 0.1, -1.0]),
            "sensors.lidar.points[0]",
        ),
        (
            "lidar intensity 255",
            point(&[1.0, 0.0, 0.1, 255.0]),
            "sensors.lidar.points[0]",
        ),
        (
            "past_lidar, no past model",
            json!({"sensors": {"lidar": {"shape": [1, 3], "points": encode_f32(&[1.0, 0.0, 0.0])}, "past_lidar": {"shape": [1, 3], "points": encode_f32(&[1.0, 0.0, 0.0])}}, "ego": ego}),
            "sensors.past_lidar",
        ),
        (
            "camera, no camera model",
            json!({"sensors": {"lidar": {"shape": [1, 3], "points": encode_f32(&[1.0, 0.0, 0.0])}, "camera": "iVBO"}, "ego": ego}),
            "sensors.camera",
        ),
    ] {
        cases.push(case(name, body, 422, field));
    }

    // Scenes: misspelled keys at every level, types deep inside, structure, physics, size.
    let agents = scene["agents"].as_array().cloned().unwrap_or_default();
    let first_agent = agents
        .first()
        .cloned()
        .unwrap_or_else(|| agent(1, 4.0, state(10.0, 1.0)));
    let with_agent = |a: Value| scene_with(&scene, "agents", json!([a]));
    let ego_of = |e: Value| scene_with(&scene, "ego", e);
    // A map of its own, and so no route through the scene's lanes.
    let map_of = |m: Value| {
        let mut s = scene_with(&scene, "map", m);
        s["scene"]["route"] = json!([]);
        s
    };
    for (name, body, field) in [
        ("scene not an object", json!({"scene": 5}), "scene"),
        ("scene null", json!({"scene": null}), "scene"),
        ("scene without ego", json!({"scene": {"agents": []}}), "scene.ego"),
        ("scene ego a number", json!({"scene": {"ego": 5}}), "scene.ego"),
        (
            "scene with ego beside",
            json!({"scene": {"ego": {}}, "ego": ego}),
            "ego",
        ),
        (
            "scene misspelled key",
            scene_with(&scene, "agent", json!([])),
            "scene.agent",
        ),
        (
            "scene ego misspelled",
            ego_of(json!({"velocty": [20.0, 0.0]})),
            "scene.ego.velocty",
        ),
        (
            "scene ego pose extra",
            ego_of(json!({"pose": {"x": 0, "y": 0, "heading": 0, "z": 1}})),
            "scene.ego.pose.z",
        ),
        (
            "scene vehicle extra",
            ego_of(json!({"vehicle": {"wheelbase": 3, "width": 2, "front_length": 4, "rear_length": 1, "mass": 1}})),
            "scene.ego.vehicle.mass",
        ),
        (
            "scene vehicle partial",
            ego_of(json!({"vehicle": {"wheelbase": 3}})),
            "scene.ego.vehicle.width",
        ),
        (
            "scene history state extra",
            ego_of(json!({"history": [{"pose": pose(0.0, 0.0, 0.0), "speed": 3}]})),
            "scene.ego.history[0].speed",
        ),
        (
            "scene agent extra",
            with_agent(with(first_agent.clone(), "colour", json!("red"))),
            "scene.agents[0].colour",
        ),
        (
            "scene agent class",
            with_agent(with(first_agent.clone(), "class", json!("truck"))),
            "scene.agents[0].class",
        ),
        (
            "scene agent heading a string",
            with_agent(agent(1, 4.0, json!({"pose": {"x": 0, "y": 0, "heading": "north"}}))),
            "scene.agents[0].state.pose.heading",
        ),
        (
            "scene agent without id",
            with_agent(json!({"length": 4, "width": 2, "state": state(5.0, 0.0)})),
            "scene.agents[0].id",
        ),
        (
            "scene agent id negative",
            with_agent(with(first_agent.clone(), "id", json!(-1))),
            "scene.agents[0].id",
        ),
        (
            "scene map extra",
            map_of(json!({"lanes": [], "kerbs": []})),
            "scene.map.kerbs",
        ),
        (
            "scene lane extra",
            map_of(json!({"lanes": [with(lane(1, json!([[0, 0], [9, 0]])), "centreline", json!([]))]})),
            "scene.map.lanes[0].centreline",
        ),
        (
            "scene lane id a float",
            map_of(json!({"lanes": [with(lane(1, json!([[0, 0], [9, 0]])), "id", json!(1.5))]})),
            "scene.map.lanes[0].id",
        ),
        (
            "scene lane line type",
            map_of(json!({"lanes": [with(lane(1, json!([[0, 0], [9, 0]])), "left_line", json!("dotted"))]})),
            "scene.map.lanes[0].left_line",
        ),
        (
            "scene lane of one point",
            map_of(json!({"lanes": [lane(1, json!([[0, 0]]))]})),
            "scene.map.lanes[0].centerline",
        ),
        (
            "scene lane point of 3",
            map_of(json!({"lanes": [lane(1, json!([[0, 0, 0], [1, 0, 0]]))]})),
            "scene.map.lanes[0].centerline[0]",
        ),
        (
            "scene duplicate lane ids",
            map_of(json!({"lanes": [lane(1, json!([[0, 0], [9, 0]])), lane(1, json!([[9, 0], [19, 0]]))]})),
            "scene.map.lanes[1].id",
        ),
        (
            "scene unknown successor",
            map_of(json!({"lanes": [with(lane(1, json!([[0, 0], [9, 0]])), "successors", json!([7]))]})),
            "scene.map.lanes[0].successors",
        ),
        (
            "scene route unknown",
            scene_with(&scene, "route", json!([123_456])),
            "scene.route",
        ),
        (
            "scene polygon of 2",
            map_of(json!({"drivable": [[[0, 0], [1, 0]]]})),
            "scene.map.drivable[0]",
        ),
        (
            "scene tag unknown",
            scene_with(&scene, "tags", json!(["speeding"])),
            "scene.tags[0]",
        ),
        (
            "scene ego speed 1000",
            ego_of(json!({"velocity": [1000.0, 0.0]})),
            "scene.ego.velocity",
        ),
        (
            "scene ego speed 1e39",
            ego_of(json!({"velocity": [1e39, 0.0]})),
            "scene.ego.velocity",
        ),
        (
            "scene ego speed 3e38",
            ego_of(json!({"velocity": [0.0, 3e38]})),
            "scene.ego.velocity",
        ),
        (
            "scene ego acceleration 1e39",
            ego_of(json!({"acceleration": [1e39, 0.0]})),
            "scene.ego.acceleration",
        ),
        (
            "scene ego acceleration 40",
            ego_of(json!({"acceleration": [-40.0, 0.0]})),
            "scene.ego.acceleration",
        ),
        (
            "scene ego far away",
            ego_of(json!({"pose": pose(1e7, 0.0, 0.0)})),
            "scene.ego.pose",
        ),
        (
            "scene ego heading 1e30",
            ego_of(json!({"pose": pose(0.0, 0.0, 1e30)})),
            "scene.ego.pose.heading",
        ),
        (
            "scene ego vehicle 0 wide",
            ego_of(json!({"vehicle": {"wheelbase": 3, "width": 0, "front_length": 4, "rear_length": 1}})),
            "scene.ego.vehicle",
        ),
        (
            "scene ego vehicle 1 km long",
            ego_of(json!({"vehicle": {"wheelbase": 3, "width": 2, "front_length": 1000, "rear_length": 1}})),
            "scene.ego.vehicle.front_length",
        ),
        (
            "scene ego history speed",
            ego_of(json!({"history": [state(0.0, 0.0), state(1.0, 300.0)]})),
            "scene.ego.history[1].velocity",
        ),
        (
            "scene agent 3e38 away",
            with_agent(agent(1, 4.0, state(3e38, 0.0))),
            "scene.agents[0].state.pose",
        ),
        (
            "scene agent speed 1e39",
            with_agent(agent(1, 4.0, state(10.0, 1e39))),
            "scene.agents[0].state.velocity",
        ),
        (
            "scene agent 1e9 long",
            with_agent(agent(1, 1e9, state(10.0, 0.0))),
            "scene.agents[0].length",
        ),
        (
            "scene agent 0 long",
            with_agent(agent(1, 0.0, state(10.0, 0.0))),
            "scene.agents[0]",
        ),
        (
            "scene agent height 100",
            with_agent(with(agent(1, 4.0, state(10.0, 0.0)), "height", json!(100.0))),
            "scene.agents[0].height",
        ),
        (
            "scene agent future far",
            with_agent(with(
                agent(1, 4.0, state(10.0, 0.0)),
                "future",
                json!([state(1e8, 0.0)]),
            )),
            "scene.agents[0].future[0].pose",
        ),
        (
            "scene lane 3e38 long",
            map_of(json!({"lanes": [lane(1, json!([[0, 0], [3e38, 0]]))]})),
            "scene.map.lanes[0].centerline[1]",
        ),
        (
            "scene lane 300 wide",
            map_of(json!({"lanes": [with(lane(1, json!([[0, 0], [9, 0]])), "width", json!(300.0))]})),
            "scene.map.lanes[0].width",
        ),
        (
            "scene lane speed limit 1e5",
            map_of(json!({"lanes": [with(lane(1, json!([[0, 0], [9, 0]])), "speed_limit", json!(1e5))]})),
            "scene.map.lanes[0].speed_limit",
        ),
        (
            "scene crosswalk vertex 1e40",
            map_of(json!({"crosswalks": [[[0, 0], [1, 0], [0, 1e40]]]})),
            "scene.map.crosswalks[0][2]",
        ),
        (
            "scene too many agents",
            scene_with(
                &scene,
                "agents",
                json!((0..300)
                    .map(|i| agent(i, 4.0, state(i as f64, 0.0)))
                    .collect::<Vec<_>>()),
            ),
            "scene.agents",
        ),
        (
            "scene too long a history",
            ego_of(json!({"history": (0..101).map(|i| state(i as f64 * 0.1, 1.0)).collect::<Vec<_>>()})),
            "scene.ego.history",
        ),
        (
            "scene too many vertices",
            map_of(json!({"lanes": [lane(1, json!((0..50_001).map(|i| [i as f64 * 0.01, 0.0]).collect::<Vec<_>>()))]})),
            "scene.map",
        ),
    ] {
        cases.push(case(name, body, 422, field));
    }
    cases
}

/// Posts `c` and checks its refusal: never 5xx, the status, a JSON error naming the field, a
/// message. Returns what differs.
fn refusal_mismatch(s: &TestServer, runtime: &str, c: &Case) -> Option<String> {
    let r = s.post_raw("/v1/plan", Some("application/json"), &c.body);
    assert!(r.status < 500, "{runtime}, {}: {} {}", c.name, r.status, r.text());
    let v = match r.json() {
        Ok(v) => v,
        Err(e) => return Some(format!("{runtime}, {}: not a JSON error: {e}", c.name)),
    };
    let got = (r.status, v["error"]["field"].as_str().unwrap_or(""));
    let message = v["error"]["message"].as_str().unwrap_or("");
    (got != (c.status, c.field.as_str()) || message.is_empty()).then(|| {
        format!(
            "{runtime}, {}: expected {} {}, got {}",
            c.name,
            c.status,
            c.field,
            r.text()
        )
    })
}

#[test]
fn a_battery_of_bad_requests_is_refused_naming_the_field_in_tract_and_ort() {
    let m = files();
    let cases = battery(&m);
    assert!(cases.len() >= 100, "{} cases", cases.len());
    let sc = tisa_scenes::generate(3);
    let goods = [features_request(&sc, &m), sensors_request(&sc, &m), scene_request(&sc)];
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let s = TestServer::start(model(), kind, test_config());
        let wrong: Vec<String> = cases
            .iter()
            .filter_map(|c| refusal_mismatch(&s, kind.name(), c))
            .collect();
        assert!(
            wrong.is_empty(),
            "{} of {} cases:\n{}",
            wrong.len(),
            cases.len(),
            wrong.join("\n")
        );
        // Still serving, every input kind.
        for good in &goods {
            let r = s.post(good);
            assert_eq!(r.status, 200, "{}: {}", kind.name(), r.text());
        }
    }
}

#[test]
fn values_within_the_limits_plan_on_both_runtimes() {
    // The edges of the accepted ranges are accepted, and plan a finite first pose near the ego.
    let m = files();
    let sc = tisa_scenes::generate(3);
    let limits = RequestLimits::default();
    let top = limits.max_speed;
    let mut scene = scene_request(&sc);
    scene["scene"]["ego"]["velocity"] = json!([top, 0.0]);
    scene["scene"]["ego"]["acceleration"] = json!([0.0, -limits.max_accel]);
    let mut feats = features_request(&sc, &m);
    feats["ego"]["velocity"] = json!([top, 0.0]);
    let n = m.manifest.config.bev.channels() * m.manifest.config.bev.size * m.manifest.config.bev.size;
    let ones = with(
        feats.clone(),
        "features",
        json!({"lidar_bev": {"shape": feats["features"]["lidar_bev"]["shape"], "data": encode_f32(&vec![1.0; n])}}),
    );
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let s = TestServer::start(model(), kind, test_config());
        for body in [&scene, &feats, &ones] {
            let r = s.post(body);
            assert_eq!(r.status, 200, "{}: {}", kind.name(), r.text());
            let p: PlanReply = serde_json::from_slice(&r.body).expect("a plan");
            let first = p.plan.poses[0];
            let x = first[0];
            assert!(
                x.is_finite() && x.abs() <= top * 0.5 + 10.0,
                "{}: first pose {first:?}",
                kind.name()
            );
        }
    }
}

/// One raw exchange: `head` (the request line and headers, without the blank line) and no body.
fn raw(addr: SocketAddr, head: &str) -> HttpResponse {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(30))).expect("timeout");
    s.write_all(format!("{head}\r\n\r\n").as_bytes()).expect("write");
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    parse_response(&out).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out)))
}

#[test]
fn the_http_layer_refuses_long_uris_and_large_heads_with_a_json_error() {
    let s = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let addr = s.addr;
    let host = format!("Host: {addr}\r\nConnection: close");
    let long_uri = format!("GET /healthz?{} HTTP/1.1\r\n{host}", "a".repeat(10_000));
    let many: String = (0..80).map(|i| format!("\r\nX-Header-{i}: {i}")).collect();
    let big = format!("\r\nX-Big: {}", "b".repeat(20_000));
    for (name, head, status, field) in [
        ("a 10 kB URI", long_uri, 414, "uri"),
        (
            "80 headers",
            format!("GET /healthz HTTP/1.1\r\n{host}{many}"),
            431,
            "headers",
        ),
        (
            "a 20 kB header",
            format!("GET /healthz HTTP/1.1\r\n{host}{big}"),
            431,
            "headers",
        ),
        (
            "a long URI on the plan route",
            format!("POST /v1/plan?{} HTTP/1.1\r\n{host}", "q".repeat(9000)),
            414,
            "uri",
        ),
    ] {
        let r = raw(addr, &head);
        let v = r.json().unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            (r.status, v["error"]["field"].as_str()),
            (status, Some(field)),
            "{name}"
        );
        assert_eq!(r.header("content-type"), Some("application/json"), "{name}");
    }
    // What hyper refuses itself, before the server sees a request: still a 4xx, and still serving.
    for (name, head) in [
        ("a garbage request line", "GARBAGE\u{1}LINE".to_string()),
        ("a 70 kB URI", format!("GET /{} HTTP/1.1\r\n{host}", "a".repeat(70_000))),
    ] {
        let r = raw(addr, &head);
        assert!((400..500).contains(&r.status), "{name}: {}", r.status);
    }
    assert_eq!(s.get("/healthz").status, 200);
}

/// How long it takes is measured by `cargo bench --bench plan` (`scene_at_the_limits`), which
/// fails when the server's part is not well under its deadline.
#[test]
fn a_scene_at_the_size_limits_is_planned_and_counts_against_max_in_flight() {
    let limits = RequestLimits::default();
    let body = largest_scene_request(&limits);
    let deadline = test_config().request_timeout;
    let mut prepare_ms = f64::INFINITY;
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let s = TestServer::start(model(), kind, test_config());
        let t = Instant::now();
        let r = s.post(&body);
        let took = t.elapsed();
        assert_eq!(r.status, 200, "{}: {}", kind.name(), r.text());
        let timing = r.json().expect("a plan")["timing_ms"].clone();
        let (decode, features) = (
            timing["decode"].as_f64().unwrap_or(f64::NAN),
            timing["features"].as_f64().unwrap_or(f64::NAN),
        );
        println!(
            "{}: the largest scene ({} bytes) planned in {took:?}: parsed and checked in {decode:.0} ms, rendered in {features:.0} ms",
            kind.name(),
            body.to_string().len()
        );
        prepare_ms = prepare_ms.min(decode + features);
    }
    // One place in flight and a deadline at half the parsing and rendering: the request is
    // answered 504, and its work keeps the place until it stops, so a request right behind it is
    // 503; soon after, the place is free again.
    let config = ServerConfig {
        max_in_flight: 1,
        request_timeout: Duration::from_secs_f64((prepare_ms / 2e3).max(0.005)),
        ..test_config()
    };
    let s = TestServer::start(model(), RuntimeKind::Tract, config);
    let r = s.post(&body);
    assert_eq!(r.status, 504, "{}", r.text());
    let small = json!({"scene": {"ego": {}}});
    let behind = s.post(&small);
    assert_eq!(behind.status, 503, "{}", behind.text());
    let t = Instant::now();
    let freed = loop {
        let r = s.post(&small);
        if r.status != 503 || t.elapsed() > deadline {
            break r;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(
        freed.status == 200 || freed.status == 504,
        "{}: {}",
        freed.status,
        freed.text()
    );
    assert!(
        t.elapsed().as_secs_f64() * 1e3 < prepare_ms + 1000.0,
        "the place came back after {:?}",
        t.elapsed()
    );
}

#[test]
fn a_body_over_the_limit_is_refused_by_its_length_before_it_is_read() {
    let s = TestServer::start(
        model(),
        RuntimeKind::Tract,
        ServerConfig {
            max_body_bytes: 1 << 20,
            ..test_config()
        },
    );
    // A Content-Length of 1 GiB and no body at all: answered at once.
    let head = format!(
        "POST /v1/plan HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}",
        s.addr,
        1u64 << 30
    );
    let t = Instant::now();
    let r = raw(s.addr, &head);
    assert_eq!(r.status, 413, "{}", r.text());
    assert_eq!(r.json().expect("JSON")["error"]["field"], "body");
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
    assert!(RequestLimits::default().body_bytes() < 64 << 20);
}
