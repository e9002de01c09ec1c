//! Which lights meet which clusters, through a hierarchy of tile boxes.
//!
//! A leaf holds the clusters of 2×2 tiles; leaves are grouped 4×4 under nodes (each
//! child's box the union of what it holds), those nodes 4×4 under nodes again, up to
//! one root. A node or leaf keeps its sixteen children's boxes side by side in f32, so
//! that a light tests them all at once (the loop vectorises) and walks down only into
//! the children its reach meets; the same [`may_reach`] as the exhaustive build then
//! decides each cluster a leaf lets through. The work is about Σ over lights of the nodes
//! near them, not lights × clusters (Olsson and Assarsson's hierarchical light
//! assignment, here over screen tiles).
//!
//! The f32 test only prunes: it is never stricter than the f64 range test of
//! [`Reaching::squared`], which is monotone in the box, so every cluster `may_reach`
//! accepts is reached, and the lists are those of the exhaustive build (see
//! [`Near::of`] for the margin).
//!
//! Lights are taken in contiguous runs, one per core, each run listing per cluster its
//! lights in light order; every cluster's list is then its runs' lists one after
//! another, copied on every core: the plan's light order without a sort.

use std::sync::atomic::{AtomicUsize, Ordering};

use glam::DVec3;

use super::{may_reach, parallel_chunks, Bounds, Clusters, Reaching, DEPTH_CLUSTERS};
use crate::scene::Scene;

/// The most list entries culling builds. Beyond it the lists would keep most pairs
/// anyway, and the plan shades without them.
pub const MAX_LISTED: usize = 1 << 27;

/// A node's edge in nodes of the level below.
const FAN: u32 = 4;
/// Children of a node.
const CHILDREN: usize = (FAN * FAN) as usize;

/// `N` boxes in f32, each axis's bounds lane by lane. A lane not in `occupied` holds
/// no surface pixel (and the empty box, `lo` = +∞, `hi` = −∞).
#[derive(Clone, Copy)]
struct Boxes<const N: usize> {
    lo: [[f32; N]; 3],
    hi: [[f32; N]; 3],
    occupied: u32,
}

impl<const N: usize> Boxes<N> {
    const EMPTY: Boxes<N> = Boxes {
        lo: [[f32::INFINITY; N]; 3],
        hi: [[f32::NEG_INFINITY; N]; 3],
        occupied: 0,
    };

    fn set(&mut self, lane: usize, b: &Box32) {
        for a in 0..3 {
            self.lo[a][lane] = b.lo[a];
            self.hi[a][lane] = b.hi[a];
        }
        self.occupied |= 1 << lane;
    }

    /// The lanes whose boxes `near` meets.
    #[inline(always)]
    fn met_by(&self, near: &Near) -> u32 {
        let mut met = 0u32;
        for lane in 0..N {
            let mut s = 0.0f32;
            for a in 0..3 {
                let d = larger(
                    larger(self.lo[a][lane] - near.p[a], near.p[a] - self.hi[a][lane]),
                    0.0,
                );
                s += d * d;
            }
            met |= ((s <= near.r2) as u32) << lane;
        }
        met & self.occupied
    }
}

/// `max` without NaN handling (no NaN reaches it: positions and boxes are finite or
/// infinite, never ∞ − ∞), so that it is one instruction per lane.
#[inline(always)]
fn larger(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// A box in f32 that holds the f64 box it was made from.
#[derive(Clone, Copy)]
struct Box32 {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Box32 {
    const EMPTY: Box32 = Box32 {
        lo: [f32::INFINITY; 3],
        hi: [f32::NEG_INFINITY; 3],
    };

    fn holding(lo: DVec3, hi: DVec3) -> Box32 {
        Box32 {
            lo: lo.to_array().map(f32_down),
            hi: hi.to_array().map(f32_up),
        }
    }

    fn union(self, o: Box32) -> Box32 {
        Box32 {
            lo: std::array::from_fn(|a| self.lo[a].min(o.lo[a])),
            hi: std::array::from_fn(|a| self.hi[a].max(o.hi[a])),
        }
    }
}

/// The largest f32 at most `x` (surface positions are f32, so their bounds convert
/// exactly; this only makes sure).
fn f32_down(x: f64) -> f32 {
    let f = x as f32;
    if f as f64 > x {
        f.next_down()
    } else {
        f
    }
}

/// The smallest f32 at least `x` (+∞ past f32's range).
fn f32_up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x {
        f.next_up()
    } else {
        f
    }
}

/// What the f32 box tests read of a light: its position rounded to f32, and a squared
/// reach that holds every box the f64 test of [`Reaching::squared`] would accept.
#[derive(Clone, Copy, Debug)]
pub(super) struct Near {
    p: [f32; 3],
    r2: f32,
}

impl Near {
    /// The f64 test accepts a box when its computed squared distance is at most `r2`;
    /// that sum of three rounded squares is within a factor 1 − 6·2^-53 of the exact
    /// one, so the exact distance is then at most D = √(r2 · (1 + 10^-12)). Rounding
    /// the position to f32 moves it by at most e = 2^-24·|p|, so the exact distance
    /// from the rounded position is at most D + e; and the f32 sum (two subtractions'
    /// worth of rounding per axis, three squares, two additions: relative error below
    /// 6·2^-24, and below 10^-37 absolute where it underflows) stays within
    /// (D + e)²·(1 + 10^-5) + 10^-37, rounded up to f32. A light without a reach (or
    /// one too long for f32) meets every box.
    pub(super) fn of(light: &Reaching) -> Near {
        let Some((p, r2)) = light.squared() else {
            return Near {
                p: [0.0; 3],
                r2: f32::INFINITY,
            };
        };
        let d = (r2 * (1.0 + 1e-12)).sqrt();
        let e = p.length() * (1.0 / (1u64 << 24) as f64) * 1.01 + 1e-37;
        Near {
            p: p.to_array().map(|c| c as f32),
            r2: f32_up((d + e) * (d + e) * (1.0 + 1e-5) + 1e-37),
        }
    }

    /// Whether a box meets this reach (the lanes' test, one box).
    #[cfg(test)]
    fn meets(&self, lo: DVec3, hi: DVec3) -> bool {
        let mut one = Boxes::<1>::EMPTY;
        one.set(0, &Box32::holding(lo, hi));
        one.met_by(self) != 0
    }
}

/// Tiles per leaf edge: a leaf holds the clusters of 2×2 tiles, one lane each.
const LEAF: u32 = 2;
const _: () = assert!((LEAF * LEAF) as usize * DEPTH_CLUSTERS == CHILDREN);

/// Level `k + 1` of the hierarchy: each node's children are nodes of level `k` (of
/// leaves, for the first).
struct Level {
    /// Nodes per row, and the level below's.
    width: u32,
    below_width: u32,
    nodes: Vec<Boxes<CHILDREN>>,
}

struct Tree {
    tiles_x: u32,
    /// Per leaf, its tiles' clusters' boxes: lane (tile within the leaf) ·
    /// [`DEPTH_CLUSTERS`] + cluster within the tile.
    leaves: Vec<Boxes<CHILDREN>>,
    /// From the leaves' parents up to the root, one node (at least one level).
    levels: Vec<Level>,
}

impl Tree {
    fn new(c: &Clusters) -> Tree {
        let (w, h) = (c.tiles_x.div_ceil(LEAF), c.tiles_y.div_ceil(LEAF));
        let mut leaves = vec![Boxes::EMPTY; (w * h) as usize];
        let mut boxes = vec![Box32::EMPTY; (w * h) as usize];
        for t in 0..(c.tiles_x * c.tiles_y) as usize {
            let (tx, ty) = (t as u32 % c.tiles_x, t as u32 / c.tiles_x);
            let leaf = ((ty / LEAF) * w + tx / LEAF) as usize;
            let first = ((ty % LEAF) * LEAF + tx % LEAF) as usize * DEPTH_CLUSTERS;
            let clusters = &c.bounds[t * DEPTH_CLUSTERS..(t + 1) * DEPTH_CLUSTERS];
            for (k, b) in clusters.iter().enumerate() {
                if b.surface_pixels > 0 {
                    let b = Box32::holding(b.lo, b.hi);
                    leaves[leaf].set(first + k, &b);
                    boxes[leaf] = boxes[leaf].union(b);
                }
            }
        }
        let mut levels = Vec::new();
        let (mut w, mut h) = (w, h);
        // At least one level, so that the walk always starts at a node.
        while levels.is_empty() || w > 1 || h > 1 {
            let (nw, nh) = (w.div_ceil(FAN), h.div_ceil(FAN));
            let mut nodes = vec![Boxes::EMPTY; (nw * nh) as usize];
            let mut up = vec![Box32::EMPTY; (nw * nh) as usize];
            for y in 0..h {
                for x in 0..w {
                    let child = boxes[(y * w + x) as usize];
                    if child.lo[0] > child.hi[0] {
                        continue;
                    }
                    let n = ((y / FAN) * nw + x / FAN) as usize;
                    nodes[n].set(((y % FAN) * FAN + x % FAN) as usize, &child);
                    up[n] = up[n].union(child);
                }
            }
            levels.push(Level {
                width: nw,
                below_width: w,
                nodes,
            });
            (w, h, boxes) = (nw, nh, up);
        }
        Tree {
            tiles_x: c.tiles_x,
            leaves,
            levels,
        }
    }
}

/// Each lane set in `mask`, lowest first.
fn lanes(mut mask: u32) -> impl Iterator<Item = u32> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let lane = mask.trailing_zeros();
            mask &= mask - 1;
            lane
        })
    })
}

/// One run's lists: per cluster, the indices into the plan's lights of those that may
/// reach it, ascending; `None` once `listed` passes [`MAX_LISTED`].
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn walk(
    tree: &Tree,
    bounds: &[Bounds],
    scene: &Scene,
    lights: &[usize],
    ambient_in_play: bool,
    run: std::ops::Range<usize>,
    listed: &AtomicUsize,
) -> Option<Vec<Vec<u32>>> {
    let mut lists = vec![Vec::new(); bounds.len()];
    let mut stack = Vec::new();
    let (mut here, mut counted) = (0usize, 0usize);
    let top = tree.levels.len() - 1;
    for k in run {
        let light = Reaching::of(&scene.lights[lights[k]], ambient_in_play);
        let near = Near::of(&light);
        // A node's children are tested before they go on the stack (the root's own
        // box is not: its children's are).
        stack.push((top, 0u32, 0u32));
        while let Some((level, nx, ny)) = stack.pop() {
            let l = &tree.levels[level];
            for lane in lanes(l.nodes[(ny * l.width + nx) as usize].met_by(&near)) {
                let (x, y) = (nx * FAN + lane % FAN, ny * FAN + lane / FAN);
                if level > 0 {
                    stack.push((level - 1, x, y));
                    continue;
                }
                let leaf = (y * l.below_width + x) as usize;
                for lane in lanes(tree.leaves[leaf].met_by(&near)) {
                    let tile = lane as usize / DEPTH_CLUSTERS;
                    let tx = x * LEAF + tile as u32 % LEAF;
                    let ty = y * LEAF + tile as u32 / LEAF;
                    let t = (ty * tree.tiles_x + tx) as usize;
                    let c = t * DEPTH_CLUSTERS + lane as usize % DEPTH_CLUSTERS;
                    if may_reach(&light, &bounds[c]) {
                        lists[c].push(k as u32);
                        here += 1;
                    }
                }
            }
        }
        if here - counted >= 1 << 16 {
            let delta = here - counted;
            counted = here;
            if listed.fetch_add(delta, Ordering::Relaxed) + delta > MAX_LISTED {
                return None;
            }
        }
    }
    listed.fetch_add(here - counted, Ordering::Relaxed);
    Some(lists)
}

/// Per cluster (first, count) into the returned indices (into `lights`), or `None`
/// past [`MAX_LISTED`] entries.
pub(super) fn lists(
    scene: &Scene,
    lights: &[usize],
    ambient_in_play: bool,
    clusters: &Clusters,
) -> Option<(Vec<[u32; 2]>, Vec<u32>)> {
    if clusters.bounds.is_empty() {
        return Some((Vec::new(), Vec::new()));
    }
    let tree = Tree::new(clusters);
    let listed = AtomicUsize::new(0);
    // Every run adds what it listed to `listed` as it goes, and all stop past the cap.
    let runs: Vec<Option<Vec<Vec<u32>>>> = parallel_chunks(lights.len(), |run| {
        let bounds = &clusters.bounds;
        vec![walk(
            &tree,
            bounds,
            scene,
            lights,
            ambient_in_play,
            run,
            &listed,
        )]
    });
    let runs: Vec<Vec<Vec<u32>>> = runs.into_iter().collect::<Option<_>>()?;
    if listed.load(Ordering::Relaxed) > MAX_LISTED {
        return None;
    }
    let mut ranges = Vec::with_capacity(clusters.bounds.len());
    let mut first = 0u32;
    for c in 0..clusters.bounds.len() {
        let n: usize = runs.iter().map(|r| r[c].len()).sum();
        ranges.push([first, n as u32]);
        first += n as u32;
    }
    let mut indices = vec![0u32; first as usize];
    concatenate(&runs, &ranges, &mut indices);
    Some((ranges, indices))
}

/// Writes each cluster's list, its runs' lists in run order, where `ranges` puts it,
/// clusters split in contiguous shares over the cores.
fn concatenate(runs: &[Vec<Vec<u32>>], ranges: &[[u32; 2]], indices: &mut [u32]) {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = ranges.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let mut tasks = Vec::new();
        let mut rest = indices;
        for start in (0..ranges.len()).step_by(per) {
            let end = (start + per).min(ranges.len());
            let [last, count] = ranges[end - 1];
            let (share, after) = rest.split_at_mut((last + count - ranges[start][0]) as usize);
            rest = after;
            tasks.push(crate::threads::spawn(s, move || {
                let mut at = 0;
                for c in start..end {
                    for run in runs {
                        share[at..at + run[c].len()].copy_from_slice(&run[c]);
                        at += run[c].len();
                    }
                }
            }));
        }
        crate::threads::join_all(tasks);
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Attenuation, Emitter, Falloff, Light};

    fn point(position: DVec3, range: f64) -> Reaching {
        let light = Light::Point {
            position: position.to_array(),
            emitter: Emitter::default(),
            falloff: Falloff {
                attenuation: Attenuation::Gltf { range: Some(range) },
                spot: None,
                range: Some(range),
            },
        };
        Reaching::of(&light, false)
    }

    /// The f64 range test the tree's f32 test must never be stricter than.
    fn f64_meets(light: &Reaching, lo: DVec3, hi: DVec3) -> bool {
        let (p, r2) = light.squared().expect("a ranged light");
        (lo - p).max(p - hi).max(DVec3::ZERO).length_squared() <= r2
    }

    /// A box of f32 corners (as surface positions make them) whose nearest corner
    /// lies about `distance` from `p` along `towards`, `size` across.
    fn box_at(p: DVec3, towards: DVec3, distance: f64, size: f64) -> (DVec3, DVec3) {
        let near = p + towards.normalize() * distance;
        let far = near + towards.signum() * size;
        let f32s = |v: DVec3| DVec3::from_array(v.to_array().map(|c| c as f32 as f64));
        let (a, b) = (f32s(near), f32s(far));
        (a.min(b), a.max(b))
    }

    #[test]
    fn f32_test_holds_every_box_the_f64_test_accepts() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut accepted, mut borderline) = (0, 0);
        for _ in 0..200_000 {
            let scale = 10f64.powf(next() * 58.0 - 28.0);
            let p = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 2.0 * scale;
            let range = 10f64.powf(next() * 40.0 - 20.0).min(1e29);
            let light = point(p, range);
            let towards = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
            if towards.length() < 1e-3 {
                continue;
            }
            // Around the reach, where the two tests are closest.
            let reach = range * (1.0 + 1e-5);
            let distance = reach * (1.0 + (next() - 0.5) * 1e-6);
            let (lo, hi) = box_at(p, towards, distance, reach * next());
            if !f64_meets(&light, lo, hi) {
                continue;
            }
            accepted += 1;
            let (d, r) = ((lo - p).max(p - hi).max(DVec3::ZERO).length(), reach);
            borderline += (d > r * (1.0 - 1e-6)) as usize;
            assert!(
                Near::of(&light).meets(lo, hi),
                "light at {p} with range {range}, box {lo}..{hi}"
            );
        }
        // The cases near the reach are many, so the test reads the edge.
        assert!(
            accepted > 50_000 && borderline > 10_000,
            "{accepted}, {borderline}"
        );
    }

    /// The allowance is the rounding and no more: a box a thousandth of the reach
    /// (plus the position's f32 rounding) beyond it is left out, wherever the light.
    #[test]
    fn f32_test_leaves_out_a_box_just_past_the_reach() {
        for (p, range) in [
            (DVec3::new(3.0, -4.0, 12.0), 0.5),
            (DVec3::new(-250.0, 40.0, 7.5), 2.0),
            (DVec3::new(1e6, 2e5, -3e5), 0.25),
            (DVec3::new(1e-3, 0.0, 2e-3), 1e-4),
        ] {
            let light = point(p, range);
            let (_, r2) = light.squared().expect("a ranged light");
            let rounding = p.length() * 2f64.powi(-22);
            let past = (r2.sqrt() + rounding) * (1.0 + 1e-3);
            let (lo, hi) = box_at(p, DVec3::new(1.0, 2.0, -2.0), past, range);
            assert!(!f64_meets(&light, lo, hi));
            assert!(
                !Near::of(&light).meets(lo, hi),
                "light at {p} with range {range}: a box {past} away is met"
            );
        }
    }

    #[test]
    fn lights_without_a_reach_meet_every_occupied_box_and_no_empty_one() {
        let light = Light::Directional {
            direction: [0.0, -1.0, 0.0],
            emitter: Emitter::default(),
        };
        let near = Near::of(&Reaching::of(&light, false));
        let mut boxes = Boxes::<CHILDREN>::EMPTY;
        let far = Box32::holding(DVec3::splat(2e38), DVec3::splat(3e38));
        let everywhere = Box32::holding(DVec3::NEG_INFINITY, DVec3::INFINITY);
        boxes.set(3, &far);
        boxes.set(9, &everywhere);
        assert_eq!(boxes.met_by(&near), (1 << 3) | (1 << 9));
        // A ranged light meets a box around all of space, and no empty lane.
        let near = Near::of(&point(DVec3::new(3.0, -2.0, 5.0), 0.4));
        assert_eq!(boxes.met_by(&near), 1 << 9);
    }
}
