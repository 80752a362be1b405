//! Traffic simulation at 0.1 s: IDM car-following along lane paths, pure-pursuit steering,
//! yielding at path conflicts in junctions and at lane drops, MOBIL lane changes (and scripted
//! cut-ins), nudging around obstacles that intrude into the lane, and pedestrians that walk
//! over zebra crossings, waiting for vehicles that cannot stop and being yielded to by those
//! that can. The ego expert is one of the vehicles.
//!
//! Every vehicle integrates `tisa_core::kinematics::step` (acceleration, yaw rate), so the
//! expert's ground truth is exactly representable by the planner's kinematic model. Lateral
//! manoeuvres (lane changes, nudges, keeping to the kerb) are a smooth lateral offset from the
//! lane path that the pure-pursuit steering follows.
//!
//! The parts: the driver's parameters and speed rules (`driver`), a road user and what it
//! carries (`vehicle`, with the generator's `scripts`), the conflict points of two paths
//! (`conflicts`), and the simulation that steps them all (`simulation`), applying what each road
//! user decided before the step (`decision`). Each decision of a step has its file: whom a driver perceives (`perception`), right of way at conflicts
//! (`right_of_way`), the acceleration and steering commands (`control`), lane changes
//! (`lane_change`), nudges (`nudge`), and pedestrians at zebra crossings (`pedestrians`).

mod conflicts;
mod control;
mod decision;
mod driver;
mod lane_change;
mod nudge;
mod pedestrians;
mod perception;
mod right_of_way;
mod scripts;
mod simulation;
#[cfg(test)]
mod test_car;
mod vehicle;

pub use driver::{stop_accel, Idm, LaneChange};
pub use scripts::{BrakeScript, ForcedChange, Unseen};
pub use simulation::{Event, Simulation};
pub use vehicle::{Behaviour, Driver, Nudge, Replay, RoutePath, Vehicle, Walker};
