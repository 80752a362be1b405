//! What a driver perceives of the others: whom it sees now (a scripted blind spot hides one until
//! a step), where another's box lies along a path, the road user ahead in its corridor, and the
//! nearest vehicles ahead and behind on a lane beside.

use super::simulation::Simulation;
use super::vehicle::{Driver, Vehicle};
use crate::geometry::{dist, Path};
use crate::scene::AgentClass;
use tisa_core::se2::wrap_angle;

/// Where another road user's box lies along a path.
#[derive(Debug, Clone, Copy)]
pub(super) struct OnPath {
    /// Arc length and lateral offset (left positive) of its box centre.
    pub(super) s: f64,
    pub(super) lateral: f64,
    /// Half extents of its box along and across the path.
    pub(super) half_along: f64,
    pub(super) half_across: f64,
    /// Its heading relative to the path's there.
    pub(super) heading: f64,
}

/// A vehicle found ahead of or behind a point of a path.
#[derive(Debug, Clone, Copy)]
pub(super) struct Neighbour {
    pub(super) index: usize,
    /// Bumper-to-bumper gap (m).
    pub(super) gap: f64,
    /// Speed along the path.
    pub(super) v: f64,
}

impl Simulation {
    /// Whether vehicle `i` perceives road user `j` now.
    pub(super) fn perceives(&self, i: usize, j: usize) -> bool {
        let id = self.vehicles[j].id;
        self.vehicles[i]
            .driver()
            .and_then(|d| d.unseen)
            .is_none_or(|u| u.id != id || self.steps >= u.until_step)
    }

    /// Projection of road user `o`'s box onto `path`, searched from `behind` metres before `s`
    /// to 90 m after it.
    pub(super) fn project_other(path: &Path, s: f64, o: &Vehicle, behind: f64) -> OnPath {
        let c = o.center();
        let (sj, lateral) = path.project_window([c.x, c.y], s - behind, s + 90.0);
        let heading = wrap_angle(c.heading - path.pose_at(sj).heading);
        let (sd, cd) = heading.sin_cos();
        OnPath {
            s: sj,
            lateral,
            half_along: 0.5 * (o.length * cd.abs() + o.width * sd.abs()),
            half_across: 0.5 * (o.length * sd.abs() + o.width * cd.abs()),
            heading,
        }
    }

    /// Whether an obstacle of `driver`'s nudge will be clear of `me` when it gets there.
    fn passes_clear(me: &Vehicle, driver: &Driver, gap: f64, lat: f64, half_across: f64) -> bool {
        if driver.nudge.is_none() {
            return false;
        }
        let target = driver.offset_target();
        let t_reach = gap.max(0.0) / me.v.max(0.3);
        let t_done = (target - me.offset).abs() / 0.6 + 1.0;
        let lat_then = if t_reach >= t_done {
            target
        } else {
            me.offset + (target - me.offset) * (t_reach / t_done)
        };
        (lat - lat_then).abs() >= 0.5 * me.width + half_across + 0.15
    }

    /// The gap (bumper to bumper along `i`'s path) and the along-path speed of the nearest
    /// road user ahead that is, or is about to be, in `i`'s corridor: overlapping it, changing
    /// into its lane, drifting into it, or (pedestrians, cyclists) crossing it.
    pub(super) fn leader_of(&self, i: usize) -> Option<Neighbour> {
        let me = &self.vehicles[i];
        let driver = me.driver();
        let my_lat = me.offset;
        let mut best: Option<Neighbour> = None;
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i || !self.perceives(i, j) {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > 90.0 {
                continue;
            }
            let on = Self::project_other(&me.path, me.s, o, 5.0);
            let (sj, lat, dh) = (on.s, on.lateral, on.heading);
            let (half_along, half_across) = (on.half_along, on.half_across);
            if sj <= me.s {
                continue;
            }
            let mut gap = sj - me.s - me.front - half_along;
            let lat_rel = lat - my_lat;
            let reach = 0.5 * me.width + half_across + 0.3;
            let mut in_lane = lat_rel.abs() <= reach;
            if let Some(d) = driver.filter(|d| in_lane && d.nudge.as_ref().is_some_and(|n| n.ids.contains(&j))) {
                in_lane = !Self::passes_clear(me, d, gap, lat, half_across);
            }
            if !in_lane && o.route.is_some() && o.route == me.route && !o.is_walker() && lat_rel.abs() < 5.5 {
                in_lane = true; // changing into my lane: as good as a turn signal
            }
            let vlat = o.v * dh.sin();
            if !in_lane && dh.abs() < 0.6 && vlat.abs() > 0.3 && lat_rel * vlat < 0.0 {
                // Drifting towards my corridor: where will it be in 1.2 s?
                let pred = lat_rel + vlat * 1.2;
                in_lane = pred.abs() <= reach || pred.signum() != lat_rel.signum();
            }
            if !in_lane
                && matches!(o.class, AgentClass::Pedestrian | AgentClass::Cyclist)
                && dh.abs() >= 0.6
                && vlat.abs() > 0.2
                && lat_rel * vlat < 0.0
            {
                // Crossing my path: in my corridor before I get past?
                let t_in = (lat_rel.abs() - reach - 0.3).max(0.0) / vlat.abs();
                let horizon = (gap.max(0.0) / me.v.max(1.0) + 1.5).min(4.0);
                in_lane = t_in <= horizon;
            }
            if !in_lane {
                continue;
            }
            if driver.is_some_and(|d| d.wait_back.contains(&j)) {
                gap -= 6.0;
            }
            let v_along = o.v * dh.cos();
            if best.is_none_or(|b| gap < b.gap) {
                best = Some(Neighbour {
                    index: j,
                    gap,
                    v: v_along,
                });
            }
        }
        best
    }

    /// The nearest vehicles ahead and behind point `s` of route `cand` (a lane `width` wide),
    /// from `i`'s point of view (its own front and rear bumpers).
    pub(super) fn neighbours_on(
        &self,
        i: usize,
        cand: usize,
        path: &Path,
        s: f64,
        width: f64,
    ) -> (Option<Neighbour>, Option<Neighbour>) {
        let me = &self.vehicles[i];
        let (mut ahead, mut behind): (Option<Neighbour>, Option<Neighbour>) = (None, None);
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i || o.is_walker() || !self.perceives(i, j) {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > 100.0 {
                continue;
            }
            let on = Self::project_other(path, s, o, 90.0);
            let (sj, lat, dh) = (on.s, on.lateral, on.heading);
            let (half_along, half_across) = (on.half_along, on.half_across);
            if (sj - s).abs() > 90.0 {
                continue;
            }
            // In that lane, or changing into it.
            if lat.abs() > 0.5 * width + half_across - 0.2 && o.route != Some(cand) {
                continue;
            }
            let v = o.v * dh.cos();
            if sj >= s {
                let gap = sj - s - me.front - half_along;
                if ahead.is_none_or(|a| gap < a.gap) {
                    ahead = Some(Neighbour { index: j, gap, v });
                }
            } else {
                let gap = s - sj - me.rear - half_along;
                if behind.is_none_or(|b| gap < b.gap) {
                    behind = Some(Neighbour { index: j, gap, v });
                }
            }
        }
        (ahead, behind)
    }
}
