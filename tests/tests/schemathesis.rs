//! The server against its own served `/openapi.json`: schemathesis (pinned by
//! `scripts/python-env`) generates requests from the document, valid and invalid, and checks
//! that none is answered ≥ 500 and that every answer matches the document, on `models/default`
//! in tract and in ONNX Runtime. The server's own request counts confirm it: no 5xx, and some
//! plans answered 200 (the generated requests reached the planner).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::repo::{root as repo, venv_tool};
use tisa_runtime::RuntimeKind;

/// Examples per operation and phase, the seed, and the time budget of one run (schemathesis
/// fuzzes until the budget is spent), seconds: two runs fit in two minutes on 2 cores.
const MAX_EXAMPLES: u32 = 40;
const SEED: u32 = 20;
const MAX_TIME_S: u64 = 50;

/// What one run of schemathesis printed and how it ended.
struct Run {
    ok: bool,
    output: String,
    seconds: f64,
}

/// Runs schemathesis against the server at `url`, in `dir` (hypothesis keeps its database there),
/// killed past three times its budget.
fn run(exe: &Path, url: &str, dir: &Path) -> Run {
    let start = Instant::now();
    let mut child = Command::new(exe)
        .current_dir(dir)
        .env("NO_COLOR", "1")
        .args(["run", url, "--checks", "not_a_server_error,response_schema_conformance"])
        .args(["--max-examples", &MAX_EXAMPLES.to_string()])
        .args(["--seed", &SEED.to_string()])
        .args(["--max-time", &MAX_TIME_S.to_string()])
        .args(["--workers", "1", "--request-timeout", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", exe.display()));
    let deadline = start + Duration::from_secs(3 * MAX_TIME_S + 60);
    let status = loop {
        match child.try_wait().expect("wait for schemathesis") {
            Some(status) => break status,
            None if Instant::now() > deadline => {
                let _ = child.kill();
                panic!("schemathesis ran past {} s", 3 * MAX_TIME_S + 60);
            }
            None => std::thread::sleep(Duration::from_millis(200)),
        }
    };
    let out = child.wait_with_output().expect("schemathesis output");
    Run {
        ok: status.success(),
        output: format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// The numbers of schemathesis' summary line `N generated, N passed[, …]`.
fn cases(output: &str) -> Option<(u64, u64)> {
    let line = output.lines().find(|l| l.contains(" generated, "))?;
    let number = |word: &str| {
        line.split(',')
            .find(|part| part.trim().ends_with(word))
            .and_then(|part| part.split_whitespace().next())
            .and_then(|n| n.parse().ok())
    };
    Some((number("generated")?, number("passed")?))
}

/// The server's `tisa_requests_total` as (route, status, count).
fn request_counts(metrics: &str) -> Vec<(String, u16, u64)> {
    metrics
        .lines()
        .filter_map(|l| l.strip_prefix("tisa_requests_total{route=\""))
        .filter_map(|rest| {
            let (route, rest) = rest.split_once("\",status=\"")?;
            let (status, count) = rest.split_once("\"} ")?;
            Some((route.to_string(), status.parse().ok()?, count.trim().parse().ok()?))
        })
        .collect()
}

#[test]
fn the_summary_and_the_metrics_are_read() {
    assert_eq!(
        cases("Test cases:\n  4715 generated, 4715 passed\n"),
        Some((4715, 4715))
    );
    assert_eq!(
        cases("  12 generated, 10 passed, 2 failed\n"),
        Some((12, 10)),
        "failures are counted apart"
    );
    assert_eq!(cases("no summary"), None);
    let m = "# TYPE tisa_requests_total counter\ntisa_requests_total{route=\"/v1/plan\",status=\"200\"} 16\n\
             tisa_requests_total{route=\"other\",status=\"404\"} 1\ntisa_in_flight 1\n";
    assert_eq!(
        request_counts(m),
        vec![("/v1/plan".to_string(), 200, 16), ("other".to_string(), 404, 1)]
    );
}

#[test]
fn schemathesis_finds_no_server_error_and_no_answer_off_the_document_in_tract_and_ort() {
    let Some(exe) = venv_tool("schemathesis") else {
        return;
    };
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("schemathesis-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a directory for schemathesis");
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let server = TestServer::start(&repo().join("models/default"), kind, test_config());
        let url = format!("http://{}/openapi.json", server.addr);
        let r = run(&exe, &url, &dir);
        let name = kind.name();
        assert!(r.ok, "{name}: schemathesis found failures:\n{}", r.output);
        let (generated, passed) =
            cases(&r.output).unwrap_or_else(|| panic!("{name}: no summary of the cases in\n{}", r.output));
        assert!(
            generated >= 100 && passed == generated,
            "{name}: {passed} of {generated} cases passed:\n{}",
            r.output
        );
        let counts = request_counts(&server.get("/metrics").text());
        let server_errors: Vec<_> = counts.iter().filter(|(_, status, _)| *status >= 500).collect();
        assert!(server_errors.is_empty(), "{name}: answers ≥ 500: {server_errors:?}");
        let plans: u64 = counts
            .iter()
            .filter(|(route, status, _)| route.ends_with("/plan") && *status == 200)
            .map(|(_, _, n)| n)
            .sum();
        assert!(plans > 0, "{name}: no generated request was planned: {counts:?}");
        let rendered = counts
            .iter()
            .any(|(route, status, _)| route == "/v1/render" && *status == 200);
        assert!(rendered, "{name}: no generated request was rendered: {counts:?}");
        eprintln!(
            "schemathesis on {name}: {generated} cases in {:.0} s, all passed; {plans} planned (200), the \
             server's counts {counts:?}",
            r.seconds
        );
        server.shutdown().expect("graceful shutdown");
    }
}
