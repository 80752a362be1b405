//! Where two vehicles' paths conflict: crossings and joins inside junctions, and the point where
//! a lane drop's taper merges into the lane beside it. Found for every pair of vehicles at the
//! start, and again for a vehicle that changes lanes.

use super::vehicle::Vehicle;
use crate::geometry::{segment_intersection, Path, P2};

/// A crossing of two vehicles' paths inside a junction, or the point where a lane drop's taper
/// comes within a vehicle width of the lane it merges into.
#[derive(Debug, Clone, Copy)]
pub(super) struct Conflict {
    pub(super) other: usize,
    /// Where each path comes within a vehicle width of the other (the boxes can touch).
    pub(super) s_self: f64,
    pub(super) s_other: f64,
    /// Where the other is clear of this path again (its rear past it).
    pub(super) clear_other: f64,
    /// This side is the merging (taper) lane; the other has the right of way.
    pub(super) merging: bool,
    /// The other side is the merging lane.
    pub(super) other_merging: bool,
}

type Seg = ((f64, f64), (P2, P2));
/// A conflict found between two spans: the points on each path, which side merges, and the
/// spans' starts.
type Found = (f64, f64, bool, bool, (f64, f64));

fn segments(p: &Path, s0: f64, s1: f64) -> impl Iterator<Item = Seg> + '_ {
    (0..p.pts.len().saturating_sub(1))
        .filter(move |&i| p.s[i + 1] > s0 + 1e-6 && p.s[i] < s1 - 1e-6)
        .map(move |i| ((p.s[i], p.s[i + 1]), (p.pts[i], p.pts[i + 1])))
}

/// The first arc length along `a`'s span [a0, a1] where its path comes within `reach` of
/// `b`'s path, and the arc length on `b` there.
fn merge_point(a: &Path, a0: f64, a1: f64, b: &Path, reach: f64) -> Option<(f64, f64)> {
    let mut s = a0;
    while s <= a1 {
        let p = a.pose_at(s);
        let (sb, lat) = b.project([p.x, p.y]);
        if lat.abs() < reach {
            return Some((s, sb));
        }
        s += 0.5;
    }
    None
}

/// The conflicts of vehicles `i` and `j` (as seen from `i`, then from `j`).
pub(super) fn conflict_pair(vs: &[Vehicle], i: usize, j: usize, merges: &[(u32, u32)]) -> Option<(Conflict, Conflict)> {
    let (a, b) = (&vs[i], &vs[j]);
    if !a.drives() || !b.drives() || a.junction_spans.is_empty() || b.junction_spans.is_empty() {
        return None;
    }
    let is_merge = |la: u32, lb: u32| {
        merges
            .iter()
            .any(|&(t, th)| (la == t && lb == th) || (la == th && lb == t))
    };
    let mut best: Option<Found> = None;
    for &(a0, a1, la) in &a.junction_spans {
        for &(b0, b1, lb) in &b.junction_spans {
            if la == lb {
                continue; // same connector: plain car-following
            }
            if is_merge(la, lb) {
                let a_tapers = merges.iter().any(|&(t, _)| t == la);
                let reach = 0.5 * (a.width + b.width) + 0.4;
                let found = if a_tapers {
                    merge_point(&a.path, a0, a1, &b.path, reach)
                } else {
                    merge_point(&b.path, b0, b1, &a.path, reach).map(|(sb, sa)| (sa, sb))
                };
                if let Some((ca, cb)) = found {
                    if best.is_none_or(|(x, ..)| ca < x) {
                        best = Some((ca, cb, a_tapers, !a_tapers, (a0, b0)));
                    }
                }
                continue;
            }
            for (sa, pa) in segments(&a.path, a0, a1) {
                for (sb, pb) in segments(&b.path, b0, b1) {
                    if let Some((u, w)) = segment_intersection(pa.0, pa.1, pb.0, pb.1) {
                        let ca = sa.0 + u * (sa.1 - sa.0);
                        let cb = sb.0 + w * (sb.1 - sb.0);
                        if best.is_none_or(|(x, ..)| ca < x) {
                            best = Some((ca, cb, false, false, (a0, b0)));
                        }
                    }
                }
            }
        }
    }
    let (ca, cb, am, bm, (a0, b0)) = best?;
    // Paths that start together (a diverge) are not a conflict.
    let diverge = !am
        && !bm
        && a.junction_spans.iter().any(|s| (s.0 - ca).abs() < 0.5)
        && b.junction_spans.iter().any(|s| (s.0 - cb).abs() < 0.5);
    if diverge {
        return None;
    }
    let (sa, sb, clear_a, clear_b) = if am || bm {
        (ca, cb, ca, cb)
    } else {
        // Crossing or joining paths: the boxes meet before the centrelines do (much before
        // where two turns join one lane), and part after it.
        let reach = 0.5 * (a.width + b.width) + 0.4;
        let near = |p: &Path, from: f64, to: f64, q: &Path, q_to: f64| {
            let mut s = from;
            while s < to {
                let pt = p.pose_at(s);
                let (sq, lat) = q.project_window([pt.x, pt.y], q_to - 40.0, q_to + 5.0);
                if lat.abs() < reach && sq <= q_to + 1.0 {
                    return s;
                }
                s += 0.5;
            }
            to
        };
        (
            near(&a.path, (ca - 40.0).max(a0 - 10.0), ca, &b.path, cb),
            near(&b.path, (cb - 40.0).max(b0 - 10.0), cb, &a.path, ca),
            ca + reach,
            cb + reach,
        )
    };
    Some((
        Conflict {
            other: j,
            s_self: sa,
            s_other: sb,
            clear_other: clear_b,
            merging: am,
            other_merging: bm,
        },
        Conflict {
            other: i,
            s_self: sb,
            s_other: sa,
            clear_other: clear_a,
            merging: bm,
            other_merging: am,
        },
    ))
}

pub(super) fn conflicts_of(vs: &[Vehicle], merges: &[(u32, u32)]) -> Vec<Vec<Conflict>> {
    let mut out = vec![vec![]; vs.len()];
    for i in 0..vs.len() {
        for j in (i + 1)..vs.len() {
            if let Some((ci, cj)) = conflict_pair(vs, i, j, merges) {
                out[i].push(ci);
                out[j].push(cj);
            }
        }
    }
    out
}
