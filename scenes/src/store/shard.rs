//! Dataset shards: a versioned, checksummed file of encoded scenes with an index at the end,
//! a reader that streams or seeks, and a dataset over a directory of shards.
//!
//! Layout (little-endian):
//! ```text
//! header (64 bytes): magic "TISASHRD", format u32, split u8, world u8, curated u8, 0,
//!                    count u32, seed u64, first_index u64, index_offset u64, 16 × 0,
//!                    crc32 of bytes 0..60
//! ```
//!
//! `world` is the world version that generated the scenes (0: not recorded, as in shards
//! written before it was; they are world version 3 or older). `curated` is 1 for a filtered
//! subset of a split (`scenes curate`), whose `first_index` counts the kept scenes.
//!
//! ```text
//! records:           per scene: length u32, crc32 u32, encoded scene (`codec`)
//! index:             count × u64 record offsets, crc32 of the index
//! ```

use crate::codec;
use crate::error::SceneError;
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

pub const MAGIC: &[u8; 8] = b"TISASHRD";
/// The shard format this build writes (3: world version 3, records carry scene tags).
pub const FORMAT_VERSION: u32 = 3;
/// The oldest shard format this build reads (2: the scenes before pedestrians, cyclists,
/// lane changes and merges; they read as scenes without tags).
pub const OLDEST_FORMAT_VERSION: u32 = 2;
pub const EXTENSION: &str = "tshard";
const HEADER_LEN: u64 = 64;
/// Scenes per shard file written by `generate`.
pub const SCENES_PER_SHARD: usize = 1000;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];
    pub const NAMES: [&'static str; 3] = ["train", "val", "test"];

    pub fn index(self) -> u8 {
        match self {
            Split::Train => 0,
            Split::Val => 1,
            Split::Test => 2,
        }
    }

    pub fn from_index(i: u8) -> Option<Split> {
        Split::ALL.get(i as usize).copied()
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self.index() as usize]
    }
}

impl std::str::FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> Result<Split, String> {
        Split::ALL
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or_else(|| format!("unknown split {s:?} (train, val or test)"))
    }
}

/// The largest user seed: seeds occupy 24 bits of the scene seed.
pub const MAX_SEED: u64 = (1 << 24) - 1;

/// The generator seed of scene `index` of `split` under user seed `seed`. The split sits in the
/// top byte, so the splits' seed ranges never overlap, whatever the user seeds.
pub fn scene_seed(split: Split, seed: u64, index: u64) -> u64 {
    ((split.index() as u64 + 1) << 56) | ((seed & MAX_SEED) << 32) | (index & 0xFFFF_FFFF)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardHeader {
    pub format: u32,
    pub split: Split,
    /// The world version of the scenes; 0 where it was not recorded.
    pub world: u8,
    pub curated: bool,
    pub count: u32,
    pub seed: u64,
    pub first_index: u64,
    pub index_offset: u64,
}

impl ShardHeader {
    fn to_bytes(self) -> [u8; HEADER_LEN as usize] {
        let mut b = [0u8; HEADER_LEN as usize];
        b[0..8].copy_from_slice(MAGIC);
        b[8..12].copy_from_slice(&self.format.to_le_bytes());
        b[12] = self.split.index();
        b[13] = self.world;
        b[14] = u8::from(self.curated);
        b[16..20].copy_from_slice(&self.count.to_le_bytes());
        b[20..28].copy_from_slice(&self.seed.to_le_bytes());
        b[28..36].copy_from_slice(&self.first_index.to_le_bytes());
        b[36..44].copy_from_slice(&self.index_offset.to_le_bytes());
        let crc = crc32fast::hash(&b[0..60]);
        b[60..64].copy_from_slice(&crc.to_le_bytes());
        b
    }

    fn parse(b: &[u8; HEADER_LEN as usize]) -> Result<ShardHeader, String> {
        if &b[0..8] != MAGIC {
            return Err("not a TISA scene shard (bad magic)".into());
        }
        let le32 = |r: std::ops::Range<usize>| {
            u32::from_le_bytes([b[r.start], b[r.start + 1], b[r.start + 2], b[r.start + 3]])
        };
        let le64 = |at: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[at..at + 8]);
            u64::from_le_bytes(a)
        };
        let format = le32(8..12);
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&format) {
            return Err(format!(
                "shard format version {format}, this build reads versions {OLDEST_FORMAT_VERSION} to {FORMAT_VERSION}"
            ));
        }
        if crc32fast::hash(&b[0..60]) != le32(60..64) {
            return Err("header checksum mismatch (file corrupt)".into());
        }
        let split = Split::from_index(b[12]).ok_or(format!("unknown split id {}", b[12]))?;
        Ok(ShardHeader {
            format,
            split,
            world: b[13],
            curated: b[14] == 1,
            count: le32(16..20),
            seed: le64(20),
            first_index: le64(28),
            index_offset: le64(36),
        })
    }
}

/// Writes one shard; the file appears under its name only once `finish` succeeds.
pub struct ShardWriter {
    path: PathBuf,
    tmp: PathBuf,
    file: std::io::BufWriter<File>,
    header: ShardHeader,
    offsets: Vec<u64>,
    at: u64,
}

impl ShardWriter {
    pub fn create(path: &Path, split: Split, seed: u64, first_index: u64) -> Result<ShardWriter, SceneError> {
        ShardWriter::create_version(path, split, seed, first_index, FORMAT_VERSION)
    }

    /// A writer of an older format (for tools that must produce shards older builds read);
    /// `push` then encodes records of that version.
    pub fn create_version(
        path: &Path,
        split: Split,
        seed: u64,
        first_index: u64,
        format: u32,
    ) -> Result<ShardWriter, SceneError> {
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&format) {
            return Err(SceneError::shard(path, format!("cannot write shard format {format}")));
        }
        let tmp = path.with_extension("tmp");
        let file = File::create(&tmp).map_err(|e| SceneError::io(&tmp, e))?;
        let header = ShardHeader {
            format,
            split,
            world: 0,
            curated: false,
            count: 0,
            seed,
            first_index,
            index_offset: 0,
        };
        let mut w = ShardWriter {
            path: path.to_path_buf(),
            tmp,
            file: std::io::BufWriter::new(file),
            header,
            offsets: vec![],
            at: 0,
        };
        w.write(&header.to_bytes())?;
        Ok(w)
    }

    /// Records the world version of the scenes and whether they are a curated subset (the
    /// header is written again by `finish`).
    pub fn set_origin(&mut self, world: u8, curated: bool) {
        self.header.world = world;
        self.header.curated = curated;
    }

    fn write(&mut self, b: &[u8]) -> Result<(), SceneError> {
        self.file.write_all(b).map_err(|e| SceneError::io(&self.tmp, e))?;
        self.at += b.len() as u64;
        Ok(())
    }

    /// Appends an encoded scene (`codec::encode`).
    pub fn push_encoded(&mut self, record: &[u8]) -> Result<(), SceneError> {
        let len = u32::try_from(record.len()).map_err(|_| SceneError::shard(&self.path, "record over 4 GiB"))?;
        self.offsets.push(self.at);
        self.write(&len.to_le_bytes())?;
        self.write(&crc32fast::hash(record).to_le_bytes())?;
        self.write(record)
    }

    pub fn push(&mut self, scene: &Scene) -> Result<(), SceneError> {
        let record = codec::encode_version(scene, self.header.format).map_err(|m| SceneError::shard(&self.path, m))?;
        self.push_encoded(&record)
    }

    pub fn finish(mut self) -> Result<PathBuf, SceneError> {
        self.header.count = self.offsets.len() as u32;
        self.header.index_offset = self.at;
        let index: Vec<u8> = self.offsets.iter().flat_map(|o| o.to_le_bytes()).collect();
        self.write(&index)?;
        self.write(&crc32fast::hash(&index).to_le_bytes())?;
        let tmp = self.tmp.clone();
        let mut file = self
            .file
            .into_inner()
            .map_err(|e| SceneError::io(&tmp, e.into_error()))?;
        use std::io::{Seek, SeekFrom};
        file.seek(SeekFrom::Start(0)).map_err(|e| SceneError::io(&tmp, e))?;
        file.write_all(&self.header.to_bytes())
            .map_err(|e| SceneError::io(&tmp, e))?;
        file.sync_all().map_err(|e| SceneError::io(&tmp, e))?;
        std::fs::rename(&tmp, &self.path).map_err(|e| SceneError::io(&self.path, e))?;
        Ok(self.path)
    }
}

/// Reads one shard: scenes by index (positional reads, so `&self` works across threads) or
/// in order.
#[derive(Debug)]
pub struct ShardReader {
    path: PathBuf,
    file: File,
    pub header: ShardHeader,
    offsets: Vec<u64>,
}

impl ShardReader {
    pub fn open(path: &Path) -> Result<ShardReader, SceneError> {
        let err = |m: String| SceneError::shard(path, m);
        let file = File::open(path).map_err(|e| SceneError::io(path, e))?;
        let size = file.metadata().map_err(|e| SceneError::io(path, e))?.len();
        if size < HEADER_LEN {
            return Err(err(format!(
                "{size} bytes is too short for a shard header (not a TISA scene shard)"
            )));
        }
        let mut hb = [0u8; HEADER_LEN as usize];
        file.read_exact_at(&mut hb, 0).map_err(|e| SceneError::io(path, e))?;
        let header = ShardHeader::parse(&hb).map_err(err)?;
        let index_len = header.count as u64 * 8;
        if header.index_offset < HEADER_LEN || header.index_offset.checked_add(index_len + 4) != Some(size) {
            return Err(err(format!(
                "file is {size} bytes but the header says {} records with the index at {} (truncated or corrupt)",
                header.count, header.index_offset
            )));
        }
        let mut ib = vec![0u8; index_len as usize + 4];
        file.read_exact_at(&mut ib, header.index_offset)
            .map_err(|e| SceneError::io(path, e))?;
        let (index, crc) = ib.split_at(index_len as usize);
        if crc32fast::hash(index) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
            return Err(err("index checksum mismatch (file corrupt)".into()));
        }
        let offsets: Vec<u64> = index
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        if offsets.windows(2).any(|w| w[1] <= w[0])
            || offsets.iter().any(|&o| o < HEADER_LEN || o + 8 > header.index_offset)
        {
            return Err(err("record offsets out of order or out of range (file corrupt)".into()));
        }
        Ok(ShardReader {
            path: path.to_path_buf(),
            file,
            header,
            offsets,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn len(&self) -> usize {
        self.offsets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    /// The raw encoded bytes of record `i`, checksum verified.
    pub fn record(&self, i: usize) -> Result<Vec<u8>, SceneError> {
        let err = |m: String| SceneError::shard(&self.path, format!("record {i}: {m}"));
        let Some(&at) = self.offsets.get(i) else {
            return Err(SceneError::shard(
                &self.path,
                format!("record {i} out of range ({} records)", self.len()),
            ));
        };
        let end = self.offsets.get(i + 1).copied().unwrap_or(self.header.index_offset);
        let mut head = [0u8; 8];
        self.file
            .read_exact_at(&mut head, at)
            .map_err(|e| SceneError::io(&self.path, e))?;
        let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as u64;
        let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
        if at + 8 + len != end {
            return Err(err(format!(
                "length {len} does not fit the record's slot (file corrupt)"
            )));
        }
        let mut body = vec![0u8; len as usize];
        self.file
            .read_exact_at(&mut body, at + 8)
            .map_err(|e| SceneError::io(&self.path, e))?;
        if crc32fast::hash(&body) != crc {
            return Err(err("checksum mismatch (file corrupt)".into()));
        }
        Ok(body)
    }

    pub fn get(&self, i: usize) -> Result<Scene, SceneError> {
        let body = self.record(i)?;
        codec::decode_version(&body, self.header.format)
            .map_err(|m| SceneError::shard(&self.path, format!("record {i}: {m}")))
    }

    pub fn iter(&self) -> impl Iterator<Item = Result<Scene, SceneError>> + '_ {
        (0..self.len()).map(|i| self.get(i))
    }
}

/// All shards of a directory, in file-name order, as one indexable sequence of scenes.
#[derive(Debug)]
pub struct Dataset {
    dir: PathBuf,
    shards: Vec<ShardReader>,
    /// Cumulative scene counts: shard k holds indices starts[k]..starts[k + 1].
    starts: Vec<usize>,
}

impl Dataset {
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset, SceneError> {
        let dir = dir.as_ref();
        let entries = std::fs::read_dir(dir).map_err(|e| SceneError::io(dir, e))?;
        let mut paths = vec![];
        for e in entries {
            let p = e.map_err(|e| SceneError::io(dir, e))?.path();
            if p.extension().is_some_and(|x| x == EXTENSION) {
                paths.push(p);
            }
        }
        paths.sort();
        if paths.is_empty() {
            return Err(SceneError::shard(
                dir,
                format!("no .{EXTENSION} shard files in this directory"),
            ));
        }
        let shards = paths
            .iter()
            .map(|p| ShardReader::open(p))
            .collect::<Result<Vec<_>, _>>()?;
        let split = shards[0].header.split;
        if let Some(s) = shards.iter().find(|s| s.header.split != split) {
            return Err(SceneError::shard(
                s.path(),
                format!(
                    "split {} differs from {} in {}",
                    s.header.split.name(),
                    split.name(),
                    shards[0].path().display()
                ),
            ));
        }
        let origin = |h: &ShardHeader| (h.world, h.curated);
        if let Some(s) = shards.iter().find(|s| origin(&s.header) != origin(&shards[0].header)) {
            let describe = |h: &ShardHeader| {
                let world = if h.world == 0 {
                    "unrecorded".to_string()
                } else {
                    h.world.to_string()
                };
                format!("world {world}{}", if h.curated { ", curated" } else { "" })
            };
            return Err(SceneError::shard(
                s.path(),
                format!(
                    "holds scenes of {}, but {} holds {}: one folder is one dataset",
                    describe(&s.header),
                    shards[0].path().display(),
                    describe(&shards[0].header)
                ),
            ));
        }
        // The same scenes twice (two runs of one seed with different counts into one folder)
        // would weigh them double: refused, naming both files.
        let mut ranges: Vec<(u64, u64, u64, &ShardReader)> = shards
            .iter()
            .map(|s| {
                (
                    s.header.seed,
                    s.header.first_index,
                    s.header.first_index + s.len() as u64,
                    s,
                )
            })
            .collect();
        ranges.sort_by_key(|r| (r.0, r.1));
        if let Some(w) = ranges.windows(2).find(|w| w[0].0 == w[1].0 && w[1].1 < w[0].2) {
            return Err(SceneError::shard(
                w[1].3.path(),
                format!(
                    "holds scenes {}..{} of seed {}, which {} holds too (scenes {}..{}): one of them is left \
                     from another run",
                    w[1].1,
                    w[1].2,
                    w[1].0,
                    w[0].3.path().display(),
                    w[0].1,
                    w[0].2
                ),
            ));
        }
        let mut starts = vec![0];
        for s in &shards {
            starts.push(starts[starts.len() - 1] + s.len());
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            shards,
            starts,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn split(&self) -> Split {
        self.shards[0].header.split
    }

    /// The world version of the scenes (0: not recorded, version 3 or older).
    pub fn world(&self) -> u8 {
        self.shards[0].header.world
    }

    /// Whether this is a curated subset of a split.
    pub fn curated(&self) -> bool {
        self.shards[0].header.curated
    }

    pub fn len(&self) -> usize {
        self.starts[self.starts.len() - 1]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn shards(&self) -> &[ShardReader] {
        &self.shards
    }

    pub fn get(&self, index: usize) -> Result<Scene, SceneError> {
        if index >= self.len() {
            return Err(SceneError::shard(
                &self.dir,
                format!("scene {index} out of range ({} scenes)", self.len()),
            ));
        }
        let k = self.starts.partition_point(|&s| s <= index) - 1;
        self.shards[k].get(index - self.starts[k])
    }

    pub fn iter(&self) -> impl Iterator<Item = Result<Scene, SceneError>> + '_ {
        self.shards.iter().flat_map(|s| s.iter())
    }
}

/// What [`generate_shards`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Generated {
    /// Every shard of the split, in order.
    pub files: Vec<PathBuf>,
    /// Of those, shards an earlier run had finished and that were kept.
    pub kept: usize,
}

/// Whether `path` is a finished shard of exactly these scenes in the current format, every record
/// verified: what an interrupted run left behind and a new one may keep. (Shards are only
/// renamed into place once complete, so a partial one never has the name.)
fn finished_shard(path: &Path, split: Split, seed: u64, world: u8, first_index: usize, count: usize) -> bool {
    let Ok(r) = ShardReader::open(path) else {
        return false;
    };
    let h = r.header;
    h.format == FORMAT_VERSION
        && h.world == world
        && !h.curated
        && h.split == split
        && h.seed == seed
        && h.first_index == first_index as u64
        && h.count as usize == count
        && (0..r.len()).all(|i| r.record(i).is_ok())
}

/// Refuses a folder that holds shards of this split and seed beyond the first `count` scenes:
/// an earlier, larger run left them, and the folder read as a dataset would include them.
fn refuse_stale_shards(out: &Path, split: Split, seed: u64, count: usize) -> Result<(), SceneError> {
    let entries = std::fs::read_dir(out).map_err(|e| SceneError::io(out, e))?;
    for e in entries {
        let p = e.map_err(|e| SceneError::io(out, e))?.path();
        if p.extension().is_none_or(|x| x != EXTENSION) {
            continue;
        }
        // A shard that does not open is overwritten if it is ours, and reported by any reader
        // otherwise; only readable ones can be stale.
        let Ok(r) = ShardReader::open(&p) else { continue };
        let h = r.header;
        if h.split == split && h.seed == seed && h.first_index >= count as u64 {
            return Err(SceneError::shard(
                &p,
                format!(
                    "holds {} scenes {}..{} of seed {seed}, beyond the {count} asked for (left by an \
                     earlier, larger run): remove it, or generate into a fresh folder",
                    split.name(),
                    h.first_index,
                    h.first_index + h.count as u64
                ),
            ));
        }
    }
    Ok(())
}

/// Generates `count` scenes of `split` into `out` (shards of `SCENES_PER_SHARD`), in parallel
/// on rayon's pool; `progress` is called with the number of scenes finished so far.
///
/// Resumable: a shard an earlier run finished (same split, seed, scene range and format, every
/// record verified) is kept rather than generated again, so an interrupted run picks up at its
/// first missing shard. Shards record the seed and `cfg.world` but not the rest of `cfg`:
/// generate with another custom `cfg` into another folder.
pub fn generate_shards(
    out: &Path,
    split: Split,
    count: usize,
    seed: u64,
    cfg: &crate::generate::GenConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Generated, SceneError> {
    use rayon::prelude::*;
    if seed > MAX_SEED {
        return Err(SceneError::Config(format!(
            "seed {seed} exceeds the maximum {MAX_SEED}"
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| SceneError::io(out, e))?;
    refuse_stale_shards(out, split, seed, count)?;
    let done = std::sync::atomic::AtomicU64::new(0);
    let mut written = vec![];
    let mut kept = 0;
    for (k, start) in (0..count).step_by(SCENES_PER_SHARD).enumerate() {
        let end = (start + SCENES_PER_SHARD).min(count);
        let path = out.join(format!("{}-s{seed:08}-{k:05}.{EXTENSION}", split.name()));
        if finished_shard(&path, split, seed, cfg.world, start, end - start) {
            let n = done.fetch_add((end - start) as u64, std::sync::atomic::Ordering::Relaxed);
            progress(n + (end - start) as u64);
            written.push(path);
            kept += 1;
            continue;
        }
        let records: Vec<Vec<u8>> = (start..end)
            .into_par_iter()
            .map(|i| {
                let scene = crate::generate::generate_with(scene_seed(split, seed, i as u64), cfg);
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(n);
                codec::encode(&scene)
            })
            .collect();
        let mut w = ShardWriter::create(&path, split, seed, start as u64)?;
        w.set_origin(cfg.world, false);
        for r in &records {
            w.push_encoded(r)?;
        }
        written.push(w.finish()?);
    }
    Ok(Generated { files: written, kept })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GenConfig;

    fn make(dir: &Path, count: usize) -> Vec<PathBuf> {
        generate_shards(
            dir,
            Split::Val,
            count,
            5,
            &crate::generate::GenConfig::default(),
            &|_| {},
        )
        .unwrap()
        .files
    }

    #[test]
    fn a_folder_holding_the_same_scenes_twice_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let first = make(dir.path(), 3).remove(0);
        // Another copy of scenes 1..3 of the same seed, under another name.
        let mut w = ShardWriter::create(&dir.path().join("z.tshard"), Split::Val, 5, 1).unwrap();
        w.set_origin(crate::generate::WORLD_VERSION, false);
        for i in 1..3 {
            w.push(&crate::generate(scene_seed(Split::Val, 5, i))).unwrap();
        }
        w.finish().unwrap();
        let msg = Dataset::open(dir.path()).map(|_| ()).unwrap_err().to_string();
        assert!(
            msg.contains("z.tshard") && msg.contains(&first.display().to_string()),
            "{msg}"
        );
        assert!(msg.contains("scenes 1..3 of seed 5"), "{msg}");
        // Another seed's scenes beside them are a larger dataset, not a duplicate.
        std::fs::remove_file(dir.path().join("z.tshard")).unwrap();
        let mut w = ShardWriter::create(&dir.path().join("z.tshard"), Split::Val, 6, 0).unwrap();
        w.set_origin(crate::generate::WORLD_VERSION, false);
        w.push(&crate::generate(scene_seed(Split::Val, 6, 0))).unwrap();
        w.finish().unwrap();
        assert_eq!(Dataset::open(dir.path()).unwrap().len(), 4);
    }

    #[test]
    fn shards_record_their_world_and_one_folder_holds_one_world() {
        let dir = tempfile::tempdir().unwrap();
        make(dir.path(), 2);
        let d = Dataset::open(dir.path()).unwrap();
        assert_eq!((d.world(), d.curated()), (crate::generate::WORLD_VERSION, false));
        // A world-3 shard of another seed beside it: refused, naming both worlds.
        let v3 = crate::GenConfig::for_version(3).unwrap();
        generate_shards(dir.path(), Split::Val, 1, 6, &v3, &|_| {}).unwrap();
        let msg = Dataset::open(dir.path()).map(|_| ()).unwrap_err().to_string();
        assert!(msg.contains("world 3") && msg.contains("world 4"), "{msg}");
        // A rerun of another world does not keep the finished shard of this one.
        let again = generate_shards(dir.path(), Split::Val, 1, 6, &crate::GenConfig::default(), &|_| {}).unwrap();
        assert_eq!(again.kept, 0);
        assert!(GenConfig::for_version(6).is_err());
    }

    #[test]
    fn a_rerun_keeps_finished_shards_and_redoes_damaged_or_different_ones() {
        let dir = tempfile::tempdir().unwrap();
        let gen = |count, seed| {
            generate_shards(
                dir.path(),
                Split::Val,
                count,
                seed,
                &crate::generate::GenConfig::default(),
                &|_| {},
            )
            .unwrap()
        };
        let first = gen(3, 5);
        assert_eq!(first.kept, 0);
        let good = std::fs::read(&first.files[0]).unwrap();
        // The same request again keeps the shard.
        assert_eq!(
            gen(3, 5),
            Generated {
                files: first.files.clone(),
                kept: 1
            }
        );
        // A damaged record, another count or another seed is generated again.
        let mut bad = good.clone();
        bad[200] ^= 0x40;
        std::fs::write(&first.files[0], &bad).unwrap();
        assert_eq!(gen(3, 5).kept, 0);
        assert_eq!(std::fs::read(&first.files[0]).unwrap(), good);
        assert_eq!(gen(4, 5).kept, 0);
        assert_eq!(gen(4, 6).kept, 0);
        assert_eq!(gen(4, 6).kept, 1);
    }

    #[test]
    fn shards_beyond_the_count_asked_for_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        // As if an earlier run of 2 × SCENES_PER_SHARD had written its second shard.
        let stale = dir.path().join(format!("val-s00000005-00001.{EXTENSION}"));
        let mut w = ShardWriter::create(&stale, Split::Val, 5, SCENES_PER_SHARD as u64).unwrap();
        w.push(&crate::generate(scene_seed(Split::Val, 5, SCENES_PER_SHARD as u64)))
            .unwrap();
        w.finish().unwrap();
        let msg = generate_shards(
            dir.path(),
            Split::Val,
            3,
            5,
            &crate::generate::GenConfig::default(),
            &|_| {},
        )
        .unwrap_err()
        .to_string();
        assert!(
            msg.contains("val-s00000005-00001") && msg.contains("beyond the 3 asked for"),
            "{msg}"
        );
        // Another seed's shards are no concern of this run.
        let other = generate_shards(
            dir.path(),
            Split::Val,
            3,
            6,
            &crate::generate::GenConfig::default(),
            &|_| {},
        )
        .unwrap();
        assert_eq!(other.files.len(), 1);
    }

    #[test]
    fn same_seed_gives_byte_identical_shards() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let pa = make(a.path(), 12);
        let pb = make(b.path(), 12);
        assert_eq!(std::fs::read(&pa[0]).unwrap(), std::fs::read(&pb[0]).unwrap());
        let ds = Dataset::open(a.path()).unwrap();
        assert_eq!(ds.len(), 12);
        assert_eq!(ds.get(3).unwrap(), crate::generate(scene_seed(Split::Val, 5, 3)));
        assert_eq!(ds.iter().count(), 12);
        assert!(ds.get(12).is_err());
    }

    #[test]
    fn a_flipped_byte_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = make(dir.path(), 3).remove(0);
        let good = std::fs::read(&path).unwrap();
        // Flip one byte in each region: header, a record body, the index.
        for at in [13usize, 200, good.len() - 10] {
            let mut bad = good.clone();
            bad[at] ^= 0x40;
            std::fs::write(&path, &bad).unwrap();
            let result = ShardReader::open(&path).and_then(|r| r.iter().collect::<Result<Vec<_>, _>>());
            let msg = result.unwrap_err().to_string();
            assert!(msg.contains(&path.display().to_string()), "{msg}");
            assert!(msg.contains("corrupt") || msg.contains("checksum"), "byte {at}: {msg}");
        }
        std::fs::write(&path, b"{\"hello\": 1}").unwrap();
        let msg = ShardReader::open(&path).unwrap_err().to_string();
        assert!(msg.contains("not a TISA scene shard"), "{msg}");
    }

    fn fixture() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/format2-test.tshard")
    }

    #[test]
    fn format_2_shards_still_read() {
        // Four records copied byte for byte from a shard the version-2 build wrote.
        let r = ShardReader::open(&fixture()).unwrap();
        assert_eq!(r.header.format, 2);
        assert_eq!(r.header.split, Split::Test);
        assert_eq!(r.len(), 4);
        for i in 0..r.len() {
            let s = r.get(i).unwrap();
            s.validate().unwrap();
            assert!(s.tags.is_empty());
            assert_ne!(s.layout, crate::scene::Layout::Merge);
            assert_eq!(s.ego.future.len(), crate::scene::FUTURE_STEPS);
            assert!(s.agents.iter().all(|a| a.class == crate::scene::AgentClass::Vehicle));
            // Decoding loses nothing: re-encoded as version 2 it is the same record.
            assert_eq!(codec::encode_version(&s, 2).unwrap(), r.record(i).unwrap());
        }
        // A directory holding a version-2 and a version-3 shard of one split is one dataset.
        let dir = tempfile::tempdir().unwrap();
        std::fs::copy(fixture(), dir.path().join("a.tshard")).unwrap();
        let mut w = ShardWriter::create(&dir.path().join("b.tshard"), Split::Test, 0, 4).unwrap();
        let mut fresh = crate::generate(scene_seed(Split::Test, 0, 4));
        fresh.tags = vec![crate::scene::SceneTag::CutIn];
        w.push(&fresh).unwrap();
        w.finish().unwrap();
        let ds = Dataset::open(dir.path()).unwrap();
        assert_eq!(ds.len(), 5);
        assert!(ds.get(0).unwrap().tags.is_empty());
        assert_eq!(ds.get(4).unwrap(), fresh);
        assert_eq!(ds.shards()[1].header.format, FORMAT_VERSION);
    }

    #[test]
    fn a_version_2_writer_writes_what_old_builds_read_and_unknown_versions_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.tshard");
        let mut w = ShardWriter::create_version(&path, Split::Val, 1, 0, 2).unwrap();
        let mut s = crate::generate(11);
        s.layout = crate::scene::Layout::Straight;
        s.tags.clear();
        w.push(&s).unwrap();
        let mut tagged = s.clone();
        tagged.tags = vec![crate::scene::SceneTag::Nudge];
        assert!(w.push(&tagged).is_err(), "a version-2 shard cannot hold tags");
        w.finish().unwrap();
        let r = ShardReader::open(&path).unwrap();
        assert_eq!((r.header.format, r.len()), (2, 1));
        assert_eq!(r.get(0).unwrap(), s);
        assert!(ShardWriter::create_version(&dir.path().join("x.tshard"), Split::Val, 1, 0, 4).is_err());
        // A header claiming format 4 (checksum fixed up) is refused by name.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[8..12].copy_from_slice(&4u32.to_le_bytes());
        let crc = crc32fast::hash(&bytes[0..60]);
        bytes[60..64].copy_from_slice(&crc.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let msg = ShardReader::open(&path).unwrap_err().to_string();
        assert!(msg.contains("format version 4") && msg.contains("2 to 3"), "{msg}");
    }

    #[test]
    fn splits_have_disjoint_seeds() {
        let a: std::collections::HashSet<u64> = (0..1000).map(|i| scene_seed(Split::Train, MAX_SEED, i)).collect();
        assert!((0..1000).all(|i| !a.contains(&scene_seed(Split::Test, MAX_SEED, i))));
        assert!((0..1000).all(|i| !a.contains(&scene_seed(Split::Val, 0, i))));
    }
}
