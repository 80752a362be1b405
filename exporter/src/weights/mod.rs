//! The checkpoint's parameters by module path, and the bookkeeping that makes weight transfer
//! exact: every graph weight must name a parameter of the right shape, and every parameter must
//! be used by some graph (or be declared training-only).

pub mod from_burn;

use crate::error::ExportError;
use std::collections::{BTreeMap, BTreeSet};

/// One parameter: row-major f32 values with their shape (burn's layout).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Parameters by module path (`decoder.0.self_attn.query.weight`), and which ones were taken.
#[derive(Debug, Clone, Default)]
pub struct Weights {
    params: BTreeMap<String, ParamTensor>,
    used: BTreeSet<String>,
}

impl Weights {
    pub fn new() -> Weights {
        Weights::default()
    }

    pub fn insert(&mut self, path: &str, shape: Vec<usize>, data: Vec<f32>) -> Result<(), ExportError> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(ExportError::ShapeMismatch {
                path: path.into(),
                expected: shape,
                found: vec![data.len()],
            });
        }
        self.params.insert(path.to_string(), ParamTensor { shape, data });
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.params.len()
    }

    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    pub fn paths(&self) -> impl Iterator<Item = &str> {
        self.params.keys().map(String::as_str)
    }

    /// Total number of values.
    pub fn numel(&self) -> usize {
        self.params.values().map(|p| p.data.len()).sum()
    }

    /// Takes the parameter at `path`, which must have `shape` and finite values.
    pub fn take(&mut self, path: &str, shape: &[usize]) -> Result<&ParamTensor, ExportError> {
        let p = self.params.get(path).ok_or_else(|| ExportError::MissingParameter {
            path: path.into(),
            shape: shape.to_vec(),
        })?;
        if p.shape != shape {
            return Err(ExportError::ShapeMismatch {
                path: path.into(),
                expected: shape.to_vec(),
                found: p.shape.clone(),
            });
        }
        if p.data.iter().any(|v| !v.is_finite()) {
            return Err(ExportError::NonFinite { path: path.into() });
        }
        self.used.insert(path.to_string());
        Ok(p)
    }

    /// Mutable access for tests that corrupt or perturb a parameter.
    pub fn get_mut(&mut self, path: &str) -> Option<&mut ParamTensor> {
        self.params.get_mut(path)
    }

    pub fn remove(&mut self, path: &str) -> Option<ParamTensor> {
        self.params.remove(path)
    }

    /// Fails unless every parameter was taken, apart from those under `training_only` prefixes
    /// (module paths such as `seg_head`, matched at a `.` boundary).
    pub fn check_all_used(&self, training_only: &[String]) -> Result<(), ExportError> {
        let unused: Vec<String> = self
            .params
            .keys()
            .filter(|p| !self.used.contains(*p))
            .filter(|p| {
                !training_only
                    .iter()
                    .any(|t| p.as_str() == t || p.starts_with(&format!("{t}.")))
            })
            .cloned()
            .collect();
        if unused.is_empty() {
            Ok(())
        } else {
            Err(ExportError::UnusedParameters { paths: unused })
        }
    }

    /// SHA-256 over every parameter (path, shape, little-endian values), in path order.
    pub fn sha256(&self) -> String {
        let mut bytes = Vec::with_capacity(self.numel() * 4);
        for (path, p) in &self.params {
            bytes.extend(path.as_bytes());
            bytes.push(0);
            for &d in &p.shape {
                bytes.extend((d as u64).to_le_bytes());
            }
            for v in &p.data {
                bytes.extend(v.to_le_bytes());
            }
        }
        tisa_core::manifest::sha256_hex(&bytes)
    }

    /// Forgets which parameters were taken (before building the graphs again).
    pub fn reset_usage(&mut self) {
        self.used.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn take_checks_presence_shape_and_values() {
        let mut w = Weights::new();
        w.insert("a.weight", vec![2, 3], vec![0.5; 6]).unwrap();
        w.insert("b", vec![2], vec![1.0, f32::NAN]).unwrap();
        w.insert("seg_head.weight", vec![1], vec![0.0]).unwrap();
        assert!(w.insert("c", vec![2], vec![0.0]).is_err());
        assert_eq!(w.take("a.weight", &[2, 3]).unwrap().data.len(), 6);
        let e = w.take("a.weight", &[3, 2]).unwrap_err().to_string();
        assert!(
            e.contains("a.weight") && e.contains("[2, 3]") && e.contains("[3, 2]"),
            "{e}"
        );
        assert!(w.take("missing", &[1]).unwrap_err().to_string().contains("missing"));
        assert!(matches!(w.take("b", &[2]), Err(ExportError::NonFinite { .. })));
        let e = w.check_all_used(&["seg_head".into()]).unwrap_err().to_string();
        assert!(e.contains(": b") && !e.contains("seg_head"), "{e}");
        w.remove("b");
        w.check_all_used(&["seg_head".into()]).unwrap();
        assert!(
            w.check_all_used(&["seg".into()]).is_err(),
            "prefixes match whole path segments"
        );
    }
}
