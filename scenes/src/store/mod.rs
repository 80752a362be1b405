//! Scenes on disk: the checksummed shard format and its record codec, curation into a subset,
//! and dataset statistics.

pub mod codec;
pub mod curate;
pub mod shard;
pub mod stats;
