// The illumination model of illum's default plan, written as a plain WGSL compute
// shader: one invocation per pixel, the inputs as packed f32 triples, every light
// read from a storage buffer. This is what a user of wgpu would write.

struct Light {
    // xyz: a point light's position, or a directional light's unit vector towards
    // the light; w: 1 for a point light, 0 for a directional one.
    vector: vec4<f32>,
    diffuse: vec4<f32>,
    specular: vec4<f32>,
}

struct Params {
    eye: vec4<f32>,
    ambient: vec4<f32>,
    kd: vec4<f32>,
    ks: vec4<f32>,
    emission: vec4<f32>,
    pixels: u32,
    lights: u32,
    blinn: u32,
    shininess: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> lights: array<Light>;
@group(0) @binding(2) var<storage, read> normals: array<f32>;
@group(0) @binding(3) var<storage, read> positions: array<f32>;
@group(0) @binding(4) var<storage, read> albedo: array<f32>;
@group(0) @binding(5) var<storage, read_write> radiance: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    if (i >= params.pixels) {
        return;
    }
    let b = 3u * i;
    let n_in = vec3<f32>(normals[b], normals[b + 1u], normals[b + 2u]);
    if (all(n_in == vec3<f32>(0.0))) {
        // Background: the renderer wrote no surface here.
        radiance[b] = 0.0;
        radiance[b + 1u] = 0.0;
        radiance[b + 2u] = 0.0;
        return;
    }
    let n = normalize(n_in);
    let p = vec3<f32>(positions[b], positions[b + 1u], positions[b + 2u]);
    let c = vec3<f32>(albedo[b], albedo[b + 1u], albedo[b + 2u]);
    let e = normalize(params.eye.xyz - p);
    let r = 2.0 * dot(e, n) * n - e;
    var diffuse = vec3<f32>(0.0);
    var specular = vec3<f32>(0.0);
    for (var k = 0u; k < params.lights; k = k + 1u) {
        let light = lights[k];
        var l = light.vector.xyz;
        if (light.vector.w != 0.0) {
            l = normalize(light.vector.xyz - p);
        }
        let ndl = dot(n, l);
        if (ndl > 0.0) {
            diffuse = diffuse + ndl * light.diffuse.xyz;
            var s: f32;
            if (params.blinn != 0u) {
                s = max(dot(n, normalize(e + l)), 0.0);
            } else {
                s = max(dot(r, l), 0.0);
            }
            specular = specular + pow(s, params.shininess) * light.specular.xyz;
        }
    }
    let color = params.emission.xyz + params.kd.xyz * c * (params.ambient.xyz + diffuse)
        + params.ks.xyz * specular;
    radiance[b] = color.x;
    radiance[b + 1u] = color.y;
    radiance[b + 2u] = color.z;
}
