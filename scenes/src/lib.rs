//! `tisa-scenes`: the synthetic NAVSIM-like world of the TISA toolkit.
//!
//! Scenes ([`scene::Scene`]) are generated from a seed ([`generate()`]), stored in checksummed
//! shards ([`shard`]), and turned into training examples with simulated sensors
//! ([`example::build_example`]).

pub mod baselines;
pub mod camera;
pub mod closed_loop;
pub mod codec;
pub mod curate;
pub mod error;
pub mod example;
pub mod forecast;
pub mod generate;
pub mod geometry;
pub mod integer;
pub mod layouts;
pub mod lidar;
pub mod pdm_closed;
pub mod pdm_score;
pub mod picture;
pub mod probe;
pub mod raster;
pub mod savgol;
pub mod scene;
pub mod score;
pub mod select;
pub mod shard;
pub mod stats;
pub mod traffic;

pub use error::SceneError;
pub use example::{build_example, ExampleConfig};
pub use generate::{generate, generate_with, GenConfig};
pub use pdm_score::PdmScorer;
pub use scene::{Agent, AgentClass, Ego, Lane, Layout, LineType, Map, Scene, SceneTag, TrackState};
pub use score::{PdmResult, PdmSummary, SceneScorer};
pub use shard::{Dataset, ShardReader, ShardWriter, Split};
