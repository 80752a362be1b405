//! The synthetic world: road layouts, the traffic simulation that moves every road user, and the
//! generator that turns a seed into a recorded scene.

pub mod generate;
pub mod layouts;
pub mod traffic;
