//! Tiled light culling: per 16×16 tile of pixels, the lights that can change it.
//!
//! As in tiled deferred shading (Lauritzen 2010; the ISPC deferred example), each tile
//! gets a bounding box of its surface positions and a cone holding its normals. A
//! light is left out of a tile when it provably contributes exactly zero to every
//! pixel of it:
//! - **range**: the light's range (or its glTF attenuation window) ends before the
//!   tile's box begins, so att = 0 (ambient part included);
//! - **behind**: every direction from the tile to the light is more than 90° from
//!   every normal of the tile (with a margin of [`BEHIND_MARGIN`] radians, far beyond
//!   f32's error in N·L), so δ = 0. Only for lights without a per-pixel ambient part,
//!   which δ does not mask.
//!
//! The tests are conservative in exact arithmetic with margins, so culling changes
//! which terms are summed, never their values.

use glam::DVec3;

use crate::gbuffer::{GBuffer, PixelClass};
use crate::scene::{Attenuation, Light, Scene};

/// Tile edge in pixels.
pub const TILE: u32 = 16;
/// Angular margin of the "behind every surface" test, in radians.
pub const BEHIND_MARGIN: f64 = 1e-3;

/// Per-tile light lists, indices into the plan's light list.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TileLists {
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// Per tile: (first index into `indices`, count).
    pub ranges: Vec<[u32; 2]>,
    pub indices: Vec<u32>,
    /// Σ over tiles of surface pixels × lights listed: the pixel-light pairs shaded.
    pub pixel_lights: u64,
    /// The same without culling: surface pixels × lights.
    pub pixel_lights_unculled: u64,
}

/// What a tile looks like to the tests.
struct TileBounds {
    lo: DVec3,
    hi: DVec3,
    /// Normal cone: axis and half-angle, when it is narrower than a hemisphere.
    cone: Option<(DVec3, f64)>,
    surface_pixels: u64,
}

fn tile_bounds(g: &GBuffer, tx: u32, ty: u32) -> Option<TileBounds> {
    let positions = g.positions()?;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    let mut sum = DVec3::ZERO;
    let mut normals = Vec::new();
    let mut surface_pixels = 0;
    for y in ty * TILE..((ty + 1) * TILE).min(g.height()) {
        for x in tx * TILE..((tx + 1) * TILE).min(g.width()) {
            let i = (y * g.width() + x) as usize;
            if g.classify(i) != PixelClass::Surface {
                continue;
            }
            surface_pixels += 1;
            let p = positions[i].map(|c| c as f64);
            let p = DVec3::from_array(p);
            lo = lo.min(p);
            hi = hi.max(p);
            let n = DVec3::from_array(g.normals()[i].map(|c| c as f64)).normalize();
            sum += n;
            normals.push(n);
        }
    }
    if surface_pixels == 0 {
        return Some(TileBounds {
            lo,
            hi,
            cone: None,
            surface_pixels,
        });
    }
    let cone = (sum.length() > 1e-9).then(|| {
        let axis = sum.normalize();
        let min_cos = normals.iter().map(|n| n.dot(axis)).fold(1.0f64, f64::min);
        (axis, min_cos.clamp(-1.0, 1.0).acos())
    });
    Some(TileBounds {
        lo,
        hi,
        cone: cone.filter(|&(_, a)| a < std::f64::consts::FRAC_PI_2),
        surface_pixels,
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

/// Whether a light with a reach can light anything inside the box.
pub fn reaches_box(light: &Light, lo: DVec3, hi: DVec3) -> bool {
    match (light, reach(light)) {
        (Light::Point { position, .. }, Some(r)) => {
            distance_to_box(DVec3::from_array(*position), lo, hi) <= r * (1.0 + 1e-5)
        }
        _ => true,
    }
}

/// Whether `light` may reach some pixel of a tile with these bounds.
fn may_reach(light: &Light, scene_ambient_part: bool, b: &TileBounds) -> bool {
    // The shader compares d > range in f32: reaches_box keeps a relative margin.
    if !reaches_box(light, b.lo, b.hi) {
        return false;
    }
    if scene_ambient_part {
        return true;
    }
    let Some((axis, theta)) = b.cone else {
        return true;
    };
    let (towards, phi) = match light {
        Light::Directional { direction, .. } => (-DVec3::from_array(*direction).normalize(), 0.0),
        Light::Point { position, .. } => {
            let center = (b.lo + b.hi) * 0.5;
            let radius = (b.hi - b.lo).length() * 0.5;
            let v = DVec3::from_array(*position) - center;
            let d = v.length();
            if d <= radius * (1.0 + 1e-9) + 1e-12 {
                return true;
            }
            (v / d, (radius / d).asin())
        }
    };
    let limit = std::f64::consts::FRAC_PI_2 + theta + phi + BEHIND_MARGIN;
    if limit >= std::f64::consts::PI {
        return true;
    }
    axis.dot(towards).clamp(-1.0, 1.0).acos() <= limit
}

/// Builds the lists for the plan's `lights` (indices into `scene.lights`).
/// `ambient_in_play`: whether some light's ambient part reaches the image (then a
/// light with an ambient part is never culled for being behind).
pub fn build(scene: &Scene, g: &GBuffer, lights: &[usize], ambient_in_play: bool) -> TileLists {
    let tiles_x = g.width().div_ceil(TILE);
    let tiles_y = g.height().div_ceil(TILE);
    let count = (tiles_x * tiles_y) as usize;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = count.div_ceil(threads).max(1);
    let mut parts: Vec<TileLists> = Vec::new();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..count)
            .step_by(per)
            .map(|start| {
                s.spawn(move || {
                    let mut ranges = Vec::new();
                    let mut indices = Vec::new();
                    let (mut culled, mut unculled) = (0u64, 0u64);
                    for t in start..(start + per).min(count) {
                        let (tx, ty) = (t as u32 % tiles_x, t as u32 / tiles_x);
                        let first = indices.len() as u32;
                        match tile_bounds(g, tx, ty) {
                            // Without positions nothing can be proved: every light.
                            None => indices.extend(0..lights.len() as u32),
                            Some(b) => {
                                if b.surface_pixels > 0 {
                                    for (k, &li) in lights.iter().enumerate() {
                                        let light = &scene.lights[li];
                                        let ambient_part = ambient_in_play
                                            && light.has_falloff()
                                            && !light.emitter().ambient.is_zero();
                                        if may_reach(light, ambient_part, &b) {
                                            indices.push(k as u32);
                                        }
                                    }
                                }
                                culled += b.surface_pixels * (indices.len() as u32 - first) as u64;
                                unculled += b.surface_pixels * lights.len() as u64;
                            }
                        }
                        ranges.push([first, indices.len() as u32 - first]);
                    }
                    TileLists {
                        tiles_x,
                        tiles_y,
                        ranges,
                        indices,
                        pixel_lights: culled,
                        pixel_lights_unculled: unculled,
                    }
                })
            })
            .collect();
        parts = handles
            .into_iter()
            // A panic in a culling thread is a bug: it goes on as that panic.
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect();
    });
    let mut out = TileLists {
        tiles_x,
        tiles_y,
        ..Default::default()
    };
    for part in parts {
        let base = out.indices.len() as u32;
        out.ranges
            .extend(part.ranges.into_iter().map(|[f, c]| [f + base, c]));
        out.indices.extend(part.indices);
        out.pixel_lights += part.pixel_lights;
        out.pixel_lights_unculled += part.pixel_lights_unculled;
    }
    out
}
