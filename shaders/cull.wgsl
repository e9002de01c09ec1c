// Clustered light culling on the GPU, for inputs the host cannot read (the record
// path): `tile_bounds` reduces each 16x16 tile's surface positions to a box, cuts its
// pixels into TILE_CLUSTERS slices of distance from the eye and reduces each slice to
// a box too, writing each pixel's slice; `assign_groups` lists per group of
// GROUP_TILES x GROUP_TILES tiles, in ascending light order, the lights that may reach
// the union of its tiles' boxes, and `assign` lists per cluster, from its tile's
// group's list, the lights that may reach the cluster's box. Both count their lists
// first and then write them to a region they take from one pool, the groups' before
// the tiles'. The shading (shade.wgsl, CULLED)
// then reads a pixel's cluster's list. The margins, and why a light left out adds
// exactly zero to every pixel of the cluster in the shading's own f32 arithmetic, are
// derived in src/gpu/gpu_cull.rs.
//
// src/shader.rs writes the inputs section below for the frame's input layout, the same
// text the shading reads its pixels with, so the boxes hold the very f32 positions
// (read, decoded or reconstructed from depth) that the shading uses.

// The push constants of every pass of one frame are the same bytes, and the lights the
// same buffer: src/shader.rs writes shade.wgsl's structs here.
// --- Shared: written by src/shader.rs ---
// --- End of shared ---

var<immediate> params: Params;

// --- Inputs: replaced by src/shader.rs for the frame's input layout ---
// --- End of inputs ---

// Per tile, TILE_RANGE_ENTRIES entries (shade.wgsl): its clusters' (first index into
// tile_lights, count), as the shading reads them, then its pixels' cluster numbers.
// Then, at [tiles * TILE_RANGE_ENTRIES + g], group g's list.
// Entries [0, light_count) hold 0, 1, ..., light_count - 1 (written by the host): the
// list of a cluster or group whose own list would not fit. The groups' lists, then the
// clusters', take their regions from one pool of pool_entries() entries from
// light_count on (`cull.pool_used` counts what is taken).
@group(0) @binding(10) var<storage, read_write> tile_ranges: array<vec2<u32>>;
@group(0) @binding(11) var<storage, read_write> tile_lights: array<u32>;
@group(0) @binding(12) var<storage, read> all_lights: array<Light>;

struct TileBox {
    lo: vec3<f32>,
    // Surface pixels in the tile.
    surface: u32,
    hi: vec3<f32>,
    // 1 when some surface pixel's position is not finite (then nothing is proved).
    not_finite: u32,
}

// The counts, then the tile boxes, then the cluster boxes (tile t's at
// [tiles + t * TILE_CLUSTERS ..]), in one buffer at the output's binding (which these
// passes do not write), so that they bind no more storage buffers than the shading.
struct CullData {
    // Entries of the pool per tile, and per tile of each group (written by the host).
    capacity: u32,
    // Tiles that found the pool full or whose lists did not come out as counted.
    overflowed: atomic<u32>,
    // [0], [1]: the low and high words of the sum over clusters of surface pixels x
    // lights listed, the pairs the shading evaluates; [2], [3]: the same with every
    // light (surface pixels x lights).
    pairs: array<atomic<u32>, 4>,
    // Groups whose list did not fit and got every light.
    overflowed_groups: atomic<u32>,
    // Entries of the pool taken so far (0 from the host).
    pool_used: atomic<u32>,
    boxes: array<TileBox>,
}
@group(0) @binding(4) var<storage, read_write> cull: CullData;

const MIN_NORMAL_F32: f32 = 1.17549435e-38;
const MAX_F32: f32 = 3.40282347e38;
const GROUP: u32 = 64u;
const TILE_PIXELS: u32 = 256u;
// Tiles along each edge of a group (GROUP_TILES in src/gpu/gpu_cull.rs).
const GROUP_TILES: u32 = 8u;
// The margins of `may_reach` (src/gpu/gpu_cull.rs derives them).
const RELATIVE_MARGIN: f32 = 1e-4;
const ABSOLUTE_MARGIN: f32 = 1e-30;

// As in shade.wgsl: the classification and the length the shading uses.
fn all_finite(v: vec3<f32>) -> bool {
    let exponent = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return all(exponent != vec3<u32>(0x7f800000u));
}

fn is_surface(raw_normal: vec3<f32>) -> bool {
    let nmax = max(max(abs(raw_normal.x), abs(raw_normal.y)), abs(raw_normal.z));
    return all_finite(raw_normal) && nmax >= MIN_NORMAL_F32;
}

fn safe_length(v: vec3<f32>) -> f32 {
    let d = dot(v, v);
    if (d >= 1e-30 && d <= 1e30) {
        return sqrt(d);
    }
    let m = max(max(abs(v.x), abs(v.y)), abs(v.z));
    if (!(m >= MIN_NORMAL_F32)) {
        return 0.0;
    }
    let s = v / m;
    return m * sqrt(dot(s, s));
}

var<workgroup> wg_lo: array<vec3<f32>, GROUP>;
var<workgroup> wg_hi: array<vec3<f32>, GROUP>;
var<workgroup> wg_surface: array<u32, GROUP>;
var<workgroup> wg_not_finite: array<u32, GROUP>;

var<workgroup> wg_codes: array<atomic<u32>, 16>;

const PIXELS_PER_INVOCATION: u32 = 4u;

// One workgroup per tile (dispatched along x, tile = y * tiles_x + x); each invocation
// takes 4 of its 256 pixels, then the workgroup reduces: the tile's box, the range of
// its surface pixels' distances from the eye, then, with the pixels cut into
// TILE_CLUSTERS equal slices of that range, each slice's box. Any cut is sound (a
// cluster's box holds exactly its own pixels' positions, and each pixel is shaded with
// its cluster's list); equal slices keep apart a near surface from a far one behind it
// and cut a slope into strips.
@compute @workgroup_size(64)
fn tile_bounds(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let tile = wid.x;
    let tiles = tile_count();
    let tx = tile % params.tiles_x;
    let ty = tile / params.tiles_x;
    let height = params.pixel_count / params.width;
    let infinity = bitcast<f32>(0x7f800000u);
    var lo = vec3<f32>(infinity);
    var hi = vec3<f32>(-infinity);
    var surface = 0u;
    var not_finite = 0u;
    // The distance of each finite surface pixel of this invocation; -2 for a surface
    // pixel whose position is not finite, -1 for the others.
    var distance = array<f32, PIXELS_PER_INVOCATION>(-1.0, -1.0, -1.0, -1.0);
    var position: array<vec3<f32>, PIXELS_PER_INVOCATION>;
    var near = infinity;
    var far = -infinity;
    if (li < 16u) {
        atomicStore(&wg_codes[li], 0u);
    }
    for (var j = 0u; j < PIXELS_PER_INVOCATION; j++) {
        let k = li + j * GROUP;
        let x = tx * params.tile_size + k % params.tile_size;
        let y = ty * params.tile_size + k / params.tile_size;
        if (x < params.width && y < height) {
            let i = y * params.width + x;
            if (is_surface(load_normal(i))) {
                surface += 1u;
                let p = load_position(i);
                if (all_finite(p)) {
                    lo = min(lo, p);
                    hi = max(hi, p);
                    position[j] = p;
                    distance[j] = safe_length(p);
                    near = min(near, distance[j]);
                    far = max(far, distance[j]);
                } else {
                    not_finite = 1u;
                    distance[j] = -2.0;
                }
            }
        }
    }
    let b = reduced(li, TileBox(lo, surface, hi, not_finite));
    // The distances' range, reduced as a box's x.
    let range = reduced(li, TileBox(vec3<f32>(near), 0u, vec3<f32>(far), 0u));
    let first = range.lo.x;
    let span = range.hi.x - first;
    var cluster_lo = array<vec3<f32>, TILE_CLUSTERS>();
    var cluster_hi = array<vec3<f32>, TILE_CLUSTERS>();
    var cluster_surface = array<u32, TILE_CLUSTERS>();
    for (var c = 0u; c < TILE_CLUSTERS; c++) {
        cluster_lo[c] = vec3<f32>(infinity);
        cluster_hi[c] = vec3<f32>(-infinity);
    }
    for (var j = 0u; j < PIXELS_PER_INVOCATION; j++) {
        if (distance[j] >= 0.0) {
            var c = 0u;
            // A span of 0, or of infinity, keeps the tile one cluster.
            if (span > 0.0 && span <= MAX_F32) {
                let t = (distance[j] - first) / span;
                c = min(u32(max(t, 0.0) * f32(TILE_CLUSTERS)), TILE_CLUSTERS - 1u);
            }
            cluster_lo[c] = min(cluster_lo[c], position[j]);
            cluster_hi[c] = max(cluster_hi[c], position[j]);
            cluster_surface[c] += 1u;
            let k = li + j * GROUP;
            atomicOr(&wg_codes[k / 16u], c << (2u * (k % 16u)));
        } else if (distance[j] == -2.0) {
            // Cluster 0's, which then lists every light, as the whole tile does.
            cluster_surface[0] += 1u;
        }
    }
    for (var c = 0u; c < TILE_CLUSTERS; c++) {
        // A tile with a position that is not finite lists every light in every cluster
        // (`assign`), whatever its boxes; its pixels that are not finite are cluster 0.
        let own = TileBox(cluster_lo[c], cluster_surface[c], cluster_hi[c], not_finite);
        let cb = reduced(li, own);
        if (li == 0u) {
            cull.boxes[tiles + tile * TILE_CLUSTERS + c] = cb;
        }
    }
    // `reduced` ends with a barrier, after every invocation's atomicOr.
    if (li < 8u) {
        let codes = vec2<u32>(atomicLoad(&wg_codes[2u * li]), atomicLoad(&wg_codes[2u * li + 1u]));
        tile_ranges[tile * TILE_RANGE_ENTRIES + TILE_CLUSTERS + li] = codes;
    }
    if (li == 0u) {
        cull.boxes[tile] = b;
    }
}

// The workgroup's union of the invocations' boxes, returned to every invocation.
fn reduced(li: u32, own: TileBox) -> TileBox {
    wg_lo[li] = own.lo;
    wg_hi[li] = own.hi;
    wg_surface[li] = own.surface;
    wg_not_finite[li] = own.not_finite;
    workgroupBarrier();
    for (var step = GROUP / 2u; step > 0u; step = step / 2u) {
        if (li < step) {
            wg_lo[li] = min(wg_lo[li], wg_lo[li + step]);
            wg_hi[li] = max(wg_hi[li], wg_hi[li + step]);
            wg_surface[li] = wg_surface[li] + wg_surface[li + step];
            wg_not_finite[li] = max(wg_not_finite[li], wg_not_finite[li + step]);
        }
        workgroupBarrier();
    }
    let b = TileBox(wg_lo[0], wg_surface[0], wg_hi[0], wg_not_finite[0]);
    // Every invocation has read the union before the arrays are written again.
    workgroupBarrier();
    return b;
}

// The distance from which the shading's falloff of `light` is exactly 0, or MAX_F32.
fn reach(position: vec4<f32>, a: vec4<f32>, models: vec4<u32>) -> f32 {
    // Directional lights, and lights without falloff (falloff() returns 1).
    if (position.w == 0.0 || (models.x == 0u && models.y == 0u && a.w >= MAX_F32)) {
        return MAX_F32;
    }
    var r = a.w;
    // glTF's window: q = d * a.x >= 1 makes 1 - q^4 <= 0.
    if (models.x == 2u && a.x >= MIN_NORMAL_F32) {
        r = min(r, 1.0 / a.x);
    }
    return r;
}

// What the tests read of light l: its position and its reach (MAX_F32 when it is not
// culled). Only the three fields they need are loaded (on lavapipe each storage load
// is a loop over the lanes).
fn light_sphere(l: u32) -> vec4<f32> {
    let position = all_lights[l].position;
    let r = reach(position, all_lights[l].attenuation, all_lights[l].models);
    if (!all_finite(position.xyz)) {
        return vec4<f32>(position.xyz, MAX_F32);
    }
    return vec4<f32>(position.xyz, r);
}

// Whether a light of `sphere` (`light_sphere`) may add anything to a pixel of box b:
// false only when the box is farther than its reach, with the margins.
fn may_reach(sphere: vec4<f32>, b: TileBox) -> bool {
    let r = sphere.w;
    let p = sphere.xyz;
    if (r >= MAX_F32) {
        return true;
    }
    let gap = max(max(b.lo - p, p - b.hi), vec3<f32>(0.0));
    let dist = safe_length(gap);
    return !(dist > r * (1.0 + RELATIVE_MARGIN) + ABSOLUTE_MARGIN);
}

// Adds x to the 64-bit count in cull.pairs[k] (low word) and [k + 1] (high word).
fn add_count(k: u32, x: u32) {
    let before = atomicAdd(&cull.pairs[k], x);
    if (before + x < before) {
        atomicAdd(&cull.pairs[k + 1u], 1u);
    }
}

var<workgroup> wg_scan: array<u32, GROUP>;

fn tile_count() -> u32 {
    let height = params.pixel_count / params.width;
    return params.tiles_x * ((height + params.tile_size - 1u) / params.tile_size);
}

fn groups_x() -> u32 {
    return (params.tiles_x + GROUP_TILES - 1u) / GROUP_TILES;
}

// Entries of the pool the groups' and the clusters' lists take their regions from:
// cull.capacity per tile and per tile of every group (src/gpu/gpu_cull.rs, `regions`).
fn pool_entries() -> u32 {
    let groups = groups_x() * ((tile_count() / params.tiles_x + GROUP_TILES - 1u) / GROUP_TILES);
    return cull.capacity * (tile_count() + groups * GROUP_TILES * GROUP_TILES);
}

// Writes from `first` on, up to `capacity` entries, the lights of the list
// tile_lights[source.x .. source.x + source.y] that may reach b, in the list's order, and
// returns how many there are (also past the capacity). The list is read in chunks of
// 64, one light per invocation, compacted by an inclusive prefix sum over the chunk.
fn compact(li: u32, source: vec2<u32>, b: TileBox, first: u32, capacity: u32) -> u32 {
    var listed = 0u;
    for (var chunk = 0u; chunk < source.y; chunk += GROUP) {
        let k = chunk + li;
        var keep = 0u;
        var l = 0u;
        if (k < source.y) {
            l = tile_lights[source.x + k];
            if (may_reach(light_sphere(l), b)) {
                keep = 1u;
            }
        }
        // Lights of this chunk before l that stay, after those of earlier chunks.
        let at = listed + scanned(li, keep) - keep;
        if (keep == 1u && at < capacity) {
            tile_lights[first + at] = l;
        }
        listed += wg_scan[GROUP - 1u];
        // Every invocation has read the sums before the next chunk overwrites them.
        workgroupBarrier();
    }
    return listed;
}

// One workgroup per group of GROUP_TILES x GROUP_TILES tiles (dispatched along x,
// group = gy * groups_x + gx): the union of its tiles' boxes, then every light tested
// against it once. A group's box holds every surface position of its tiles, so a light
// it leaves out is left out by each of its tiles' boxes too (src/gpu/gpu_cull.rs).
@compute @workgroup_size(64)
fn assign_groups(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let group = wid.x;
    let gx = group % groups_x();
    let gy = group / groups_x();
    let tiles = tile_count();
    let tiles_y = tiles / params.tiles_x;
    let infinity = bitcast<f32>(0x7f800000u);
    var own = TileBox(vec3<f32>(infinity), 0u, vec3<f32>(-infinity), 0u);
    for (var k = li; k < GROUP_TILES * GROUP_TILES; k += GROUP) {
        let tx = gx * GROUP_TILES + k % GROUP_TILES;
        let ty = gy * GROUP_TILES + k / GROUP_TILES;
        if (tx < params.tiles_x && ty < tiles_y) {
            let t = cull.boxes[ty * params.tiles_x + tx];
            own.lo = min(own.lo, t.lo);
            own.hi = max(own.hi, t.hi);
            own.surface += t.surface;
            own.not_finite = max(own.not_finite, t.not_finite);
        }
    }
    let b = reduced(li, own);
    let n = params.light_count;
    // Background-only groups list nothing; a group with a non-finite position lists
    // every light. Either way no light is tested (the same for the whole workgroup).
    var tested = n;
    if (b.surface == 0u || b.not_finite != 0u) {
        tested = 0u;
    }
    // Counting (nothing written), then a region of the pool as long as the list, then
    // writing: a group's list is as long as it is, not as a fixed share allows, so the
    // groups far from the eye, which meet many more lights, still get their lists.
    let counted = compact(li, vec2<u32>(0u, tested), b, 0u, 0u);
    if (li == 0u) {
        let at = take_from_pool(counted, pool_entries());
        wg_fits = select(0u, 1u, at != 0xffffffffu);
        wg_first = n + select(0u, at, at != 0xffffffffu);
    }
    let fits = workgroupUniformLoad(&wg_fits) != 0u;
    let first = workgroupUniformLoad(&wg_first);
    var listed = 0u;
    if (fits) {
        listed = compact(li, vec2<u32>(0u, select(tested, 0u, counted == 0u)), b, first, counted);
    }
    if (li == 0u) {
        // The tests run again (compiled apart from the counting) need not round the same
        // way at a margin: a list that did not come out as counted is not used.
        let kept = fits && listed == counted;
        var range = vec2<u32>(first, counted);
        if (b.not_finite != 0u || !kept) {
            range = vec2<u32>(0u, n);
        }
        if (!kept) {
            atomicAdd(&cull.overflowed_groups, 1u);
        }
        tile_ranges[tiles * TILE_RANGE_ENTRIES + group] = range;
    }
}

var<workgroup> wg_kept: array<atomic<u32>, TILE_CLUSTERS>;
var<workgroup> wg_first: u32;
// 1 when the pool had room for the workgroup's lists (a group's, or a tile's clusters').
var<workgroup> wg_fits: u32;

// Lights that reach some cluster, kept by `assign` between its two sweeps: a light's
// index (below 2^28: the host culls at most 2^24 lights) and its clusters' bits above.
const SURVIVORS: u32 = 2048u;
const SURVIVOR_MASK_SHIFT: u32 = 28u;
const SURVIVOR_INDEX: u32 = 0x0fffffffu;
var<workgroup> wg_survivors: array<u32, SURVIVORS>;

// One step of the prefix sum over wg_scan: adds the entry `offset` places before.
fn scan_step(li: u32, offset: u32) {
    var v = wg_scan[li];
    if (li >= offset) {
        v += wg_scan[li - offset];
    }
    workgroupBarrier();
    wg_scan[li] = v;
    workgroupBarrier();
}

// The workgroup's inclusive prefix sum of `own` at this invocation; wg_scan[GROUP - 1]
// then holds the total until the caller's next barrier. Its six steps are written out,
// not looped: lavapipe ends an invocation's loops after 65535 iterations in all, and
// the callers' loops take one iteration per 64 lights.
fn scanned(li: u32, own: u32) -> u32 {
    wg_scan[li] = own;
    workgroupBarrier();
    scan_step(li, 1u);
    scan_step(li, 2u);
    scan_step(li, 4u);
    scan_step(li, 8u);
    scan_step(li, 16u);
    scan_step(li, 32u);
    return wg_scan[li];
}

// Bit `bit` when `light` may reach cluster box `b` and the cluster has surface pixels.
fn cluster_bit(light: vec4<f32>, b: TileBox, bit: u32) -> u32 {
    return select(0u, bit, b.surface != 0u && may_reach(light, b));
}

// Which of the tile's clusters `light` may reach: bit c for cluster c (only clusters
// with surface pixels), 0 when it does not reach the tile's box. Written out, not
// looped (see `scanned`).
fn cluster_mask(light: vec4<f32>, b: TileBox, clusters: array<TileBox, TILE_CLUSTERS>) -> u32 {
    if (!may_reach(light, b)) {
        return 0u;
    }
    return cluster_bit(light, clusters[0], 1u) | cluster_bit(light, clusters[1], 2u)
        | cluster_bit(light, clusters[2], 4u) | cluster_bit(light, clusters[3], 8u);
}

// Writes light l at its place in cluster c's list, if the chunk keeps it there:
// `before` holds, one byte per cluster, the chunk's lights kept before it.
fn write_listed(l: u32, mask: u32, c: u32, before: u32, listed: u32, count: u32, first: u32) {
    let at = listed + ((before >> (8u * c)) & 0xffu);
    if ((mask & (1u << c)) != 0u && at < count) {
        tile_lights[first + at] = l;
    }
}

// Takes `entries` of the pool, all or none; returns their first index into the pool,
// or 0xffffffff when they do not fit. Never takes more than the pool, so the count
// cannot wrap.
fn take_from_pool(entries: u32, pool: u32) -> u32 {
    var used = atomicLoad(&cull.pool_used);
    loop {
        if (used > pool || entries > pool - used) {
            return 0xffffffffu;
        }
        let r = atomicCompareExchangeWeak(&cull.pool_used, used, used + entries);
        if (r.exchanged) {
            return used;
        }
        used = r.old_value;
    }
    return 0xffffffffu;
}

// One workgroup per tile: its group's list tested against the tile's box and its
// clusters' boxes, counting each cluster's list and keeping the lights that reach some
// cluster, with their clusters, in workgroup memory while they fit; then, in a region
// of the pool the tile takes for its lists together, writing them, each in its group
// list's (ascending) order, from what was kept or, past SURVIVORS, from the group's
// list tested again. A tile that finds the pool full, or whose lists did not come out
// as counted, shades each cluster with its group's list.
@compute @workgroup_size(64)
fn assign(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let tile = wid.x;
    let tiles = tile_count();
    let b = cull.boxes[tile];
    var clusters: array<TileBox, TILE_CLUSTERS>;
    for (var c = 0u; c < TILE_CLUSTERS; c++) {
        clusters[c] = cull.boxes[tiles + tile * TILE_CLUSTERS + c];
    }
    let n = params.light_count;
    let tx = tile % params.tiles_x;
    let ty = tile / params.tiles_x;
    let group = (ty / GROUP_TILES) * groups_x() + tx / GROUP_TILES;
    let group_list = tile_ranges[tiles * TILE_RANGE_ENTRIES + group];
    var source = group_list;
    // Background-only tiles list nothing; a tile with a non-finite position lists
    // every light. Either way no light is tested (the same for the whole workgroup).
    if (b.surface == 0u || b.not_finite != 0u) {
        source.y = 0u;
    }
    if (li < TILE_CLUSTERS) {
        atomicStore(&wg_kept[li], 0u);
    }
    // Counting: each invocation its own lights, then the workgroup's sums; the lights
    // that reach some cluster are kept, in order, with their clusters, in workgroup
    // memory while they fit (compacted by a prefix sum over each chunk of 64).
    var kept = vec4<u32>(0u);
    var survivors = 0u;
    for (var chunk = 0u; chunk < source.y; chunk += GROUP) {
        let k = chunk + li;
        var mask = 0u;
        var l = 0u;
        if (k < source.y) {
            l = tile_lights[source.x + k];
            mask = cluster_mask(light_sphere(l), b, clusters);
        }
        kept += (vec4<u32>(mask) >> vec4<u32>(0u, 1u, 2u, 3u)) & vec4<u32>(1u);
        let survives = select(0u, 1u, mask != 0u);
        let before = survivors + scanned(li, survives) - survives;
        if (survives == 1u && before < SURVIVORS) {
            wg_survivors[before] = l | (mask << SURVIVOR_MASK_SHIFT);
        }
        survivors += wg_scan[GROUP - 1u];
        // Every invocation has read the sums before the next chunk overwrites them.
        workgroupBarrier();
    }
    for (var c = 0u; c < TILE_CLUSTERS; c++) {
        atomicAdd(&wg_kept[c], kept[c]);
    }
    workgroupBarrier();
    var count = vec4<u32>(0u);
    for (var c = 0u; c < TILE_CLUSTERS; c++) {
        count[c] = atomicLoad(&wg_kept[c]);
    }
    // Where every light that reaches a cluster was kept, the lists are written from
    // those alone; where not, from the group's list tested again.
    let kept_all = survivors <= SURVIVORS;
    if (li == 0u) {
        let at = take_from_pool(count.x + count.y + count.z + count.w, pool_entries());
        wg_fits = select(0u, 1u, at != 0xffffffffu);
        wg_first = n + select(0u, at, at != 0xffffffffu);
    }
    let fits = workgroupUniformLoad(&wg_fits) != 0u;
    let base = workgroupUniformLoad(&wg_first);
    // Cluster c's list starts after those of the clusters before it.
    let first = base + vec4<u32>(0u, count.x, count.x + count.y, count.x + count.y + count.z);
    // Writing: chunks of 64 lights, one per invocation, compacted by a prefix sum over
    // the chunk of the clusters' keep bits, one byte each (at most 64).
    let entries = select(source.y, survivors, kept_all);
    var listed = vec4<u32>(0u);
    if (fits) {
        for (var chunk = 0u; chunk < entries; chunk += GROUP) {
            let k = chunk + li;
            var mask = 0u;
            var l = 0u;
            if (k < entries) {
                if (kept_all) {
                    l = wg_survivors[k] & SURVIVOR_INDEX;
                    mask = wg_survivors[k] >> SURVIVOR_MASK_SHIFT;
                } else {
                    l = tile_lights[source.x + k];
                    mask = cluster_mask(light_sphere(l), b, clusters);
                }
            }
            let keep = (mask & 1u) | (mask & 2u) << 7u | (mask & 4u) << 14u | (mask & 8u) << 21u;
            let before = scanned(li, keep) - keep;
            write_listed(l, mask, 0u, before, listed.x, count.x, first.x);
            write_listed(l, mask, 1u, before, listed.y, count.y, first.y);
            write_listed(l, mask, 2u, before, listed.z, count.z, first.z);
            write_listed(l, mask, 3u, before, listed.w, count.w, first.w);
            let chunk_kept = wg_scan[GROUP - 1u];
            listed += (vec4<u32>(chunk_kept) >> vec4<u32>(0u, 8u, 16u, 24u)) & vec4<u32>(0xffu);
            // Every invocation has read the sums before the next chunk overwrites them.
            workgroupBarrier();
        }
    }
    if (li == 0u) {
        // The tests run again (compiled apart from the first run) need not round the
        // same way at a margin: a list that did not come out as counted is not used.
        let as_counted = all(listed == count);
        if ((!fits || !as_counted) && b.surface != 0u && b.not_finite == 0u) {
            atomicAdd(&cull.overflowed, 1u);
        }
        for (var c = 0u; c < TILE_CLUSTERS; c++) {
            var range = vec2<u32>(first[c], count[c]);
            if (b.not_finite != 0u) {
                range = vec2<u32>(0u, n);
            } else if (!fits || !as_counted) {
                // The pool is full, or the lists did not come out as counted: the
                // group's list holds every light that may reach the tile, in order.
                range = group_list;
            }
            tile_ranges[tile * TILE_RANGE_ENTRIES + c] = range;
            add_count(0u, clusters[c].surface * range.y);
        }
        add_count(2u, b.surface * n);
    }
}
