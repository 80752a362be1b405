//! Generates burn code for the golden tiny export (`golden/*.onnx`, written by
//! `tisa-export-untrained --preset tiny --seed 7`) with burn-onnx's ModelGen.

fn main() {
    let graphs = ["golden/encoder.onnx", "golden/step.onnx", "golden/decoder_full.onnx"];
    let mut gen = burn_onnx::ModelGen::new();
    for g in graphs {
        println!("cargo:rerun-if-changed={g}");
        gen.input(g);
    }
    // No simplification: burn-onnx 0.22.0's attention fusion (onnx-ir `coalesce_attention`)
    // turns MatMul–Softmax–MatMul into burn's attention op without checking that the batch
    // dimensions agree, but the graphs broadcast them (the ego query and the TISA slots are
    // [1, …]); burn-flex then panics "attention_naive: key batch mismatch".
    gen.simplify(false);
    gen.out_dir("model/").run_from_script();
}
