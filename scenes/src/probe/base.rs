//! What every probe scene is made of: a map the world's layouts build, the ego driving one of
//! its routes at a set speed (a steady past, nothing else on the road), and road users whose
//! tracks are given as functions of time.

use crate::generate::route_paths;
use crate::geometry::Path;
use crate::layouts::{self, BuiltMap};
use crate::scene::{Agent, AgentClass, Ego, Layout, Scene, TrackState, FUTURE_STEPS, HISTORY_STEPS, SCENE_DT};
use crate::traffic::RoutePath;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tisa_core::{Command, Pose2, VehicleParams};

/// A map of the world with the routes its road users follow.
pub struct Road {
    pub built: BuiltMap,
    pub routes: Vec<RoutePath>,
}

impl Road {
    /// The map of `layout` that the world builds from `seed`.
    pub fn new(layout: Layout, seed: u64) -> Road {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
        let built = layouts::build(layout, &mut rng);
        let routes = route_paths(&built);
        Road { built, routes }
    }

    /// Adds a zebra crossing `s` m along the road's reference line (roads only).
    pub fn with_crossing(mut self, s: f64, width: f64) -> Option<Road> {
        layouts::add_crossing(&mut self.built, s, width)?;
        self.routes = route_paths(&self.built);
        Some(self)
    }

    /// The ego's forward routes on a road, ordered from the centre out (the last is the kerb
    /// side).
    pub fn ego_routes(&self) -> &[usize] {
        &self.built.ego_routes
    }

    pub fn path(&self, route: usize) -> &Path {
        &self.routes[route].path
    }

    /// The driving command of route `route` for an ego at `s`, as the world sets it: the turn
    /// when its junction starts within 60 m, straight otherwise.
    fn command(&self, route: usize, s: f64) -> Command {
        match self.built.routes[route].command {
            Command::Straight | Command::Unknown => Command::Straight,
            turn => {
                let junction = self.routes[route]
                    .spans
                    .iter()
                    .find(|&&(_, end, id)| end > s && self.built.map.lane(id).is_some_and(|l| l.in_junction));
                match junction {
                    Some(&(start, _, _)) if start - s < 60.0 => turn,
                    _ => Command::Straight,
                }
            }
        }
    }

    /// A scene of this map with the ego's rear axle at `s` on `route`, driving at `speed`
    /// (steadily for the last 1.5 s) and no one else on the road. It has no expert future: a
    /// probe asks what the planner does, not what a log did.
    pub fn scene(&self, id: u64, route: usize, s: f64, speed: f64) -> Scene {
        let path = self.path(route);
        let at = |s: f64| {
            let p = path.pose_at(s);
            TrackState {
                pose: p,
                velocity: [speed * p.heading.cos(), speed * p.heading.sin()],
            }
        };
        let history = (1..=HISTORY_STEPS)
            .rev()
            .map(|k| at(s - speed * k as f64 * SCENE_DT))
            .collect();
        Scene {
            id,
            layout: self.built.layout,
            ego: Ego {
                pose: path.pose_at(s),
                velocity: [speed, 0.0],
                acceleration: [0.0, 0.0],
                command: self.command(route, s),
                vehicle: VehicleParams::default(),
                history,
                future: vec![],
            },
            agents: vec![],
            map: self.built.map.clone(),
            route: self.built.routes[route].lanes.clone(),
            tags: vec![],
        }
    }
}

/// Where an ego at `s` on `path` has its front bumper.
pub fn front_of(s: f64) -> f64 {
    s + VehicleParams::default().front_length
}

/// An agent's size and class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub class: AgentClass,
    pub length: f64,
    pub width: f64,
    pub height: f64,
}

impl Body {
    pub const CAR: Body = Body {
        class: AgentClass::Vehicle,
        length: 4.6,
        width: 1.85,
        height: 1.5,
    };
    pub const PEDESTRIAN: Body = Body {
        class: AgentClass::Pedestrian,
        length: 0.6,
        width: 0.6,
        height: 1.75,
    };
}

/// An agent whose box-centre state at time `t` (s, relative to the scene's t) is `track(t)`,
/// recorded over the scene's past and future.
pub fn agent(id: u32, body: Body, is_static: bool, track: impl Fn(f64) -> TrackState) -> Agent {
    let at = |k: i64| track(k as f64 * SCENE_DT);
    Agent {
        id,
        class: body.class,
        length: body.length,
        width: body.width,
        height: body.height,
        state: at(0),
        is_static,
        history: (1..=HISTORY_STEPS as i64).rev().map(|k| at(-k)).collect(),
        future: (1..=FUTURE_STEPS as i64).map(at).collect(),
    }
}

/// The state of a road user moving along `path` to arc length `s`, offset `lateral` m to
/// the left, at speed `v` along it.
pub fn on_path(path: &Path, s: f64, lateral: f64, v: f64) -> TrackState {
    let p = path.pose_at(s).compose(&Pose2::new(0.0, lateral, 0.0));
    TrackState {
        pose: p,
        velocity: [v * p.heading.cos(), v * p.heading.sin()],
    }
}

/// A road user cruising at `v0` along a path, braking at `decel` from time `t_brake` (s,
/// relative to the scene's t; negative: it was braking already) until it stands, and at
/// arc length `s_now` at the scene's t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Braking {
    pub s_now: f64,
    pub v0: f64,
    pub t_brake: f64,
    pub decel: f64,
}

impl Braking {
    /// Distance travelled from the brake onset at time `t` (negative before it), and speed.
    fn since_onset(&self, t: f64) -> (f64, f64) {
        let dt = t - self.t_brake;
        if dt <= 0.0 {
            return (self.v0 * dt, self.v0);
        }
        let t_stop = self.v0 / self.decel;
        if dt >= t_stop {
            (self.v0 * t_stop / 2.0, 0.0)
        } else {
            (self.v0 * dt - 0.5 * self.decel * dt * dt, self.v0 - self.decel * dt)
        }
    }

    /// Arc length and speed at time `t`.
    pub fn at(&self, t: f64) -> (f64, f64) {
        let (d, v) = self.since_onset(t);
        (self.s_now - self.since_onset(0.0).0 + d, v)
    }
}
