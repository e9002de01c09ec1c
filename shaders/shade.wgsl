// The classic illumination model, evaluated once per G-buffer pixel.
//
// This file is the only GPU definition of the model. `src/shader.rs` compiles it
// with naga and fixes the `override` constants below per scene (see `src/plan.rs`),
// so a term the scene does not need is a constant-false branch that the driver's
// compiler removes.
//
// Conventions shared with the f64 reference (`src/cpu/reference.rs`):
// - Positions and light positions are relative to the eye (the host subtracts the
//   eye in f64 before upload), so the eye is the origin and E = normalize(-P).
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
// Compensated (Neumaier) light sums. Only sound when the host marks every float
// operation NoContraction (src/shader.rs does): otherwise drivers may simplify the
// compensation away, which lavapipe does.
override COMPENSATED: bool = false;

// Layout pinned by `gpu::layout` tests: 3 x vec4 = 48 bytes, no padding surprises.
struct Light {
    // xyz: eye-relative position (w = 1) or unit vector towards the light (w = 0).
    position: vec4<f32>,
    // Id (times the light colour when the scene tints the diffuse term).
    diffuse: vec4<f32>,
    // Is times the light colour.
    specular: vec4<f32>,
}

struct Params {
    // K_amb * (a + sum_i a_i), per channel.
    ambient: vec4<f32>,
    kd: vec4<f32>,
    ks: vec4<f32>,
    emission: vec4<f32>,
    shininess: f32,
    // Pixels in this pass; the bindings start at the pass's first pixel.
    pixel_count: u32,
    // Lights in this chunk; the light binding starts at the chunk's first light.
    light_count: u32,
    // 1 for the first light chunk (writes the constant terms), 0 for later chunks
    // (adds to what earlier chunks wrote).
    first_chunk: u32,
}

@group(0) @binding(0) var<storage, read> lights: array<Light>;
@group(0) @binding(1) var<storage, read> normals: array<f32>;
@group(0) @binding(2) var<storage, read> positions: array<f32>;
@group(0) @binding(3) var<storage, read> albedo: array<f32>;
@group(0) @binding(4) var<storage, read_write> radiance: array<f32>;

var<immediate> params: Params;

const MIN_NORMAL_F32: f32 = 1.17549435e-38;
const MAX_F32: f32 = 3.40282347e38;

fn load3_normals(i: u32) -> vec3<f32> {
    return vec3<f32>(normals[3u * i], normals[3u * i + 1u], normals[3u * i + 2u]);
}

fn load3_positions(i: u32) -> vec3<f32> {
    return vec3<f32>(positions[3u * i], positions[3u * i + 1u], positions[3u * i + 2u]);
}

fn load3_albedo(i: u32) -> vec3<f32> {
    return vec3<f32>(albedo[3u * i], albedo[3u * i + 1u], albedo[3u * i + 2u]);
}

fn store3(i: u32, c: vec3<f32>) {
    radiance[3u * i] = c.x;
    radiance[3u * i + 1u] = c.y;
    radiance[3u * i + 2u] = c.z;
}

// Finite test on the bit pattern: drivers may assume no NaN in float compares.
fn all_finite(v: vec3<f32>) -> bool {
    let exponent = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return all(exponent != vec3<u32>(0x7f800000u));
}

// normalize() that neither underflows nor overflows: dot(v, v) leaves f32's range
// for |v| outside about [1e-19, 1e19], so such vectors are scaled by their largest
// component first. Vectors shorter than the smallest normal f32 are degenerate.
fn safe_normalize(v: vec3<f32>, fallback: vec3<f32>) -> vec3<f32> {
    let d = dot(v, v);
    if (d >= 1e-30 && d <= 1e30) {
        return v * inverseSqrt(d);
    }
    let m = max(max(abs(v.x), abs(v.y)), abs(v.z));
    if (!(m >= MIN_NORMAL_F32) || !(m <= MAX_F32)) {
        return fallback;
    }
    let s = v / m;
    return s * inverseSqrt(dot(s, s));
}

// s^f with 0^0 = 1 and s <= 0 giving 0 (s is already clamped at 0 by the caller).
fn specular_power(s: f32, f: f32) -> f32 {
    if (f == 0.0) {
        return 1.0;
    }
    if (s <= 0.0) {
        return 0.0;
    }
    return pow(s, f);
}

// Neumaier's compensated sum: `sum + comp` carries the running total with the
// rounding error of every addition kept in `comp`.
fn neumaier(sum: ptr<function, vec3<f32>>, comp: ptr<function, vec3<f32>>, x: vec3<f32>) {
    let s = *sum;
    let t = s + x;
    let s_bigger = abs(s) >= abs(x);
    let big = select(x, s, s_bigger);
    let small = select(s, x, s_bigger);
    *comp += (big - t) + small;
    *sum = t;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.pixel_count) {
        return;
    }
    let first = params.first_chunk != 0u;

    let raw_normal = load3_normals(i);
    let nmax = max(max(abs(raw_normal.x), abs(raw_normal.y)), abs(raw_normal.z));
    if (!all_finite(raw_normal) || !(nmax >= MIN_NORMAL_F32)) {
        if (first) {
            store3(i, vec3<f32>(0.0));
        }
        return;
    }
    let n = safe_normalize(raw_normal, vec3<f32>(0.0, 0.0, 1.0));

    var p = vec3<f32>(0.0);
    if (POSITIONS) {
        p = load3_positions(i);
    }
    let e = safe_normalize(-p, n);
    // Phong's eye reflection is the same for every light: hoisted.
    let r_eye = 2.0 * dot(e, n) * n - e;

    var diffuse_sum = vec3<f32>(0.0);
    var specular_sum = vec3<f32>(0.0);
    var diffuse_comp = vec3<f32>(0.0);
    var specular_comp = vec3<f32>(0.0);
    let f = params.shininess;
    for (var l = 0u; l < params.light_count; l++) {
        let light = lights[l];
        // Point lights: position - P; directional lights: the stored direction.
        let to_light = light.position.xyz - p * light.position.w;
        let ldir = safe_normalize(to_light, n);
        let n_dot_l = dot(n, ldir);
        if (n_dot_l > 0.0) {
            if (DIFFUSE) {
                let d = n_dot_l * light.diffuse.xyz;
                if (COMPENSATED) {
                    neumaier(&diffuse_sum, &diffuse_comp, d);
                } else {
                    diffuse_sum += d;
                }
            }
            if (SPECULAR != 0u) {
                var s = 0.0;
                if (SPECULAR == 1u) {
                    s = dot(r_eye, ldir);
                } else if (SPECULAR == 2u) {
                    let r_light = 2.0 * n_dot_l * n - ldir;
                    s = dot(r_light, e);
                } else {
                    let h = safe_normalize(e + ldir, n);
                    s = dot(n, h);
                }
                let t = specular_power(max(s, 0.0), f) * light.specular.xyz;
                if (COMPENSATED) {
                    neumaier(&specular_sum, &specular_comp, t);
                } else {
                    specular_sum += t;
                }
            }
        }
    }

    diffuse_sum += diffuse_comp;
    specular_sum += specular_comp;

    var c = vec3<f32>(0.0);
    var c_obj = vec3<f32>(1.0);
    if (DIFFUSE || AMBIENT) {
        c_obj = load3_albedo(i);
    }
    if (first) {
        if (EMISSION) {
            c += params.emission.xyz;
        }
        if (AMBIENT) {
            c += params.ambient.xyz * c_obj;
        }
    } else {
        c = vec3<f32>(radiance[3u * i], radiance[3u * i + 1u], radiance[3u * i + 2u]);
    }
    if (DIFFUSE) {
        c += params.kd.xyz * c_obj * diffuse_sum;
    }
    if (SPECULAR != 0u) {
        c += params.ks.xyz * specular_sum;
    }
    store3(i, c);
}
