//! Right of way at path conflicts: where another vehicle goes first (the one that gets there
//! first at a crossing, the through lane at a lane drop), the stop short of the conflict point.

use super::simulation::Simulation;
use super::vehicle::Vehicle;

impl Simulation {
    /// Distance to a stop before a conflict point where another vehicle has the right of way.
    pub(super) fn yield_gap(&self, i: usize) -> Option<f64> {
        let me = &self.vehicles[i];
        let mut best: Option<f64> = None;
        for c in self.conflicts[i].iter().filter(|c| self.perceives(i, c.other)) {
            let o = &self.vehicles[c.other];
            let d_me = c.s_self - me.s;
            if d_me - me.front < -1.0 || d_me > 70.0 {
                continue; // passed it, or far away
            }
            if o.s - o.rear > c.clear_other + 1.5 {
                continue; // the other has cleared it
            }
            // Committed: cannot stop before the point any more.
            let stop_dist = me.v * me.v / (2.0 * 5.0);
            if d_me - me.front - 1.0 < stop_dist && me.v > 1.0 {
                continue;
            }
            let d_o = c.s_other - o.s;
            if d_o > 90.0 {
                continue;
            }
            let inside = |d: f64, v: &Vehicle| d - v.front < 2.0;
            let (me_in, o_in) = (inside(d_me, me), inside(d_o, o));
            let t_me = (d_me - me.front).max(0.0) / me.v.max(1.0);
            let t_o = (d_o - o.front).max(0.0) / o.v.max(1.0);
            let other_first = if c.merging {
                // Merging: only into a gap of 1.5 s before the other arrives.
                (o_in || !me_in) && t_o < t_me + 1.5
            } else if c.other_merging {
                (o_in && !me_in) || t_o + 1.5 < t_me
            } else if me_in != o_in {
                o_in
            } else if (t_o - t_me).abs() > 0.3 {
                t_o < t_me
            } else {
                o.id < me.id
            };
            if other_first {
                let gap = d_me - me.front - 1.5;
                if best.is_none_or(|g| gap < g) {
                    best = Some(gap);
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Path;
    use crate::scene::AgentClass;
    use crate::world::traffic::Idm;

    #[test]
    fn crossing_paths_yield() {
        let pa = Path::new(&[[-100.0, 0.0], [100.0, 0.0]]);
        let pb = Path::new(&[[0.0, -100.0], [0.0, 100.0]]);
        let idm = Idm::default();
        let a = Vehicle::on_path(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            pa,
            &[10.0; 2],
            vec![(90.0, 110.0, 10)],
            60.0,
            10.0,
            idm,
        );
        let b = Vehicle::on_path(
            2,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            pb,
            &[10.0; 2],
            vec![(90.0, 110.0, 11)],
            62.0,
            10.0,
            idm,
        );
        let mut sim = Simulation::new(vec![a, b]);
        let mut min_d = f64::INFINITY;
        for _ in 0..150 {
            sim.step();
            let (p, q) = (sim.vehicles[0].pose, sim.vehicles[1].pose);
            min_d = min_d.min(p.distance(&q));
        }
        assert!(min_d > 4.0, "vehicles came within {min_d} m");
    }
}
