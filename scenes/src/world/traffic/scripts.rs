//! What the scene generator scripts into a road user's behaviour: a cut-in, a road user it does
//! not perceive before a step, and a hard stop.

/// A scripted lane change into `target` (a cut-in): tried every step in
/// [`from_step`, `until_step`] and taken once vehicle `ahead_of` would be the new follower and
/// would not have to brake harder than `safe_decel`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcedChange {
    pub target: usize,
    pub from_step: usize,
    pub until_step: usize,
    pub ahead_of: u32,
    pub safe_decel: f64,
}

/// A road user this vehicle does not perceive before a step (it is hidden, or the driver is
/// looking elsewhere): the expert of a reaction scene notices an obstacle only at t, so that
/// its state at t says nothing of what is ahead and only the sensors show it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unseen {
    pub id: u32,
    pub until_step: usize,
}

/// A scripted hard stop: from `from_step` the vehicle brakes at `decel` until it stands, and
/// then stays where it stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeScript {
    pub from_step: usize,
    pub decel: f64,
}
