//! The host path's tile lists as the shader reads them: per 16×16 tile, its depth
//! clusters' lists and the union of those lists.
//!
//! A subgroup whose surface pixels lie in one list reads that list in groups of
//! [`LIGHT_GROUP`] lights, one load per invocation serving the group through
//! `subgroupShuffle`. A subgroup that mixes clusters cannot share one of their lists,
//! and each invocation used to read its own, one light at a time: on lavapipe a
//! quarter of a many-light frame's subgroups, and more than a third of its time
//! (*Many lights* in BENCHMARKS.md). Such a subgroup, when it lies in one tile, now
//! reads the union of the tile's lists in groups.
//!
//! The union changes no bit: it keeps the plan's light order, and a light it adds to
//! a pixel is one the culling left out of that pixel's cluster, which adds an exact
//! zero, as `--full` (every light at every pixel) adds it; culled and `--full`
//! images are the same bit for bit on every backend (`tests/many_lights.rs`).
//!
//! Layout: tile `t`'s entries of `tile_ranges` are `t · HOST_TILE_ENTRIES ..`, its
//! [`DEPTH_CLUSTERS`] clusters' ranges and then its union's; a pixel's cluster `c` of
//! [`TileLists`] travels as `c + c / DEPTH_CLUSTERS`. A union longer than the loop
//! takes whole, or one that would not fit the binding, has the count [`NO_UNION`]:
//! those tiles' mixed subgroups read their own lists as before.

use crate::cull::{TileLists, DEPTH_CLUSTERS};
use crate::gbuffer::PixelClass;
use crate::shader::LIGHT_GROUP;

use super::passes::Span;

/// Entries of `tile_ranges` per tile on the host path (`HOST_TILE_ENTRIES` in the
/// shader).
pub const HOST_TILE_ENTRIES: usize = DEPTH_CLUSTERS + 1;

/// The count of a union the shader is not to read (`NO_CLUSTER` in the shader).
pub const NO_UNION: u32 = u32::MAX;

/// The ranges and indices the shader binds, and each tile's union length
/// ([`NO_UNION`] where it has none).
pub(super) struct HostLists {
    pub ranges: Vec<[u32; 2]>,
    pub indices: Vec<u32>,
    pub union_len: Vec<u32>,
}

impl HostLists {
    /// `tiles` in the shader's layout; with `unions`, each tile's union of no more
    /// than `longest` lights, as long as all the indices stay within `max_indices`.
    pub fn new(tiles: &TileLists, unions: bool, longest: u64, max_indices: u64) -> HostLists {
        let count = (tiles.tiles_x * tiles.tiles_y) as usize;
        let mut ranges = Vec::with_capacity(count * HOST_TILE_ENTRIES);
        let mut indices = tiles.indices.clone();
        let mut union_len = vec![NO_UNION; count];
        let mut union = Vec::new();
        for (tile, len) in union_len.iter_mut().enumerate() {
            let clusters = tile * DEPTH_CLUSTERS..(tile + 1) * DEPTH_CLUSTERS;
            ranges.extend_from_slice(&tiles.ranges[clusters]);
            let mut entry = [0, NO_UNION];
            if unions {
                tile_union(tiles, tile, &mut union);
                let total = indices.len() as u64 + union.len() as u64;
                if union.len() as u64 <= longest && total <= max_indices {
                    entry = [indices.len() as u32, union.len() as u32];
                    *len = union.len() as u32;
                    indices.extend_from_slice(&union);
                }
            }
            ranges.push(entry);
        }
        HostLists {
            ranges,
            indices,
            union_len,
        }
    }
}

/// Cluster `c` of [`TileLists`] as the shader's entry of `tile_ranges`.
pub fn host_entry(c: u32) -> u32 {
    c + c / DEPTH_CLUSTERS as u32
}

/// The lights of tile `tile`'s cluster lists together, each once, in the plan's order
/// (every list keeps it: ascending indices), into `out`.
pub fn tile_union(tiles: &TileLists, tile: usize, out: &mut Vec<u32>) {
    out.clear();
    let mut lists: Vec<&[u32]> = (tile * DEPTH_CLUSTERS..(tile + 1) * DEPTH_CLUSTERS)
        .map(|c| tiles.list(c))
        .filter(|l| !l.is_empty())
        .collect();
    if let [one] = lists[..] {
        out.extend_from_slice(one);
        return;
    }
    while let Some(next) = lists.iter().filter_map(|l| l.first()).min().copied() {
        out.push(next);
        for l in &mut lists {
            if l.first() == Some(&next) {
                *l = &l[1..];
            }
        }
    }
}

/// The pairs the shader adds beyond `tiles.pixel_lights` when its grouped list loop
/// runs `spans` (each its own dispatch) in subgroups of `subgroup` invocations: each
/// surface pixel of a subgroup that reads its tile's union shades the union's lights
/// rather than its own list's. The same conditions as `main_list_grouped`.
pub(super) fn union_pairs(
    tiles: &TileLists,
    union_len: &[u32],
    classes: &[PixelClass],
    spans: &[Span],
    subgroup: u32,
) -> u64 {
    if subgroup < LIGHT_GROUP {
        return 0;
    }
    let mut extra = 0;
    for span in spans {
        let pixels = span.start as usize..(span.start + span.count) as usize;
        let pixels = &tiles.pixel_cluster[pixels.clone()]
            .iter()
            .zip(&classes[pixels])
            .collect::<Vec<_>>();
        for group in pixels.chunks(subgroup as usize) {
            let surface = |&&(_, class): &&(&u32, &PixelClass)| *class == PixelClass::Surface;
            let Some(&(&first_surface, _)) = group.iter().find(surface) else {
                continue;
            };
            // Invocation 0's cluster shared by every surface pixel: one list.
            let shared = surface(&&group[0])
                && group
                    .iter()
                    .filter(surface)
                    .all(|&(&c, _)| c == first_surface);
            if shared {
                continue;
            }
            let tile = *group[0].0 as usize / DEPTH_CLUSTERS;
            if group
                .iter()
                .any(|&(&c, _)| c as usize / DEPTH_CLUSTERS != tile)
            {
                continue;
            }
            let Some(&len) = union_len.get(tile).filter(|&&l| l != NO_UNION) else {
                continue;
            };
            for &(&c, _) in group.iter().filter(surface) {
                extra += u64::from(len) - u64::from(tiles.ranges[c as usize][1]);
            }
        }
    }
    extra
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lists(cluster_lists: &[&[u32]]) -> TileLists {
        let mut t = TileLists {
            tiles_x: 1,
            tiles_y: 1,
            ..TileLists::default()
        };
        for l in cluster_lists {
            t.ranges.push([t.indices.len() as u32, l.len() as u32]);
            t.indices.extend_from_slice(l);
        }
        t
    }

    #[test]
    fn a_union_keeps_every_list_s_lights_once_in_order() {
        let t = lists(&[&[1, 4, 9], &[], &[0, 4, 5, 11], &[9, 12]]);
        let mut out = Vec::new();
        tile_union(&t, 0, &mut out);
        assert_eq!(out, [0, 1, 4, 5, 9, 11, 12]);
        let t = lists(&[&[], &[2, 3], &[], &[]]);
        tile_union(&t, 0, &mut out);
        assert_eq!(out, [2, 3]);
        let t = lists(&[&[], &[], &[], &[]]);
        tile_union(&t, 0, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn a_union_longer_than_the_loop_takes_is_left_out() {
        let t = lists(&[&[1, 4], &[2], &[], &[3]]);
        let whole = HostLists::new(&t, true, 4, u64::MAX);
        assert_eq!(whole.union_len, [4]);
        assert_eq!(whole.ranges[4], [4, 4]);
        assert_eq!(&whole.indices[4..], [1, 2, 3, 4]);
        for cut in [
            HostLists::new(&t, true, 3, u64::MAX),
            HostLists::new(&t, true, 4, 7),
            HostLists::new(&t, false, 4, u64::MAX),
        ] {
            assert_eq!(cut.union_len, [NO_UNION]);
            assert_eq!(cut.ranges[4], [0, NO_UNION]);
            assert_eq!(cut.indices, t.indices);
            assert_eq!(cut.ranges[..4], t.ranges[..]);
        }
    }

    #[test]
    fn entries_leave_room_for_each_tile_s_union() {
        assert_eq!(host_entry(0), 0);
        assert_eq!(host_entry(3), 3);
        assert_eq!(host_entry(4), 5);
        assert_eq!(host_entry(9), 11);
    }
}
