//! Finding the ONNX Runtime shared library: `--ort-lib`, then `ORT_DYLIB_PATH`, then the
//! project's own Python environment (`.venv/lib/python*/site-packages/onnxruntime/capi`).

use std::path::{Path, PathBuf};

/// Where the library was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OrtLibrarySource {
    Flag,
    Env,
    Venv,
}

/// Resolves the library path. `start` is where the search for a `.venv` begins (it walks up
/// through the parents); `env` is the value of `ORT_DYLIB_PATH`.
pub fn find_ort_library(
    flag: Option<&Path>,
    env: Option<&str>,
    start: &Path,
) -> Result<(PathBuf, OrtLibrarySource), String> {
    if let Some(p) = flag {
        return if p.is_file() {
            Ok((p.to_path_buf(), OrtLibrarySource::Flag))
        } else {
            Err(format!("--ort-lib {}: no such file", p.display()))
        };
    }
    if let Some(e) = env.filter(|e| !e.is_empty()) {
        let p = PathBuf::from(e);
        return if p.is_file() {
            Ok((p, OrtLibrarySource::Env))
        } else {
            Err(format!("ORT_DYLIB_PATH={e}: no such file"))
        };
    }
    for dir in start.ancestors() {
        if let Some(p) = venv_library(&dir.join(".venv")) {
            return Ok((p, OrtLibrarySource::Venv));
        }
    }
    Err(format!(
        "no ONNX Runtime library: pass --ort-lib PATH/libonnxruntime.so, set ORT_DYLIB_PATH, or install onnxruntime into a .venv at or above {}",
        start.display()
    ))
}

/// `libonnxruntime.so*` in `venv/lib/python*/site-packages/onnxruntime/capi`.
fn venv_library(venv: &Path) -> Option<PathBuf> {
    let lib = venv.join("lib");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&lib)
        .ok()?
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("python"))
        .flat_map(|py| {
            std::fs::read_dir(py.path().join("site-packages/onnxruntime/capi"))
                .into_iter()
                .flatten()
                .flatten()
        })
        .map(|e| e.path())
        .filter(|p| {
            let n = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            (n.starts_with("libonnxruntime.so") || n == "libonnxruntime.dylib") && !n.contains("providers")
        })
        .collect();
    // The versioned file (libonnxruntime.so.1.x.y) sorts last and is the real one.
    found.sort();
    found.pop()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_wins_and_missing_files_are_named() {
        let e = find_ort_library(Some(Path::new("/no/such/libonnxruntime.so")), None, Path::new("/")).unwrap_err();
        assert!(e.contains("--ort-lib /no/such/libonnxruntime.so"));
        let e = find_ort_library(None, Some("/no/such.so"), Path::new("/")).unwrap_err();
        assert!(e.contains("ORT_DYLIB_PATH"));
    }

    #[test]
    fn venv_is_found_from_below() {
        let root = std::env::temp_dir().join(format!("tisa-ortlib-{}", std::process::id()));
        let capi = root.join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        std::fs::write(capi.join("libonnxruntime.so.1.31.1"), b"").unwrap();
        std::fs::write(capi.join("libonnxruntime_providers_shared.so"), b"").unwrap();
        let below = root.join("a/b");
        std::fs::create_dir_all(&below).unwrap();
        let (p, src) = find_ort_library(None, None, &below).unwrap();
        assert_eq!(src, OrtLibrarySource::Venv);
        assert!(p.ends_with("libonnxruntime.so.1.31.1"));
        let none = find_ort_library(None, None, Path::new("/proc")).unwrap_err();
        assert!(none.contains("--ort-lib"));
        std::fs::remove_dir_all(&root).unwrap();
    }
}
