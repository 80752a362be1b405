//! What only the `trainer` binary has, not the `tisa-trainer` library: progress bars on the
//! terminal and the runs' PNG curves (`loss.png`, `dpo-loss.png`, `dpo-val-pdms.png`), drawn at
//! each checkpoint through the library's `Watch`.

pub mod bars;
pub mod curves;
pub mod dpo_curves;
