//! `tisa-runtime`: runs a TISA planner, and plans with it.
//!
//! - [`Runtime`] and [`StepDecoder`]: encode a batch of scenes once, then step a decoder that
//!   carries its own KV cache. [`tract`] and [`ort`] implement them over the exported graphs
//!   (`encoder.onnx`, `step.onnx`, `decoder_full.onnx` of the contract in `tisa_core::graph`);
//!   the trainer implements them over the burn model.
//! - [`Planner`]: the one plan loop over any of them — greedy or seeded sampling
//!   (`tisa_core::sampling`), N candidates per scene, `tisa_core` kinematics, and a pluggable
//!   [`Select`] of the plan among the candidates.
//! - [`ModelFiles`]: a model directory, its manifest and graphs verified.
//!
//! One tensor type ([`Tensor`]) and one error type ([`RuntimeError`]) cross every boundary. The
//! `tract` and `ort` features (on by default) bring the two runtimes; without them the crate is
//! the loop and its traits, which is what the trainer needs.

pub mod candidate;
pub mod encoding;
pub mod error;
#[cfg(all(feature = "tract", feature = "ort"))]
pub mod load;
pub mod model_dir;
pub mod planner;
pub mod pool;
pub mod runtime;
pub mod tensor;

#[cfg(feature = "ort")]
pub mod ort;
#[cfg(feature = "tract")]
pub mod tract;

pub use candidate::{Candidate, MostLikely, Select};
pub use encoding::{Encoded, EncoderInput, InputShapes};
pub use error::RuntimeError;
#[cfg(all(feature = "tract", feature = "ort"))]
pub use load::{load, load_each, Loaded};
pub use model_dir::{ModelError, ModelFiles};
pub use planner::{BatchShare, PlanError, PlanOutput, PlanSpec, PlanTiming, Planner, RowSharing, SceneTask};
pub use runtime::{GraphBytes, Runtime, RuntimeKind, RuntimeOptions, StepDecoder};
pub use tensor::Tensor;
