// The classic illumination model, evaluated once per G-buffer pixel.
//
// This file is the only GPU definition of the model. `src/shader.rs` compiles it
// with naga and fixes the `override` constants below per scene (see `src/plan.rs`),
// so a term the scene does not need is a constant-false branch that the driver's
// compiler removes.
//
// Conventions shared with the f64 reference (`src/cpu/reference.rs`):
// - Positions and light positions are relative to an anchor near the surfaces (the
//   host subtracts it in f64 before upload: `kernel::pack::anchor`), and so is the
//   eye (`eye_position`): E = normalize(eye - P). The record path's anchor is the eye
//   itself (positions from depth are eye-relative), where eye - P is -P exactly.
// - A background pixel has a zero normal (the host writes one for every pixel it
//   classifies as background); it shades to exactly 0.
// - A vector shorter than the smallest normal f32 (a pixel at a light or at the eye)
//   normalises to the surface normal N; a degenerate Blinn half vector (E = -L) is N.

// --- Variant constants (see `VariantKey` in src/plan.rs) ---
// 0: no specular term, 1: Phong with the eye reflection (R_E . L),
// 2: Phong with the light reflection (R_L . E), 3: Blinn (N . H).
override SPECULAR: u32 = 1u;
override DIFFUSE: bool = true;
// The constant term K_amb * c_obj * (a + sum a_i).
override AMBIENT: bool = true;
override EMISSION: bool = true;
// Positions are read only when a point light or the specular term needs them.
override POSITIONS: bool = true;
// Compensated (Neumaier) light sums. Only guaranteed when the host marks every float
// operation NoContraction (src/shader.rs does): otherwise SPIR-V lets a driver
// simplify the compensation away.
override COMPENSATED: bool = false;
// Blocked light sums: plain partial sums of SUM_BLOCK lights added into the total.
// A block is a fixed run of the scene's light index (its lights [8k, 8k + 8), each
// light's index in Light.models.z), so neither a plan that leaves lights out nor a
// culled list changes the partial sums. SUM_BLOCK is LIGHT_GROUP: where the plan
// lists every light of the scene, each group of `main_grouped` is one block.
override BLOCKED: bool = false;
const SUM_BLOCK: u32 = 8u;
// With BLOCKED: the block sums are added into the total by Neumaier's method (plain
// within a block), so the error stays near 8u times the sum of the terms' magnitudes
// whatever the light count (src/tolerance.rs). Marked NoContraction by the host, as
// COMPENSATED is.
override COMPENSATED_BLOCKS: bool = false;
// Some light has attenuation, a spot cone or a range (reads the falloff fields).
override FALLOFF: bool = false;
// With FALLOFF, the models some light uses (src/plan/variant.rs falloff_bits): 1 OpenGL
// attenuation, 2 glTF attenuation, 4 OpenGL spot, 8 glTF spot. lavapipe runs both sides
// of a branch, so every pair would pay for each model; the others are never taken.
override FALLOFF_MODELS: u32 = 15u;
// Some light has a spot cone (the spot fields are read).
override HAS_SPOTS: bool = (FALLOFF_MODELS & 12u) != 0u;
// Some such light has an ambient part, which then varies per pixel.
override LIGHT_AMBIENT: bool = false;
// Per-pixel material layers read: 1 kd, 2 ks, 4 ka, 8 emission, 16 shininess.
override MATERIAL: u32 = 0u;
// Where K_amb comes from: 0 params.k_ambient, 1 the kd layer, 2 the ka layer.
override AMBIENT_SOURCE: u32 = 0u;
// Per-cluster light lists (src/cull) instead of every light at every pixel.
override CULLED: bool = false;
// The final combination overflow-safe (Term below); off when the host proved that
// none of its products and sums can overflow, and the plain ones are the same numbers.
override SAFE_COMBINE: bool = true;
// The culled lists' loops take 16 lights an iteration before 4, for lists beyond what
// 4 an iteration shade whole on lavapipe (src/shader.rs LightLoop::GroupedLongLists).
override LONG_LISTS: bool = false;
// With BLOCKED, in `main_grouped`: the chunk's blocks are its runs of SUM_BLOCK lights
// from its start (the plan lists every light of the scene in order, and the chunk
// starts at a multiple of SUM_BLOCK; src/shader.rs LightLoop::GroupedBlocks), so the
// loop flushes after each group instead of finding each block's end, which on
// lavapipe costs a second, masked pass of a block's loop.
override GROUPS_ARE_BLOCKS: bool = false;
// The scene's shininess n where the specular term takes s^n by repeated squaring (an
// integer in 1..=512, no shininess layer; src/plan/variant.rs integer_shininess), else
// 0; SHININESS_FLOOR is the cosine below which s^n is flushed to 0.
override INTEGER_SHININESS: u32 = 0u;
override SHININESS_FLOOR: f32 = 0.0;
// The chunk's lights where `main` writes its light loop out (src/shader.rs
// LightLoop::Unrolled: no culling, one light chunk, 1..=UNROLLED_UP_TO lights), else 0.
// lavapipe runs a loop's body once more, masked, as the loop leaves, and reads a
// uniform inside any loop or branch lane by lane: written out and read before the
// first branch, each light is read once for all lanes.
override UNROLLED_LIGHTS: u32 = 0u;
const UNROLLED_UP_TO: u32 = 15u;

// --- Shared: src/shader.rs splices this section into cull.wgsl too ---
// One pixel of a vec4 channel: xyz read as one vec3. lavapipe loads a storage buffer
// lane by lane and component by component, so reading the unused w would cost a
// quarter more; w is read only where it carries something (a culled normal's list).
struct Texel {
    v: vec3<f32>,
    w: f32,
}

// Layout pinned by `gpu::layout` tests: 8 x vec4 = 128 bytes, no padding surprises.
struct Light {
    // xyz: position relative to the anchor (w = 1) or unit vector towards the light
    // (w = 0).
    position: vec4<f32>,
    // Id (times the light colour when the scene tints the diffuse term).
    diffuse: vec4<f32>,
    // Is times the light colour.
    specular: vec4<f32>,
    // a_i of a light with falloff (the others' a_i are folded into params.ambient).
    ambient: vec4<f32>,
    // OpenGL: (constant, linear, quadratic, range); glTF: (1/range or 0, 0, 0, range).
    // range: no contribution beyond it (MAX_F32 when unlimited).
    attenuation: vec4<f32>,
    // xyz: unit vector the spot points along.
    spot_direction: vec4<f32>,
    // OpenGL: (cos cutoff, exponent, 0, 0); glTF: (scale, offset, 0, 0).
    spot: vec4<f32>,
    // x: attenuation model (0 none, 1 OpenGL, 2 glTF); y: spot model (same codes);
    // z: the light's index in the scene; w: the lights from this one to the end of its
    // block in the plan's list (BLOCKED).
    models: vec4<u32>,
}

struct Params {
    // a + the a_i of lights without falloff, divided by scale.z.
    ambient: vec4<f32>,
    // K_amb (kd or ka); the shader multiplies it by scale.z.
    k_ambient: vec4<f32>,
    // kd and ks; the shader multiplies them by scale.x and scale.y. The w lanes of
    // kd, ks and emission hold the eye relative to the anchor (`eye_position`):
    // these 128 bytes are Vulkan's guaranteed minimum, all in use.
    kd: vec4<f32>,
    ks: vec4<f32>,
    emission: vec4<f32>,
    // Powers of two the host divided the light weights by (diffuse, specular,
    // ambient); material layers are multiplied by them.
    scale: vec4<f32>,
    shininess: f32,
    // Pixels in this pass; the bindings start at the pass's first pixel.
    pixel_count: u32,
    // Lights in this chunk; the light binding starts at the chunk's first light.
    light_count: u32,
    // 1 for the first light chunk (writes the constant terms), 0 for later chunks
    // (adds to what earlier chunks wrote).
    first_chunk: u32,
    // For culling: the pass's first pixel, the image width, and for the GPU's 2D tile
    // lists tiles per row and the tile edge in pixels (tile_size 0: the host's depth
    // clusters, whose index each pixel carries; see `pixel_cluster`).
    pixel_base: u32,
    width: u32,
    tiles_x: u32,
    tile_size: u32,
}
// The record path's tile lists (src/gpu/gpu_cull.rs): per 16x16 tile,
// TILE_RANGE_ENTRIES entries of tile_ranges: its TILE_CLUSTERS depth clusters'
// ranges, then its 256 pixels' cluster numbers, 2 bits each, 16 to a word.
const TILE_CLUSTERS: u32 = 4u;
const TILE_RANGE_ENTRIES: u32 = 12u;
// The entry of tile_ranges holding the list of pixel (x, y) on the record path: its
// tile's cluster whose number the bounds pass wrote (src/gpu/gpu_cull.rs).
// In the shared section because the culling passes' inputs section, which defines
// `pixel_cluster`, calls it too.
fn tile_pixel_cluster(x: u32, y: u32) -> u32 {
    let tile = (y / params.tile_size) * params.tiles_x + x / params.tile_size;
    let k = (y % params.tile_size) * params.tile_size + x % params.tile_size;
    let words = tile_ranges[tile * TILE_RANGE_ENTRIES + TILE_CLUSTERS + k / 32u];
    let word = select(words.x, words.y, (k / 16u) % 2u == 1u);
    return tile * TILE_RANGE_ENTRIES + ((word >> (2u * (k % 16u))) & 3u);
}
// --- End of shared ---

// The lights of this chunk: a uniform buffer, because every invocation reads the same
// light at the same time (a constant cache on GPUs; lavapipe loads uniform buffers
// without the per-lane loop it runs for storage buffers). 512 lights = 64 KiB, the
// common maxUniformBufferRange; the host never binds or reads more than the device's
// range (src/gpu/passes.rs).
const UNIFORM_LIGHTS: u32 = 512u;
@group(0) @binding(0) var<uniform> chunk_lights: array<Light, UNIFORM_LIGHTS>;
// --- Inputs: the per-pixel channels and the functions that read and write a pixel ---
// src/shader.rs writes this section anew for a caller's images: this text is the
// buffer layout, and every layout keeps these functions' names and meanings.
// One vec4 per pixel: one load per channel and pixel. w is unused, but for the
// normals of a culled variant on the host path: there it is the entry of tile_ranges
// for the pixel's cluster.
@group(0) @binding(1) var<storage, read> normals: array<Texel>;
@group(0) @binding(2) var<storage, read> positions: array<Texel>;
@group(0) @binding(3) var<storage, read> albedo: array<Texel>;
@group(0) @binding(4) var<storage, read_write> radiance: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> kd_layer: array<Texel>;
@group(0) @binding(6) var<storage, read> ks_layer: array<Texel>;
@group(0) @binding(7) var<storage, read> ka_layer: array<Texel>;
@group(0) @binding(8) var<storage, read> emission_layer: array<Texel>;
@group(0) @binding(9) var<storage, read> shininess_layer: array<f32>;

fn load_normal(i: u32) -> vec3<f32> {
    return normals[i].v;
}

// P - anchor.
fn load_position(i: u32) -> vec3<f32> {
    return positions[i].v;
}

fn load_albedo(i: u32) -> vec3<f32> {
    return albedo[i].v;
}

fn load_kd(i: u32) -> vec3<f32> {
    return kd_layer[i].v;
}

fn load_ks(i: u32) -> vec3<f32> {
    return ks_layer[i].v;
}

fn load_ka(i: u32) -> vec3<f32> {
    return ka_layer[i].v;
}

fn load_emission(i: u32) -> vec3<f32> {
    return emission_layer[i].v;
}

fn load_shininess(i: u32) -> f32 {
    return shininess_layer[i];
}

// What earlier light chunks wrote.
fn load_radiance(i: u32) -> vec3<f32> {
    return radiance[i].xyz;
}

fn store3(i: u32, c: vec3<f32>) {
    radiance[i] = vec4<f32>(c, 0.0);
}

// Which entry of tile_ranges holds pixel i's light list (CULLED). On the host path
// (tile_size 0) its depth cluster's entry, which the host wrote in its normal's w; on the
// record path, whose lists the GPU built per depth cluster of a tile
// (src/gpu/gpu_cull.rs), the cluster its tile's bounds pass put it in.
fn pixel_cluster(i: u32) -> u32 {
    if (params.tile_size == 0u) {
        return u32(normals[i].w);
    }
    let pixel = params.pixel_base + i;
    return tile_pixel_cluster(pixel % params.width, pixel / params.width);
}
// --- End of inputs ---

// Light lists: (first index into tile_lights, count). On the host path 16 entries a
// tile, one per set of its depth clusters (src/gpu/tile_unions.rs); on the record path
// TILE_RANGE_ENTRIES a tile (src/gpu/gpu_cull.rs).
@group(0) @binding(10) var<storage, read> tile_ranges: array<vec2<u32>>;
// Indices into `all_lights`.
@group(0) @binding(11) var<storage, read> tile_lights: array<u32>;
// Every light, for tiled culling (its lists index all of them, beyond one chunk).
@group(0) @binding(12) var<storage, read> all_lights: array<Light>;

var<immediate> params: Params;

const MIN_NORMAL_F32: f32 = 1.17549435e-38;
const MAX_F32: f32 = 3.40282347e38;
// Attenuation treats shorter distances as this (scene::MIN_LIGHT_DISTANCE).
const MIN_LIGHT_DISTANCE: f32 = 1e-6;

fn load3_layer(layer: u32, i: u32) -> vec3<f32> {
    switch layer {
        case 1u: {
            return load_kd(i);
        }
        case 2u: {
            return load_ks(i);
        }
        case 4u: {
            return load_ka(i);
        }
        default: {
            return load_emission(i);
        }
    }
}

// Light l of the chunk, or (tiled culling) of all lights, with only the fields this
// variant reads (the others 0). Fields are loaded one by one: a whole-struct load
// reads all 128 bytes, and lavapipe then loads the falloff fields even when FALLOFF
// is off.
fn chunk_light(l: u32) -> Light {
    var light: Light;
    light.position = chunk_lights[l].position;
    if (DIFFUSE) {
        light.diffuse = chunk_lights[l].diffuse;
    }
    if (SPECULAR != 0u) {
        light.specular = chunk_lights[l].specular;
    }
    if (FALLOFF) {
        light.attenuation = chunk_lights[l].attenuation;
        if (HAS_SPOTS) {
            light.spot_direction = chunk_lights[l].spot_direction;
            light.spot = chunk_lights[l].spot;
        }
        if (FALLOFF_MODELS != 0u) {
            light.models = chunk_lights[l].models;
        }
        if (LIGHT_AMBIENT) {
            light.ambient = chunk_lights[l].ambient;
        }
    }
    return light;
}

fn listed_light(l: u32) -> Light {
    var light: Light;
    light.position = all_lights[l].position;
    if (DIFFUSE) {
        light.diffuse = all_lights[l].diffuse;
    }
    if (SPECULAR != 0u) {
        light.specular = all_lights[l].specular;
    }
    if (FALLOFF) {
        light.attenuation = all_lights[l].attenuation;
        if (HAS_SPOTS) {
            light.spot_direction = all_lights[l].spot_direction;
            light.spot = all_lights[l].spot;
        }
        if (LIGHT_AMBIENT) {
            light.ambient = all_lights[l].ambient;
        }
    }
    // The models, or for a block's scene index (BLOCKED) only z.
    if (FALLOFF && FALLOFF_MODELS != 0u) {
        light.models = all_lights[l].models;
    } else if (BLOCKED) {
        light.models.z = all_lights[l].models.z;
    }
    return light;
}

// Where the block that starts at light `s` of this chunk ends: the loops flush once
// per block, not at every light (lavapipe would run a per-light flush masked). The
// whole chunk when sums are not blocked; never before s + 1.
fn block_end(s: u32, count: u32) -> u32 {
    if (!BLOCKED) {
        return count;
    }
    return min(s + max(chunk_lights[s].models.w, 1u), count);
}

// Finite test on the bit pattern: drivers may assume no NaN in float compares.
fn all_finite(v: vec3<f32>) -> bool {
    let exponent = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return all(exponent != vec3<u32>(0x7f800000u));
}

// normalize() that neither underflows nor overflows: dot(v, v) leaves f32's range
// for |v| outside about [1e-19, 1e19], so every vector is first scaled by the power of
// two 2^-e of its largest component m in [2^e, 2^(e+1)), exactly, with bit operations.
// Vectors shorter than the smallest normal f32 (or not finite) are degenerate.
// Branch-free: lavapipe executes both sides of a branch, so a rarely taken slow path
// would cost every pixel-light (its division alone cost more than this scaling).
fn safe_normalize(v: vec3<f32>, fallback: vec3<f32>) -> vec3<f32> {
    let a = abs(v);
    let m = max(max(a.x, a.y), a.z);
    // The exponent field of m, capped at 2^126 so that 2^-e stays a normal f32.
    let biased = min(bitcast<u32>(m) & 0x7f800000u, 0x7e800000u);
    // 2^-e has the exponent field 254 - (e + 127): (254 << 23) = 0x7f000000.
    let s = v * bitcast<f32>(0x7f000000u - biased);
    let r = s * inverseSqrt(dot(s, s));
    return select(fallback, r, m >= MIN_NORMAL_F32 && m <= MAX_F32);
}

// s^f with 0^0 = 1 and s <= 0 giving 0 (s is already clamped at 0 by the caller).
// s is a cosine: exactly at most 1, so a rounded one above 1 is taken as 1 (a huge f
// would otherwise turn it into +Inf where the exact power is at most 1), and 1 to any
// exponent is exactly 1: pow's exp2(f * log2(1)) may be off there by f times log2's
// error (up to +Inf for f near MAX_F32 on a conforming device).
fn specular_power(s: f32, f: f32) -> f32 {
    if (f == 0.0) {
        return 1.0;
    }
    if (s <= 0.0) {
        return 0.0;
    }
    if (s >= 1.0) {
        return 1.0;
    }
    return pow(s, f);
}

// s^f of the specular term: by repeated squaring for an integer shininess, as the fast
// CPU backend does (src/cpu/fast/math.rs integer_power_v, whose proof holds on any
// device that rounds products correctly, as Vulkan's rules say: within γ(n − 1) of
// s^n, inside what the bound allows pow; every square it uses stays a normal f32 above
// SHININESS_FLOOR, below which s^n is flushed to 0); else `specular_power`.
fn shininess_power(s: f32, f: f32) -> f32 {
    if (INTEGER_SHININESS == 0u) {
        return specular_power(s, f);
    }
    let x = min(s, 1.0);
    let kept = x >= SHININESS_FLOOR;
    var square = select(1.0, x, kept);
    var power = 1.0;
    // s^(2^bit) for every bit of n, multiplied in where the bit is set.
    for (var bit = 0u; bit < 10u; bit++) {
        if (((INTEGER_SHININESS >> bit) & 1u) != 0u) {
            power = power * square;
        }
        if ((INTEGER_SHININESS >> (bit + 1u)) != 0u) {
            square = square * square;
        }
    }
    return select(0.0, power, kept);
}

// |v| without overflow or underflow (as in safe_normalize).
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

// att * spot * [d <= range] for one light (1 for lights without falloff).
fn falloff(light: Light, to_light: vec3<f32>, ldir: vec3<f32>) -> f32 {
    let models = light.models;
    let a = light.attenuation;
    if (models.x == 0u && models.y == 0u && a.w >= MAX_F32) {
        return 1.0;
    }
    let d = max(safe_length(to_light), MIN_LIGHT_DISTANCE);
    if (d > a.w) {
        return 0.0;
    }
    var att = 1.0;
    if ((FALLOFF_MODELS & 1u) != 0u && models.x == 1u) {
        // A denominator below the smallest normal f32 is taken as that (as in the
        // reference): the weight stays finite, so a spot's 0 cannot meet an Inf, and
        // the division stays within the divisor range Vulkan's precision covers.
        att = 1.0 / max(a.x + a.y * d + a.z * (d * d), MIN_NORMAL_F32);
    } else if ((FALLOFF_MODELS & 2u) != 0u && models.x == 2u) {
        let q = d * a.x;
        let q2 = q * q;
        att = clamp(1.0 - q2 * q2, 0.0, 1.0) / (d * d);
    }
    var spot = 1.0;
    if (HAS_SPOTS) {
        let cd = dot(light.spot_direction.xyz, -ldir);
        if ((FALLOFF_MODELS & 4u) != 0u && models.y == 1u) {
            if (cd < light.spot.x) {
                spot = 0.0;
            } else {
                spot = specular_power(max(cd, 0.0), light.spot.y);
            }
        } else if ((FALLOFF_MODELS & 8u) != 0u && models.y == 2u) {
            let t = clamp(cd * light.spot.x + light.spot.y, 0.0, 1.0);
            spot = t * t;
        }
    }
    return att * spot;
}

// One term's running light sum over the lights, by the variant's scheme.
struct LightSum {
    sum: vec3<f32>,
    // Neumaier's compensation: the rounding errors of the additions (COMPENSATED).
    comp: vec3<f32>,
    // The current block's partial sum (BLOCKED).
    block: vec3<f32>,
}

// Adds one light's term x. (By value: naga cannot pass a pointer to a struct member
// as a function argument.)
fn accumulate(acc: LightSum, x: vec3<f32>) -> LightSum {
    var out = acc;
    if (COMPENSATED) {
        // Neumaier's compensated sum: `sum + comp` carries the running total.
        let s = acc.sum;
        let t = s + x;
        let s_bigger = abs(s) >= abs(x);
        let big = select(x, s, s_bigger);
        let small = select(s, x, s_bigger);
        out.comp = acc.comp + ((big - t) + small);
        out.sum = t;
    } else if (BLOCKED) {
        out.block = acc.block + x;
    } else {
        out.sum = acc.sum + x;
    }
    return out;
}

// Adds the block's partial sum into the total (BLOCKED).
fn flush_block(acc: LightSum) -> LightSum {
    if (COMPENSATED_BLOCKS) {
        // Neumaier's step with the block sum as the term. A zero block changes
        // nothing, not even after the sum has overflowed (where the correction would
        // be Inf - Inf): culled lists skip such blocks.
        let s = acc.sum;
        let b = acc.block;
        let t = s + b;
        let s_bigger = abs(s) >= abs(b);
        let big = select(b, s, s_bigger);
        let small = select(s, b, s_bigger);
        let e = select((big - t) + small, vec3<f32>(0.0), b == vec3<f32>(0.0));
        return LightSum(t, acc.comp + e, vec3<f32>(0.0));
    }
    return LightSum(acc.sum + acc.block, acc.comp, vec3<f32>(0.0));
}

// The finished sum: the last block and the compensation added in.
fn total(acc: LightSum) -> vec3<f32> {
    if (COMPENSATED_BLOCKS) {
        // The open block by the same step as the others, wherever the list ended.
        let flushed = flush_block(acc);
        return flushed.sum + flushed.comp;
    }
    return (acc.sum + acc.block) + acc.comp;
}

// Whether this dispatch shades the first light chunk (which writes the constant
// terms): always where the loop is written out, for one chunk.
fn first_chunk(pc: Params) -> bool {
    return UNROLLED_LIGHTS != 0u || pc.first_chunk != 0u;
}

// What the light loop needs of one pixel.
struct Pixel {
    n: vec3<f32>,
    p: vec3<f32>,
    e: vec3<f32>,
    // Phong's eye reflection is the same for every light: hoisted.
    r_eye: vec3<f32>,
    f: f32,
}

// The running light sums of one pixel.
struct Sums {
    ambient: vec3<f32>,
    diffuse: LightSum,
    specular: LightSum,
    // The block of the scene's light index the partial sums hold (BLOCKED).
    open_block: u32,
}

// Whether a (classified) normal marks a surface: background pixels have zero normals.
fn is_surface(raw_normal: vec3<f32>) -> bool {
    let nmax = max(max(abs(raw_normal.x), abs(raw_normal.y)), abs(raw_normal.z));
    return all_finite(raw_normal) && nmax >= MIN_NORMAL_F32;
}

// The eye relative to the anchor (see Params).
fn eye_position(pc: Params) -> vec3<f32> {
    return vec3<f32>(pc.kd.w, pc.ks.w, pc.emission.w);
}

fn load_pixel(i: u32, raw_normal: vec3<f32>, pc: Params) -> Pixel {
    var px: Pixel;
    px.n = safe_normalize(raw_normal, vec3<f32>(0.0, 0.0, 1.0));
    px.p = vec3<f32>(0.0);
    if (POSITIONS) {
        px.p = load_position(i);
    }
    px.e = safe_normalize(eye_position(pc) - px.p, px.n);
    px.r_eye = 2.0 * dot(px.e, px.n) * px.n - px.e;
    px.f = pc.shininess;
    if ((MATERIAL & 16u) != 0u) {
        px.f = load_shininess(i);
    }
    return px;
}

fn start_sums(pc: Params) -> Sums {
    var sums: Sums;
    // Later light chunks add only their lights' ambient parts.
    sums.ambient = select(vec3<f32>(0.0), pc.ambient.xyz, first_chunk(pc));
    let zero = vec3<f32>(0.0);
    sums.diffuse = LightSum(zero, zero, zero);
    sums.specular = LightSum(zero, zero, zero);
    sums.open_block = 0u;
    return sums;
}

// One light's terms at one pixel, added to `sums` (the light's fields as
// `chunk_light` or `listed_light` give them).
fn add_light(px: Pixel, light: Light, sums: ptr<function, Sums>) {
    // Point lights: position - P; directional lights: the stored direction.
    let to_light = light.position.xyz - px.p * light.position.w;
    let ldir = safe_normalize(to_light, px.n);
    var w = 1.0;
    if (FALLOFF) {
        w = falloff(light, to_light, ldir);
        if (LIGHT_AMBIENT) {
            (*sums).ambient += w * light.ambient.xyz;
        }
    }
    let n_dot_l = dot(px.n, ldir);
    if (n_dot_l > 0.0) {
        if (DIFFUSE) {
            (*sums).diffuse = accumulate((*sums).diffuse, (w * n_dot_l) * light.diffuse.xyz);
        }
        if (SPECULAR != 0u) {
            var s = 0.0;
            if (SPECULAR == 1u) {
                s = dot(px.r_eye, ldir);
            } else if (SPECULAR == 2u) {
                let r_light = 2.0 * n_dot_l * px.n - ldir;
                s = dot(r_light, px.e);
            } else {
                let h = safe_normalize(px.e + ldir, px.n);
                s = dot(px.n, h);
            }
            let t = (w * shininess_power(max(s, 0.0), px.f)) * light.specular.xyz;
            (*sums).specular = accumulate((*sums).specular, t);
        }
    }
}

// Before the light whose index in the scene is `scene_index` (BLOCKED): ends the open
// block when that index lies in a later one. A light left out by the plan or by a
// culled list adds an exact zero to a sum that is never -0, and a skipped block's
// partial sum is +0, so the partial sums and the total are those of the whole scene's
// list, bit for bit.
fn enter_block(scene_index: u32, sums: ptr<function, Sums>) {
    let block = scene_index / SUM_BLOCK;
    if (BLOCKED && block != (*sums).open_block) {
        (*sums).diffuse = flush_block((*sums).diffuse);
        (*sums).specular = flush_block((*sums).specular);
        (*sums).open_block = block;
    }
}

// --- The final combination, safe from overflow (the overflow semantics of
// src/tolerance.rs; src/cpu/combine.rs is the same on the CPU) ---
// A factor or term is m * 2^e: m an f32 below 4 in magnitude (or 0), e an integer.
// Products multiply the m's and add the e's, sums scale every m to the largest e, and
// only the result is scaled back, by exact powers of two: so no product or partial
// sum overflows unless the result does (then it is +-Inf), and a zero factor makes
// its term exactly 0 whatever the others are (no Inf * 0 = NaN). In f32's normal
// range this is the same arithmetic, rounding for rounding, as the plain products
// and sums, since scaling by powers of two is exact there.
struct Term {
    m: vec3<f32>,
    e: vec3<i32>,
}

// 2^k, exactly, for k in [-126, 126].
fn pow2(k: vec3<i32>) -> vec3<f32> {
    return bitcast<vec3<f32>>(vec3<u32>(k + vec3<i32>(127)) << vec3<u32>(23u));
}

// x = m * 2^e with e in [-126, 126] (so 2^-e is a normal f32), |m| < 4.
fn split(x: vec3<f32>) -> Term {
    let field = (bitcast<vec3<u32>>(x) >> vec3<u32>(23u)) & vec3<u32>(0xffu);
    let e = clamp(vec3<i32>(field), vec3<i32>(1), vec3<i32>(253)) - vec3<i32>(127);
    return Term(x * pow2(-e), e);
}

// a * b, exactly 0 when either is 0.
fn times(a: Term, b: Term) -> Term {
    let zero = (a.m == vec3<f32>(0.0)) | (b.m == vec3<f32>(0.0));
    return Term(select(a.m * b.m, vec3<f32>(0.0), zero), a.e + b.e);
}

// t's exponent, or far below any other when t is 0.
fn top_exponent(t: Term) -> vec3<i32> {
    return select(t.e, vec3<i32>(-100000), t.m == vec3<f32>(0.0));
}

// t in units of 2^top (top >= t.e for every term that is not 0); terms more than 126
// binades below the top are dropped, as an f32 sum would absorb them.
fn in_units(t: Term, top: vec3<i32>) -> vec3<f32> {
    let d = t.e - top;
    let scaled = t.m * pow2(clamp(d, vec3<i32>(-126), vec3<i32>(126)));
    return select(scaled, vec3<f32>(0.0), d < vec3<i32>(-126));
}

// ((a + b) + c) + d, each a term, as an f32 (+-Inf when it overflows).
fn sum4(a: Term, b: Term, c: Term, d: Term) -> vec3<f32> {
    let top = max(max(top_exponent(a), top_exponent(b)), max(top_exponent(c), top_exponent(d)));
    var r = ((in_units(a, top) + in_units(b, top)) + in_units(c, top)) + in_units(d, top);
    // Back by 2^top in steps that stay exact powers of two (|top| <= 4 * 126 + 2).
    var rest = top;
    for (var k = 0u; k < 5u; k++) {
        let step = clamp(rest, vec3<i32>(-126), vec3<i32>(126));
        r = r * pow2(step);
        rest = rest - step;
    }
    return r;
}

// Writes pixel i's radiance.
fn store_finished(i: u32, sums: Sums, pc: Params) {
    store3(i, finish(i, sums, pc));
}

// Pixel i's radiance: the sums combined with the material terms (and, after the first
// light chunk, with what earlier chunks wrote).
fn finish(i: u32, sums: Sums, pc: Params) -> vec3<f32> {
    let first = first_chunk(pc);
    let none = Term(vec3<f32>(0.0), vec3<i32>(0));
    let scale = split(pc.scale.xyz);

    var c_obj = vec3<f32>(1.0);
    if (DIFFUSE || AMBIENT) {
        c_obj = load_albedo(i);
    }
    var kd = pc.kd.xyz;
    if ((MATERIAL & 1u) != 0u) {
        kd = load3_layer(1u, i);
    }
    var ks = pc.ks.xyz;
    if ((MATERIAL & 2u) != 0u) {
        ks = load3_layer(2u, i);
    }
    var k_ambient = pc.k_ambient.xyz;
    if (AMBIENT_SOURCE != 0u) {
        k_ambient = load3_layer(select(4u, 1u, AMBIENT_SOURCE == 1u), i);
    }
    var emission = pc.emission.xyz;
    if ((MATERIAL & 8u) != 0u) {
        emission = load3_layer(8u, i);
    }
    if (!SAFE_COMBINE) {
        // The same products and sums, in the same order, without the exponents.
        var c = vec3<f32>(0.0);
        if (first) {
            if (EMISSION) {
                c += emission;
            }
        } else {
            c = load_radiance(i);
        }
        if (AMBIENT && (first || LIGHT_AMBIENT)) {
            c += ((k_ambient * pc.scale.z) * c_obj) * sums.ambient;
        }
        if (DIFFUSE) {
            c += ((kd * pc.scale.x) * c_obj) * total(sums.diffuse);
        }
        if (SPECULAR != 0u) {
            c += (ks * pc.scale.y) * total(sums.specular);
        }
        return c;
    }
    // What is there already: the emission with the first chunk, earlier chunks' sum
    // with later ones.
    var before = none;
    if (first) {
        if (EMISSION) {
            before = split(emission);
        }
    } else {
        before = split(load_radiance(i));
    }
    // A light's ambient part varies per pixel only with falloff; otherwise the whole
    // ambient term is added once, with the first chunk.
    var ambient = none;
    if (AMBIENT && (first || LIGHT_AMBIENT)) {
        let k = times(split(k_ambient), Term(scale.m.zzz, scale.e.zzz));
        ambient = times(times(k, split(c_obj)), split(sums.ambient));
    }
    var diffuse = none;
    if (DIFFUSE) {
        let k = times(split(kd), Term(scale.m.xxx, scale.e.xxx));
        diffuse = times(times(k, split(c_obj)), split(total(sums.diffuse)));
    }
    var specular = none;
    if (SPECULAR != 0u) {
        let k = times(split(ks), Term(scale.m.yyy, scale.e.yyy));
        specular = times(k, split(total(sums.specular)));
    }
    return sum4(before, ambient, diffuse, specular);
}

// Lights of a culled list per loop iteration, and with LONG_LISTS (src/shader.rs
// SHORT_LISTS_UP_TO, LONG_LISTS_UP_TO): lavapipe ends an invocation's loops after
// 65535 iterations in all, so these many times that are the longest lists it shades
// whole.
const LIST_UNROLL: u32 = 4u;
const LONG_LIST_UNROLL: u32 = 16u;

// Marks an invocation without a cluster (past the end or background) in
// `main_list_grouped`.
const NO_CLUSTER: u32 = 0xffffffffu;

// Adds light l of all lights, entering its block first (BLOCKED).
fn add_listed_light(px: Pixel, light: Light, sums: ptr<function, Sums>) {
    if (BLOCKED) {
        enter_block(light.models.z, sums);
    }
    add_light(px, light, sums);
}

// The k-th light of a culled list that starts at tile_lights[first].
fn list_light(first: u32, k: u32) -> Light {
    return listed_light(tile_lights[first + k]);
}

// Every light of this invocation's cluster list, read by this invocation alone.
fn add_cluster_lights(px: Pixel, cluster: u32, sums: ptr<function, Sums>) {
    let range = tile_ranges[cluster];
    let first = range.x;
    let count = range.y;
    // LIST_UNROLL lights per iteration, LONG_LIST_UNROLL first with LONG_LISTS (see
    // there).
    var k = 0u;
    if (LONG_LISTS) {
        for (; k + LONG_LIST_UNROLL <= count; k += LONG_LIST_UNROLL) {
            add_listed_run(px, first, k, sums);
            add_listed_run(px, first, k + LIST_UNROLL, sums);
            add_listed_run(px, first, k + 2u * LIST_UNROLL, sums);
            add_listed_run(px, first, k + 3u * LIST_UNROLL, sums);
        }
    }
    for (; k + LIST_UNROLL <= count; k += LIST_UNROLL) {
        add_listed_run(px, first, k, sums);
    }
    for (; k < count; k++) {
        add_listed_light(px, list_light(first, k), sums);
    }
}

// LIST_UNROLL lights of a list from its k-th, read by this invocation alone.
fn add_listed_run(px: Pixel, first: u32, k: u32, sums: ptr<function, Sums>) {
    add_listed_light(px, list_light(first, k), sums);
    add_listed_light(px, list_light(first, k + 1u), sums);
    add_listed_light(px, list_light(first, k + 2u), sums);
    add_listed_light(px, list_light(first, k + 3u), sums);
}

// One light at a time, each read by every invocation.
// Every uniform is read first, before any branch: lavapipe reads a uniform once for
// all lanes only outside branches and loops (and an early return would put the rest
// of the function inside one). Out-of-range invocations read pixel 0 and store
// nothing; the one store is the last thing.
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let pc = params;
    let held = unrolled_lights();
    let i = gid.x;
    let in_range = i < pc.pixel_count;
    let at = select(0u, i, in_range);
    let raw_normal = load_normal(at);
    let surface = in_range && is_surface(raw_normal);
    // Background pixels shade to 0, written with the first light chunk.
    var c = vec3<f32>(0.0);
    if (surface) {
        let px = load_pixel(at, raw_normal, pc);
        var sums = start_sums(pc);
        if (CULLED) {
            add_cluster_lights(px, pixel_cluster(at), &sums);
        } else if (UNROLLED_LIGHTS != 0u) {
            add_unrolled_lights(px, held, &sums);
        } else {
            let light_count = pc.light_count;
            // Block by block (the whole chunk when sums are not blocked).
            var s = 0u;
            while (s < light_count) {
                if (BLOCKED) {
                    enter_block(chunk_lights[s].models.z, &sums);
                }
                let end = block_end(s, light_count);
                for (var k = s; k < end; k++) {
                    add_light(px, chunk_light(k), &sums);
                }
                s = end;
            }
        }
        c = finish(at, sums, pc);
    }
    if (in_range && (surface || first_chunk(pc))) {
        store3(i, c);
    }
}

// Light k of the chunk where the loop is written out, with its scene index for
// blocked sums.
fn unrolled_light(k: u32) -> Light {
    var light = chunk_light(k);
    if (BLOCKED) {
        light.models.z = chunk_lights[k].models.z;
    }
    return light;
}

// The chunk's lights where the loop is written out, read before any branch. Each line
// is decided by UNROLLED_LIGHTS alone, so the pruned module keeps only the chunk's.
fn unrolled_lights() -> array<Light, UNROLLED_UP_TO> {
    var held: array<Light, UNROLLED_UP_TO>;
    if (UNROLLED_LIGHTS > 0u) {
        held[0] = unrolled_light(0u);
    }
    if (UNROLLED_LIGHTS > 1u) {
        held[1] = unrolled_light(1u);
    }
    if (UNROLLED_LIGHTS > 2u) {
        held[2] = unrolled_light(2u);
    }
    if (UNROLLED_LIGHTS > 3u) {
        held[3] = unrolled_light(3u);
    }
    if (UNROLLED_LIGHTS > 4u) {
        held[4] = unrolled_light(4u);
    }
    if (UNROLLED_LIGHTS > 5u) {
        held[5] = unrolled_light(5u);
    }
    if (UNROLLED_LIGHTS > 6u) {
        held[6] = unrolled_light(6u);
    }
    if (UNROLLED_LIGHTS > 7u) {
        held[7] = unrolled_light(7u);
    }
    if (UNROLLED_LIGHTS > 8u) {
        held[8] = unrolled_light(8u);
    }
    if (UNROLLED_LIGHTS > 9u) {
        held[9] = unrolled_light(9u);
    }
    if (UNROLLED_LIGHTS > 10u) {
        held[10] = unrolled_light(10u);
    }
    if (UNROLLED_LIGHTS > 11u) {
        held[11] = unrolled_light(11u);
    }
    if (UNROLLED_LIGHTS > 12u) {
        held[12] = unrolled_light(12u);
    }
    if (UNROLLED_LIGHTS > 13u) {
        held[13] = unrolled_light(13u);
    }
    if (UNROLLED_LIGHTS > 14u) {
        held[14] = unrolled_light(14u);
    }
    return held;
}

// The held lights in the chunk's order, as `main`'s loop adds them: each entering its
// block first (BLOCKED), which flushes exactly where the loop's blocks end.
fn add_unrolled_lights(px: Pixel, held: array<Light, UNROLLED_UP_TO>, sums: ptr<function, Sums>) {
    if (UNROLLED_LIGHTS > 0u) {
        add_unrolled_light(px, held[0], sums);
    }
    if (UNROLLED_LIGHTS > 1u) {
        add_unrolled_light(px, held[1], sums);
    }
    if (UNROLLED_LIGHTS > 2u) {
        add_unrolled_light(px, held[2], sums);
    }
    if (UNROLLED_LIGHTS > 3u) {
        add_unrolled_light(px, held[3], sums);
    }
    if (UNROLLED_LIGHTS > 4u) {
        add_unrolled_light(px, held[4], sums);
    }
    if (UNROLLED_LIGHTS > 5u) {
        add_unrolled_light(px, held[5], sums);
    }
    if (UNROLLED_LIGHTS > 6u) {
        add_unrolled_light(px, held[6], sums);
    }
    if (UNROLLED_LIGHTS > 7u) {
        add_unrolled_light(px, held[7], sums);
    }
    if (UNROLLED_LIGHTS > 8u) {
        add_unrolled_light(px, held[8], sums);
    }
    if (UNROLLED_LIGHTS > 9u) {
        add_unrolled_light(px, held[9], sums);
    }
    if (UNROLLED_LIGHTS > 10u) {
        add_unrolled_light(px, held[10], sums);
    }
    if (UNROLLED_LIGHTS > 11u) {
        add_unrolled_light(px, held[11], sums);
    }
    if (UNROLLED_LIGHTS > 12u) {
        add_unrolled_light(px, held[12], sums);
    }
    if (UNROLLED_LIGHTS > 13u) {
        add_unrolled_light(px, held[13], sums);
    }
    if (UNROLLED_LIGHTS > 14u) {
        add_unrolled_light(px, held[14], sums);
    }
}

fn add_unrolled_light(px: Pixel, light: Light, sums: ptr<function, Sums>) {
    if (BLOCKED) {
        enter_block(light.models.z, sums);
    }
    add_light(px, light, sums);
}

// Lights in groups of LIGHT_GROUP (for variants without culling, on devices whose
// subgroups hold at least LIGHT_GROUP invocations): invocation j of a
// subgroup reads light g + j % LIGHT_GROUP, and subgroupShuffle hands each light to
// every invocation. On lavapipe a uniform-buffer read at an index it cannot prove
// uniform is a per-lane gather of every component; this way one gather serves
// LIGHT_GROUP lights. The lights are added in the same order as by `main`, with the
// same arithmetic. Every invocation of a subgroup with a surface pixel runs the loop
// (a shuffle needs its source active): pixels past the end and background pixels are
// discarded only after it.
const LIGHT_GROUP: u32 = 8u;

// Whether no invocation of this subgroup has a surface pixel: then each stores its
// zero (with the first chunk), and the grouped entry point returns, all together.
fn subgroup_has_no_surface(i: u32, in_range: bool, surface: bool) -> bool {
    if (subgroupAll(!surface)) {
        if (in_range && params.first_chunk != 0u) {
            store3(i, vec3<f32>(0.0));
        }
        return true;
    }
    return false;
}

// The end of a grouped entry point, after its loop: only now are pixels past the end
// and background pixels discarded (a shuffle needs its source active).
fn finish_grouped(i: u32, in_range: bool, surface: bool, sums: Sums, pc: Params) {
    if (!in_range) {
        return;
    }
    if (!surface) {
        if (params.first_chunk != 0u) {
            store3(i, vec3<f32>(0.0));
        }
        return;
    }
    store_finished(i, sums, pc);
}

@compute @workgroup_size(64)
fn main_grouped(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    // The uniforms before any branch (see `main`).
    let pc = params;
    let i = gid.x;
    let in_range = i < pc.pixel_count;
    let at = select(0u, i, in_range);
    let raw_normal = load_normal(at);
    let surface = in_range && is_surface(raw_normal);
    // A subgroup without a surface pixel leaves at once, all together.
    if (subgroup_has_no_surface(i, in_range, surface)) {
        return;
    }
    let px = load_pixel(at, raw_normal, pc);
    var sums = start_sums(pc);
    let count = pc.light_count;
    if (BLOCKED && GROUPS_ARE_BLOCKS) {
        // Each group is one block, flushed as it ends: the same partial sums, in the same
        // order, as the block-by-block loop below (an unfinished last block is flushed by
        // `total`).
        let grouped = count - count % LIGHT_GROUP;
        for (var g = 0u; g < grouped; g += LIGHT_GROUP) {
            add_chunk_group(px, g, lane, &sums);
            sums.diffuse = flush_block(sums.diffuse);
            sums.specular = flush_block(sums.specular);
        }
        for (var k = grouped; k < count; k++) {
            add_light(px, chunk_light(k), &sums);
        }
    } else {
        // Block by block (the whole chunk when sums are not blocked): in each, whole
        // groups, then the rest one at a time (lavapipe would run every member of a
        // partial group, masked). A block starts a group, so the grouped loop never
        // flushes inside one.
        var s = 0u;
        while (s < count) {
            if (BLOCKED) {
                enter_block(chunk_lights[s].models.z, &sums);
            }
            let end = block_end(s, count);
            let grouped = end - (end - s) % LIGHT_GROUP;
            for (var g = s; g < grouped; g += LIGHT_GROUP) {
                add_chunk_group(px, g, lane, &sums);
            }
            for (var k = grouped; k < end; k++) {
                add_light(px, chunk_light(k), &sums);
            }
            s = end;
        }
    }
    finish_grouped(i, in_range, surface, sums, pc);
}

// The LIGHT_GROUP lights of the chunk from light g: invocation j reads light
// g + j % LIGHT_GROUP, and each is shuffled to every invocation.
fn add_chunk_group(px: Pixel, g: u32, lane: u32, sums: ptr<function, Sums>) {
    let held = chunk_light(g + lane % LIGHT_GROUP);
    for (var j = 0u; j < LIGHT_GROUP; j++) {
        add_light(px, shuffled_light(held, j), sums);
    }
}

// Light j of the group whose lights the subgroup's invocations hold (invocation j
// holds light j, and each invocation j + LIGHT_GROUP * m the same): only the fields
// the variant reads are shuffled.
fn shuffled_light(held: Light, j: u32) -> Light {
    var light: Light;
    light.position = subgroupShuffle(held.position, j);
    if (DIFFUSE) {
        light.diffuse = subgroupShuffle(held.diffuse, j);
    }
    if (SPECULAR != 0u) {
        light.specular = subgroupShuffle(held.specular, j);
    }
    if (FALLOFF) {
        light.attenuation = subgroupShuffle(held.attenuation, j);
        if (HAS_SPOTS) {
            light.spot_direction = subgroupShuffle(held.spot_direction, j);
            light.spot = subgroupShuffle(held.spot, j);
        }
        if (LIGHT_AMBIENT) {
            light.ambient = subgroupShuffle(held.ambient, j);
        }
    }
    if (FALLOFF && FALLOFF_MODELS != 0u) {
        light.models = subgroupShuffle(held.models, j);
    } else if (BLOCKED) {
        light.models.z = subgroupShuffle(held.models.z, j);
    }
    return light;
}

// Culled lists (CULLED) read in groups of LIGHT_GROUP where a whole subgroup shades
// one list: on lavapipe every storage-buffer read is a per-lane loop, and this way
// one read of each field serves LIGHT_GROUP lights (as in `main_grouped`). Where the
// subgroup's surface pixels lie in different clusters of one tile of the host's lists,
// that list is the union of theirs (`subgroup_list_entry`); elsewhere each invocation
// reads its own list, as `main` does. Either way every pixel adds its list's lights in
// the list's order with the same arithmetic as `main`, and a union's other lights add
// exact zeros (culling left them out of the pixel's list), so the images are the same
// bit for bit.
// Each group is unrolled, so that a list of n lights takes n / LIGHT_GROUP + 7 loop
// iterations, and with LONG_LISTS each pair of groups, n / LONG_LIST_UNROLL + 8
// (lavapipe's limit of 65535 per invocation; see LIST_UNROLL).
@compute @workgroup_size(64)
fn main_list_grouped(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
    @builtin(subgroup_size) size: u32,
) {
    // The uniforms before any branch (see `main`).
    let pc = params;
    let i = gid.x;
    let in_range = i < pc.pixel_count;
    let at = select(0u, i, in_range);
    let raw_normal = load_normal(at);
    let surface = in_range && is_surface(raw_normal);
    if (subgroup_has_no_surface(i, in_range, surface)) {
        return;
    }
    let px = load_pixel(at, raw_normal, pc);
    var sums = start_sums(pc);
    var cluster = NO_CLUSTER;
    if (surface) {
        cluster = pixel_cluster(at);
    }
    let entry = subgroup_list_entry(at, in_range, cluster, size);
    if (entry != NO_CLUSTER) {
        add_grouped_list(px, tile_ranges[entry], lane, &sums);
    } else if (surface) {
        add_cluster_lights(px, cluster, &sums);
    }
    finish_grouped(i, in_range, surface, sums, pc);
}

// Entries of tile_ranges per tile of the host's lists (src/gpu/tile_unions.rs), one
// per set of its TILE_CLUSTERS clusters (bit k: cluster k): a one-cluster set's is
// that cluster's list, a larger set's the union of its clusters' lists.
const HOST_TILE_ENTRIES: u32 = 16u;

// The entry of tile_ranges with the list the whole subgroup shades, or NO_CLUSTER
// where each invocation reads its own (`cluster`, NO_CLUSTER for an invocation
// without a surface pixel): invocation 0's cluster if every surface pixel lies in it;
// else, on the host's lists, the entry of the set of clusters the surface pixels lie
// in, when every invocation in range lies in one tile (a pixel that is not a surface
// carries its tile's first cluster) and the host built that set's union (else its
// count is NO_CLUSTER). Every invocation calls it, in uniform control flow.
fn subgroup_list_entry(at: u32, in_range: bool, cluster: u32, size: u32) -> u32 {
    let shared_cluster = subgroupShuffle(cluster, 0u);
    if (shared_cluster != NO_CLUSTER
        && subgroupAll(cluster == shared_cluster || cluster == NO_CLUSTER)) {
        return shared_cluster;
    }
    if (params.tile_size != 0u) {
        return NO_CLUSTER;
    }
    let tile = select(NO_CLUSTER, pixel_cluster(at) / HOST_TILE_ENTRIES, in_range);
    // Invocation 0 is in range whenever any invocation is.
    let shared_tile = subgroupShuffle(tile, 0u);
    if (!subgroupAll(tile == shared_tile || tile == NO_CLUSTER)) {
        return NO_CLUSTER;
    }
    var clusters = select(cluster % HOST_TILE_ENTRIES, 0u, cluster == NO_CLUSTER);
    for (var step = 1u; step < size; step <<= 1u) {
        clusters |= subgroupShuffleXor(clusters, step);
    }
    let entry = shared_tile * HOST_TILE_ENTRIES + clusters;
    if (tile_ranges[entry].y == NO_CLUSTER) {
        return NO_CLUSTER;
    }
    return entry;
}

// Every light of the list `range` (first entry of tile_lights, count), which the whole
// subgroup shades, in groups of LIGHT_GROUP; with LONG_LISTS two groups an iteration
// first.
fn add_grouped_list(px: Pixel, range: vec2<u32>, lane: u32, sums: ptr<function, Sums>) {
    let first = range.x;
    let count = range.y;
    var k = 0u;
    if (LONG_LISTS) {
        let paired = count - count % LONG_LIST_UNROLL;
        for (; k < paired; k += LONG_LIST_UNROLL) {
            add_listed_group(px, first, k, lane, sums);
            add_listed_group(px, first, k + LIGHT_GROUP, lane, sums);
        }
    }
    let grouped = count - count % LIGHT_GROUP;
    for (; k < grouped; k += LIGHT_GROUP) {
        add_listed_group(px, first, k, lane, sums);
    }
    for (; k < count; k++) {
        add_listed_light(px, list_light(first, k), sums);
    }
}

// Lights k to k + LIGHT_GROUP - 1 of a list that the whole subgroup shades: invocation
// j reads light k + j % LIGHT_GROUP, and each is shuffled to every invocation.
fn add_listed_group(px: Pixel, first: u32, k: u32, lane: u32, sums: ptr<function, Sums>) {
    let held = list_light(first, k + lane % LIGHT_GROUP);
    add_listed_light(px, shuffled_light(held, 0u), sums);
    add_listed_light(px, shuffled_light(held, 1u), sums);
    add_listed_light(px, shuffled_light(held, 2u), sums);
    add_listed_light(px, shuffled_light(held, 3u), sums);
    add_listed_light(px, shuffled_light(held, 4u), sums);
    add_listed_light(px, shuffled_light(held, 5u), sums);
    add_listed_light(px, shuffled_light(held, 6u), sums);
    add_listed_light(px, shuffled_light(held, 7u), sums);
}
