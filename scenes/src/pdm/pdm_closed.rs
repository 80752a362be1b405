//! PDM-Closed (Dauner et al., as NAVSIM uses it): IDM along the route centreline at several
//! target-speed fractions and lateral offsets, each proposal simulated against the other road
//! users and scored; the best proposal is the plan. It is the EP normaliser of the PDM score
//! and a baseline.
//!
//! As NAVSIM runs it, PDM-Closed never sees the log's future: the road users are forecast at
//! constant velocity from their state at t, for the simulation and for choosing among the
//! proposals. The oracle variant simulates and scores against their true future tracks.

use crate::forecast::{seen_with, Forecast};
use crate::geometry::Path;
use crate::scene::{Scene, SCENE_DT};
use crate::score::{PdmConfig, SceneScorer};
use crate::traffic::{Idm, Simulation, Vehicle};
use tisa_core::{Pose2, Trajectory};

#[derive(Debug, Clone, PartialEq)]
pub struct PdmClosedConfig {
    /// Target speeds as fractions of the speed limit.
    pub speed_fractions: Vec<f64>,
    /// Lateral offsets of the centreline (m, left positive).
    pub lateral_offsets: Vec<f64>,
    /// IDM of the proposals (NAVSIM's PDM-Closed: gap 1 m, headway 1.5 s, 1.5 / 3 m/s²).
    pub idm: Idm,
    pub horizon: f64,
}

impl Default for PdmClosedConfig {
    fn default() -> Self {
        PdmClosedConfig {
            speed_fractions: vec![0.2, 0.4, 0.6, 0.8, 1.0],
            lateral_offsets: vec![0.0, -1.0, 1.0],
            idm: Idm {
                speed_factor: 1.0,
                headway: 1.5,
                min_gap: 1.0,
                max_accel: 1.5,
                comfort_decel: 3.0,
            },
            horizon: 4.0,
        }
    }
}

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// The centreline shifted to `offset`, blending from the ego's current lateral position.
fn offset_path(center: &Path, s0: f64, lat0: f64, offset: f64, speed: f64) -> Path {
    let blend = 12.0 + 1.5 * speed;
    let end = center.length() + 150.0;
    let mut pts = vec![];
    let mut s = (s0 - 2.0).max(0.0);
    while s <= end {
        let p = center.pose_at(s);
        let lat = lat0 + (offset - lat0) * smoothstep((s - s0) / blend);
        pts.push([p.x - lat * p.heading.sin(), p.y + lat * p.heading.cos()]);
        s += 1.0;
    }
    Path::new(&pts)
}

/// The proposals, in the frame of t at 0.1 s over the horizon.
pub fn proposals(scene: &Scene, scorer: &SceneScorer, cfg: &PdmClosedConfig) -> Vec<Trajectory> {
    let center = scorer.centerline();
    let (s0, lat0) = center.project([0.0, 0.0]);
    let v0 = scorer.ego_speed();
    let limit = scene
        .route
        .first()
        .and_then(|id| scene.map.lane(*id))
        .map_or(13.9, |l| l.speed_limit);
    let ego = scene.ego.pose;
    let steps = (cfg.horizon / SCENE_DT).round() as usize;
    // Agents replay their tracks in the frame of t.
    let agents: Vec<Vehicle> = scene
        .agents
        .iter()
        .map(|a| {
            let track = (0..=steps as i64)
                .map(|k| {
                    let mut s = a.state_at(k);
                    let (c, sn) = (ego.heading.cos(), ego.heading.sin());
                    s.pose = ego.relative(&s.pose);
                    s.velocity = [
                        c * s.velocity[0] + sn * s.velocity[1],
                        -sn * s.velocity[0] + c * s.velocity[1],
                    ];
                    s
                })
                .collect();
            Vehicle::replaying(a.id + 1, a.class, (a.length, a.width, a.height), track)
        })
        .collect();
    let vp = scorer.vehicle();
    let mut out = vec![];
    for &offset in &cfg.lateral_offsets {
        let path = offset_path(center, s0, lat0, offset, v0);
        let limits = vec![limit; path.pts.len()];
        for &frac in &cfg.speed_fractions {
            let idm = Idm {
                speed_factor: frac,
                ..cfg.idm
            };
            let (s_start, _) = path.project([0.0, 0.0]);
            let mut me = Vehicle::on_path(
                0,
                crate::scene::AgentClass::Vehicle,
                (vp.length(), vp.width, 1.8),
                path.clone(),
                &limits,
                vec![],
                s_start,
                v0,
                idm,
            );
            me.is_ego = true;
            me.pose = Pose2::default();
            me.front = vp.front_length;
            me.rear = vp.rear_length;
            me.center_offset = (vp.front_length - vp.rear_length) / 2.0;
            me.a = scene.ego.acceleration[0];
            me.yaw_rate = if v0 > 0.1 { scene.ego.acceleration[1] / v0 } else { 0.0 };
            let mut vehicles = vec![me];
            vehicles.extend(agents.iter().cloned());
            let mut sim = Simulation::new(vehicles);
            let mut traj = Trajectory::default();
            for k in 0..=steps {
                if k > 0 {
                    sim.step();
                }
                let e = &sim.vehicles[0];
                traj.timestamps.push(k as f64 * SCENE_DT);
                traj.poses.push(e.pose);
                traj.speeds.push(e.v);
            }
            out.push(traj);
        }
    }
    out
}

/// PDM-Closed's plan for `scene`, choosing among proposals with `scorer`'s sub-metrics (EP
/// normalised by the best proposal's progress, as PDM-Closed scores its proposals together).
pub fn plan_with(scene: &Scene, scorer: &SceneScorer, cfg: &PdmClosedConfig) -> Trajectory {
    let props = proposals(scene, scorer, cfg);
    let raws: Vec<_> = props.iter().map(|p| scorer.raw(p)).collect();
    let max_progress = raws
        .iter()
        .flatten()
        .map(|r| r.progress * r.multiplier())
        .fold(0.0, f64::max);
    let mut best: Option<(f64, usize)> = None;
    for (i, r) in raws.iter().enumerate() {
        let Ok(r) = r else { continue };
        let s = scorer.finish(r, max_progress).pdms;
        if best.is_none_or(|(b, _)| s > b) {
            best = Some((s, i));
        }
    }
    match best {
        Some((_, i)) => props[i].clone(),
        None => props.into_iter().next().unwrap_or_default(),
    }
}

/// PDM-Closed's plan for `scene` with `forecast` (at 0.1 s, 41 states, in the frame of t).
pub fn plan(scene: &Scene, forecast: Forecast) -> Result<Trajectory, crate::error::SceneError> {
    let seen = seen_with(scene, forecast);
    let scorer = SceneScorer::without_reference(&seen, &PdmConfig::default())?;
    Ok(plan_with(&seen, &scorer, &PdmClosedConfig::default()))
}
