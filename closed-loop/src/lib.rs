//! `tisa-closed-loop`: the planners that drive the closed loop of `tisa_scenes::closed_loop`
//! from outside the world — the model over HTTP against a running `tisa-server`, greedy,
//! sampled or with the server's scored selection among its candidates (the model in process
//! through `tisa-runtime`'s plan loop is not here yet) — and the `closed-loop` CLI that runs
//! episodes over a dataset and compares the runs.

pub mod http_planner;
