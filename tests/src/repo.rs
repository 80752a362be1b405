//! Paths of the repository the tests run in, and the project's Python tools (`.venv`, made by
//! `scripts/python-env`).

use std::path::PathBuf;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `.venv/bin/NAME`; without it the calling test is skipped, loudly, except in CI (`CI` set),
/// where it fails.
pub fn venv_tool(name: &str) -> Option<PathBuf> {
    let exe = root().join(".venv/bin").join(name);
    if exe.is_file() {
        return Some(exe);
    }
    let why = format!("{} is missing: run scripts/python-env", exe.display());
    if std::env::var_os("CI").is_some() {
        panic!("{why}");
    }
    eprintln!("\n*** SKIPPED: {why} ***\n");
    None
}
