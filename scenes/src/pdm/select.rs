//! Choosing among a planner's candidates with what a caller has at t: the PDM scorer's
//! sub-metrics and aggregation (`score.rs`, not a second scorer) against the scene as it is
//! now — the other road users forecast at constant velocity from their state at t
//! (`forecast::present_only`) or at constant acceleration from their recent history
//! (`forecast::present_accelerating`), the drivable area, lanes and route — with progress normalised
//! by the best candidate's, as PDM-Closed scores its own proposals.

use crate::error::SceneError;
use crate::forecast::SeenForecast;
use crate::scene::Scene;
use crate::score::{PdmConfig, PdmResult, SceneScorer};
use tisa_core::Trajectory;

/// Each candidate's score at t (trajectories from t = 0 in the frame of t, as the scorer
/// reads them), the road users forecast at constant velocity.
pub fn score_candidates(scene: &Scene, candidates: &[Trajectory]) -> Result<Vec<PdmResult>, SceneError> {
    score_candidates_with(scene, candidates, SeenForecast::ConstantVelocity)
}

/// [`score_candidates`] with the road users forecast by `forecast`: each candidate's lowest
/// score over the forecast's scenes.
pub fn score_candidates_with(
    scene: &Scene,
    candidates: &[Trajectory],
    forecast: SeenForecast,
) -> Result<Vec<PdmResult>, SceneError> {
    let mut lowest: Option<Vec<PdmResult>> = None;
    for seen in forecast.scenes(scene) {
        let scores = score_seen(&seen, candidates)?;
        lowest = Some(match lowest {
            None => scores,
            Some(low) => low
                .into_iter()
                .zip(scores)
                .map(|(a, b)| if b.pdms < a.pdms { b } else { a })
                .collect(),
        });
    }
    Ok(lowest.unwrap_or_default())
}

/// Each candidate's score against a scene whose road users' futures are the forecast.
fn score_seen(seen: &Scene, candidates: &[Trajectory]) -> Result<Vec<PdmResult>, SceneError> {
    let scorer = SceneScorer::without_reference(seen, &PdmConfig::default())?;
    let raws = candidates
        .iter()
        .map(|c| scorer.raw(c))
        .collect::<Result<Vec<_>, _>>()?;
    let best_progress = raws.iter().map(|r| r.progress * r.multiplier()).fold(0.0, f64::max);
    Ok(raws.iter().map(|r| scorer.finish(r, best_progress)).collect())
}

/// The index of the best score; ties go to the earliest candidate, so a planner that puts its
/// greedy plan first gets it back whenever nothing scores better.
pub fn best_index(scores: &[PdmResult]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, s) in scores.iter().enumerate() {
        if best.is_none_or(|(_, b)| s.pdms > b) {
            best = Some((i, s.pdms));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::{agent, on_path, Body, Road};
    use crate::scene::{Layout, SCENE_DT};
    use tisa_core::Pose2;

    fn straight(speed: f64, accel: f64) -> Trajectory {
        let mut t = Trajectory::default();
        let (mut x, mut v) = (0.0, speed);
        for k in 0..=40 {
            if k > 0 {
                let next = (v + accel * SCENE_DT).max(0.0);
                x += 0.5 * (v + next) * SCENE_DT;
                v = next;
            }
            t.timestamps.push(k as f64 * SCENE_DT);
            t.poses.push(Pose2::new(x, 0.0, 0.0));
            t.speeds.push(v);
        }
        t
    }

    #[test]
    fn a_candidate_that_drives_into_a_forecast_agent_is_never_chosen_over_one_that_does_not() {
        let road = Road::new(Layout::Straight, 1);
        let route = *road.ego_routes().last().unwrap();
        let path = road.path(route).clone();
        let mut scene = road.scene(3, route, 110.0, 10.0);
        // A car standing 20 m ahead; the first candidate drives on, the second stops short.
        let s_car = 110.0 + scene.ego.vehicle.front_length + 20.0 + Body::CAR.length / 2.0;
        scene
            .agents
            .push(agent(1, Body::CAR, false, |_| on_path(&path, s_car, 0.0, 0.0)));
        let candidates = [straight(10.0, 0.0), straight(10.0, -3.0)];
        let scores = score_candidates(&scene, &candidates).unwrap();
        assert_eq!(scores[0].nc, 0.0);
        assert_eq!(scores[1].nc, 1.0);
        assert_eq!(best_index(&scores), Some(1));
    }

    #[test]
    fn the_cautious_forecast_sees_a_lead_braking_at_t_that_constant_velocity_does_not() {
        let road = Road::new(Layout::Straight, 1);
        let route = *road.ego_routes().last().unwrap();
        let path = road.path(route).clone();
        let mut scene = road.scene(3, route, 110.0, 10.0);
        // A lead 25 m ahead at 10 m/s at t, braking at 5 m/s² since 1 s before t.
        let s0 = 110.0 + 25.0;
        scene.agents.push(agent(1, Body::CAR, false, |t| {
            let v = (10.0 - 5.0 * t).clamp(0.0, 15.0);
            let s = if t <= 2.0 {
                s0 + 10.0 * t - 2.5 * t * t
            } else {
                s0 + 10.0
            };
            on_path(&path, s, 0.0, v)
        }));
        let candidates = [straight(10.0, 0.0), straight(10.0, -3.0)];
        let cv = score_candidates_with(&scene, &candidates, SeenForecast::ConstantVelocity).unwrap();
        assert_eq!(cv[0].nc, 1.0, "at constant velocity the lead keeps its distance");
        let cautious = score_candidates_with(&scene, &candidates, SeenForecast::Cautious).unwrap();
        assert_eq!(cautious[0].nc, 0.0, "braking on, the lead is hit");
        assert_eq!(cautious[1].nc, 1.0);
        assert_eq!(best_index(&cautious), Some(1));
        assert!(cautious.iter().zip(&cv).all(|(a, b)| a.pdms <= b.pdms));
    }

    #[test]
    fn equal_candidates_give_back_the_first() {
        let road = Road::new(Layout::Straight, 1);
        let scene = road.scene(3, road.ego_routes()[0], 110.0, 10.0);
        let same = vec![straight(10.0, 0.0); 5];
        let scores = score_candidates(&scene, &same).unwrap();
        assert!(scores.windows(2).all(|w| w[0] == w[1]));
        assert_eq!(best_index(&scores), Some(0));
        assert_eq!(best_index(&[]), None);
    }

    #[test]
    fn the_score_uses_nothing_of_the_future() {
        // An agent whose recorded future swerves into the ego's lane: it stands still at t, so
        // the forecast leaves it where it is, and selection cannot know.
        let road = Road::new(Layout::Straight, 1);
        let route = *road.ego_routes().last().unwrap();
        let path = road.path(route).clone();
        let mut scene = road.scene(3, route, 110.0, 10.0);
        let s_car = 110.0 + 25.0;
        scene.agents.push(agent(1, Body::CAR, false, |t| {
            let lateral = if t <= 0.0 { 3.5 } else { (3.5 - 2.0 * t).max(0.0) };
            on_path(&path, s_car, lateral, 0.0)
        }));
        let cv = [straight(10.0, 0.0)];
        assert_eq!(score_candidates(&scene, &cv).unwrap()[0].nc, 1.0);
        assert_eq!(crate::PdmScorer::default().score(&scene, &cv[0]).unwrap().nc, 0.0);
    }
}
