//! Compact binary encoding of a scene for shards: little-endian, floats as f32 (scenes are
//! quantised to f32 when generated, so decoding gives back the same scene), lengths as u32.
//! Decoding checks every length against the bytes left, so a damaged record is an error, not a
//! huge allocation or a panic.
//!
//! Versions (the shard header's format): 2 is the original record; 3 appends the scene tags
//! (u32 bit set, `SceneTag::to_bits`) and allows the `merge` layout. Version-2 records decode
//! to scenes without tags.

use crate::scene::{Agent, AgentClass, Body, Ego, Lane, Layout, LineType, Map, Scene, SceneTag, TrackState};

/// The record version `encode` writes.
pub const VERSION: u32 = 3;
/// The oldest record version `decode_version` reads.
pub const OLDEST_VERSION: u32 = 2;
use tisa_core::{Command, Pose2, VehicleParams};

pub struct Enc {
    pub buf: Vec<u8>,
}

impl Enc {
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f(&mut self, v: f64) {
        self.buf.extend_from_slice(&(v as f32).to_le_bytes());
    }
    fn len(&mut self, n: usize) {
        self.u32(n as u32);
    }
    fn pose(&mut self, p: &Pose2) {
        self.f(p.x);
        self.f(p.y);
        self.f(p.heading);
    }
    fn state(&mut self, s: &TrackState) {
        self.pose(&s.pose);
        self.f(s.velocity[0]);
        self.f(s.velocity[1]);
    }
    fn states(&mut self, v: &[TrackState]) {
        self.len(v.len());
        v.iter().for_each(|s| self.state(s));
    }
    fn points(&mut self, v: &[[f64; 2]]) {
        self.len(v.len());
        for p in v {
            self.f(p[0]);
            self.f(p[1]);
        }
    }
}

/// Encodes `scene` as a record of the current version.
pub fn encode(scene: &Scene) -> Vec<u8> {
    encode_version(scene, VERSION).unwrap_or_default()
}

/// Encodes `scene` as a record of `version` (2 or 3). Version 2 cannot hold tags or the
/// `merge` layout: such a scene is an error.
pub fn encode_version(scene: &Scene, version: u32) -> Result<Vec<u8>, String> {
    if !(OLDEST_VERSION..=VERSION).contains(&version) {
        return Err(format!("cannot write record version {version}"));
    }
    if version < 3 && (!scene.tags.is_empty() || scene.layout == Layout::Merge) {
        return Err("a version-2 record holds neither tags nor the merge layout".into());
    }
    let mut e = Enc {
        buf: Vec::with_capacity(32 * 1024),
    };
    e.u64(scene.id);
    e.u8(scene.layout.index());
    let g = &scene.ego;
    e.pose(&g.pose);
    g.velocity.iter().chain(&g.acceleration).for_each(|v| e.f(*v));
    e.u8(g.command.index() as u8);
    let vp = &g.vehicle;
    [vp.wheelbase, vp.width, vp.front_length, vp.rear_length]
        .iter()
        .for_each(|v| e.f(*v));
    e.states(&g.history);
    e.states(&g.future);
    e.len(scene.agents.len());
    for a in &scene.agents {
        e.u32(a.id);
        e.u8(a.class.id());
        e.f(a.length);
        e.f(a.width);
        e.f(a.height);
        e.u8(a.is_static as u8);
        e.state(&a.state);
        e.states(&a.history);
        e.states(&a.future);
    }
    let m = &scene.map;
    e.len(m.lanes.len());
    for l in &m.lanes {
        e.u32(l.id);
        e.points(&l.centerline);
        e.f(l.width);
        e.len(l.successors.len());
        l.successors.iter().for_each(|s| e.u32(*s));
        e.f(l.speed_limit);
        e.u8(l.left_line.index());
        e.u8(l.right_line.index());
        e.u8(l.in_junction as u8);
    }
    for polys in [&m.drivable, &m.crosswalks, &m.intersections] {
        e.len(polys.len());
        polys.iter().for_each(|p| e.points(p));
    }
    e.len(scene.route.len());
    scene.route.iter().for_each(|r| e.u32(*r));
    if version >= 3 {
        e.u32(SceneTag::to_bits(&scene.tags));
    }
    Ok(e.buf)
}

struct Dec<'a> {
    b: &'a [u8],
    at: usize,
}

type R<T> = Result<T, String>;

impl Dec<'_> {
    fn take(&mut self, n: usize) -> R<&[u8]> {
        if self.b.len() - self.at < n {
            return Err(format!("record truncated at byte {}", self.at));
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self) -> R<u8> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> R<u32> {
        let mut a = [0u8; 4];
        a.copy_from_slice(self.take(4)?);
        Ok(u32::from_le_bytes(a))
    }
    fn u64(&mut self) -> R<u64> {
        let mut a = [0u8; 8];
        a.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(a))
    }
    fn f(&mut self) -> R<f64> {
        let mut a = [0u8; 4];
        a.copy_from_slice(self.take(4)?);
        Ok(f32::from_le_bytes(a) as f64)
    }
    /// A count of items of at least `item_bytes` each, checked against what is left.
    fn len(&mut self, item_bytes: usize) -> R<usize> {
        let n = self.u32()? as usize;
        if n.saturating_mul(item_bytes) > self.b.len() - self.at {
            return Err(format!("length {n} at byte {} exceeds the record", self.at - 4));
        }
        Ok(n)
    }
    fn pose(&mut self) -> R<Pose2> {
        Ok(Pose2::new(self.f()?, self.f()?, self.f()?))
    }
    fn state(&mut self) -> R<TrackState> {
        Ok(TrackState {
            pose: self.pose()?,
            velocity: [self.f()?, self.f()?],
        })
    }
    fn states(&mut self) -> R<Vec<TrackState>> {
        let n = self.len(20)?;
        (0..n).map(|_| self.state()).collect()
    }
    fn points(&mut self) -> R<Vec<[f64; 2]>> {
        let n = self.len(8)?;
        (0..n).map(|_| Ok([self.f()?, self.f()?])).collect()
    }
}

/// Decodes a record of the current version.
pub fn decode(bytes: &[u8]) -> Result<Scene, String> {
    decode_version(bytes, VERSION)
}

/// Decodes a record of `version` (2 or 3).
pub fn decode_version(bytes: &[u8], version: u32) -> Result<Scene, String> {
    if !(OLDEST_VERSION..=VERSION).contains(&version) {
        return Err(format!("record version {version} is not one this build reads"));
    }
    let mut d = Dec { b: bytes, at: 0 };
    let id = d.u64()?;
    let layout = d.u8()?;
    let layout = Layout::from_index(layout)
        .filter(|l| version >= 3 || *l != Layout::Merge)
        .ok_or(format!("unknown layout {layout}"))?;
    let ego = d.ego()?;
    let n = d.len(45)?;
    let agents = (0..n).map(|_| d.agent()).collect::<R<Vec<_>>>()?;
    let n = d.len(27)?;
    let lanes = (0..n).map(|_| d.lane()).collect::<R<Vec<_>>>()?;
    let mut polys = [vec![], vec![], vec![]];
    for p in &mut polys {
        let n = d.len(4)?;
        *p = (0..n).map(|_| d.points()).collect::<R<Vec<_>>>()?;
    }
    let [drivable, crosswalks, intersections] = polys;
    let n = d.len(4)?;
    let route = (0..n).map(|_| d.u32()).collect::<R<Vec<_>>>()?;
    let tags = if version >= 3 {
        SceneTag::from_bits(d.u32()?)?
    } else {
        vec![]
    };
    if d.at != bytes.len() {
        return Err(format!("{} trailing bytes after the scene", bytes.len() - d.at));
    }
    Ok(Scene {
        id,
        layout,
        ego,
        agents,
        map: Map {
            lanes,
            drivable,
            crosswalks,
            intersections,
        },
        route,
        tags,
    })
}

impl Dec<'_> {
    /// The ego: its state, command, vehicle, history and future.
    fn ego(&mut self) -> R<Ego> {
        let pose = self.pose()?;
        let velocity = [self.f()?, self.f()?];
        let acceleration = [self.f()?, self.f()?];
        let c = self.u8()?;
        let command = Command::from_index(c as usize).ok_or(format!("unknown command {c}"))?;
        let vehicle = VehicleParams {
            wheelbase: self.f()?,
            width: self.f()?,
            front_length: self.f()?,
            rear_length: self.f()?,
        };
        Ok(Ego {
            pose,
            velocity,
            acceleration,
            command,
            vehicle,
            history: self.states()?,
            future: self.states()?,
        })
    }

    /// One road user: its box, state, history and future.
    fn agent(&mut self) -> R<Agent> {
        let id = self.u32()?;
        let c = self.u8()?;
        let class = AgentClass::from_id(c).ok_or(format!("unknown agent class {c}"))?;
        let (length, width, height) = (self.f()?, self.f()?, self.f()?);
        let is_static = self.u8()? != 0;
        let body = Body {
            id,
            class,
            length,
            width,
            height,
            is_static,
        };
        let state = self.state()?;
        let history = self.states()?;
        let future = self.states()?;
        Ok(Agent::new(body, state, history, future))
    }

    /// One lane: centreline, width, successors, speed limit, painted lines, junction flag.
    fn lane(&mut self) -> R<Lane> {
        let id = self.u32()?;
        let centerline = self.points()?;
        let width = self.f()?;
        let k = self.len(4)?;
        let successors = (0..k).map(|_| self.u32()).collect::<R<Vec<_>>>()?;
        let speed_limit = self.f()?;
        let line = |v: u8| LineType::from_index(v).ok_or(format!("unknown line type {v}"));
        Ok(Lane {
            id,
            centerline,
            width,
            successors,
            speed_limit,
            left_line: line(self.u8()?)?,
            right_line: line(self.u8()?)?,
            in_junction: self.u8()? != 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        for seed in 0..10 {
            let s = crate::generate(seed);
            assert_eq!(decode(&encode(&s)).unwrap(), s);
        }
    }

    #[test]
    fn version_2_records_read_as_scenes_without_tags() {
        for seed in 0..10 {
            let mut s = crate::generate(seed);
            if s.layout == Layout::Merge {
                assert!(encode_version(&s, 2).is_err());
                continue;
            }
            s.tags.clear();
            let v2 = encode_version(&s, 2).unwrap();
            // A version-2 record is the version-3 one without the trailing tag word.
            assert_eq!(v2.len() + 4, encode(&s).len());
            assert_eq!(decode_version(&v2, 2).unwrap(), s);
            // Read as version 3 it is one word short: an error, not a wrong scene.
            assert!(decode(&v2).is_err());
        }
        let mut s = crate::generate(1);
        s.tags = vec![SceneTag::CutIn];
        assert!(encode_version(&s, 2).is_err());
        assert!(decode_version(&encode(&s), 4).is_err());
    }

    #[test]
    fn tags_round_trip_and_unknown_bits_are_an_error() {
        let mut s = crate::generate(2);
        s.tags = SceneTag::ALL.to_vec();
        assert_eq!(decode(&encode(&s)).unwrap(), s);
        let mut b = encode(&s);
        let n = b.len();
        b[n - 1] = 0x80;
        assert!(decode(&b).unwrap_err().contains("tag"));
    }

    #[test]
    fn truncation_is_an_error() {
        let b = encode(&crate::generate(1));
        for cut in [0, 5, b.len() / 2, b.len() - 1] {
            assert!(decode(&b[..cut]).is_err());
        }
    }
}
