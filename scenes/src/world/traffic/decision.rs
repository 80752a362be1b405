//! What a road user decides before a step, from the state before it: its commands, the lane
//! change and the nudge it starts or ends, whom it waits behind, and whether it yields. Every
//! decision module writes its part; the simulation applies them all after.

use super::vehicle::Nudge;

/// What one road user decides before a step (for a pedestrian, `accel` is its next speed).
pub(super) struct Decision {
    pub(super) accel: f64,
    pub(super) yaw_rate: f64,
    pub(super) change: Option<RouteChange>,
    pub(super) nudge: NudgeChange,
    pub(super) wait_back: Vec<usize>,
    pub(super) yielding: bool,
    pub(super) walker_waiting: bool,
}

/// A lane change a vehicle decides on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct RouteChange {
    /// The route changed onto.
    pub(super) to: usize,
    /// The id of the vehicle it changes in front of, if any.
    pub(super) follower: Option<u32>,
    /// A scripted change (`ForcedChange`) rather than a MOBIL one.
    pub(super) forced: bool,
}

/// What a vehicle's decision does to the nudge it is making.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum NudgeChange {
    /// Leaves it as it is (none, or the one under way).
    Keep,
    /// Starts this nudge, or extends the one under way to it.
    Set(Nudge),
    /// Ends the one under way: every obstacle in it is behind.
    End,
}
