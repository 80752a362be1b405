//! The Python reference server (`bench/python/reference_server.py`, the baseline of the serving
//! comparison) answers the plans `tisa-server` answers: `bench/python/check_reference.py` posts
//! the features example and variants of it to both and fails on the first difference, here
//! against the server as the test suite runs it, in tract and in ONNX Runtime.

use std::process::Command;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::repo::{root as repo, venv_tool};
use tisa_runtime::RuntimeKind;

#[test]
fn the_python_reference_server_answers_the_plans_of_tisa_server_in_tract_and_ort() {
    let Some(python) = venv_tool("python") else {
        return;
    };
    let model = repo().join("models/default");
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let server = TestServer::start(&model, kind, test_config());
        let out = Command::new(&python)
            .arg(repo().join("bench/python/check_reference.py"))
            .arg("--model")
            .arg(&model)
            .args(["--tisa-url", &format!("http://{}", server.addr), "--repeat", "3"])
            .output()
            .expect("run check_reference.py");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        println!("{}:\n{text}", kind.name());
        assert!(
            out.status.success(),
            "{}: the reference disagrees:\n{text}",
            kind.name()
        );
        assert!(
            text.contains("ok: the reference server answers tisa-server's plans"),
            "{text}"
        );
    }
}
