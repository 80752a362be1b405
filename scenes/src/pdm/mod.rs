//! The PDM score as NAVSIM computes it, the reference planners it is compared with (the expert,
//! constant velocity, PDM-Closed), the forecasts they plan against, and the selection of a
//! planner's candidates by the same scorer.

pub mod baselines;
pub mod forecast;
pub mod pdm_closed;
pub mod pdm_score;
pub mod savgol;
pub mod score;
pub mod select;
