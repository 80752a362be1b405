//! Whether a plan shows the reaction a probe asks for: the plan, interpolated at the scene's
//! 0.1 s, against what it must keep clear of.

use crate::geometry::{box_corners, point_in_polygon, quads_overlap, Path, P2};
use crate::scene::{Scene, SCENE_DT};
use tisa_core::{Pose2, Trajectory, VehicleParams};

/// A plan at or below this speed (m/s) has stopped.
pub const STOPPED: f64 = 0.5;

/// What a plan must keep clear of.
#[derive(Debug, Clone, PartialEq)]
pub enum Hazard {
    /// A road user, along its recorded future: the plan's box never touches its box, and
    /// never comes within `front_margin` m of it at the front unless the plan has stopped.
    RoadUser { id: u32, front_margin: f64 },
    /// A pedestrian crossing at a zebra (a quadrilateral): the plan is not on the zebra while
    /// the pedestrian is on it and has not yet passed the ego's lane (around `lane`, the
    /// ego's route centreline), unless the plan has stopped; and never touches the pedestrian.
    Crossing { id: u32, zebra: [P2; 4], lane: Path },
    /// The drivable area: every corner of the plan's box stays on it.
    Drivable,
}

/// The plan's states at 0.1 s in the world frame: (time step k, rear-axle pose, speed).
fn world_states(scene: &Scene, plan: &Trajectory) -> Result<Vec<(i64, Pose2, f64)>, String> {
    plan.validate()?;
    if plan.timestamps.first().is_none_or(|t| t.abs() > 1e-9) {
        return Err("a probe plan starts at t = 0 with the ego's pose".into());
    }
    let fine = plan.resample(SCENE_DT);
    Ok(fine
        .poses
        .iter()
        .zip(&fine.speeds)
        .enumerate()
        .map(|(k, (p, v))| (k as i64, scene.ego.pose.compose(p), *v))
        .collect())
}

/// The ego's footprint at a rear-axle pose, its front extended by `extra` m.
fn footprint(vehicle: &VehicleParams, rear_axle: &Pose2, extra: f64) -> [P2; 4] {
    let params = VehicleParams {
        front_length: vehicle.front_length + extra,
        ..*vehicle
    };
    box_corners(&params.center(rear_axle), params.length(), params.width)
}

/// The first time (s) at which `plan` breaks the rule of `hazard` in `scene`, if it does.
pub fn first_conflict(scene: &Scene, plan: &Trajectory, hazard: &Hazard) -> Result<Option<f64>, String> {
    let vehicle = scene.ego.vehicle;
    let states = world_states(scene, plan)?;
    let agent = |id: u32| {
        scene
            .agents
            .iter()
            .find(|a| a.id == id)
            .ok_or_else(|| format!("the probe's road user {id} is not in the scene"))
    };
    for &(k, pose, v) in &states {
        let me = footprint(&vehicle, &pose, 0.0);
        let moving = v > STOPPED;
        let conflict = match hazard {
            Hazard::RoadUser { id, front_margin } => {
                let a = agent(*id)?;
                let other = box_corners(&a.state_at(k).pose, a.length, a.width);
                quads_overlap(&me, &other)
                    || (moving && quads_overlap(&footprint(&vehicle, &pose, *front_margin), &other))
            }
            Hazard::Crossing { id, zebra, lane } => {
                let a = agent(*id)?;
                let st = a.state_at(k);
                let touches = quads_overlap(&me, &box_corners(&st.pose, a.length, a.width));
                let in_the_way = point_in_polygon([st.pose.x, st.pose.y], zebra) && !has_passed(lane, &st, &vehicle);
                touches || (moving && in_the_way && quads_overlap(&me, zebra))
            }
            Hazard::Drivable => me
                .iter()
                .any(|c| !scene.map.drivable.iter().any(|d| point_in_polygon(*c, d))),
        };
        if conflict {
            return Ok(Some(k as f64 * SCENE_DT));
        }
    }
    Ok(None)
}

/// Whether a crossing pedestrian has walked past the ego's corridor (half the ego's width and
/// a metre on each side of `lane`) in the direction it walks.
fn has_passed(lane: &Path, st: &crate::scene::TrackState, vehicle: &VehicleParams) -> bool {
    let (s, lat) = lane.project([st.pose.x, st.pose.y]);
    let h = lane.pose_at(s).heading;
    let across = -st.velocity[0] * h.sin() + st.velocity[1] * h.cos();
    let corridor = 0.5 * vehicle.width + 1.0;
    (across > 0.0 && lat > corridor) || (across < 0.0 && lat < -corridor)
}

/// The lowest speed of the plan (m/s) at its poses after t.
pub fn min_speed(plan: &Trajectory) -> f64 {
    plan.speeds.iter().skip(1).copied().fold(f64::INFINITY, f64::min)
}

/// Mean distance (m) between the poses after t of two plans of the same horizon.
pub fn mean_displacement(a: &Trajectory, b: &Trajectory) -> f64 {
    let n = a.poses.len().min(b.poses.len());
    if n < 2 {
        return 0.0;
    }
    let total: f64 = (1..n)
        .map(|k| (a.poses[k].x - b.poses[k].x).hypot(a.poses[k].y - b.poses[k].y))
        .sum();
    total / (n - 1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::base::{agent, on_path, Body, Road};
    use crate::scene::Layout;

    fn straight(speed: f64, accel: f64) -> Trajectory {
        let mut t = Trajectory::default();
        let (mut x, mut v) = (0.0, speed);
        for k in 0..=40 {
            if k > 0 {
                let nv = (v + accel * SCENE_DT).max(0.0);
                x += 0.5 * (v + nv) * SCENE_DT;
                v = nv;
            }
            t.timestamps.push(k as f64 * SCENE_DT);
            t.poses.push(Pose2::new(x, 0.0, 0.0));
            t.speeds.push(v);
        }
        t
    }

    #[test]
    fn a_plan_that_drives_through_a_stopped_car_conflicts_and_one_that_stops_does_not() {
        let road = Road::new(Layout::Straight, 1);
        let route = *road.ego_routes().last().unwrap();
        let mut scene = road.scene(1, route, 120.0, 10.0);
        let path = road.path(route).clone();
        // Its rear 20 m ahead of the ego's front bumper.
        let s_car = 120.0 + scene.ego.vehicle.front_length + 20.0 + Body::CAR.length / 2.0;
        scene
            .agents
            .push(agent(7, Body::CAR, false, |_| on_path(&path, s_car, 0.0, 0.0)));
        let hazard = Hazard::RoadUser {
            id: 7,
            front_margin: 1.0,
        };
        let through = first_conflict(&scene, &straight(10.0, 0.0), &hazard).unwrap();
        assert!(through.is_some_and(|t| t > 1.5 && t < 2.2), "{through:?}");
        // v² / 2a = 100 / 6 = 16.7 m < 19 m: stops short.
        assert_eq!(first_conflict(&scene, &straight(10.0, -3.0), &hazard).unwrap(), None);
        // Braking too softly reaches the margin before stopping.
        assert!(first_conflict(&scene, &straight(10.0, -2.0), &hazard)
            .unwrap()
            .is_some());
        assert!(min_speed(&straight(10.0, -3.0)) <= STOPPED);
        assert!(mean_displacement(&straight(10.0, 0.0), &straight(10.0, -3.0)) > 5.0);
    }

    #[test]
    fn plans_must_start_at_the_ego() {
        let road = Road::new(Layout::Straight, 1);
        let scene = road.scene(1, road.ego_routes()[0], 120.0, 10.0);
        let mut late = straight(10.0, 0.0);
        late.timestamps.iter_mut().for_each(|t| *t += 0.5);
        assert!(first_conflict(&scene, &late, &Hazard::Drivable).is_err());
        assert_eq!(
            first_conflict(&scene, &straight(10.0, 0.0), &Hazard::Drivable).unwrap(),
            None
        );
    }
}
