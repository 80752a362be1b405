//! `tisa-scenes`: the synthetic NAVSIM-like world of the TISA toolkit.
//!
//! Scenes ([`scene::Scene`]) are generated from a seed ([`generate()`], [`world`]), stored in
//! checksummed shards ([`store::shard`]), turned into training examples with simulated sensors
//! ([`sensors::example::build_example`]) and scored as NAVSIM scores a plan ([`pdm`]). The
//! closed-loop simulator and the reaction probes build on all four.

// The layers, each a folder: the world, the sensors, the stores, the scorer.
pub mod pdm;
pub mod sensors;
pub mod store;
pub mod world;

pub mod closed_loop;
pub mod error;
pub mod geometry;
pub mod integer;
pub mod picture;
pub mod probe;
pub mod scene;

// The modules of the layers by their own names, as the rest of the workspace uses them.
pub use pdm::{baselines, forecast, pdm_closed, pdm_score, savgol, score, select};
pub use sensors::{camera, example, lidar, raster};
pub use store::{codec, curate, shard, stats};
pub use world::{generate, layouts, traffic};

pub use error::SceneError;
pub use example::{build_example, ExampleConfig};
pub use generate::{generate, generate_with, GenConfig};
pub use pdm_score::PdmScorer;
pub use scene::{Agent, AgentClass, Body, Ego, Lane, Layout, LineType, Map, Scene, SceneTag, TrackState};
pub use score::{PdmResult, PdmScores, PdmSummary, SceneScorer};
pub use shard::{Dataset, ShardReader, ShardWriter, Split};
