//! Metrics as JSON lines (`metrics.jsonl`), one object per logged step.

use crate::checkpoint::CheckpointError;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

/// A JSON-lines record that belongs to an optimiser step.
pub trait StepRecord: Serialize + DeserializeOwned {
    fn step(&self) -> usize;
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRecord {
    pub step: usize,
    pub epoch: u64,
    pub lr: f64,
    /// Mean total loss over the steps since the previous record.
    pub loss: f64,
    pub ce: f64,
    pub seg: f64,
    /// The detection set loss and its class and box terms (absent in runs without the head).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub det: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub det_class: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub det_box: Option<f64>,
    /// Teacher-forced tokens whose argmax is the label.
    pub token_accuracy: f64,
    pub samples_per_s: f64,
    pub elapsed_s: f64,
}

impl StepRecord for MetricsRecord {
    fn step(&self) -> usize {
        self.step
    }
}

pub struct MetricsWriter<T = MetricsRecord> {
    path: PathBuf,
    record: PhantomData<T>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// The records of an imitation run's metrics file.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRecord>, CheckpointError> {
    read_records(path)
}

/// The records of a metrics file; lines that do not parse (a line cut by a kill) are skipped.
pub fn read_records<T: StepRecord>(path: &Path) -> Result<Vec<T>, CheckpointError> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
}

impl<T: StepRecord> MetricsWriter<T> {
    /// Opens `path` for a run at `step`: records past `step` (written after the checkpoint a
    /// killed run resumes from) are dropped, so the file never holds a step twice.
    pub fn open(path: &Path, step: usize) -> Result<MetricsWriter<T>, CheckpointError> {
        let kept: Vec<T> = read_records::<T>(path)?
            .into_iter()
            .filter(|r| r.step() <= step)
            .collect();
        let mut text = String::new();
        for r in &kept {
            text.push_str(&serde_json::to_string(r).unwrap_or_default());
            text.push('\n');
        }
        std::fs::write(path, text).map_err(io(path))?;
        Ok(MetricsWriter {
            path: path.to_path_buf(),
            record: PhantomData,
        })
    }

    pub fn write(&mut self, record: &T) -> Result<(), CheckpointError> {
        let line = serde_json::to_string(record).map_err(|e| CheckpointError::Corrupt {
            path: self.path.display().to_string(),
            message: e.to_string(),
        })?;
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&self.path)
            .map_err(io(&self.path))?;
        writeln!(f, "{line}").map_err(io(&self.path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_without_detection_read_and_write_as_before() {
        let old = r#"{"step":10,"epoch":0,"lr":0.0006,"loss":2.5,"ce":2.4,"seg":0.2,"token_accuracy":0.3,"samples_per_s":27.0,"elapsed_s":12.0}"#;
        let r: MetricsRecord = serde_json::from_str(old).unwrap();
        assert_eq!(r.det, None);
        assert_eq!(serde_json::to_string(&r).unwrap(), old);
        let with = MetricsRecord {
            det: Some(1.5),
            det_class: Some(0.5),
            det_box: Some(1.0),
            ..r
        };
        let text = serde_json::to_string(&with).unwrap();
        assert!(text.contains(r#""det":1.5,"det_class":0.5,"det_box":1.0"#), "{text}");
    }
}
