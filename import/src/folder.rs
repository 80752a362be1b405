//! Finding the files of a dataset folder by their Argoverse 2 names.

use crate::error::{ImportError, Result};
use std::path::{Path, PathBuf};

/// Files in `dir` whose names start with `prefix` and end with `suffix`, sorted.
pub fn matching(dir: &Path, prefix: &str, suffix: &str) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        return Err(ImportError::Missing {
            path: dir.to_path_buf(),
            what: "no such folder".into(),
        });
    }
    let entries = std::fs::read_dir(dir).map_err(|e| ImportError::io(dir, e))?;
    let mut found = Vec::new();
    for e in entries {
        let p = e.map_err(|e| ImportError::io(dir, e))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if name.starts_with(prefix) && name.ends_with(suffix) && p.is_file() {
            found.push(p);
        }
    }
    found.sort();
    Ok(found)
}

/// The one file in `dir` named `prefix…suffix`; none or several is an error naming the folder.
pub fn exactly_one(dir: &Path, prefix: &str, suffix: &str) -> Result<PathBuf> {
    let mut found = matching(dir, prefix, suffix)?;
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(ImportError::Missing {
            path: dir.to_path_buf(),
            what: format!("no {prefix}*{suffix} file"),
        }),
        n => Err(ImportError::Missing {
            path: dir.to_path_buf(),
            what: format!("{n} {prefix}*{suffix} files, expected one"),
        }),
    }
}

/// The first of `names` that exists in `dir`.
pub fn first_of(dir: &Path, names: &[&str]) -> Result<PathBuf> {
    names
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.is_file())
        .ok_or_else(|| ImportError::Missing {
            path: dir.to_path_buf(),
            what: format!("none of {} here", names.join(", ")),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_and_ambiguous_files_name_the_folder() {
        let dir = tempfile::tempdir().unwrap();
        let e = exactly_one(dir.path(), "log_map_archive_", ".json")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&dir.path().display().to_string()) && e.contains("no log_map_archive_*.json"),
            "{e}"
        );
        std::fs::write(dir.path().join("log_map_archive_a.json"), "{}").unwrap();
        assert!(exactly_one(dir.path(), "log_map_archive_", ".json").is_ok());
        std::fs::write(dir.path().join("log_map_archive_b.json"), "{}").unwrap();
        assert!(exactly_one(dir.path(), "log_map_archive_", ".json")
            .unwrap_err()
            .to_string()
            .contains("2 log_map_archive_"));
        let e = first_of(dir.path(), &["annotations.feather", "annotations_with_ego.feather"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("none of annotations.feather, annotations_with_ego.feather"),
            "{e}"
        );
        assert!(matching(&dir.path().join("nope"), "", "")
            .unwrap_err()
            .to_string()
            .contains("no such folder"));
    }
}
