// Tiled light culling on the GPU, for inputs the host cannot read (the record path):
// `tile_bounds` reduces each 16x16 tile's surface positions to a box, `assign_groups`
// lists per group of GROUP_TILES x GROUP_TILES tiles, in ascending light order, the
// lights that may reach the union of its tiles' boxes, and `assign` lists per tile,
// from its group's list, the lights that may reach the tile's box. The shading
// (shade.wgsl, CULLED) then reads a tile's list. The margins, and why a light left out
// adds exactly zero to every pixel of the tile in the shading's own f32 arithmetic,
// are derived in src/gpu/gpu_cull.rs.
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

// Per tile: (first index into tile_lights, count), as the shading reads it.
@group(0) @binding(10) var<storage, read_write> tile_ranges: array<vec2<u32>>;
// Then, at [tiles + g], group g's list.
// Entries [0, light_count) hold 0, 1, ..., light_count - 1 (written by the host): the
// list of a tile or group whose own list would not fit. Tile t's own list starts at
// light_count + t * cull.capacity, group g's after every tile's, at
// light_count + tiles * cull.capacity + g * group_capacity().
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

// The counts, then the tile boxes, in one buffer at the output's binding (which these
// passes do not write), so that they bind no more storage buffers than the shading.
struct CullData {
    // Entries of one tile's own list (written by the host).
    capacity: u32,
    // Tiles whose list did not fit and got every light.
    overflowed: atomic<u32>,
    // [0], [1]: the low and high words of the sum over tiles of surface pixels x
    // lights listed, the pairs the shading evaluates; [2], [3]: the same with every
    // light (surface pixels x lights).
    pairs: array<atomic<u32>, 4>,
    // Groups whose list did not fit and got every light.
    overflowed_groups: atomic<u32>,
    // Up to the boxes' 16-byte alignment.
    unused: u32,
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

// One workgroup per tile (dispatched along x, tile = y * tiles_x + x); each invocation
// takes 4 of its 256 pixels, then the workgroup reduces.
@compute @workgroup_size(64)
fn tile_bounds(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let tile = wid.x;
    let tx = tile % params.tiles_x;
    let ty = tile / params.tiles_x;
    let height = params.pixel_count / params.width;
    let infinity = bitcast<f32>(0x7f800000u);
    var lo = vec3<f32>(infinity);
    var hi = vec3<f32>(-infinity);
    var surface = 0u;
    var not_finite = 0u;
    for (var k = li; k < TILE_PIXELS; k += GROUP) {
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
                } else {
                    not_finite = 1u;
                }
            }
        }
    }
    let b = reduced(li, TileBox(lo, surface, hi, not_finite));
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
fn reach(light: Light) -> f32 {
    let a = light.attenuation;
    // Directional lights, and lights without falloff (falloff() returns 1).
    if (light.position.w == 0.0 || (light.models.x == 0u && light.models.y == 0u && a.w >= MAX_F32)) {
        return MAX_F32;
    }
    var r = a.w;
    // glTF's window: q = d * a.x >= 1 makes 1 - q^4 <= 0.
    if (light.models.x == 2u && a.x >= MIN_NORMAL_F32) {
        r = min(r, 1.0 / a.x);
    }
    return r;
}

// Whether `light` may add anything to a pixel of box b: false only when the box is
// farther than its reach, with the margins.
fn may_reach(light: Light, b: TileBox) -> bool {
    let r = reach(light);
    let p = light.position.xyz;
    if (r >= MAX_F32 || !all_finite(p)) {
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

// Entries of one group's own list: those of its tiles together.
fn group_capacity() -> u32 {
    return cull.capacity * GROUP_TILES * GROUP_TILES;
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
            if (may_reach(all_lights[l], b)) {
                keep = 1u;
            }
        }
        wg_scan[li] = keep;
        workgroupBarrier();
        for (var offset = 1u; offset < GROUP; offset = offset * 2u) {
            var v = wg_scan[li];
            if (li >= offset) {
                v += wg_scan[li - offset];
            }
            workgroupBarrier();
            wg_scan[li] = v;
            workgroupBarrier();
        }
        // Lights of this chunk before l that stay, after those of earlier chunks.
        let at = listed + wg_scan[li] - keep;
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
    let capacity = group_capacity();
    let first = n + tiles * cull.capacity + group * capacity;
    // Background-only groups list nothing; a group with a non-finite position lists
    // every light. Either way no light is tested (the same for the whole workgroup).
    var tested = n;
    if (b.surface == 0u || b.not_finite != 0u) {
        tested = 0u;
    }
    let listed = compact(li, vec2<u32>(0u, tested), b, first, capacity);
    if (li == 0u) {
        var range = vec2<u32>(first, listed);
        if (b.not_finite != 0u || listed > capacity) {
            range = vec2<u32>(0u, n);
        }
        if (listed > capacity) {
            atomicAdd(&cull.overflowed_groups, 1u);
        }
        tile_ranges[tiles + group] = range;
    }
}

// One workgroup per tile: its group's list, tested against the tile's box.
@compute @workgroup_size(64)
fn assign(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let tile = wid.x;
    let b = cull.boxes[tile];
    let n = params.light_count;
    let capacity = cull.capacity;
    let first = n + tile * capacity;
    let tx = tile % params.tiles_x;
    let ty = tile / params.tiles_x;
    let tiles = tile_count();
    var source = tile_ranges[tiles + (ty / GROUP_TILES) * groups_x() + tx / GROUP_TILES];
    // Background-only tiles list nothing; a tile with a non-finite position lists
    // every light. Either way no light is tested (the same for the whole workgroup).
    if (b.surface == 0u || b.not_finite != 0u) {
        source.y = 0u;
    }
    let listed = compact(li, source, b, first, capacity);
    if (li == 0u) {
        var range = vec2<u32>(first, listed);
        if (b.not_finite != 0u || listed > capacity) {
            range = vec2<u32>(0u, n);
        }
        if (listed > capacity) {
            atomicAdd(&cull.overflowed, 1u);
        }
        tile_ranges[tile] = range;
        add_count(0u, b.surface * range.y);
        add_count(2u, b.surface * n);
    }
}
