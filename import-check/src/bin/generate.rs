//! `import-check-generate`: burn-onnx's ModelGen over the golden tiny export (`golden/*.onnx`),
//! writing burn code and weights to `generated/`, and the SHA-256 of each graph it read to
//! `generated/golden.sha256` (the test suite refuses generated code older than its graphs).
//!
//! Run it when the golden export changes:
//! `cargo run -p tisa-import-check --features generate --bin import-check-generate`.

use sha2::{Digest, Sha256};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = root.join("generated");
    let mut gen = burn_onnx::ModelGen::new();
    let mut hashes = String::new();
    for graph in tisa_import_check::GRAPHS {
        let path = root.join("golden").join(graph);
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        hashes += &format!("{:x}  {graph}\n", Sha256::digest(&bytes));
        gen.input(path.to_str().ok_or("non-UTF-8 path")?);
    }
    // No simplification: burn-onnx 0.22.0's attention fusion (onnx-ir `coalesce_attention`)
    // turns MatMul–Softmax–MatMul into burn's attention op without checking that the batch
    // dimensions agree, but the graphs broadcast them (the ego query and the TISA slots are
    // [1, …]); burn-flex then panics "attention_naive: key batch mismatch".
    gen.simplify(false);
    // Weights as bytes that the test reads from `generated/`, not a path baked into the code.
    gen.load_strategy(burn_onnx::LoadStrategy::Bytes);
    gen.out_dir(out.to_str().ok_or("non-UTF-8 path")?).run_from_cli();
    // The generator names its input by absolute path; keep the files free of this machine's.
    let prefix = format!("{}/", root.parent().unwrap_or(root).display());
    for graph in tisa_import_check::GRAPHS {
        let rs = out.join(graph.replace(".onnx", ".rs"));
        let code = std::fs::read_to_string(&rs)?;
        std::fs::write(&rs, code.replace(&prefix, ""))?;
    }
    std::fs::write(out.join("golden.sha256"), hashes)?;
    println!("wrote {}", out.display());
    Ok(())
}
