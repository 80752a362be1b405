//! `tisa-closed-loop`: the planners that drive the closed loop of `tisa_scenes::closed_loop`
//! from outside the world — the model over HTTP against a running `tisa-server`, or in process
//! through `tisa-runtime` (tract or ORT) on the server's own rendering and selection, greedy,
//! sampled or with the scored selection among its candidates — and the `closed-loop` CLI that
//! runs episodes over a dataset and compares the runs.

pub mod http_planner;
pub mod model_sampling;
pub mod runtime_planner;
