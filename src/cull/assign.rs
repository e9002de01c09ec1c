//! Which lights meet which clusters, through a hierarchy of tile boxes.
//!
//! Level 0 holds each tile's box (the union of its clusters' boxes); each level
//! above holds the union of 2×2 nodes of the one below, up to one root. A light
//! walks down from the root only into nodes its reach meets (the squared range test
//! of [`Reaching::squared`] is monotone in the box, so a node it misses holds no
//! cluster it could reach), and at the leaves the same [`may_reach`] as the exhaustive
//! build decides. The work is
//! about Σ over lights of the nodes near them, not lights × clusters (Olsson and
//! Assarsson's hierarchical light assignment, here over screen tiles).
//!
//! Lights are taken in contiguous runs, one per core, each listing (cluster, light)
//! pairs in light order; a stable counting sort by cluster then gives every list in
//! the plan's light order.

use std::sync::atomic::{AtomicUsize, Ordering};

use glam::DVec3;

use super::{may_reach, parallel_chunks, Clusters, Reaching, DEPTH_CLUSTERS};
use crate::scene::Scene;

/// The most list entries culling builds (1 GiB of pairs while sorting). Beyond it the
/// lists would keep most pairs anyway, and the plan shades without them.
pub const MAX_LISTED: usize = 1 << 27;

/// A box, empty when `lo > hi`.
#[derive(Clone, Copy)]
struct NodeBox {
    lo: DVec3,
    hi: DVec3,
}

impl NodeBox {
    const EMPTY: NodeBox = NodeBox {
        lo: DVec3::INFINITY,
        hi: DVec3::NEG_INFINITY,
    };
    fn is_empty(&self) -> bool {
        // Surface positions are finite: no NaN.
        self.lo.x > self.hi.x
    }
    fn union(self, o: NodeBox) -> NodeBox {
        if o.is_empty() {
            return self;
        }
        if self.is_empty() {
            return o;
        }
        NodeBox {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
        }
    }
}

/// The levels of tile boxes: `levels[0]` per tile, each next one 2×2 coarser.
struct Tree {
    levels: Vec<(u32, u32, Vec<NodeBox>)>,
}

impl Tree {
    fn new(c: &Clusters) -> Tree {
        let tile_box = |t: usize| {
            c.bounds[t * DEPTH_CLUSTERS..(t + 1) * DEPTH_CLUSTERS]
                .iter()
                .filter(|b| b.surface_pixels > 0)
                .fold(NodeBox::EMPTY, |a, b| {
                    a.union(NodeBox { lo: b.lo, hi: b.hi })
                })
        };
        let base: Vec<NodeBox> = (0..(c.tiles_x * c.tiles_y) as usize)
            .map(tile_box)
            .collect();
        let mut levels = Vec::new();
        let (mut w, mut h, mut below) = (c.tiles_x, c.tiles_y, base);
        while w > 1 || h > 1 {
            let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
            let mut up = vec![NodeBox::EMPTY; (nw * nh) as usize];
            for y in 0..h {
                for x in 0..w {
                    let i = ((y / 2) * nw + x / 2) as usize;
                    up[i] = up[i].union(below[(y * w + x) as usize]);
                }
            }
            levels.push((w, h, below));
            (w, h, below) = (nw, nh, up);
        }
        levels.push((w, h, below));
        Tree { levels }
    }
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
    let parts: Vec<Vec<(u32, u32)>> = parallel_chunks(lights.len(), |run| {
        let mut pairs = Vec::new();
        let mut stack = Vec::new();
        let mut counted = 0;
        let top = tree.levels.len() - 1;
        for k in run {
            let light = Reaching::of(&scene.lights[lights[k]], ambient_in_play);
            // Whether the light's reach meets a node's box (every node of a light
            // without one).
            let squared = light.squared();
            let meets = |b: &NodeBox| match squared {
                _ if b.is_empty() => false,
                Some((p, r2)) => (b.lo - p).max(p - b.hi).max(DVec3::ZERO).length_squared() <= r2,
                None => true,
            };
            let root = &tree.levels[top].2[0];
            if meets(root) {
                stack.push((top, 0u32, 0u32));
            }
            // Every node on the stack meets the light: its children are tested
            // before they go on it.
            while let Some((level, x, y)) = stack.pop() {
                if level == 0 {
                    let t = (y * tree.levels[0].0 + x) as usize;
                    for c in t * DEPTH_CLUSTERS..(t + 1) * DEPTH_CLUSTERS {
                        let cb = &clusters.bounds[c];
                        if cb.surface_pixels > 0 && may_reach(&light, cb) {
                            pairs.push((c as u32, k as u32));
                        }
                    }
                    continue;
                }
                let (bw, bh, boxes) = &tree.levels[level - 1];
                for cy in 2 * y..(2 * y + 2).min(*bh) {
                    for cx in 2 * x..(2 * x + 2).min(*bw) {
                        if meets(&boxes[(cy * bw + cx) as usize]) {
                            stack.push((level - 1, cx, cy));
                        }
                    }
                }
            }
            if pairs.len() - counted >= 1 << 16 {
                let delta = pairs.len() - counted;
                counted = pairs.len();
                if listed.fetch_add(delta, Ordering::Relaxed) + delta > MAX_LISTED {
                    return Vec::new();
                }
            }
        }
        listed.fetch_add(pairs.len() - counted, Ordering::Relaxed);
        vec![pairs]
    });
    if listed.load(Ordering::Relaxed) > MAX_LISTED {
        return None;
    }
    let mut counts = vec![0u32; clusters.bounds.len()];
    for part in &parts {
        for &(c, _) in part {
            counts[c as usize] += 1;
        }
    }
    let mut ranges = Vec::with_capacity(counts.len());
    let mut first = 0u32;
    for &n in &counts {
        ranges.push([first, n]);
        first += n;
    }
    let mut next: Vec<u32> = ranges.iter().map(|r| r[0]).collect();
    let mut indices = vec![0u32; first as usize];
    for part in &parts {
        for &(c, k) in part {
            indices[next[c as usize] as usize] = k;
            next[c as usize] += 1;
        }
    }
    Some((ranges, indices))
}
