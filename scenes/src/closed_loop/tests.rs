//! The closed loop on hand-built episodes (a collision, leaving the road, a stall, a cut-in
//! that reactive traffic brakes for, a wrong-way drive) and on generated ones (the start is the
//! stored scene, the log continues its futures, an episode replays bit for bit).

use super::baseline_planners::{ConstantVelocityPlanner, IdmLaneFollower, PdmClosedPlanner};
use super::episode::{run, simulate_log, EpisodeConfig};
use super::metrics::metrics;
use super::observe::observe;
use super::planner::{PlanCall, PlanError, Planner};
use super::record::{AgentMode, EpisodeEnd};
use super::start::EpisodeStart;
use crate::generate::GenConfig;
use crate::geometry::{dist, Path};
use crate::scene::{AgentClass, Ego, Lane, LineType, Map, Scene, SCENE_DT};
use crate::traffic::{Behaviour, Idm, RoutePath, Simulation, Vehicle};
use tisa_core::kinematics::{rollout, Action, EgoState};
use tisa_core::{Command, Trajectory, VehicleParams};

/// A straight road along +x with two lanes 3.5 m wide, lane 1 at y = 0 and lane 2 at
/// y = 3.5 (same direction, or oncoming with `oncoming`), drivable y ∈ [−1.75, 5.25].
fn two_lanes(oncoming: bool) -> (Map, Vec<RoutePath>) {
    let lane = |id: u32, y: f64, rev: bool| Lane {
        id,
        centerline: if rev {
            vec![[600.0, y], [-100.0, y]]
        } else {
            vec![[-100.0, y], [600.0, y]]
        },
        width: 3.5,
        successors: vec![],
        speed_limit: 12.0,
        left_line: LineType::Solid,
        right_line: LineType::Solid,
        in_junction: false,
    };
    let lanes = vec![lane(1, 0.0, false), lane(2, 3.5, oncoming)];
    let routes = lanes
        .iter()
        .map(|l| RoutePath {
            path: Path::new(&l.centerline),
            limits: vec![l.speed_limit; 2],
            spans: vec![],
            crosswalks: vec![],
            lane_end: None,
            lane_width: l.width,
        })
        .collect();
    let map = Map {
        lanes,
        drivable: vec![vec![[-100.0, -1.75], [600.0, -1.75], [600.0, 5.25], [-100.0, 5.25]]],
        ..Default::default()
    };
    (map, routes)
}

/// The ego (the expert, IDM) with its rear axle at `x` on route `route`, `offset` m to the
/// left of it, at `v`.
fn ego(routes: &[RoutePath], route: usize, x: f64, offset: f64, v: f64) -> Vehicle {
    let p = VehicleParams::default();
    let mut e = Vehicle::on_route(
        0,
        AgentClass::Vehicle,
        (p.length(), p.width, 1.8),
        route,
        &routes[route],
        x + 100.0,
        offset,
        v,
        Idm::default(),
    );
    e.is_ego = true;
    e.front = p.front_length;
    e.rear = p.rear_length;
    e.center_offset = (p.front_length - p.rear_length) / 2.0;
    e
}

/// A car (box centre at `x` along route `route`) at `v`.
fn car(routes: &[RoutePath], id: u32, route: usize, x: f64, v: f64) -> Vehicle {
    Vehicle::on_route(
        id,
        AgentClass::Vehicle,
        (4.5, 1.9, 1.5),
        route,
        &routes[route],
        x + 100.0,
        0.0,
        v,
        Idm::default(),
    )
}

/// A start on the two-lane road, the scene's route lane `route_lane`.
fn start_on(map: Map, routes: Vec<RoutePath>, vehicles: Vec<Vehicle>, route_lane: u32) -> EpisodeStart {
    let e = &vehicles[0];
    let scene = Scene {
        id: 11,
        ego: Ego {
            pose: e.pose,
            velocity: [e.v, 0.0],
            command: Command::Straight,
            ..Default::default()
        },
        map: map.clone(),
        route: vec![route_lane],
        ..Default::default()
    };
    let sim = Simulation::with_world(vehicles, routes, vec![vec![1], vec![0]], vec![], map.drivable);
    EpisodeStart::new(scene, sim, Command::Straight).unwrap()
}

fn config(duration: f64, agents: AgentMode) -> EpisodeConfig {
    EpisodeConfig {
        duration,
        agents,
        ..EpisodeConfig::default()
    }
}

/// A planner that rolls one action out for 4 s, whatever it sees.
struct Steady(Action);

impl Planner for Steady {
    fn name(&self) -> String {
        "steady".into()
    }
    fn plan(&mut self, scene: &Scene, _: PlanCall) -> Result<Trajectory, PlanError> {
        let init = EgoState::initial(scene.ego.velocity[0]);
        let acts = vec![self.0; 8];
        Ok(Trajectory::from_states(&init, &rollout(&init, &acts, 0.5), 0.5, acts))
    }
}

#[test]
fn driving_into_a_parked_car_is_an_at_fault_collision_that_ends_the_episode() {
    let (map, routes) = two_lanes(false);
    let mut parked = car(&routes, 7, 0, 40.0, 0.0);
    parked.behaviour = Behaviour::Stands;
    let vehicles = vec![ego(&routes, 0, 0.0, 0.0, 10.0), parked];
    let start = start_on(map, routes, vehicles, 1);
    let done = run(&start, &mut ConstantVelocityPlanner, &config(8.0, AgentMode::Reactive)).unwrap();
    // The front bumper (4.05 m ahead of the axle) meets the car's rear (37.75) after 3.37 s.
    assert_eq!(
        done.episode.end,
        EpisodeEnd::Collision {
            tick: 34,
            id: 7,
            class: AgentClass::Vehicle
        }
    );
    assert_eq!(done.episode.last_tick(), 34);
    let m = metrics(&done.episode, &start.scene, &done.expert).unwrap();
    assert_eq!((m.nc, m.score), (0.0, 0.0));
    // The expert, IDM, stops behind it.
    assert_eq!(done.expert.end, EpisodeEnd::Completed);
    assert!(metrics(&done.expert, &start.scene, &done.expert).unwrap().nc == 1.0);
}

#[test]
fn steering_off_the_road_ends_the_episode_off_road() {
    let (map, routes) = two_lanes(false);
    let start = start_on(map, routes.clone(), vec![ego(&routes, 0, 0.0, 0.0, 10.0)], 1);
    let mut right = Steady(Action {
        accel: 0.0,
        yaw_rate: -0.15,
    });
    let done = run(&start, &mut right, &config(8.0, AgentMode::Reactive)).unwrap();
    let EpisodeEnd::OffRoad { tick } = done.episode.end else {
        panic!("{:?}", done.episode.end)
    };
    // The first corner over the kerb is where the episode stops, and not before.
    let v = VehicleParams::default();
    let lowest = |k: usize| {
        v.corners(&done.episode.ego[k].pose)
            .iter()
            .map(|c| c.y)
            .fold(f64::INFINITY, f64::min)
    };
    assert!(lowest(tick) < -1.75 && lowest(tick - 1) >= -1.75, "tick {tick}");
    let m = metrics(&done.episode, &start.scene, &done.expert).unwrap();
    assert_eq!((m.dac, m.score), (0.0, 0.0));
    assert!(m
        .off_road_time
        .is_some_and(|t| (t - tick as f64 * SCENE_DT).abs() < 1e-9));
}

#[test]
fn standing_still_while_the_expert_drives_on_is_a_stall() {
    let (map, routes) = two_lanes(false);
    let start = start_on(map, routes.clone(), vec![ego(&routes, 0, 0.0, 0.0, 0.0)], 1);
    let mut stand = Steady(Action::default());
    let done = run(&start, &mut stand, &config(10.0, AgentMode::Reactive)).unwrap();
    assert_eq!(done.episode.end, EpisodeEnd::Stalled { tick: 60 });
    let m = metrics(&done.episode, &start.scene, &done.expert).unwrap();
    assert!(m.expert_progress > 10.0 && m.progress < 0.5, "{m:?}");
    assert_eq!((m.making_progress, m.score), (0.0, 0.0));
}

#[test]
fn reactive_traffic_brakes_for_an_ego_that_cuts_in_and_replayed_traffic_does_not() {
    // The ego's simulated vehicle keeps lane 2 (the expert does), but the route it is given is
    // lane 1: the IDM follower steers into lane 1, 6.6 m ahead of a car there.
    let (map, routes) = two_lanes(false);
    let vehicles = vec![ego(&routes, 1, 10.0, 0.0, 10.0), car(&routes, 3, 0, 0.0, 10.0)];
    let start = start_on(map, routes, vehicles, 1);
    let car_speed = |e: &super::record::Episode, k: usize| e.road_users[0].states[k].speed();
    let reactive = run(&start, &mut IdmLaneFollower, &config(6.0, AgentMode::Reactive)).unwrap();
    let e = &reactive.episode;
    assert_eq!(e.end, EpisodeEnd::Completed, "{:?}", e.end);
    // The ego is in lane 1 (its whole width within it) by 6 s.
    let y = e.ego[e.last_tick()].pose.y;
    assert!(y.abs() < 0.6, "ego at y = {y}");
    let slowest = (0..=e.last_tick())
        .map(|k| car_speed(e, k))
        .fold(f64::INFINITY, f64::min);
    assert!(slowest < 9.0, "the car never braked: slowest {slowest} m/s");
    // In the log, with the expert keeping lane 2, the car did not brake at all.
    let logged = &reactive.expert;
    assert!((0..=logged.last_tick()).all(|k| car_speed(logged, k) >= 10.0 - 1e-9));
    let replayed = run(&start, &mut IdmLaneFollower, &config(6.0, AgentMode::NonReactive)).unwrap();
    let r = &replayed.episode;
    for k in 0..=r.last_tick() {
        assert_eq!(r.road_users[0].states[k], logged.road_users[0].states[k], "tick {k}");
    }
}

#[test]
fn driving_against_the_lane_and_over_the_limit_are_scored() {
    // The ego drives +x in lane 2, which runs −x, at 15 m/s where the limit is 12.
    let (map, routes) = two_lanes(true);
    let start = start_on(map, routes.clone(), vec![ego(&routes, 0, 0.0, 3.5, 15.0)], 1);
    let done = run(&start, &mut ConstantVelocityPlanner, &config(3.0, AgentMode::Reactive)).unwrap();
    let m = metrics(&done.episode, &start.scene, &done.expert).unwrap();
    assert!((m.wrong_way - 15.0).abs() < 1e-6, "{}", m.wrong_way);
    assert_eq!((m.ddc, m.score), (0.0, 0.0));
    // 3 m/s over for the whole drive: 1 − 3 / 2.23 < 0.
    assert!((m.max_overspeed - 3.0).abs() < 1e-9 && m.speed_limit == 0.0, "{m:?}");
}

fn generated(seed: u64) -> EpisodeStart {
    EpisodeStart::generated(seed, &GenConfig::default())
}

#[test]
fn the_start_is_the_stored_scene_and_the_log_continues_its_futures() {
    let start = generated(5);
    let s = &start.scene;
    let seen = observe(&start, &start.sim, &start.past, 0);
    let near = |a: f64, b: f64| (a - b).abs() < 1e-4 * (1.0 + a.abs());
    let same = |a: &crate::scene::TrackState, b: &crate::scene::TrackState| {
        near(a.pose.x, b.pose.x) && near(a.pose.y, b.pose.y) && near(a.pose.heading, b.pose.heading)
    };
    assert_eq!(seen.id, s.id);
    assert_eq!(seen.ego.command, s.ego.command);
    assert!(same(&seen.ego.history[0], &s.ego.history[0]) && seen.ego.history.len() == s.ego.history.len());
    assert!(near(seen.ego.velocity[0], s.ego.velocity[0]) && near(seen.ego.acceleration[1], s.ego.acceleration[1]));
    for a in &seen.agents {
        let stored = s
            .agents
            .iter()
            .find(|b| b.id == a.id)
            .expect("an observed agent is in the scene");
        assert!(same(&a.state, &stored.state) && same(&a.history[0], &stored.history[0]));
        assert!(a.future.is_empty());
    }
    let within = s
        .agents
        .iter()
        .filter(|a| dist([a.state.pose.x, a.state.pose.y], [s.ego.pose.x, s.ego.pose.y]) < 79.0);
    for a in within {
        assert!(seen.agents.iter().any(|b| b.id == a.id), "agent {} is not seen", a.id);
    }
    let log = simulate_log(&start, 50);
    for k in 1..=50 {
        assert!(same(&log.ego[k], &s.ego.future[k - 1]), "ego at {k}");
        for a in &s.agents {
            let u = log.road_users.iter().find(|u| u.body.id == a.id).unwrap();
            assert!(same(&u.states[k], &a.future[k - 1]), "agent {} at {k}", a.id);
        }
    }
}

#[test]
fn an_episode_replays_bit_for_bit() {
    let start = generated(3);
    for agents in [AgentMode::Reactive, AgentMode::NonReactive] {
        let cfg = config(3.0, agents);
        let a = run(&start, &mut PdmClosedPlanner, &cfg).unwrap();
        let b = run(&start, &mut PdmClosedPlanner, &cfg).unwrap();
        assert_eq!(a.episode, b.episode);
        assert_eq!(
            serde_json::to_string(&a.episode).unwrap(),
            serde_json::to_string(&b.episode).unwrap()
        );
        assert!(!a.episode.plans.is_empty());
        let m = metrics(&a.episode, &start.scene, &a.expert).unwrap();
        assert!((0.0..=1.0).contains(&m.score));
        if agents == AgentMode::NonReactive {
            // Every road user replays the log, whatever the ego does.
            let log = simulate_log(&start, cfg.ticks());
            // (Poses exactly; the velocity is rebuilt from speed and heading, to rounding.)
            for (u, logged) in a.episode.road_users.iter().zip(&log.road_users) {
                assert_eq!(u.body.id, logged.body.id);
                for (k, (s, l)) in u.states.iter().zip(&logged.states).enumerate() {
                    assert_eq!(s.pose, l.pose, "road user {} at tick {k}", u.body.id);
                    assert!(
                        (s.speed() - l.speed()).abs() < 1e-9,
                        "road user {} at tick {k}",
                        u.body.id
                    );
                }
            }
        }
    }
}

#[test]
fn an_episode_animates_as_a_gif_of_its_frames() {
    let start = generated(3);
    let done = run(&start, &mut PdmClosedPlanner, &config(1.0, AgentMode::Reactive)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("e.gif");
    let cfg = super::animation::AnimationConfig {
        size: 64,
        ..Default::default()
    };
    super::animation::write_gif(&done.episode, &done.expert, &start.scene, &cfg, &out).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut d = opts.read_info(std::fs::File::open(&out).unwrap()).unwrap();
    let mut frames = 0;
    while let Some(f) = d.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height), (64, 64));
        frames += 1;
    }
    // Ticks 0, 2, …, 10.
    assert_eq!(frames, 6);
}
