//! Scene → training example: sensors rendered for the ego at t, status, GT future and its
//! inferred labels, map-segmentation target and object boxes.

use crate::error::SceneError;
use crate::lidar::{self, LidarConfig};
use crate::raster::{lane_lines, to_ego, EgoGrid};
use crate::scene::{Scene, SCENE_DT};
use serde::{Deserialize, Serialize};
use tisa_core::example::{
    Example, ObjectBox, MOVING_SPEED, SEG_AGENT, SEG_AGENT_MOVING, SEG_CLASSES_WITH_MOTION, SEG_DRIVABLE,
    SEG_LANE_MARKING,
};
use tisa_core::{bev, infer_labels, ActionBins, BevConfig, Horizon, LabelConfig, ModelConfig, Pose2, StatusVector};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExampleConfig {
    pub bev: BevConfig,
    pub lidar: LidarConfig,
    pub horizon: Horizon,
    /// Label inference settings; its `dt` must equal `horizon.dt`.
    pub labels: LabelConfig,
    pub bins: ActionBins,
    /// Build the map-segmentation target.
    pub seg_target: bool,
    /// In the segmentation target, mark moving road users apart from standing ones
    /// (`SEG_AGENT_MOVING`); for a head of `SEG_CLASSES_WITH_MOTION` classes.
    #[serde(default)]
    pub seg_moving_agents: bool,
    /// Render the camera image (three front views concatenated).
    pub camera: Option<crate::camera::CameraRenderConfig>,
    /// Render the sensors; false (a model that sees only its status): the BEV is all zeros.
    #[serde(default = "render_sensors")]
    pub sensors: bool,
}

fn render_sensors() -> bool {
    true
}

impl Default for ExampleConfig {
    fn default() -> Self {
        ExampleConfig {
            bev: BevConfig::default(),
            lidar: LidarConfig::default(),
            horizon: Horizon::default(),
            labels: LabelConfig::default(),
            bins: ActionBins::default(),
            seg_target: true,
            seg_moving_agents: false,
            camera: None,
            sensors: true,
        }
    }
}

impl ExampleConfig {
    /// The sensor settings a model takes (its BEV raster, the past sweep included, camera size
    /// and horizon; labels at its Δt; the segmentation target when the model has that head; no
    /// sensors rendered for a status-only model). The trainer, the exporter's parity scenes and
    /// the server's `scene` input all render with these.
    pub fn for_model(model: &ModelConfig) -> ExampleConfig {
        ExampleConfig {
            bev: model.bev.clone(),
            horizon: model.horizon,
            labels: LabelConfig {
                dt: model.horizon.dt,
                ..LabelConfig::default()
            },
            seg_target: model.map_segmentation,
            seg_moving_agents: model.map_segmentation && model.seg_classes >= SEG_CLASSES_WITH_MOTION,
            camera: model.camera.as_ref().map(|c| crate::camera::CameraRenderConfig {
                width: c.width,
                height: c.height,
                ..Default::default()
            }),
            sensors: !model.status_only,
            ..ExampleConfig::default()
        }
    }

    pub fn validate(&self) -> Result<(), SceneError> {
        self.bev.validate().map_err(SceneError::Config)?;
        self.lidar.validate().map_err(SceneError::Config)?;
        self.bins.validate().map_err(SceneError::Config)?;
        if (self.labels.dt - self.horizon.dt).abs() > 1e-9 {
            return Err(SceneError::Config(format!(
                "labels.dt ({}) must equal horizon.dt ({})",
                self.labels.dt, self.horizon.dt
            )));
        }
        let ratio = self.horizon.dt / SCENE_DT;
        if self.horizon.steps == 0 || (ratio - ratio.round()).abs() > 1e-6 || ratio < 0.5 {
            return Err(SceneError::Config(format!(
                "horizon.dt ({}) must be a positive multiple of {SCENE_DT} s",
                self.horizon.dt
            )));
        }
        if let Some(c) = &self.camera {
            c.validate().map_err(SceneError::Config)?;
        }
        Ok(())
    }
}

/// The GT future poses at k·Δt, k = 1..T, in the frame of t.
pub fn gt_future(scene: &Scene, horizon: &Horizon) -> Result<Vec<Pose2>, SceneError> {
    let stride = (horizon.dt / SCENE_DT).round() as usize;
    let need = stride * horizon.steps;
    if scene.ego.future.len() < need {
        return Err(SceneError::Unusable {
            id: scene.id,
            reason: format!(
                "ego future has {} states at 0.1 s, the horizon needs {need}",
                scene.ego.future.len()
            ),
        });
    }
    Ok((1..=horizon.steps)
        .map(|k| scene.ego.pose.relative(&scene.ego.future[k * stride - 1].pose))
        .collect())
}

/// The model's status input at t.
pub fn status(scene: &Scene) -> StatusVector {
    StatusVector {
        command: scene.ego.command,
        velocity: scene.ego.velocity,
        acceleration: scene.ego.acceleration,
    }
}

/// Agents at t as boxes in the ego frame, those whose centre is within the BEV (static
/// objects are not detection targets: `ObjectBox` classes are vehicle, pedestrian, cyclist).
pub fn objects(scene: &Scene, bev: &BevConfig) -> Vec<ObjectBox> {
    scene
        .agents
        .iter()
        .filter(|a| a.class != crate::scene::AgentClass::StaticObject)
        .filter_map(|a| {
            let c = scene.ego.pose.relative(&a.state.pose);
            bev.covers(c.x, c.y).then_some(ObjectBox {
                center: c,
                length: a.length,
                width: a.width,
                class: a.class.id(),
            })
        })
        .collect()
}

/// The map-segmentation target on the BEV grid: drivable area, painted lines, agents at t
/// (with `moving_apart`, those moving faster than `MOVING_SPEED` as `SEG_AGENT_MOVING`).
pub fn seg_target(scene: &Scene, bev: &BevConfig, moving_apart: bool) -> Vec<u8> {
    let ego = &scene.ego.pose;
    let mut g = EgoGrid::aligned_with(bev);
    for poly in &scene.map.drivable {
        g.fill_polygon(&to_ego(ego, poly), SEG_DRIVABLE);
    }
    for poly in &scene.map.crosswalks {
        g.fill_polygon(&to_ego(ego, poly), SEG_LANE_MARKING);
    }
    for (line, kind) in lane_lines(&scene.map) {
        // At least a pixel wide, so that lines survive the coarse grid.
        let w = crate::raster::LINE_WIDTH.max(bev.resolution);
        g.stroke(
            &to_ego(ego, &line),
            w,
            kind == crate::scene::LineType::Dashed,
            SEG_LANE_MARKING,
        );
    }
    for a in &scene.agents {
        let c = ego.relative(&a.state.pose);
        let moving = moving_apart && a.state.velocity[0].hypot(a.state.velocity[1]) > MOVING_SPEED;
        let class = if moving { SEG_AGENT_MOVING } else { SEG_AGENT };
        g.fill_polygon(&crate::geometry::box_corners(&c, a.length, a.width), class);
    }
    g.data
}

/// Renders the LiDAR sweep (and, for a BEV with `past_sweep`, the earlier sweep's obstacle
/// returns from the scene's histories) and rasterises them with `tisa_core::bev`.
pub fn lidar_bev(scene: &Scene, cfg: &ExampleConfig) -> tisa_core::BevRaster {
    if !cfg.sensors {
        return bev::build_bev(&[], &cfg.bev);
    }
    let now = lidar::render(scene, &cfg.lidar);
    match cfg.bev.past_sweep {
        Some(age) => bev::build_bev_with_past(&now, &lidar::render_past_obstacles(scene, &cfg.lidar, age), &cfg.bev),
        None => bev::build_bev(&now, &cfg.bev),
    }
}

/// Builds the training example of `scene`.
pub fn build_example(scene: &Scene, cfg: &ExampleConfig) -> Result<Example, SceneError> {
    cfg.validate()?;
    let gt = gt_future(scene, &cfg.horizon)?;
    let status = status(scene);
    let labels = infer_labels(&gt, status.speed(), &cfg.bins, &cfg.labels);
    let camera = cfg.camera.as_ref().map(|c| crate::camera::render(scene, c));
    Ok(Example {
        bev: lidar_bev(scene, cfg),
        camera,
        status,
        gt_future: gt,
        labels,
        seg_target: cfg
            .seg_target
            .then(|| seg_target(scene, &cfg.bev, cfg.seg_moving_agents)),
        objects: objects(scene, &cfg.bev),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn examples_from_generated_scenes() {
        let cfg = ExampleConfig::default();
        let mut filtered = 0;
        for seed in 0..20 {
            let scene = crate::generate(seed);
            let ex = build_example(&scene, &cfg).unwrap();
            assert_eq!(ex.bev.shape(), [2, 256, 256]);
            assert_eq!(ex.gt_future.len(), 8);
            assert_eq!(ex.labels.actions.len(), 8);
            filtered += ex.labels.is_filtered() as usize;
            let seg = ex.seg_target.unwrap();
            assert_eq!(seg.len(), 256 * 256);
            // The ego stands on drivable ground.
            let (row, col) = cfg.bev.cell(0.0, 0.0).unwrap();
            assert_ne!(seg[row * 256 + col], 0, "seed {seed}");
            assert!(ex.bev.data.iter().any(|&v| v > 0.0));
        }
        assert!(filtered <= 1, "{filtered} of 20 filtered");
    }

    #[test]
    fn moving_road_users_get_a_class_of_their_own_when_asked() {
        let bev = BevConfig::default();
        let (mut moving, mut standing) = (0, 0);
        for seed in 0..10 {
            let scene = crate::generate(seed);
            let plain = seg_target(&scene, &bev, false);
            let split = seg_target(&scene, &bev, true);
            assert!(!plain.contains(&SEG_AGENT_MOVING));
            for (a, b) in plain.iter().zip(&split) {
                // Only road-user pixels change class, and only to the moving one.
                assert!(a == b || (*a == SEG_AGENT && *b == SEG_AGENT_MOVING));
            }
            moving += split.iter().filter(|&&c| c == SEG_AGENT_MOVING).count();
            standing += split.iter().filter(|&&c| c == SEG_AGENT).count();
        }
        assert!(
            moving > 0 && standing > 0,
            "moving {moving}, standing {standing} pixels"
        );
    }

    #[test]
    fn pedestrians_and_cyclists_are_detection_targets_with_their_sizes() {
        let bev = BevConfig::default();
        let (mut peds, mut cycs) = (0, 0);
        for seed in 0..40 {
            let scene = crate::generate(seed);
            for o in objects(&scene, &bev) {
                match crate::scene::AgentClass::from_id(o.class) {
                    Some(crate::scene::AgentClass::Pedestrian) => {
                        assert!(o.length < 1.0 && o.width < 1.0, "{o:?}");
                        peds += 1;
                    }
                    Some(crate::scene::AgentClass::Cyclist) => {
                        assert!(o.length < 2.0 && o.width < 1.0, "{o:?}");
                        cycs += 1;
                    }
                    _ => assert!(o.length > 3.0, "{o:?}"),
                }
            }
        }
        assert!(peds > 0 && cycs > 0, "{peds} pedestrians, {cycs} cyclists in 40 scenes");
    }

    #[test]
    fn a_bev_centred_ahead_shows_a_car_40_m_ahead_that_the_ego_centred_one_cannot() {
        use crate::probe::{Body, Road};
        use crate::scene::Layout;
        let road = Road::new(Layout::Straight, 1);
        let route = *road.ego_routes().last().unwrap();
        let path = road.path(route).clone();
        let mut scene = road.scene(5, route, 110.0, 15.0);
        let s_car = 110.0 + 44.0;
        scene.agents.push(crate::probe::agent(1, Body::CAR, false, |_| {
            crate::probe::on_path(&path, s_car, 0.0, 0.0)
        }));
        let bev = |center_ahead| BevConfig {
            size: 128,
            resolution: 0.5,
            center_ahead,
            ..Default::default()
        };
        // Obstacle returns and road-user target cells more than 35 m ahead, near the lane.
        let far_ahead = |cfg: &ExampleConfig| {
            let raster = lidar_bev(&scene, cfg);
            let target = seg_target(&scene, &cfg.bev, false);
            let (mut returns, mut cells) = (0, 0);
            for row in 0..cfg.bev.size {
                for col in 0..cfg.bev.size {
                    let (x, y) = cfg.bev.cell_center(row, col);
                    if x > 35.0 && y.abs() < 6.0 {
                        returns += usize::from(raster.get(0, row, col) > 0.0);
                        cells += usize::from(target[row * cfg.bev.size + col] == SEG_AGENT);
                    }
                }
            }
            (returns, cells, objects(&scene, &cfg.bev).len())
        };
        let centred = ExampleConfig {
            bev: bev(0.0),
            ..Default::default()
        };
        assert_eq!(far_ahead(&centred), (0, 0, 0));
        let ahead = ExampleConfig {
            bev: bev(16.0),
            ..Default::default()
        };
        let (returns, cells, objects) = far_ahead(&ahead);
        assert!(
            returns > 0 && cells > 0 && objects == 1,
            "{returns} returns, {cells} cells, {objects} objects"
        );
        // The ego still stands on the raster, on drivable ground.
        let (row, col) = ahead.bev.cell(0.0, 0.0).unwrap();
        assert_eq!(row, 96);
        assert_eq!(seg_target(&scene, &ahead.bev, false)[row * 128 + col], SEG_DRIVABLE);
    }

    #[test]
    fn the_past_sweep_shows_a_moving_car_behind_itself_and_a_standing_one_in_place() {
        use crate::probe::{Body, Road};
        use crate::scene::Layout;
        let road = Road::new(Layout::Straight, 1);
        let route = *road.ego_routes().last().unwrap();
        let path = road.path(route).clone();
        let cfg = ExampleConfig {
            bev: BevConfig {
                size: 128,
                resolution: 0.5,
                past_sweep: Some(1.0),
                ..Default::default()
            },
            ..Default::default()
        };
        // The ego at 10 m/s; a car 25 m ahead, standing or driving away at 10 m/s.
        let centre_of_mass = |bev: &tisa_core::BevRaster, channel: usize| {
            let (mut w, mut x) = (0.0, 0.0);
            for row in 0..bev.size {
                for col in 0..bev.size {
                    let v = bev.get(channel, row, col) as f64;
                    let (cx, cy) = cfg.bev.cell_center(row, col);
                    if v > 0.0 && cx > 10.0 && cy.abs() < 3.0 {
                        w += v;
                        x += v * cx;
                    }
                }
            }
            x / w
        };
        for (v_car, shift) in [(0.0, 0.0), (10.0, 10.0)] {
            let mut scene = road.scene(5, route, 110.0, 10.0);
            let s_car = 110.0 + 25.0;
            scene.agents.push(crate::probe::agent(1, Body::CAR, false, |t| {
                crate::probe::on_path(&path, s_car + v_car * t, 0.0, v_car)
            }));
            let bev = lidar_bev(&scene, &cfg);
            assert_eq!(bev.channels, 3);
            let moved = centre_of_mass(&bev, 0) - centre_of_mass(&bev, 2);
            assert!(
                (moved - shift).abs() < 1.5,
                "car at {v_car} m/s: returns moved {moved} m in 1 s"
            );
        }
    }

    #[test]
    fn config_mismatch_is_an_error() {
        let mut cfg = ExampleConfig::default();
        cfg.labels.dt = 0.25;
        let e = build_example(&crate::generate(1), &cfg).unwrap_err().to_string();
        assert!(e.contains("labels.dt"), "{e}");
    }
}
