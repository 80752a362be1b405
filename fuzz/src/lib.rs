//! Fuzz targets of what a user controls: the body of `POST /v1/plan`, parsed and turned into the
//! encoder's tensors as the server does before it plans (for `models/default`), and scene data:
//! a whole shard file (header, record index, every record) and one scene record. Each target
//! takes any bytes and must answer with a value or an error naming what was wrong, never panic.
//!
//! `cargo +nightly fuzz run plan_request examples -- -max_total_time=60` drives them with
//! libFuzzer (`fuzz_targets/`, built with the `libfuzzer` feature); the tests below run every
//! target over a seed corpus and deterministic mutations of it, so that the suite catches a
//! regression without a fuzzer.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use tisa_runtime::{InputShapes, ModelFiles};
use tisa_scenes::shard::ShardReader;
use tisa_server::http::request::{parse, RequestLimits};
use tisa_server::inputs::encoder_input;

/// The model the request target parses for, loaded once.
struct Served {
    model: ModelFiles,
    shapes: InputShapes,
    limits: RequestLimits,
}

/// `models/default` of this checkout.
pub fn default_model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default")
}

fn served() -> &'static Served {
    static SERVED: OnceLock<Served> = OnceLock::new();
    SERVED.get_or_init(|| {
        let dir = default_model_dir();
        // The harness's own setup, not input: without the model there is nothing to fuzz.
        let model = ModelFiles::load(&dir).unwrap_or_else(|e| panic!("loading {}: {e}", dir.display()));
        let shapes = InputShapes::of(&model.manifest.config);
        Served {
            model,
            shapes,
            limits: RequestLimits::default(),
        }
    })
}

/// A `POST /v1/plan` body, as far as the server takes it before the model runs: the request
/// parsed and checked, its input rendered into encoder tensors. `Err` is the refusal's message.
pub fn plan_request(body: &[u8]) -> Result<(), String> {
    let s = served();
    let request = parse(body, &s.shapes, &s.limits).map_err(|e| e.to_string())?;
    encoder_input(request.input, request.ego, &s.model, &s.shapes).map_err(|e| e.to_string())?;
    Ok(())
}

/// A scene shard file: opened (header, index and its checksum) and every record read and
/// decoded. Returns the number of scenes.
pub fn shard_file(bytes: &[u8]) -> Result<usize, String> {
    // One file per thread, so that libFuzzer's workers and parallel tests do not share it.
    let path = std::env::temp_dir().join(format!(
        "tisa-fuzz-{}-{:?}.tshard",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::write(&path, bytes).map_err(|e| format!("writing {}: {e}", path.display()))?;
    let read = || -> Result<usize, String> {
        let reader = ShardReader::open(&path).map_err(|e| e.to_string())?;
        for i in 0..reader.len() {
            reader.get(i).map_err(|e| e.to_string())?;
        }
        Ok(reader.len())
    };
    let result = read();
    let _ = std::fs::remove_file(&path);
    result
}

/// One scene record (a shard's payload), decoded at the current record version.
pub fn scene_record(bytes: &[u8]) -> Result<(), String> {
    tisa_scenes::codec::decode(bytes).map(|_| ())
}

#[cfg(test)]
mod tests;
