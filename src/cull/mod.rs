//! Clustered light culling: per depth cluster of a 16×16 tile of pixels, the lights
//! that can change it.
//!
//! As in tiled deferred shading (Lauritzen 2010; the ISPC deferred example), with the
//! tile's surface pixels split in depth (2.5D, as Olsson and Assarsson's clustered
//! shading splits a tile's depth range): [`DEPTH_CLUSTERS`] clusters per tile, the
//! pixels ordered by distance from the eye and cut in halves twice, each cut where it
//! leaves the least pixels × depth extent, so that a tile across a silhouette keeps
//! apart the near and the far surface and a slope is cut in slices. Each cluster gets a
//! bounding box of its surface positions and a cone holding its normals. A light is
//! left out of a cluster when it provably contributes exactly zero to every pixel of
//! it:
//! - **range**: the light's range (or its glTF attenuation window) ends before the
//!   cluster's box begins, so att = 0 (ambient part included);
//! - **behind**: every direction from the cluster to the light is more than 90° from
//!   every normal of the cluster (with a margin of [`BEHIND_MARGIN`] radians, far
//!   beyond f32's error in N·L), so δ = 0. Only for lights without a per-pixel
//!   ambient part, which δ does not mask.
//!
//! The tests are conservative in exact arithmetic with margins, so culling changes
//! which terms are summed, never their values. Which lights meet which clusters is
//! found through a hierarchy of tile boxes (`assign.rs`), so the work grows with the
//! pairs that meet rather than with lights × clusters; the leaf test is the same
//! `may_reach` the exhaustive build ([`build_exhaustive`]) applies to every pair.

use glam::DVec3;

use crate::gbuffer::{GBuffer, PixelClass};
use crate::scene::{Attenuation, Light, Scene};

mod assign;

/// Tile edge in pixels.
pub const TILE: u32 = 16;
/// Depth clusters per tile: tile `t`'s are the lists `t · DEPTH_CLUSTERS ..`.
pub const DEPTH_CLUSTERS: usize = 4;
/// Angular margin of the "behind every surface" test, in radians.
pub const BEHIND_MARGIN: f64 = 1e-3;

/// Per-cluster light lists, indices into the plan's light list, and each pixel's
/// cluster.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TileLists {
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// Per cluster (tile `t`'s at `t · DEPTH_CLUSTERS ..`): (first index into
    /// `indices`, count). Within a list the lights keep the plan's order, so that the
    /// sums add the same terms in the same order as without culling.
    pub ranges: Vec<[u32; 2]>,
    pub indices: Vec<u32>,
    /// Per pixel, row-major: the cluster (index into `ranges`) whose list shades it.
    /// A pixel that is not a surface has its tile's first cluster (it shades to 0).
    pub pixel_cluster: Vec<u32>,
    /// Σ over clusters of surface pixels × lights listed: the pixel-light pairs shaded.
    pub pixel_lights: u64,
    /// The same without culling: surface pixels × lights.
    pub pixel_lights_unculled: u64,
}

impl TileLists {
    /// Lists that hold every one of `lights` for every pixel of a `width`×`height`
    /// image: the unculled sum in the lists' one pass (the GPU runs `--full` plans
    /// with more lights than one light chunk this way, so that they sum as culled
    /// plans do).
    pub fn every_light(width: u32, height: u32, lights: usize) -> TileLists {
        let (tiles_x, tiles_y) = (width.div_ceil(TILE), height.div_ceil(TILE));
        let clusters = (tiles_x * tiles_y) as usize * DEPTH_CLUSTERS;
        let pixels = width as u64 * height as u64;
        TileLists {
            tiles_x,
            tiles_y,
            ranges: vec![[0, lights as u32]; clusters],
            indices: (0..lights as u32).collect(),
            pixel_cluster: vec![0; pixels as usize],
            pixel_lights: pixels * lights as u64,
            pixel_lights_unculled: pixels * lights as u64,
        }
    }

    /// The light list of cluster `c`.
    pub fn list(&self, c: usize) -> &[u32] {
        let [first, count] = self.ranges[c];
        &self.indices[first as usize..(first + count) as usize]
    }
}

/// What a cluster looks like to the tests.
#[derive(Clone, Debug)]
pub(crate) struct Bounds {
    pub lo: DVec3,
    pub hi: DVec3,
    /// Normal cone: axis and half-angle, when it is narrower than a hemisphere.
    pub cone: Option<(DVec3, f64)>,
    pub surface_pixels: u64,
    /// The box's centre and half its diagonal: a sphere around it, for the cone test
    /// (formed once here rather than once per light).
    pub center: DVec3,
    pub radius: f64,
}

impl Bounds {
    fn of(points: &[(DVec3, DVec3)]) -> Bounds {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let mut sum = DVec3::ZERO;
        for &(p, n) in points {
            lo = lo.min(p);
            hi = hi.max(p);
            sum += n;
        }
        let cone = (!points.is_empty() && sum.length() > 1e-9).then(|| {
            let axis = sum.normalize();
            let min_cos = points
                .iter()
                .map(|(_, n)| n.dot(axis))
                .fold(1.0f64, f64::min);
            (axis, min_cos.clamp(-1.0, 1.0).acos())
        });
        Bounds::new(
            lo,
            hi,
            cone.filter(|&(_, a)| a < std::f64::consts::FRAC_PI_2),
            points.len() as u64,
        )
    }

    fn new(lo: DVec3, hi: DVec3, cone: Option<(DVec3, f64)>, surface_pixels: u64) -> Bounds {
        Bounds {
            lo,
            hi,
            cone,
            surface_pixels,
            center: (lo + hi) * 0.5,
            radius: (hi - lo).length() * 0.5,
        }
    }
}

/// Where to cut ascending `depth` in two: the cut that leaves the least Σ pixels ×
/// depth extent over the two parts (a silhouette's gap, or about the middle of an
/// even slope).
fn best_cut(depth: &[f64]) -> usize {
    let n = depth.len();
    if n < 2 {
        return n;
    }
    let cost = |j: usize| {
        j as f64 * (depth[j - 1] - depth[0]) + (n - j) as f64 * (depth[n - 1] - depth[j])
    };
    (1..n)
        .min_by(|&a, &b| cost(a).total_cmp(&cost(b)))
        .unwrap_or(n)
}

/// One tile's clusters: their bounds (`None` without positions: nothing can be
/// proved) and each pixel's cluster within the tile, row by row.
struct TileClusters {
    bounds: Option<[Bounds; DEPTH_CLUSTERS]>,
    surface_pixels: u64,
    /// (pixel index, cluster within the tile), for the tile's surface pixels.
    members: Vec<(usize, u8)>,
}

fn tile_clusters(g: &GBuffer, eye: DVec3, tx: u32, ty: u32) -> TileClusters {
    let mut points = Vec::new();
    let mut pixels = Vec::new();
    for y in ty * TILE..((ty + 1) * TILE).min(g.height()) {
        for x in tx * TILE..((tx + 1) * TILE).min(g.width()) {
            let i = (y * g.width() + x) as usize;
            if g.classify(i) != PixelClass::Surface {
                continue;
            }
            pixels.push(i);
            if let Some(positions) = g.positions() {
                let p = DVec3::from_array(positions[i].map(|c| c as f64));
                let n = DVec3::from_array(g.normals()[i].map(|c| c as f64)).normalize();
                points.push((p, n));
            }
        }
    }
    let surface_pixels = pixels.len() as u64;
    if g.positions().is_none() {
        return TileClusters {
            bounds: None,
            surface_pixels,
            members: pixels.into_iter().map(|i| (i, 0)).collect(),
        };
    }
    // Cut the pixels, ordered by distance from the eye, in halves and halves again,
    // each cut where it least leaves of pixels × depth extent.
    let depth: Vec<f64> = points.iter().map(|(p, _)| (*p - eye).length()).collect();
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| depth[a].total_cmp(&depth[b]).then(a.cmp(&b)));
    let sorted: Vec<f64> = order.iter().map(|&k| depth[k]).collect();
    let mut parts: Vec<std::ops::Range<usize>> = std::iter::once(0..sorted.len()).collect();
    while parts.len() < DEPTH_CLUSTERS {
        parts = parts
            .into_iter()
            .flat_map(|r| {
                let cut = best_cut(&sorted[r.clone()]) + r.start;
                [r.start..cut, cut..r.end]
            })
            .collect();
    }
    let cuts: Vec<usize> = parts.iter().skip(1).map(|r| r.start).collect();
    let mut cluster = vec![0u8; points.len()];
    let mut c = 0u8;
    for (rank, &k) in order.iter().enumerate() {
        while (c as usize) < cuts.len() && cuts[c as usize] <= rank {
            c += 1;
        }
        cluster[k] = c;
    }
    let bounds = std::array::from_fn(|c| {
        let mine: Vec<_> = (0..points.len())
            .filter(|&k| cluster[k] as usize == c)
            .map(|k| points[k])
            .collect();
        Bounds::of(&mine)
    });
    TileClusters {
        bounds: Some(bounds),
        surface_pixels,
        members: pixels.into_iter().zip(cluster).collect(),
    }
}

/// Every cluster of every tile, and each pixel's cluster.
pub(crate) struct Clusters {
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// Per cluster, as [`TileLists::ranges`]. Without positions a cluster's box is
    /// all of space (every light may reach it).
    pub bounds: Vec<Bounds>,
    pub pixel_cluster: Vec<u32>,
}

fn clusters(scene: &Scene, g: &GBuffer) -> Clusters {
    let tiles_x = g.width().div_ceil(TILE);
    let tiles_y = g.height().div_ceil(TILE);
    let count = (tiles_x * tiles_y) as usize;
    let eye = DVec3::from_array(scene.eye);
    // The pixel classes are computed once, on every core, before the tiles read them.
    g.classes();
    let tiles: Vec<TileClusters> = parallel_chunks(count, |range| {
        range
            .map(|t| tile_clusters(g, eye, t as u32 % tiles_x, t as u32 / tiles_x))
            .collect()
    });
    let mut pixel_cluster: Vec<u32> = (0..g.pixel_count())
        .map(|i| {
            let (x, y) = (i as u32 % g.width(), i as u32 / g.width());
            ((y / TILE) * tiles_x + x / TILE) * DEPTH_CLUSTERS as u32
        })
        .collect();
    let mut bounds = Vec::with_capacity(count * DEPTH_CLUSTERS);
    for (t, tile) in tiles.into_iter().enumerate() {
        for &(i, c) in &tile.members {
            pixel_cluster[i] = (t * DEPTH_CLUSTERS) as u32 + c as u32;
        }
        match tile.bounds {
            Some(b) => bounds.extend(b),
            None => {
                bounds.push(Bounds::new(
                    DVec3::NEG_INFINITY,
                    DVec3::INFINITY,
                    None,
                    tile.surface_pixels,
                ));
                bounds.extend((1..DEPTH_CLUSTERS).map(|_| Bounds::of(&[])));
            }
        }
    }
    Clusters {
        tiles_x,
        tiles_y,
        bounds,
        pixel_cluster,
    }
}

/// `work` over `0..count` cut into one contiguous range per core, the results in
/// order.
pub(crate) fn parallel_chunks<T: Send>(
    count: usize,
    work: impl Fn(std::ops::Range<usize>) -> Vec<T> + Sync,
) -> Vec<T> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = count.div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let work = &work;
        let handles: Vec<_> = (0..count)
            .step_by(per)
            .map(|start| crate::threads::spawn(s, move || work(start..(start + per).min(count))))
            .collect();
        handles
            .into_iter()
            // A panic in a culling thread is a bug: it goes on as that panic.
            .flat_map(crate::threads::Task::join)
            .collect()
    })
}

/// The distance beyond which a light contributes nothing, if any.
pub fn reach(light: &Light) -> Option<f64> {
    match light {
        Light::Point { falloff, .. } => {
            let window = match falloff.attenuation {
                Attenuation::Gltf { range } => range,
                _ => None,
            };
            match (falloff.range, window) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            }
        }
        Light::Directional { .. } => None,
    }
}

fn distance_to_box(p: DVec3, lo: DVec3, hi: DVec3) -> f64 {
    (lo - p).max(p - hi).max(DVec3::ZERO).length()
}

/// Surface positions' bounding box over the whole G-buffer, if it has positions and
/// any surface pixel.
pub fn gbuffer_bounds(g: &GBuffer) -> Option<(DVec3, DVec3)> {
    let positions = g.positions()?;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (i, p) in positions.iter().enumerate() {
        if g.classify(i) == PixelClass::Surface {
            let p = DVec3::from_array(p.map(|c| c as f64));
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    (lo.x <= hi.x).then_some((lo, hi))
}

/// Whether a light with a reach can light anything inside the box. Monotone in the
/// box (each rounding is), so a box that holds another is reached whenever it is:
/// what lets `assign.rs` test groups of clusters first.
pub fn reaches_box(light: &Light, lo: DVec3, hi: DVec3) -> bool {
    match (light, reach(light)) {
        (Light::Point { position, .. }, Some(r)) => {
            distance_to_box(DVec3::from_array(*position), lo, hi) <= r * (1.0 + 1e-5)
        }
        _ => true,
    }
}

/// The lights of `lights` (indices into `scene.lights`) that [`reaches_box`] keeps for
/// the box, in order; a million lights are tested on every core.
pub fn reaching_box(scene: &Scene, lights: &[usize], lo: DVec3, hi: DVec3) -> Vec<usize> {
    let keep = |run: &[usize]| -> Vec<usize> {
        run.iter()
            .copied()
            .filter(|&i| reaches_box(&scene.lights[i], lo, hi))
            .collect()
    };
    if lights.len() < 1 << 14 {
        return keep(lights);
    }
    parallel_chunks(lights.len(), |run| keep(&lights[run]))
}

/// What the cluster tests read of a light, formed once per light.
pub(crate) struct Reaching {
    /// The point light's position and its reach with the margin `reaches_box` keeps.
    range: Option<(DVec3, f64)>,
    kind: Towards,
    /// Whether its per-pixel ambient part is in play (then it is never behind).
    ambient: bool,
}

enum Towards {
    /// The direction towards a directional light.
    Direction(DVec3),
    Position(DVec3),
}

impl Reaching {
    pub(crate) fn of(light: &Light, ambient_in_play: bool) -> Reaching {
        let range = match (light, reach(light)) {
            (Light::Point { position, .. }, Some(r)) => {
                Some((DVec3::from_array(*position), r * (1.0 + 1e-5)))
            }
            _ => None,
        };
        let kind = match light {
            Light::Directional { direction, .. } => {
                Towards::Direction(-DVec3::from_array(*direction).normalize())
            }
            Light::Point { position, .. } => Towards::Position(DVec3::from_array(*position)),
        };
        Reaching {
            range,
            kind,
            ambient: ambient_part(light, ambient_in_play),
        }
    }

    /// The point light's position and its reach with margin, squared with a margin far
    /// beyond the rounding of both forms (so never stricter than [`reaches_box`]): the
    /// range test of the clusters and of the hierarchy's nodes, without a square root.
    pub(crate) fn squared(&self) -> Option<(DVec3, f64)> {
        self.range.map(|(p, r)| (p, r * r * (1.0 + 1e-9)))
    }
}

/// Whether the light may reach some pixel of a cluster with these bounds.
#[inline]
fn may_reach(light: &Reaching, b: &Bounds) -> bool {
    // The shader compares d > range in f32: the reach keeps a relative margin.
    if let Some((p, r2)) = light.squared() {
        if (b.lo - p).max(p - b.hi).max(DVec3::ZERO).length_squared() > r2 {
            return false;
        }
    }
    if light.ambient {
        return true;
    }
    let Some((axis, theta)) = b.cone else {
        return true;
    };
    let (towards, sin_phi) = match light.kind {
        Towards::Direction(towards) => (towards, 0.0),
        Towards::Position(position) => {
            let v = position - b.center;
            // Clearly within 90° of the axis (by far more than the rounding of the
            // forms below): true, as the tests below would give, without the square
            // root and the divisions.
            if axis.dot(v) > 1e-12 * v.abs().element_sum() {
                return true;
            }
            let d = v.length();
            if d <= b.radius * (1.0 + 1e-9) + 1e-12 {
                return true;
            }
            (v / d, b.radius / d)
        }
    };
    let cos = axis.dot(towards);
    // Within 90° of the axis, within every limit below (they all exceed 90°): the
    // common case, decided without the inverse sines and cosines.
    if cos >= 0.0 {
        return true;
    }
    let limit = std::f64::consts::FRAC_PI_2 + theta + sin_phi.asin() + BEHIND_MARGIN;
    if limit >= std::f64::consts::PI {
        return true;
    }
    cos.clamp(-1.0, 1.0).acos() <= limit
}

/// Whether a light's per-pixel ambient part is in play (then δ does not mask it and
/// it is never culled for being behind).
fn ambient_part(light: &Light, ambient_in_play: bool) -> bool {
    ambient_in_play && light.has_falloff() && !light.emitter().ambient.is_zero()
}

/// Builds the lists for the plan's `lights` (indices into `scene.lights`).
/// `ambient_in_play`: whether some light's ambient part reaches the image (then a
/// light with an ambient part is never culled for being behind). `None` when the
/// lists would hold more than `MAX_LISTED` (2^27) entries: then culling could not
/// pay, and the plan shades without it.
pub fn build(
    scene: &Scene,
    g: &GBuffer,
    lights: &[usize],
    ambient_in_play: bool,
) -> Option<TileLists> {
    let clusters = clusters(scene, g);
    let (ranges, indices) = assign::lists(scene, lights, ambient_in_play, &clusters)?;
    Some(finish(clusters, ranges, indices, lights.len()))
}

/// [`build`] by testing every light against every cluster: what the hierarchy must
/// give, list for list (the tests hold it to that).
pub fn build_exhaustive(
    scene: &Scene,
    g: &GBuffer,
    lights: &[usize],
    ambient_in_play: bool,
) -> TileLists {
    let clusters = clusters(scene, g);
    let (mut ranges, mut indices) = (Vec::new(), Vec::new());
    for b in &clusters.bounds {
        let first = indices.len() as u32;
        if b.surface_pixels > 0 {
            for (k, &li) in lights.iter().enumerate() {
                if may_reach(&Reaching::of(&scene.lights[li], ambient_in_play), b) {
                    indices.push(k as u32);
                }
            }
        }
        ranges.push([first, indices.len() as u32 - first]);
    }
    finish(clusters, ranges, indices, lights.len())
}

fn finish(c: Clusters, ranges: Vec<[u32; 2]>, indices: Vec<u32>, lights: usize) -> TileLists {
    let (mut culled, mut unculled) = (0u64, 0u64);
    for (b, r) in c.bounds.iter().zip(&ranges) {
        culled += b.surface_pixels * r[1] as u64;
        unculled += b.surface_pixels * lights as u64;
    }
    TileLists {
        tiles_x: c.tiles_x,
        tiles_y: c.tiles_y,
        ranges,
        indices,
        pixel_cluster: c.pixel_cluster,
        pixel_lights: culled,
        pixel_lights_unculled: unculled,
    }
}
