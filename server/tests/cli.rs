//! The binary's refusals: a missing model directory, an unknown runtime.

use std::process::Command;

fn server() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tisa-server"))
}

#[test]
fn a_missing_model_dir_is_refused_with_its_path() {
    let out = server()
        .args(["--model", "/no/such/model", "--addr", "127.0.0.1:0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/no/such/model"), "{err}");
}

#[test]
fn an_unknown_runtime_is_refused() {
    let out = server().args(["--runtime", "burn"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tract or ort"));
}

#[test]
fn help_lists_the_flags() {
    let out = server().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in [
        "--model",
        "--runtime",
        "--addr",
        "--ort-lib",
        "--max-in-flight",
        "--timeout-ms",
        "--max-batch",
        "--batch-window-us",
        "--batch-inexact",
    ] {
        assert!(text.contains(flag), "{flag}");
    }
}
