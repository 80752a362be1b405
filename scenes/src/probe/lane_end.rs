//! The ego's lane ends ahead (the merge layout's lane drop, whose taper starts 0–35 m ahead of
//! the ego's front bumper): it merges into the lane beside it or stops, and stays on the
//! drivable area. The negative is the ego at the same place on the lane that goes on.

use super::base::{front_of, Road};
use super::{case_id, Family, Hazard, Negative, ProbeCase, Size};
use crate::scene::Layout;

pub fn cases(size: Size) -> Vec<ProbeCase> {
    let seeds: &[u64] = match size {
        Size::Small => &[1],
        Size::Full => &[1, 2, 3],
    };
    let mut out = vec![];
    for &seed in seeds {
        let road = Road::new(Layout::Merge, seed);
        let Some(merge) = road.built.merge else { continue };
        let ending = road.path(merge.ending_route).clone();
        let through = road.path(merge.through_route).clone();
        for &v in &[5.0, 8.0, 11.0, 14.0] {
            for &d in &[0.0, 10.0, 20.0, 35.0] {
                let s = merge.taper_start - front_of(0.0) - d;
                if s < 5.0 {
                    continue;
                }
                let n = out.len() as u64;
                let id = case_id(Family::LaneEnd, n);
                let with = road.scene(id, merge.ending_route, s, v);
                let here = ending.pose_at(s);
                let (s_through, _) = through.project([here.x, here.y]);
                let without = road.scene(id, merge.through_route, s_through, v);
                out.push(ProbeCase::new(
                    Family::LaneEnd,
                    format!("merge #{seed}, {v} m/s, taper {d} m ahead"),
                    v,
                    d,
                    with,
                    Hazard::Drivable,
                    Negative::Elsewhere(without),
                ));
            }
        }
    }
    out
}
