//! Host-side preparation of what the shader reads: classified normals, positions
//! relative to an anchor near the surfaces (subtracted in f64, so geometry far from
//! the origin, or from the viewer, keeps its precision where L = l − P is formed),
//! albedo, material layers, lights, the eye relative to the same anchor, and push
//! constants.

use glam::DVec3;

use super::layout::{PackedLight, PackedParams, PIXEL_FLOATS};
use crate::gbuffer::{GBuffer, PixelClass};
use crate::plan::{AmbientSource, Plan, SUM_BLOCK};
use crate::scene::{Attenuation, Light, Rgb, Scene, Spot};

/// What the shader reads of pixel `i` of a per-pixel channel: `value` for a surface
/// pixel, 0 for every other (for normals, the shader's background marker; for the
/// other channels, so that no NaN is ever read). The one rule the GPU's buffers and
/// the CPU backend's lanes both follow; this is where the host's classification
/// reaches the shading.
#[inline(always)]
pub fn surface_value<const C: usize>(
    classes: &[PixelClass],
    i: usize,
    value: impl FnOnce() -> [f32; C],
) -> [f32; C] {
    if classes[i] == PixelClass::Surface {
        value()
    } else {
        [0.0; C]
    }
}

/// Writes every pixel's `surface_value` into `dst`, `stride` floats per pixel.
fn fill<const C: usize>(
    dst: &mut [f32],
    stride: usize,
    g: &GBuffer,
    value: impl Fn(usize) -> [f32; C],
) {
    let classes = g.classes();
    for (i, out) in dst.chunks_exact_mut(stride).take(classes.len()).enumerate() {
        out[..C].copy_from_slice(&surface_value(classes, i, || value(i)));
    }
}

/// Normals, (0, 0, 0) for every pixel that is not a surface.
pub fn fill_normals(dst: &mut [f32], g: &GBuffer) {
    let normals = g.normals();
    fill(dst, PIXEL_FLOATS, g, |i| normals[i]);
}

/// How far from the surfaces the eye may be, in half-widths of their bounds, and still
/// be their anchor: there the eye-relative coordinates are at most this many times
/// larger (and their roundings too) than those of the bounds' centre.
pub const EYE_ANCHOR_REACH: f64 = 16.0;

/// The point every position the f32 backends read is relative to on the host path,
/// chosen near the surfaces so that P − anchor and l − anchor keep what L = l − P
/// needs however far the eye is: the eye itself where it lies within
/// [`EYE_ANCHOR_REACH`] half-widths of the surface pixels' position bounds (the
/// common case, where images stay as eye-relative coordinates made them, and a pixel
/// turned invalid changes no other pixel's bits); else the centre of those bounds, in
/// f64; the eye where the G-buffer has no positions or no surface. The eye goes up as
/// a vector relative to the anchor ([`params`]), which E = eye − P needs only to
/// direction accuracy. The record path (positions from depth, relative to the eye)
/// keeps the eye as its anchor.
pub fn anchor(scene: &Scene, g: &GBuffer) -> DVec3 {
    let eye = DVec3::from_array(scene.eye);
    match surface_bounds(g) {
        Some((lo, hi)) => {
            let centre = (lo + hi) * 0.5;
            let half_width = ((hi - lo) * 0.5).max_element();
            if (eye - centre).abs().max_element() <= EYE_ANCHOR_REACH * half_width {
                eye
            } else {
                centre
            }
        }
        None => eye,
    }
}

/// The bounds of the surface pixels' positions, in f64; `None` without positions or
/// surface pixels.
fn surface_bounds(g: &GBuffer) -> Option<(DVec3, DVec3)> {
    let ps = g.positions()?;
    let classes = g.classes();
    let bounds = |range: std::ops::Range<usize>| {
        let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        for i in range.filter(|&i| classes[i] == PixelClass::Surface) {
            let p = DVec3::from_array(ps[i].map(f64::from));
            lo = lo.min(p);
            hi = hi.max(p);
        }
        (lo, hi)
    };
    // Every core a contiguous share: a 4K frame's positions are 100 MB.
    let n = ps.len().min(classes.len());
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
    let per = n.div_ceil(threads).max(1 << 16);
    let parts: Vec<(DVec3, DVec3)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..n)
            .step_by(per)
            .map(|first| crate::threads::spawn(s, move || bounds(first..(first + per).min(n))))
            .collect();
        handles
            .into_iter()
            .map(crate::threads::Task::join)
            .collect()
    });
    let (lo, hi) = parts.into_iter().fold(
        (DVec3::INFINITY, DVec3::NEG_INFINITY),
        |(lo, hi), (a, b)| (lo.min(a), hi.max(b)),
    );
    lo.cmple(hi).all().then_some((lo, hi))
}

/// `p` relative to `anchor`, subtracted in f64 and rounded once.
#[inline]
pub fn relative(p: [f32; 3], anchor: DVec3) -> [f32; 3] {
    (DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) - anchor)
        .as_vec3()
        .to_array()
}

/// Positions relative to `anchor`, subtracted in f64 and rounded once: the host
/// path's is [`anchor`]; the record path's (an engine's caller filling its own
/// position buffer) is the eye, with the eye's anchor-relative vector then zero.
pub fn fill_positions(dst: &mut [f32], g: &GBuffer, anchor: [f64; 3]) {
    let anchor = DVec3::from_array(anchor);
    if let Some(ps) = g.positions() {
        fill(dst, PIXEL_FLOATS, g, |i| relative(ps[i], anchor));
    }
}

/// A per-pixel RGB channel (albedo or a material layer).
pub fn fill_rgb(dst: &mut [f32], g: &GBuffer, data: Option<&[[f32; 3]]>) {
    if let Some(a) = data {
        fill(dst, PIXEL_FLOATS, g, |i| a[i]);
    }
}

/// The shininess layer, one float per pixel.
pub fn fill_scalar(dst: &mut [f32], g: &GBuffer, data: Option<&[f32]>) {
    if let Some(a) = data {
        fill(dst, 1, g, |i| [a[i]]);
    }
}

/// Powers of two the diffuse, specular and ambient light weights are divided by (and
/// the coefficients multiplied by) before upload, so the largest weight is about 1.
/// Exact, and it keeps sums of many intensities near f32's limit from overflowing
/// when the result itself is finite, and subnormal intensities from being flushed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prescale {
    pub diffuse: f64,
    pub specular: f64,
    pub ambient: f64,
}

fn max_abs(m: f64, c: Rgb) -> f64 {
    c.0.iter().fold(m, |m, v| m.max(v.abs()))
}

impl Prescale {
    pub fn of(scene: &Scene, plan: &Plan) -> Prescale {
        let (mut d, mut s) = (0.0f64, 0.0f64);
        let mut a = max_abs(0.0, scene.constant_ambient_light());
        for &i in plan.lights() {
            let light = &scene.lights[i];
            let (dw, sw) = scene.light_weights(light);
            d = max_abs(d, dw);
            s = max_abs(s, sw);
            if light.has_falloff() {
                a = max_abs(a, light.emitter().ambient);
            }
        }
        let pow2 = |m: f64| {
            if m > 0.0 && m.is_finite() {
                // Within f32's normal exponents, so the scale itself is a finite f32.
                2f64.powi((m.log2().round() as i32).clamp(-126, 127))
            } else {
                1.0
            }
        };
        Prescale {
            diffuse: pow2(d),
            specular: pow2(s),
            ambient: pow2(a),
        }
    }
}

fn rgb4(c: Rgb) -> [f32; 4] {
    [c.0[0] as f32, c.0[1] as f32, c.0[2] as f32, 0.0]
}

fn with_w(v: [f32; 4], w: f32) -> [f32; 4] {
    [v[0], v[1], v[2], w]
}

fn vec4(v: DVec3, w: f32) -> [f32; 4] {
    let v = v.as_vec3();
    [v.x, v.y, v.z, w]
}

/// The plan's lights, weights combined in f64, prescaled and rounded once; point
/// lights' positions relative to `anchor` (see [`anchor`]).
pub fn lights(scene: &Scene, plan: &Plan, scale: Prescale, anchor: DVec3) -> Vec<PackedLight> {
    let mut packed = vec![PackedLight::default(); plan.lights().len()];
    lights_into(scene, plan, scale, anchor, &mut packed);
    packed
}

/// [`lights`] written into `out` (one place per light of the plan), in order and
/// each light once, never read back: `out` may be mapped device memory, so that a
/// million lights are not held a second time on the host.
pub fn lights_into(
    scene: &Scene,
    plan: &Plan,
    scale: Prescale,
    anchor: DVec3,
    out: &mut [PackedLight],
) {
    let indices = plan.lights();
    // Each light's run to the end of its block (blocks of the scene's light index).
    let block = |i: usize| indices[i] / SUM_BLOCK as usize;
    let mut end = 0;
    for (i, (place, mut light)) in out
        .iter_mut()
        .zip(light_terms(scene, plan, scale, anchor))
        .enumerate()
    {
        if i == end {
            end = i + 1;
            while end < indices.len() && block(end) == block(i) {
                end += 1;
            }
        }
        light.models[3] = (end - i) as u32;
        *place = light;
    }
}

/// The plan's lights one by one, as [`lights`] packs them but for their runs
/// (`models[3]`, zero here).
pub fn light_terms<'a>(
    scene: &'a Scene,
    plan: &'a Plan,
    scale: Prescale,
    anchor: DVec3,
) -> impl Iterator<Item = PackedLight> + 'a {
    plan.lights().iter().map(move |&i| {
        let light = &scene.lights[i];
        let (diffuse, specular) = scene.light_weights(light);
        let mut g = PackedLight {
            diffuse: rgb4(diffuse.scale(1.0 / scale.diffuse)),
            specular: rgb4(specular.scale(1.0 / scale.specular)),
            attenuation: [0.0, 0.0, 0.0, f32::MAX],
            // A scene's lights are far fewer than 2^32.
            models: [0, 0, i as u32, 0],
            ..Default::default()
        };
        match light {
            Light::Point {
                position,
                falloff,
                emitter,
            } => {
                g.position = vec4(DVec3::from_array(*position) - anchor, 1.0);
                if !falloff.is_none() {
                    g.ambient = rgb4(emitter.ambient.scale(1.0 / scale.ambient));
                }
                let range = falloff.range.map_or(f32::MAX, |r| r as f32);
                g.attenuation = match falloff.attenuation {
                    Attenuation::None => [0.0, 0.0, 0.0, range],
                    Attenuation::OpenGl {
                        constant,
                        linear,
                        quadratic,
                    } => {
                        g.models[0] = 1;
                        [constant as f32, linear as f32, quadratic as f32, range]
                    }
                    Attenuation::Gltf { range: window } => {
                        g.models[0] = 2;
                        [window.map_or(0.0, |r| (1.0 / r) as f32), 0.0, 0.0, range]
                    }
                };
                match falloff.spot_cone() {
                    None => {}
                    Some(&Spot::OpenGl {
                        direction,
                        cutoff_deg,
                        exponent,
                    }) => {
                        g.models[1] = 1;
                        g.spot_direction = vec4(DVec3::from_array(direction).normalize(), 0.0);
                        g.spot = [
                            cutoff_deg.to_radians().cos() as f32,
                            exponent as f32,
                            0.0,
                            0.0,
                        ];
                    }
                    Some(spot @ &Spot::Gltf { direction, .. }) => {
                        g.models[1] = 2;
                        g.spot_direction = vec4(DVec3::from_array(direction).normalize(), 0.0);
                        let (scale, offset) = spot.gltf_terms().unwrap_or((0.0, 0.0));
                        g.spot = [scale as f32, offset as f32, 0.0, 0.0];
                    }
                }
            }
            Light::Directional { direction, .. } => {
                g.position = vec4(-DVec3::from_array(*direction).normalize(), 0.0);
            }
        }
        g
    })
}

/// Push constants, without the per-pass counts; the eye relative to `anchor`
/// ([`PackedParams::eye`]).
pub fn params(scene: &Scene, plan: &Plan, scale: Prescale, anchor: DVec3) -> PackedParams {
    let m = &scene.material;
    let eye = (DVec3::from_array(scene.eye) - anchor).as_vec3();
    let k_ambient = if plan.variant().ambient_source == AmbientSource::Constant {
        scene.ambient_material()
    } else {
        Rgb::ZERO
    };
    PackedParams {
        ambient: rgb4(scene.constant_ambient_light().scale(1.0 / scale.ambient)),
        // The coefficients go up unscaled: the shader multiplies by `scale` in its
        // overflow-safe combination, where kd·scale may exceed f32 and the product
        // with the (scaled-down) sums still fit.
        k_ambient: rgb4(k_ambient),
        kd: with_w(rgb4(m.kd), eye.x),
        ks: with_w(rgb4(m.ks), eye.y),
        emission: with_w(rgb4(m.emission), eye.z),
        scale: [
            scale.diffuse as f32,
            scale.specular as f32,
            scale.ambient as f32,
            0.0,
        ],
        shininess: m.shininess as f32,
        ..Default::default()
    }
}
