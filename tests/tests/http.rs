//! End to end over real HTTP on 127.0.0.1: the tiny model trained and exported by the fixture,
//! served by tisa-server in tract and ONNX Runtime.

use serde_json::{json, Value};
use std::path::Path;
use std::time::{Duration, Instant};
use tisa_e2e::fixture;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::requests::{features_request, scene_request, sensors_request, with};
use tisa_runtime::{ModelFiles, RuntimeKind};
use tisa_server::config::ServerConfig;
use tisa_server::http::response::PlanReply;

fn model() -> &'static Path {
    fixture::model_dir(Path::new(env!("CARGO_TARGET_TMPDIR")))
}

fn files() -> ModelFiles {
    ModelFiles::load(model()).expect("fixture model loads")
}

fn reply(r: &tisa_server::http::client::HttpResponse) -> PlanReply {
    assert_eq!(r.status, 200, "{}", r.text());
    serde_json::from_slice(&r.body).unwrap_or_else(|e| panic!("{e}: {}", r.text()))
}

fn check_plan(p: &PlanReply, steps: usize) {
    assert_eq!(p.plan.poses.len(), steps);
    assert_eq!(p.plan.speeds.len(), steps);
    assert_eq!(p.plan.actions.len(), steps);
    assert!(p.plan.poses.iter().flatten().all(|v| v.is_finite()));
    assert!(p.plan.speeds.iter().all(|v| *v >= 0.0));
    assert!(p.plan.log_prob.is_finite() && p.plan.log_prob <= 0.0);
}

fn scene() -> tisa_scenes::Scene {
    tisa_scenes::generate(3)
}

#[test]
fn a_plan_of_t_poses_for_each_input_kind_and_the_same_plan_from_each() {
    let m = files();
    let steps = m.manifest.horizon.steps;
    let s = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let sc = scene();
    let plans: Vec<PlanReply> = [scene_request(&sc), sensors_request(&sc, &m), features_request(&sc, &m)]
        .iter()
        .map(|b| reply(&s.post(b)))
        .collect();
    for (p, kind) in plans.iter().zip(["scene", "sensors", "features"]) {
        check_plan(p, steps);
        assert_eq!(p.input, kind);
        assert_eq!(p.runtime, "tract");
        assert_eq!(p.model_id, m.manifest.model_id);
        assert_eq!(p.timing_ms.steps.len(), steps);
    }
    assert_eq!(plans[0].plan.action_indices, plans[1].plan.action_indices);
    assert_eq!(plans[0].plan.action_indices, plans[2].plan.action_indices);
    assert_eq!(plans[0].plan.poses, plans[2].plan.poses);
    // The old path answers too.
    reply(&s.post_raw(
        "/plan",
        Some("application/json"),
        features_request(&sc, &m).to_string().as_bytes(),
    ));
}

#[test]
fn tract_and_ort_give_the_same_greedy_plan() {
    let m = files();
    let tract = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let ort = TestServer::start(model(), RuntimeKind::Ort, test_config());
    for seed in [1u64, 4, 7] {
        let body = features_request(&tisa_scenes::generate(seed), &m);
        let a = reply(&tract.post(&body));
        let b = reply(&ort.post(&body));
        assert_eq!(b.runtime, "ort");
        assert_eq!(a.plan.action_indices, b.plan.action_indices, "scene {seed}");
        assert_eq!(a.plan.poses, b.plan.poses);
        assert!(
            (a.plan.log_prob - b.plan.log_prob).abs() < 1e-3,
            "{} vs {}",
            a.plan.log_prob,
            b.plan.log_prob
        );
    }
}

#[test]
fn the_same_seed_gives_the_same_sampled_plan() {
    let m = files();
    let s = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let base = features_request(&scene(), &m);
    let sampled = |seed: u64| {
        let body = with(
            with(with(base.clone(), "samples", json!(8)), "temperature", json!(3.0)),
            "seed",
            json!(seed),
        );
        reply(&s.post(&body))
    };
    let (a, b, c) = (sampled(11), sampled(11), sampled(12));
    let cands = |p: &PlanReply| p.candidates.clone().expect("candidates when samples > 1");
    assert_eq!(cands(&a).len(), 8);
    assert_eq!(cands(&a), cands(&b));
    assert_eq!(a.best, b.best);
    let indices = |p: &PlanReply| cands(p).iter().map(|c| c.action_indices.clone()).collect::<Vec<_>>();
    assert_ne!(indices(&a), indices(&c), "another seed, other samples");
    assert_eq!(a.sampling.mode, "sample");
    let best = &cands(&a)[a.best];
    assert!(cands(&a).iter().all(|c| c.log_prob <= best.log_prob));
    assert_eq!(a.plan.action_indices, best.action_indices);
}

/// `body` asking for the best-scored of `samples` candidates.
fn scored(body: Value, samples: usize) -> Value {
    with(with(body, "select", json!("score")), "samples", json!(samples))
}

#[test]
fn scored_selection_returns_the_greedy_plan_when_every_candidate_scores_the_same() {
    let s = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let sc = scene();
    let greedy = reply(&s.post(&scene_request(&sc)));
    // At temperature 0 every candidate is the greedy plan: equal scores, and the first wins.
    let same = reply(&s.post(&with(scored(scene_request(&sc), 6), "temperature", json!(0.0))));
    assert_eq!(same.selection.rule, "score");
    let scores = same.selection.scores.as_ref().expect("scores with select: score");
    assert_eq!(scores.len(), 6);
    assert!(scores.windows(2).all(|w| w[0] == w[1]), "{scores:?}");
    assert_eq!(same.best, 0);
    assert_eq!(same.plan.action_indices, greedy.plan.action_indices);
    assert!(same.timing_ms.scoring > 0.0);
    assert_eq!(greedy.selection.rule, "likelihood");
    assert!(greedy.selection.scores.is_none());
    // Sampled, the first candidate is still the greedy plan, and the plan the best-scored.
    let sampled = reply(&s.post(&scored(scene_request(&sc), 16)));
    let candidates = sampled.candidates.as_ref().expect("candidates");
    assert_eq!(candidates[0].action_indices, greedy.plan.action_indices);
    let scores = sampled.selection.scores.as_ref().expect("scores");
    let best = scores[sampled.best].pdms;
    assert!(scores.iter().all(|c| c.pdms <= best));
    assert!(
        scores.iter().take(sampled.best).all(|c| c.pdms < best),
        "ties go to the first"
    );
    assert_eq!(sampled.plan, candidates[sampled.best]);
}

#[test]
fn scored_selection_gives_the_same_plan_in_tract_and_ort_and_from_a_scene_beside_the_features() {
    let m = files();
    let tract = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let ort = TestServer::start(model(), RuntimeKind::Ort, test_config());
    for seed in [1u64, 4, 7] {
        let sc = tisa_scenes::generate(seed);
        let body = with(scored(scene_request(&sc), 16), "seed", json!(seed));
        let a = reply(&tract.post(&body));
        let b = reply(&ort.post(&body));
        assert_eq!(a.best, b.best, "scene {seed}");
        assert_eq!(a.plan.action_indices, b.plan.action_indices, "scene {seed}");
        let pdms = |p: &PlanReply| {
            p.selection
                .scores
                .as_ref()
                .map(|s| s.iter().map(|c| c.pdms).collect::<Vec<_>>())
        };
        assert_eq!(pdms(&a), pdms(&b));
        // The features rendered from the same scene, the scene beside them to score against.
        let beside = with(
            with(scored(features_request(&sc, &m), 16), "seed", json!(seed)),
            "scene",
            scene_request(&sc)["scene"].clone(),
        );
        let c = reply(&tract.post(&beside));
        assert_eq!(c.input, "features");
        assert_eq!((c.best, &c.plan.action_indices), (a.best, &a.plan.action_indices));
    }
}

#[test]
fn bad_requests_get_their_4xx_naming_the_field_and_the_server_stays_up() {
    let m = files();
    let config = ServerConfig {
        max_body_bytes: 4 << 20,
        ..test_config()
    };
    let s = TestServer::start(model(), RuntimeKind::Tract, config);
    let good = features_request(&scene(), &m);
    let ego = good["ego"].clone();
    let lidar = good["features"]["lidar_bev"].clone();
    let shape = lidar["shape"].clone();
    let n: usize = shape
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_u64().unwrap() as usize)
        .product();
    let nan = tisa_server::http::json_fields::encode_f32(&vec![f32::NAN; n]);
    let feats = |l: Value| json!({"features": {"lidar_bev": l}, "ego": ego});
    let with_ego = |e: Value| with(good.clone(), "ego", e);
    let pts =
        |shape: Value, points: Value| json!({"sensors": {"lidar": {"shape": shape, "points": points}}, "ego": ego});
    let one_point = tisa_server::http::json_fields::encode_f32(&[1.0, 2.0, 0.5]);
    let cases: Vec<(&str, Value, u16, &str)> = vec![
        ("array body", json!([1, 2]), 422, "body"),
        ("string body", json!("plan"), 422, "body"),
        (
            "unknown top-level field",
            with(good.clone(), "colour", json!("red")),
            422,
            "colour",
        ),
        ("no input", json!({"ego": ego}), 422, "input"),
        (
            "two inputs",
            with(good.clone(), "scene", json!({"ego": {}})),
            422,
            "scene",
        ),
        ("samples 0", with(good.clone(), "samples", json!(0)), 422, "samples"),
        (
            "samples too many",
            with(good.clone(), "samples", json!(100_000)),
            422,
            "samples",
        ),
        (
            "samples fractional",
            with(good.clone(), "samples", json!(1.5)),
            422,
            "samples",
        ),
        (
            "samples string",
            with(good.clone(), "samples", json!("4")),
            422,
            "samples",
        ),
        (
            "temperature negative",
            with(good.clone(), "temperature", json!(-0.5)),
            422,
            "temperature",
        ),
        (
            "temperature huge",
            with(good.clone(), "temperature", json!(1e9)),
            422,
            "temperature",
        ),
        (
            "temperature string",
            with(good.clone(), "temperature", json!("hot")),
            422,
            "temperature",
        ),
        ("top_k negative", with(good.clone(), "top_k", json!(-1)), 422, "top_k"),
        (
            "top_k beyond the vocabulary",
            with(good.clone(), "top_k", json!(8193)),
            422,
            "top_k",
        ),
        ("seed negative", with(good.clone(), "seed", json!(-7)), 422, "seed"),
        ("seed null", with(good.clone(), "seed", Value::Null), 422, "seed"),
        ("ego missing", json!({"features": good["features"]}), 422, "ego"),
        ("ego not an object", with_ego(json!([5, 0])), 422, "ego[0]"),
        (
            "ego velocity missing",
            with_ego(json!({"command": "left"})),
            422,
            "ego.velocity",
        ),
        (
            "ego velocity length",
            with_ego(json!({"velocity": [1.0, 2.0, 3.0]})),
            422,
            "ego.velocity",
        ),
        (
            "ego velocity not numbers",
            with_ego(json!({"velocity": ["a", 0]})),
            422,
            "ego.velocity[0]",
        ),
        (
            "ego velocity out of range",
            with_ego(json!({"velocity": [500.0, 0.0]})),
            422,
            "ego.velocity",
        ),
        (
            "ego acceleration",
            with_ego(json!({"velocity": [1.0, 0.0], "acceleration": [1.0]})),
            422,
            "ego.acceleration",
        ),
        (
            "ego command",
            with_ego(json!({"velocity": [1.0, 0.0], "command": "backwards"})),
            422,
            "ego.command",
        ),
        (
            "ego unknown field",
            with_ego(json!({"velocity": [1.0, 0.0], "yaw": 1})),
            422,
            "ego.yaw",
        ),
        (
            "features not an object",
            json!({"features": 3, "ego": ego}),
            422,
            "features",
        ),
        (
            "features without lidar",
            json!({"features": {}, "ego": ego}),
            422,
            "features.lidar_bev",
        ),
        (
            "features unknown tensor",
            json!({"features": {"lidar_bev": lidar, "radar": {}}, "ego": ego}),
            422,
            "features.radar",
        ),
        (
            "features camera on a camera-less model",
            json!({"features": {"lidar_bev": lidar, "camera": lidar}, "ego": ego}),
            422,
            "features.camera",
        ),
        (
            "features status",
            json!({"features": {"lidar_bev": lidar, "status": lidar}, "ego": ego}),
            422,
            "features.status",
        ),
        (
            "lidar_bev wrong shape",
            feats(json!({"shape": [1, 2, 3], "data": ""})),
            422,
            "features.lidar_bev.shape",
        ),
        (
            "lidar_bev shape missing",
            feats(json!({"data": ""})),
            422,
            "features.lidar_bev.shape",
        ),
        (
            "lidar_bev zero dim",
            feats(json!({"shape": [0, 64, 64], "data": ""})),
            422,
            "features.lidar_bev.shape",
        ),
        (
            "lidar_bev not base64",
            feats(json!({"shape": shape, "data": "%%%"})),
            422,
            "features.lidar_bev.data",
        ),
        (
            "lidar_bev short data",
            feats(json!({"shape": shape, "data": "AAAAAA=="})),
            422,
            "features.lidar_bev.data",
        ),
        (
            "lidar_bev NaN",
            feats(json!({"shape": shape, "data": nan})),
            422,
            "features.lidar_bev.data",
        ),
        (
            "lidar_bev dtype",
            feats(json!({"shape": shape, "data": lidar["data"], "dtype": "f64"})),
            422,
            "features.lidar_bev.dtype",
        ),
        (
            "sensors without lidar",
            json!({"sensors": {}, "ego": ego}),
            422,
            "sensors.lidar",
        ),
        (
            "lidar 5 columns",
            pts(json!([1, 5]), json!("")),
            422,
            "sensors.lidar.shape",
        ),
        (
            "lidar 3-d shape",
            pts(json!([1, 3, 1]), json!("")),
            422,
            "sensors.lidar.shape",
        ),
        (
            "lidar points mismatch",
            pts(json!([2, 3]), json!(one_point)),
            422,
            "sensors.lidar.points",
        ),
        (
            "lidar points not a string",
            pts(json!([1, 3]), json!([1, 2, 3])),
            422,
            "sensors.lidar.points",
        ),
        (
            "camera on a camera-less model",
            json!({"sensors": {"lidar": {"shape": [1, 3], "points": one_point}, "camera": "iVBO"}, "ego": ego}),
            422,
            "sensors.camera",
        ),
        ("scene not a scene", json!({"scene": {"ego": 5}}), 422, "scene.ego"),
        (
            "scene with a bad lane",
            json!({"scene": {"ego": {}, "map": {"lanes": [{"id": 1, "centerline": [[0.0, 0.0]], "width": 3.5}]}}}),
            422,
            "scene.map.lanes[0].centerline",
        ),
        ("scene with ego", json!({"scene": {"ego": {}}, "ego": ego}), 422, "ego"),
    ];
    assert!(cases.len() >= 30);
    for (name, body, status, field) in &cases {
        let r = s.post(body);
        let v = r.json().unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            (r.status, v["error"]["field"].as_str().unwrap_or("")),
            (*status, *field),
            "{name}: {}",
            r.text()
        );
        assert!(v["error"]["message"].as_str().is_some_and(|m| !m.is_empty()), "{name}");
    }
    // Transport-level refusals.
    type RawCase<'a> = (&'a str, &'a str, Option<&'a str>, Vec<u8>, u16, &'a str);
    let raw: Vec<RawCase> = vec![
        (
            "not JSON",
            "/v1/plan",
            Some("application/json"),
            b"{\"features\": ".to_vec(),
            400,
            "body",
        ),
        (
            "no content type",
            "/v1/plan",
            None,
            good.to_string().into_bytes(),
            415,
            "content-type",
        ),
        (
            "text content type",
            "/v1/plan",
            Some("text/plain"),
            good.to_string().into_bytes(),
            415,
            "content-type",
        ),
        (
            "body over the limit",
            "/v1/plan",
            Some("application/json"),
            vec![b' '; 5 << 20],
            413,
            "body",
        ),
        (
            "unknown route",
            "/v2/plan",
            Some("application/json"),
            b"{}".to_vec(),
            404,
            "path",
        ),
    ];
    for (name, path, ct, body, status, field) in raw {
        let r = s.post_raw(path, ct, &body);
        let v = r.json().unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            (r.status, v["error"]["field"].as_str().unwrap_or("")),
            (status, field),
            "{name}: {}",
            r.text()
        );
    }
    let r = s.get("/v1/plan");
    assert_eq!(r.status, 405);
    assert_eq!(s.get("/healthz").json().unwrap()["status"], "ok");
    reply(&s.post(&good));
    let metrics = s.get("/metrics").text();
    assert!(
        metrics.contains("tisa_requests_total{route=\"/v1/plan\",status=\"422\"}"),
        "{metrics}"
    );
}

#[test]
fn the_concurrency_limit_answers_503_with_retry_after() {
    let m = files();
    let config = ServerConfig {
        max_in_flight: 1,
        workers: 1,
        ..test_config()
    };
    let s = TestServer::start(model(), RuntimeKind::Tract, config);
    let heavy = with(features_request(&scene(), &m), "samples", json!(256));
    let body = heavy.to_string();
    let addr = s.addr;
    let answers: Vec<tisa_server::http::client::HttpResponse> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..12)
            .map(|_| {
                sc.spawn(|| tisa_server::http::client::post_json(addr, "/v1/plan", body.as_bytes()).expect("answer"))
            })
            .collect();
        hs.into_iter().map(|h| h.join().expect("client thread")).collect()
    });
    let busy: Vec<_> = answers.iter().filter(|r| r.status == 503).collect();
    assert!(
        !busy.is_empty(),
        "statuses {:?}",
        answers.iter().map(|r| r.status).collect::<Vec<_>>()
    );
    assert!(answers.iter().all(|r| r.status == 200 || r.status == 503));
    for r in busy {
        assert_eq!(r.header("retry-after"), Some("1"));
        assert_eq!(r.json().unwrap()["error"]["field"], "request");
    }
    assert_eq!(s.get("/healthz").status, 200);
    reply(&s.post(&features_request(&scene(), &m)));
}

#[test]
fn a_plan_over_the_time_limit_is_504() {
    let m = files();
    let config = ServerConfig {
        request_timeout: Duration::from_millis(1),
        ..test_config()
    };
    let s = TestServer::start(model(), RuntimeKind::Tract, config);
    let r = s.post(&with(features_request(&scene(), &m), "samples", json!(256)));
    assert_eq!(r.status, 504, "{}", r.text());
    assert_eq!(r.json().unwrap()["error"]["field"], "request");
    assert_eq!(s.get("/healthz").status, 200);
}

#[test]
fn shutdown_drains_the_requests_in_flight() {
    let m = files();
    let s = TestServer::start(
        model(),
        RuntimeKind::Tract,
        ServerConfig {
            workers: 1,
            ..test_config()
        },
    );
    let addr = s.addr;
    let heavy = with(features_request(&scene(), &m), "samples", json!(256)).to_string();
    let app = s.app.clone();
    let client = std::thread::spawn(move || tisa_server::http::client::post_json(addr, "/v1/plan", heavy.as_bytes()));
    let t = Instant::now();
    while app.metrics.in_flight() == 0 && t.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(app.metrics.in_flight() > 0, "the request never arrived");
    s.shutdown().expect("graceful shutdown");
    let r = client
        .join()
        .expect("client")
        .expect("the in-flight request is answered");
    let p = reply(&r);
    assert_eq!(p.candidates.map(|c| c.len()), Some(256));
    assert!(
        tisa_server::http::client::get(addr, "/healthz").is_err(),
        "the server stopped listening"
    );
}

#[test]
fn model_manifest_metrics_and_openapi() {
    let m = files();
    let s = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let v = s.get("/v1/model").json().unwrap();
    assert_eq!(v["model_id"], m.manifest.model_id.as_str());
    assert_eq!(v["graphs"]["step"]["file"], "step.onnx");
    let h = s.get("/healthz").json().unwrap();
    assert_eq!(
        (h["status"].as_str(), h["runtime"].as_str()),
        (Some("ok"), Some("tract"))
    );
    reply(&s.post(&features_request(&scene(), &m)));
    let r = s.get("/metrics");
    assert!(r.header("content-type").unwrap_or("").starts_with("text/plain"));
    let text = r.text();
    for needle in [
        "tisa_requests_total{route=\"/v1/plan\",status=\"200\"} 1",
        "tisa_stage_seconds_count{stage=\"step\"} 8",
        "tisa_in_flight",
        "tisa_stage_seconds_bucket{stage=\"encoder\"",
    ] {
        assert!(text.contains(needle), "{needle} in\n{text}");
    }
    let o = s.get("/openapi.json").json().unwrap();
    assert!(o["paths"]["/v1/plan"]["post"].is_object());
}

#[test]
fn render_draws_the_encoder_inputs_that_a_plan_request_would_get() {
    let m = files();
    let s = TestServer::start(model(), RuntimeKind::Tract, test_config());
    let sc = scene();
    let render = |body: &Value| {
        let r = s.post_raw("/v1/render", Some("application/json"), body.to_string().as_bytes());
        assert_eq!(r.status, 200, "{}", r.text());
        assert_eq!(r.header("content-type"), Some("image/png"));
        image::load_from_memory_with_format(&r.body, image::ImageFormat::Png)
            .expect("a PNG")
            .to_rgb8()
    };
    // The scene as the plan route renders it, drawn.
    let (input, _) = tisa_server::inputs::scene::render_scene_until(&sc, &m, &|| false).unwrap();
    let want = tisa_server::http::render::input_picture(&input).unwrap();
    let from_scene = render(&scene_request(&sc));
    assert_eq!(from_scene, want);
    // The features of the same scene are the same tensors; the sensors give a picture as large.
    assert_eq!(render(&features_request(&sc, &m)), want);
    assert_eq!(render(&sensors_request(&sc, &m)).dimensions(), want.dimensions());
    let bev = &input.lidar_bev.shape;
    let gaps = (bev[1] as u32 - 1) * tisa_server::http::render::GAP;
    assert!(want.width() >= bev[1] as u32 * bev[3] as u32 + gaps && want.height() >= bev[2] as u32);
    assert!(
        want.pixels().any(|p| p.0 != [0, 0, 0] && p.0 != [255, 255, 255]),
        "an empty raster"
    );
    // A bad request is refused as the plan route refuses it, and counted under its route.
    let r = s.post_raw(
        "/v1/render",
        Some("application/json"),
        br#"{"scene": {"ego": {"velocty": [1, 0]}}}"#,
    );
    assert_eq!(r.status, 422, "{}", r.text());
    assert!(r.json().unwrap()["error"]["field"]
        .as_str()
        .unwrap_or("")
        .starts_with("scene"));
    let metrics = s.get("/metrics").text();
    assert!(
        metrics.contains("tisa_requests_total{route=\"/v1/render\",status=\"200\"} 3"),
        "{metrics}"
    );
    let o = s.get("/openapi.json").json().unwrap();
    assert!(o["paths"]["/v1/render"]["post"]["responses"]["200"]["content"]["image/png"].is_object());
}

#[test]
fn a_model_whose_files_do_not_match_the_manifest_is_refused_naming_the_file() {
    let src = model();
    let bad = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("tisa-e2e-tampered-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&bad);
    std::fs::create_dir_all(&bad).unwrap();
    for f in ["encoder.onnx", "step.onnx", "decoder_full.onnx", "manifest.json"] {
        std::fs::copy(src.join(f), bad.join(f)).unwrap();
    }
    let mut step = std::fs::read(bad.join("step.onnx")).unwrap();
    let last = step.len() - 1;
    step[last] ^= 0x5a;
    std::fs::write(bad.join("step.onnx"), step).unwrap();
    let e = ModelFiles::load(&bad).unwrap_err().to_string();
    assert!(e.contains("step.onnx") && e.contains("SHA-256"), "{e}");
    std::fs::remove_dir_all(&bad).unwrap();
}
