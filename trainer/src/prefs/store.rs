//! The preference data on disk: every sampled candidate of every scene with its PDM sub-metrics
//! and reference log-probability, so that any pairing rule (multi-objective or naive) can be
//! drawn from the same file by later runs.
//!
//! ```text
//! PREFS/
//!   meta.json        PrefsMeta: format version, reference checkpoint (step, config hash, SHA-256
//!                    of its weights), data (dir, split, scenes), sampling (samples, temperature,
//!                    top-k, seed), horizon
//!   candidates.bin   "TISAPREF", version u32, steps u32, samples u32, then one record per scene
//!                    in scene order: payload length u32, CRC-32 of the payload u32, payload
//! ```
//! Payload (little-endian): scene index u32, seed u64, initial speed f64, candidate count u16,
//! then per candidate: `steps` action indices u16, log-probability f64, NC, DAC, TTC, comfort,
//! EP, PDMS as f32. Records are appended as they are made; a generation that was interrupted
//! resumes after the last complete record, and a reader refuses a file with a bad record, a
//! wrong header or fewer scenes than `meta.json` promises, naming the file and what is wrong.

use super::select::CandidateScore;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use tisa_core::actions::{ActionIndex, JOINT_ACTIONS};

pub const PREFS_FORMAT_VERSION: u32 = 1;
pub const META_FILE: &str = "meta.json";
pub const CANDIDATES_FILE: &str = "candidates.bin";
const MAGIC: &[u8; 8] = b"TISAPREF";
const HEADER_LEN: u64 = 8 + 4 + 4 + 4;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("cannot access {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path} is corrupt: {message}")]
    Corrupt { path: String, message: String },
    #[error("{path} was made differently: {message}")]
    Mismatch { path: String, message: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn corrupt(path: &Path, message: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// The checkpoint the candidates were sampled from: the DPO reference policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceInfo {
    pub run: String,
    pub checkpoint: String,
    pub step: usize,
    pub config_hash: String,
    /// SHA-256 of the checkpoint's model.bpk.
    pub weights_sha256: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataInfo {
    pub dir: String,
    pub split: String,
    /// Scenes 0..scenes of the data directory.
    pub scenes: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SamplingInfo {
    pub samples: usize,
    pub temperature: f32,
    pub top_k: usize,
    /// Scene i's j-th sampled candidate drew from `sample_rng(scene_seed(seed, i), j)` (stored at
    /// index j, behind the greedy plan and the expert's when they are included).
    pub seed: u64,
    /// The greedy plan is stored first, before the `samples` sampled ones.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub include_greedy: bool,
    /// The expert's plan as the action vocabulary reproduces it (the scene's action labels) is
    /// stored next, scored like the others, with the reference policy's teacher-forced
    /// log-probability: a winner that the policy may never sample (stopping for a standing car).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub include_expert: bool,
}

impl SamplingInfo {
    /// Where a scene's candidates hold the expert's plan: behind the greedy one, if stored.
    pub fn expert_index(&self) -> Option<usize> {
        self.include_expert.then_some(usize::from(self.include_greedy))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrefsMeta {
    pub format_version: u32,
    pub reference: ReferenceInfo,
    pub data: DataInfo,
    pub sampling: SamplingInfo,
    /// Actions per candidate (the model's horizon T).
    pub steps: usize,
}

/// One scene's candidates.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneCandidates {
    pub scene: usize,
    pub seed: u64,
    pub speed: f64,
    /// Per candidate, its T actions.
    pub actions: Vec<Vec<ActionIndex>>,
    pub scores: Vec<CandidateScore>,
}

impl SceneCandidates {
    pub fn encode(&self, steps: usize) -> Vec<u8> {
        let mut out = Vec::with_capacity(24 + self.actions.len() * (steps * 2 + 32));
        out.extend_from_slice(&(self.scene as u32).to_le_bytes());
        out.extend_from_slice(&self.seed.to_le_bytes());
        out.extend_from_slice(&self.speed.to_le_bytes());
        out.extend_from_slice(&(self.actions.len() as u16).to_le_bytes());
        for (actions, s) in self.actions.iter().zip(&self.scores) {
            for a in actions.iter().take(steps) {
                out.extend_from_slice(&(a.joint() as u16).to_le_bytes());
            }
            out.extend_from_slice(&s.log_prob.to_le_bytes());
            for v in [s.nc, s.dac, s.ttc, s.comfort, s.ep, s.pdms] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    pub fn decode(bytes: &[u8], steps: usize) -> Result<SceneCandidates, String> {
        let mut r = Cursor { bytes, at: 0 };
        let scene = r.u32()? as usize;
        let seed = r.u64()?;
        let speed = r.f64()?;
        let n = r.u16()? as usize;
        let mut actions = Vec::with_capacity(n);
        let mut scores = Vec::with_capacity(n);
        for c in 0..n {
            let mut seq = Vec::with_capacity(steps);
            for _ in 0..steps {
                let index = r.u16()? as usize;
                seq.push(
                    ActionIndex::new(index)
                        .ok_or_else(|| format!("candidate {c}: action {index} is outside 0..{JOINT_ACTIONS}"))?,
                );
            }
            let log_prob = r.f64()?;
            let mut m = [0f32; 6];
            for v in &mut m {
                *v = r.f32()?;
            }
            if !log_prob.is_finite() || m.iter().any(|v| !v.is_finite()) {
                return Err(format!("candidate {c} has a non-finite score"));
            }
            actions.push(seq);
            scores.push(CandidateScore {
                nc: m[0],
                dac: m[1],
                ttc: m[2],
                comfort: m[3],
                ep: m[4],
                pdms: m[5],
                log_prob,
            });
        }
        if r.at != bytes.len() {
            return Err(format!("{} bytes after the last candidate", bytes.len() - r.at));
        }
        Ok(SceneCandidates {
            scene,
            seed,
            speed,
            actions,
            scores,
        })
    }
}

struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let end = self.at + N;
        let slice = self
            .bytes
            .get(self.at..end)
            .ok_or_else(|| format!("truncated at byte {}", self.at))?;
        self.at = end;
        let mut out = [0u8; N];
        out.copy_from_slice(slice);
        Ok(out)
    }
    fn u16(&mut self) -> Result<u16, String> {
        self.take().map(u16::from_le_bytes)
    }
    fn u32(&mut self) -> Result<u32, String> {
        self.take().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Result<u64, String> {
        self.take().map(u64::from_le_bytes)
    }
    fn f32(&mut self) -> Result<f32, String> {
        self.take().map(f32::from_le_bytes)
    }
    fn f64(&mut self) -> Result<f64, String> {
        self.take().map(f64::from_le_bytes)
    }
}

fn header(meta: &PrefsMeta) -> Vec<u8> {
    let mut h = MAGIC.to_vec();
    h.extend_from_slice(&PREFS_FORMAT_VERSION.to_le_bytes());
    h.extend_from_slice(&(meta.steps as u32).to_le_bytes());
    h.extend_from_slice(&(meta.sampling.samples as u32).to_le_bytes());
    h
}

pub fn read_meta(dir: &Path) -> Result<PrefsMeta, StoreError> {
    let path = dir.join(META_FILE);
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let meta: PrefsMeta = serde_json::from_str(&text).map_err(|e| corrupt(&path, e))?;
    if meta.format_version != PREFS_FORMAT_VERSION {
        return Err(corrupt(
            &path,
            format!(
                "format version {}, this build reads {PREFS_FORMAT_VERSION}",
                meta.format_version
            ),
        ));
    }
    Ok(meta)
}

/// Reads the complete records of `candidates.bin`; returns them and the byte length they span.
/// `strict`: a damaged or partial record is an error; otherwise reading stops before it (resume).
fn read_records(dir: &Path, meta: &PrefsMeta, strict: bool) -> Result<(Vec<SceneCandidates>, u64), StoreError> {
    let path = dir.join(CANDIDATES_FILE);
    let mut bytes = Vec::new();
    std::fs::File::open(&path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(io(&path))?;
    let expected = header(meta);
    if bytes.len() < expected.len() || bytes[..8] != MAGIC[..] {
        return Err(corrupt(&path, "not a TISA preference file (bad magic)"));
    }
    if bytes[..expected.len()] != expected[..] {
        return Err(StoreError::Mismatch {
            path: path.display().to_string(),
            message: format!(
                "its header (version, steps, samples) differs from {META_FILE}'s: version {PREFS_FORMAT_VERSION}, {} steps, {} samples",
                meta.steps, meta.sampling.samples
            ),
        });
    }
    let mut at = expected.len();
    let mut records = Vec::new();
    while at < bytes.len() {
        let fail = |message: String| -> Result<(Vec<SceneCandidates>, u64), StoreError> {
            Err(corrupt(
                &path,
                format!("record {} at byte {at}: {message}", records.len()),
            ))
        };
        let Some(head) = bytes.get(at..at + 8) else {
            if strict {
                return fail("truncated record header".into());
            }
            break;
        };
        let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        let Some(payload) = bytes.get(at + 8..at + 8 + len) else {
            if strict {
                return fail(format!("truncated: {len} bytes announced"));
            }
            break;
        };
        if crc32fast::hash(payload) != crc {
            if strict {
                return fail("CRC-32 mismatch".into());
            }
            break;
        }
        let record = match SceneCandidates::decode(payload, meta.steps) {
            Ok(r) => r,
            Err(m) => return fail(m),
        };
        if record.scene != records.len() {
            return fail(format!(
                "holds scene {}, expected scene {}",
                record.scene,
                records.len()
            ));
        }
        records.push(record);
        at += 8 + len;
    }
    Ok((records, at as u64))
}

/// Reads a complete preference directory.
pub fn read_prefs(dir: &Path) -> Result<(PrefsMeta, Vec<SceneCandidates>), StoreError> {
    let meta = read_meta(dir)?;
    let (records, _) = read_records(dir, &meta, true)?;
    if records.len() != meta.data.scenes {
        return Err(corrupt(
            &dir.join(CANDIDATES_FILE),
            format!(
                "holds {} of the {} scenes {META_FILE} promises (an interrupted `trainer prefs`? run it again to finish)",
                records.len(),
                meta.data.scenes
            ),
        ));
    }
    Ok((meta, records))
}

/// Appends scene records to a preference directory, resuming an interrupted one.
pub struct PrefsWriter {
    path: PathBuf,
    file: std::fs::File,
    steps: usize,
    /// Scenes already written.
    pub done: usize,
}

impl PrefsWriter {
    /// Opens `dir` for `meta`: a new directory starts empty; an existing one must have been made
    /// with the same meta, and continues after its last complete record.
    pub fn open(dir: &Path, meta: &PrefsMeta) -> Result<PrefsWriter, StoreError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let meta_path = dir.join(META_FILE);
        let path = dir.join(CANDIDATES_FILE);
        let done = if meta_path.exists() && path.exists() {
            let found = read_meta(dir)?;
            if &found != meta {
                return Err(StoreError::Mismatch {
                    path: meta_path.display().to_string(),
                    message: format!(
                        "it was made with {}, this run asks for {} (use another --out)",
                        serde_json::to_string(&found).unwrap_or_default(),
                        serde_json::to_string(meta).unwrap_or_default()
                    ),
                });
            }
            let (records, end) = read_records(dir, meta, false)?;
            let file = std::fs::OpenOptions::new().write(true).open(&path).map_err(io(&path))?;
            file.set_len(end).map_err(io(&path))?;
            records.len()
        } else {
            let text = serde_json::to_string_pretty(meta).map_err(|e| corrupt(&meta_path, e))?;
            std::fs::write(&meta_path, text).map_err(io(&meta_path))?;
            std::fs::write(&path, header(meta)).map_err(io(&path))?;
            0
        };
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        debug_assert!(file.metadata().map(|m| m.len() >= HEADER_LEN).unwrap_or(true));
        Ok(PrefsWriter {
            path,
            file,
            steps: meta.steps,
            done,
        })
    }

    /// Appends the next scene (it must be scene `done`) and flushes it.
    pub fn push(&mut self, record: &SceneCandidates) -> Result<(), StoreError> {
        if record.scene != self.done {
            return Err(corrupt(
                &self.path,
                format!("scene {} appended where scene {} is next", record.scene, self.done),
            ));
        }
        let payload = record.encode(self.steps);
        let mut buf = Vec::with_capacity(payload.len() + 8);
        buf.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        buf.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        buf.extend_from_slice(&payload);
        self.file
            .write_all(&buf)
            .and_then(|_| self.file.flush())
            .map_err(io(&self.path))?;
        self.done += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(scenes: usize) -> PrefsMeta {
        PrefsMeta {
            format_version: PREFS_FORMAT_VERSION,
            reference: ReferenceInfo {
                run: "runs/x".into(),
                checkpoint: "step-00000010".into(),
                step: 10,
                config_hash: "abc".into(),
                weights_sha256: "def".into(),
            },
            data: DataInfo {
                dir: "data/train".into(),
                split: "train".into(),
                scenes,
            },
            sampling: SamplingInfo {
                samples: 3,
                temperature: 1.0,
                top_k: 0,
                seed: 7,
                include_greedy: false,
                include_expert: false,
            },
            steps: 2,
        }
    }

    fn record(scene: usize) -> SceneCandidates {
        let a = |i: usize| ActionIndex::new(i).unwrap();
        let s = |pdms: f32| CandidateScore {
            nc: 1.0,
            dac: 1.0,
            ttc: 0.0,
            comfort: 1.0,
            ep: 0.5,
            pdms,
            log_prob: -3.25,
        };
        SceneCandidates {
            scene,
            seed: 99 + scene as u64,
            speed: 4.5,
            actions: vec![vec![a(1), a(8191)], vec![a(0), a(17)], vec![a(5), a(5)]],
            scores: vec![s(0.9), s(0.5), s(0.1)],
        }
    }

    #[test]
    fn round_trip_resume_and_refusals() {
        let dir = std::env::temp_dir().join(format!("tisa-prefs-store-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let m = meta(3);
        let mut w = PrefsWriter::open(&dir, &m).unwrap();
        w.push(&record(0)).unwrap();
        assert!(w.push(&record(2)).is_err(), "out of order");
        w.push(&record(1)).unwrap();
        drop(w);
        // Incomplete: two of three scenes.
        let err = read_prefs(&dir).unwrap_err().to_string();
        assert!(err.contains("holds 2 of the 3 scenes"), "{err}");
        // A torn tail (a killed writer) is dropped on resume.
        let bin = dir.join(CANDIDATES_FILE);
        let mut f = std::fs::OpenOptions::new().append(true).open(&bin).unwrap();
        f.write_all(&[200, 0, 0, 0, 1, 2]).unwrap();
        drop(f);
        let mut w = PrefsWriter::open(&dir, &m).unwrap();
        assert_eq!(w.done, 2);
        w.push(&record(2)).unwrap();
        drop(w);
        let (got_meta, records) = read_prefs(&dir).unwrap();
        assert_eq!(got_meta, m);
        assert_eq!(records, vec![record(0), record(1), record(2)]);
        // Another meta is refused.
        let mut other = meta(3);
        other.sampling.temperature = 0.5;
        assert!(matches!(
            PrefsWriter::open(&dir, &other),
            Err(StoreError::Mismatch { .. })
        ));
        // A flipped byte is a CRC error naming the record.
        let mut bytes = std::fs::read(&bin).unwrap();
        let last = bytes.len() - 3;
        bytes[last] ^= 0x40;
        std::fs::write(&bin, &bytes).unwrap();
        let err = read_prefs(&dir).unwrap_err().to_string();
        assert!(err.contains("record 2") && err.contains("CRC"), "{err}");
        std::fs::write(&bin, b"garbage!garbage!garbage!").unwrap();
        assert!(read_prefs(&dir).unwrap_err().to_string().contains("bad magic"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
