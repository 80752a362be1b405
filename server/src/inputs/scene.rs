//! The structured `scene` input: a tisa-scenes `Scene` (ego, agents as oriented boxes with
//! velocity, lanes as centreline polylines with widths and successors, drivable polygons),
//! rendered with the same sensor model as training: the LiDAR sweep of `tisa_scenes::lidar`
//! through `tisa_core`'s BEV builder, the camera of `tisa_scenes::camera`, the status of
//! `tisa_scenes::example::status`. These are the sensor parts of `build_example`, which
//! itself also needs the expert future for labels, a scene at serving time has none.

use super::error::InputError;
use super::status::status_tensor;
use crate::limits::RequestLimits;
use tisa_core::status::StatusVector;
use tisa_core::Pose2;
use tisa_runtime::{EncoderInput, ModelFiles, Tensor};
use tisa_scenes::example::ExampleConfig;
use tisa_scenes::{Scene, SceneError, TrackState};

/// Checks a parsed scene: first its size against the limits (which bound what rendering and
/// scoring it cost), then what `Scene::validate` asks (finite, ids, successors, route), then
/// every number against the physical limits. Errors name the field under `scene`.
pub fn check_scene(scene: &Scene, limits: &RequestLimits) -> Result<(), InputError> {
    check_size(scene, limits)?;
    scene.validate().map_err(|e| match e {
        SceneError::Invalid { field, reason } => InputError::invalid(format!("scene.{field}"), reason),
        other => InputError::invalid("scene", other.to_string()),
    })?;
    check_physics(scene, limits)
}

fn check_size(scene: &Scene, l: &RequestLimits) -> Result<(), InputError> {
    let count = RequestLimits::count;
    count("scene.agents", scene.agents.len(), l.max_agents, "max_agents")?;
    count("scene.map.lanes", scene.map.lanes.len(), l.max_lanes, "max_lanes")?;
    count("scene.route", scene.route.len(), l.max_lanes, "max_lanes")?;
    let m = &scene.map;
    let polygons = [&m.drivable, &m.crosswalks, &m.intersections];
    let n_polygons: usize = polygons.iter().map(|p| p.len()).sum();
    count(
        "scene.map",
        n_polygons,
        l.max_polygons,
        "max_polygons (drivable, crosswalks and intersections)",
    )?;
    let vertices = m.lanes.iter().map(|l| l.centerline.len()).sum::<usize>()
        + polygons.iter().flat_map(|p| p.iter()).map(Vec::len).sum::<usize>();
    count(
        "scene.map",
        vertices,
        l.max_vertices,
        "max_vertices (centreline and polygon points)",
    )?;
    let tracks = [("scene.ego", &scene.ego.history, &scene.ego.future)]
        .into_iter()
        .map(|(f, h, fu)| (f.to_string(), h, fu))
        .chain(
            scene
                .agents
                .iter()
                .enumerate()
                .map(|(i, a)| (format!("scene.agents[{i}]"), &a.history, &a.future)),
        );
    for (field, history, future) in tracks {
        count(
            &format!("{field}.history"),
            history.len(),
            l.max_track_states,
            "max_track_states",
        )?;
        count(
            &format!("{field}.future"),
            future.len(),
            l.max_track_states,
            "max_track_states",
        )?;
    }
    Ok(())
}

fn check_pose(l: &RequestLimits, field: &str, p: &Pose2) -> Result<(), InputError> {
    l.position(field, p.x, p.y)?;
    named(|f| l.heading(f, p.heading), || format!("{field}.heading"))
}

/// Runs `check` on a value of a long list; the field's name (a `format!` per state or point) is
/// built only for the value that fails, so valid input costs no allocation per element.
fn named(check: impl Fn(&str) -> Result<(), InputError>, name: impl FnOnce() -> String) -> Result<(), InputError> {
    check("").or_else(|_| check(&name()))
}

fn check_states(l: &RequestLimits, field: &str, states: &[TrackState]) -> Result<(), InputError> {
    for (i, s) in states.iter().enumerate() {
        named(|f| check_pose(l, f, &s.pose), || format!("{field}[{i}].pose"))?;
        named(|f| l.velocity(f, s.velocity), || format!("{field}[{i}].velocity"))?;
    }
    Ok(())
}

fn check_points(l: &RequestLimits, field: &str, points: &[[f64; 2]]) -> Result<(), InputError> {
    for (i, p) in points.iter().enumerate() {
        named(|f| l.position(f, p[0], p[1]), || format!("{field}[{i}]"))?;
    }
    Ok(())
}

fn check_physics(scene: &Scene, l: &RequestLimits) -> Result<(), InputError> {
    let e = &scene.ego;
    check_pose(l, "scene.ego.pose", &e.pose)?;
    l.velocity("scene.ego.velocity", e.velocity)?;
    l.acceleration("scene.ego.acceleration", e.acceleration)?;
    let v = &e.vehicle;
    for (name, x) in [
        ("wheelbase", v.wheelbase),
        ("width", v.width),
        ("front_length", v.front_length),
    ] {
        l.size(&format!("scene.ego.vehicle.{name}"), x)?;
    }
    // The rear bumper may sit at the axle.
    if v.rear_length != 0.0 {
        l.size("scene.ego.vehicle.rear_length", v.rear_length)?;
    }
    check_states(l, "scene.ego.history", &e.history)?;
    check_states(l, "scene.ego.future", &e.future)?;
    for (i, a) in scene.agents.iter().enumerate() {
        let f = format!("scene.agents[{i}]");
        for (name, x) in [("length", a.length), ("width", a.width), ("height", a.height)] {
            l.size(&format!("{f}.{name}"), x)?;
        }
        check_pose(l, &format!("{f}.state.pose"), &a.state.pose)?;
        l.velocity(&format!("{f}.state.velocity"), a.state.velocity)?;
        check_states(l, &format!("{f}.history"), &a.history)?;
        check_states(l, &format!("{f}.future"), &a.future)?;
    }
    for (i, lane) in scene.map.lanes.iter().enumerate() {
        let f = format!("scene.map.lanes[{i}]");
        check_points(l, &format!("{f}.centerline"), &lane.centerline)?;
        l.lane_width(&format!("{f}.width"), lane.width)?;
        l.speed(&format!("{f}.speed_limit"), lane.speed_limit)?;
    }
    for (name, polygons) in [
        ("drivable", &scene.map.drivable),
        ("crosswalks", &scene.map.crosswalks),
        ("intersections", &scene.map.intersections),
    ] {
        for (i, p) in polygons.iter().enumerate() {
            check_points(l, &format!("scene.map.{name}[{i}]"), p)?;
        }
    }
    Ok(())
}

/// The sensor configuration the model was trained with (no labels: a scene at serving time has
/// no future).
pub fn example_config(model: &ModelFiles) -> ExampleConfig {
    ExampleConfig {
        seg_target: false,
        ..ExampleConfig::for_model(&model.manifest.config)
    }
}

/// Renders a parsed scene's sensors for the ego at t.
pub fn render_scene(scene: &Scene, model: &ModelFiles) -> (EncoderInput, StatusVector) {
    let cfg = example_config(model);
    let lidar_bev = lidar_tensor(scene, &cfg);
    with_camera_and_status(scene, &cfg, lidar_bev)
}

/// [`render_scene`] for a request that may give up: `cancelled` is asked between the sensors
/// (the LiDAR sweep, then the camera), and `None` returned once it says so. What each costs is
/// bounded by the scene limits.
pub fn render_scene_until(
    scene: &Scene,
    model: &ModelFiles,
    cancelled: &dyn Fn() -> bool,
) -> Option<(EncoderInput, StatusVector)> {
    let cfg = example_config(model);
    let lidar_bev = lidar_tensor(scene, &cfg);
    (!cancelled()).then(|| with_camera_and_status(scene, &cfg, lidar_bev))
}

fn lidar_tensor(scene: &Scene, cfg: &ExampleConfig) -> Tensor {
    let bev = tisa_scenes::example::lidar_bev(scene, cfg);
    Tensor {
        shape: vec![1, bev.channels, bev.size, bev.size],
        data: bev.data,
    }
}

fn with_camera_and_status(scene: &Scene, cfg: &ExampleConfig, lidar_bev: Tensor) -> (EncoderInput, StatusVector) {
    let camera = cfg.camera.as_ref().map(|c| {
        let img = tisa_scenes::camera::render(scene, c);
        Tensor {
            shape: vec![1, 3, img.height, img.width],
            data: img.data,
        }
    });
    let status = tisa_scenes::example::status(scene);
    (
        EncoderInput {
            lidar_bev,
            camera,
            status: status_tensor(&status),
        },
        status,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(json: serde_json::Value) -> Scene {
        serde_json::from_value(json).expect("a scene")
    }

    fn field_of(json: serde_json::Value) -> String {
        let e = check_scene(&scene(json), &RequestLimits::default()).expect_err("refused");
        e.field().unwrap_or("").to_string()
    }

    #[test]
    fn bad_scenes_name_the_field() {
        assert_eq!(
            field_of(
                serde_json::json!({"ego": {}, "map": {"lanes": [{"id": 1, "centerline": [[0.0, 0.0]], "width": 3.5}]}})
            ),
            "scene.map.lanes[0].centerline"
        );
        assert!(check_scene(
            &scene(serde_json::json!({"ego": {"velocity": [5.0, 0.0]}})),
            &RequestLimits::default()
        )
        .is_ok());
        let generated = tisa_scenes::generate(3);
        check_scene(&generated, &RequestLimits::default()).expect("a scene of the world is within every limit");
    }

    #[test]
    fn every_number_of_a_scene_is_within_the_physical_limits() {
        let state = |x: f64, v: f64| serde_json::json!({"pose": {"x": x, "y": 0, "heading": 0}, "velocity": [v, 0]});
        let agent =
            |length: f64, s: serde_json::Value| serde_json::json!({"id": 1, "length": length, "width": 2, "state": s});
        let lane = |x: f64, width: f64, limit: f64| serde_json::json!({"id": 1, "centerline": [[0, 0], [x, 0]], "width": width, "speed_limit": limit});
        for (json, field) in [
            (
                serde_json::json!({"ego": {"velocity": [1000, 0]}}),
                "scene.ego.velocity",
            ),
            (
                serde_json::json!({"ego": {"velocity": [1e39, 0]}}),
                "scene.ego.velocity",
            ),
            (
                serde_json::json!({"ego": {"acceleration": [0, 3e38]}}),
                "scene.ego.acceleration",
            ),
            (
                serde_json::json!({"ego": {"pose": {"x": 1e6, "y": 0, "heading": 0}}}),
                "scene.ego.pose",
            ),
            (
                serde_json::json!({"ego": {"pose": {"x": 0, "y": 0, "heading": 1e30}}}),
                "scene.ego.pose.heading",
            ),
            (
                serde_json::json!({"ego": {"vehicle": {"wheelbase": 3, "width": 1e9, "front_length": 4, "rear_length": 1}}}),
                "scene.ego.vehicle.width",
            ),
            (
                serde_json::json!({"ego": {"history": [state(0.0, 0.0), state(0.0, 500.0)]}}),
                "scene.ego.history[1].velocity",
            ),
            (
                serde_json::json!({"ego": {}, "agents": [agent(4.0, state(2e5, 0.0))]}),
                "scene.agents[0].state.pose",
            ),
            (
                serde_json::json!({"ego": {}, "agents": [agent(4.0, state(10.0, 100.0))]}),
                "scene.agents[0].state.velocity",
            ),
            (
                serde_json::json!({"ego": {}, "agents": [agent(1e38, state(10.0, 1.0))]}),
                "scene.agents[0].length",
            ),
            (
                serde_json::json!({"ego": {}, "map": {"lanes": [lane(3e38, 3.5, 10.0)]}}),
                "scene.map.lanes[0].centerline[1]",
            ),
            (
                serde_json::json!({"ego": {}, "map": {"lanes": [lane(50.0, 300.0, 10.0)]}}),
                "scene.map.lanes[0].width",
            ),
            (
                serde_json::json!({"ego": {}, "map": {"lanes": [lane(50.0, 3.5, 1e4)]}}),
                "scene.map.lanes[0].speed_limit",
            ),
            (
                serde_json::json!({"ego": {}, "map": {"drivable": [[[0, 0], [1, 0], [0, -1e40]]]}}),
                "scene.map.drivable[0][2]",
            ),
        ] {
            assert_eq!(field_of(json.clone()), field, "{json}");
        }
    }

    #[test]
    fn the_size_of_a_scene_is_bounded() {
        let limits = RequestLimits {
            max_agents: 2,
            max_vertices: 5,
            max_track_states: 3,
            ..RequestLimits::default()
        };
        let agent =
            serde_json::json!({"id": 1, "length": 4, "width": 2, "state": {"pose": {"x": 0, "y": 0, "heading": 0}}});
        let refused = |json: serde_json::Value| {
            let e = check_scene(&scene(json), &limits).expect_err("over a limit");
            (e.field().unwrap_or("").to_string(), e.to_string())
        };
        let (field, message) = refused(serde_json::json!({"ego": {}, "agents": [agent, agent, agent]}));
        assert_eq!(field, "scene.agents");
        assert!(message.contains("max_agents = 2"), "{message}");
        let line = serde_json::json!([[0, 0], [1, 0], [2, 0]]);
        let (field, message) = refused(serde_json::json!({"ego": {}, "map": {"lanes": [
            {"id": 1, "centerline": line, "width": 3}, {"id": 2, "centerline": line, "width": 3}]}}));
        assert_eq!(field, "scene.map");
        assert!(message.contains("max_vertices"), "{message}");
        let s = serde_json::json!({"pose": {"x": 0, "y": 0, "heading": 0}});
        let (field, _) = refused(serde_json::json!({"ego": {"history": [s, s, s, s]}}));
        assert_eq!(field, "scene.ego.history");
    }
}
