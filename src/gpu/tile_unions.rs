//! The host path's tile lists as the shader reads them: per 16×16 tile, its depth
//! clusters' lists and the unions of those lists that the tile's subgroups shade.
//!
//! A subgroup whose surface pixels lie in one list reads that list in groups of
//! [`LIGHT_GROUP`] lights, one load per invocation serving the group through
//! `subgroupShuffle`. A subgroup that mixes clusters cannot share one of their lists,
//! and each invocation used to read its own, one light at a time: on lavapipe a
//! quarter of a many-light frame's subgroups, and more than a third of its time
//! (*Many lights* in BENCHMARKS.md). Such a subgroup, when it lies in one tile, now
//! reads the union of the lists of the clusters its surface pixels lie in, in groups.
//!
//! A union changes no bit: it keeps the plan's light order, and a light it adds to a
//! pixel is one the culling left out of that pixel's cluster, which adds an exact
//! zero, as `--full` (every light at every pixel) adds it; culled and `--full` images
//! are the same bit for bit on every backend (`tests/many_lights.rs`).
//!
//! Layout: tile `t`'s entries of `tile_ranges` are `t · HOST_TILE_ENTRIES + mask`, one
//! per set of its [`DEPTH_CLUSTERS`] clusters (bit `k` of `mask`: cluster `k`): the
//! one-cluster sets are the clusters' lists, a larger set the union of its clusters'
//! lists. A pixel's cluster `c` of [`TileLists`] travels as its one-cluster entry
//! ([`host_entry`]). Only the unions some subgroup shades are built (subgroups of the
//! device's size, aligned to the image's first pixel, as the host path's passes are);
//! the others, and a union longer than the loop takes whole or one that would not
//! fit the binding, have the count [`NO_UNION`]: there each invocation reads its own
//! list as before.

use crate::cull::{TileLists, DEPTH_CLUSTERS};
use crate::gbuffer::PixelClass;
use crate::shader::LIGHT_GROUP;

use super::passes::Span;

/// Entries of `tile_ranges` per tile on the host path, one per set of its clusters
/// (`HOST_TILE_ENTRIES` in the shader).
pub const HOST_TILE_ENTRIES: usize = 1 << DEPTH_CLUSTERS;

/// The count of an entry the shader is not to read (`NO_CLUSTER` in the shader).
pub const NO_UNION: u32 = u32::MAX;

/// The ranges and indices the shader binds.
pub(super) struct HostLists {
    pub ranges: Vec<[u32; 2]>,
    pub indices: Vec<u32>,
}

impl HostLists {
    /// `tiles` in the shader's layout; with `subgroup` (the device's subgroup size,
    /// when the grouped list loop runs), the unions its subgroups shade, each of no more
    /// than `longest` lights, as long as all the indices stay within `max_indices`.
    pub fn new(
        tiles: &TileLists,
        classes: &[PixelClass],
        subgroup: Option<u32>,
        longest: u64,
        max_indices: u64,
    ) -> HostLists {
        let mut ranges = vec![[0, NO_UNION]; entries(tiles)];
        for (c, &range) in tiles.ranges.iter().enumerate() {
            ranges[host_entry(c as u32) as usize] = range;
        }
        let mut indices = tiles.indices.clone();
        let mut wanted = vec![false; ranges.len()];
        if let Some(subgroup) = subgroup {
            let all = Span {
                start: 0,
                count: tiles.pixel_cluster.len() as u64,
            };
            for_each_shared_subgroup(tiles, classes, &[all], subgroup, |entry, _| {
                wanted[entry] = true;
            });
        }
        let mut union = Vec::new();
        for (entry, _) in wanted.iter().enumerate().filter(|(_, &w)| w) {
            let (tile, mask) = (entry / HOST_TILE_ENTRIES, entry % HOST_TILE_ENTRIES);
            if mask.count_ones() < 2 {
                continue;
            }
            tile_union(tiles, tile, mask, &mut union);
            let total = indices.len() as u64 + union.len() as u64;
            if union.len() as u64 <= longest && total <= max_indices {
                ranges[entry] = [indices.len() as u32, union.len() as u32];
                indices.extend_from_slice(&union);
            }
        }
        HostLists { ranges, indices }
    }
}

/// Entries of `tile_ranges` for `tiles`: [`HOST_TILE_ENTRIES`] a tile.
pub fn entries(tiles: &TileLists) -> usize {
    tiles.ranges.len() / DEPTH_CLUSTERS * HOST_TILE_ENTRIES
}

/// Cluster `c` of [`TileLists`] as the shader's entry of `tile_ranges`: its tile's
/// entry for the set of it alone.
pub fn host_entry(c: u32) -> u32 {
    let clusters = DEPTH_CLUSTERS as u32;
    (c / clusters) * HOST_TILE_ENTRIES as u32 + (1 << (c % clusters))
}

/// The lights of the lists of tile `tile`'s clusters in `mask` together, each once, in
/// the plan's order (every list keeps it: ascending indices), into `out`.
pub fn tile_union(tiles: &TileLists, tile: usize, mask: usize, out: &mut Vec<u32>) {
    out.clear();
    let mut lists: Vec<&[u32]> = (0..DEPTH_CLUSTERS)
        .filter(|k| mask & (1 << k) != 0)
        .map(|k| tiles.list(tile * DEPTH_CLUSTERS + k))
        .filter(|l| !l.is_empty())
        .collect();
    while let Some(next) = lists.iter().filter_map(|l| l.first()).min().copied() {
        out.push(next);
        for l in &mut lists {
            if l.first() == Some(&next) {
                *l = &l[1..];
            }
        }
    }
}

/// Calls `f(entry, group)` for each subgroup of `subgroup` invocations of `spans` (each
/// its own dispatch) that `main_list_grouped` does not hand to one cluster's list by
/// its first test (invocation 0's cluster, shared by every surface pixel) and that lies
/// in one tile with a surface pixel: `entry` is the set of its surface pixels'
/// clusters, `group` its pixels. The same conditions as the shader's
/// `subgroup_list_entry`.
fn for_each_shared_subgroup(
    tiles: &TileLists,
    classes: &[PixelClass],
    spans: &[Span],
    subgroup: u32,
    mut f: impl FnMut(usize, std::ops::Range<usize>),
) {
    if subgroup < LIGHT_GROUP {
        return;
    }
    let surface = |i: usize| classes[i] == PixelClass::Surface;
    for span in spans {
        let (start, end) = (span.start as usize, (span.start + span.count) as usize);
        for first in (start..end).step_by(subgroup as usize) {
            let group = first..(first + subgroup as usize).min(end);
            let cluster = |i: usize| tiles.pixel_cluster[i] as usize;
            let lane0 = cluster(first);
            if surface(first)
                && group
                    .clone()
                    .filter(|&i| surface(i))
                    .all(|i| cluster(i) == lane0)
            {
                continue;
            }
            let tile = lane0 / DEPTH_CLUSTERS;
            if group.clone().any(|i| cluster(i) / DEPTH_CLUSTERS != tile) {
                continue;
            }
            let mask = group
                .clone()
                .filter(|&i| surface(i))
                .fold(0, |m, i| m | 1 << (cluster(i) % DEPTH_CLUSTERS));
            if mask != 0 {
                f(tile * HOST_TILE_ENTRIES + mask, group);
            }
        }
    }
}

/// The pairs the shader adds beyond `tiles.pixel_lights` when its grouped list loop
/// runs `spans` (each its own dispatch) in subgroups of `subgroup` invocations over
/// `lists`: each surface pixel of a subgroup that reads a union shades the union's
/// lights rather than its own list's.
pub(super) fn union_pairs(
    tiles: &TileLists,
    lists: &HostLists,
    classes: &[PixelClass],
    spans: &[Span],
    subgroup: u32,
) -> u64 {
    let mut extra = 0;
    for_each_shared_subgroup(tiles, classes, spans, subgroup, |entry, group| {
        let [_, len] = lists.ranges[entry];
        if len == NO_UNION {
            return;
        }
        for i in group.filter(|&i| classes[i] == PixelClass::Surface) {
            let own = tiles.ranges[tiles.pixel_cluster[i] as usize][1];
            extra += u64::from(len) - u64::from(own);
        }
    });
    extra
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One tile's lists, and a row of `clusters.len()` pixels in them (`None`: not a
    /// surface, in cluster 0).
    fn lists(cluster_lists: &[&[u32]], clusters: &[Option<u32>]) -> (TileLists, Vec<PixelClass>) {
        let mut t = TileLists {
            tiles_x: 1,
            tiles_y: 1,
            ..TileLists::default()
        };
        for l in cluster_lists {
            t.ranges.push([t.indices.len() as u32, l.len() as u32]);
            t.indices.extend_from_slice(l);
        }
        t.pixel_cluster = clusters.iter().map(|c| c.unwrap_or(0)).collect();
        let class = |c: &Option<u32>| match c {
            Some(_) => PixelClass::Surface,
            None => PixelClass::Background,
        };
        (t, clusters.iter().map(class).collect())
    }

    #[test]
    fn a_union_keeps_its_lists_lights_once_in_order() {
        let (t, _) = lists(&[&[1, 4, 9], &[], &[0, 4, 5, 11], &[9, 12]], &[]);
        let mut out = Vec::new();
        tile_union(&t, 0, 0b1111, &mut out);
        assert_eq!(out, [0, 1, 4, 5, 9, 11, 12]);
        tile_union(&t, 0, 0b0101, &mut out);
        assert_eq!(out, [0, 1, 4, 5, 9, 11]);
        tile_union(&t, 0, 0b0010, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn only_the_unions_subgroups_shade_are_built() {
        let (t, classes) = lists(
            &[&[1, 4], &[2], &[3], &[5]],
            &[
                // Clusters 0 and 2: their union.
                Some(0),
                Some(2),
                Some(0),
                Some(0),
                Some(2),
                Some(0),
                Some(0),
                Some(0),
                // One cluster after a background pixel: its own list.
                None,
                Some(3),
                Some(3),
                Some(3),
                Some(3),
                Some(3),
                Some(3),
                Some(3),
            ],
        );
        let l = HostLists::new(&t, &classes, Some(8), 16, u64::MAX);
        assert_eq!(l.ranges[0b0101], [5, 3]);
        assert_eq!(&l.indices[5..], [1, 3, 4]);
        for (entry, &range) in l.ranges.iter().enumerate() {
            match entry {
                1 | 2 | 4 | 8 => assert_eq!(range, t.ranges[entry.trailing_zeros() as usize]),
                0b0101 => {}
                _ => assert_eq!(range[1], NO_UNION, "entry {entry}"),
            }
        }
        let all = [Span {
            start: 0,
            count: 16,
        }];
        // Six pixels of cluster 0 shade one more light, two of cluster 2 two more.
        assert_eq!(union_pairs(&t, &l, &classes, &all, 8), 6 + 2 * 2);
        for cut in [
            HostLists::new(&t, &classes, Some(8), 2, u64::MAX),
            HostLists::new(&t, &classes, Some(8), 16, 6),
            HostLists::new(&t, &classes, None, 16, u64::MAX),
        ] {
            assert_eq!(cut.ranges[0b0101], [0, NO_UNION]);
            assert_eq!(cut.indices, t.indices);
            assert_eq!(union_pairs(&t, &cut, &classes, &all, 8), 0);
        }
    }

    #[test]
    fn entries_are_each_tile_s_sets_of_clusters() {
        assert_eq!(host_entry(0), 1);
        assert_eq!(host_entry(3), 8);
        assert_eq!(host_entry(4), 17);
        assert_eq!(host_entry(9), 34);
    }
}
