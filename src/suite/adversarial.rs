//! A hostile but conforming evaluator: the model in f32 as `shaders/shade.wgsl`
//! evaluates it, operation for operation, where every operation's result is as far
//! from its exact value as the precision rules of [`crate::tolerance`] allow, in a
//! direction chosen per operation. [`worst`] searches those directions for the one
//! that takes a pixel's result furthest from the f64 reference: what a legal device
//! could do there, to hold the derived bound against (soundness: never beyond it;
//! tightness: close to it where one term dominates).
//!
//! **Why it is a legal device.** The bound is derived for any evaluator whose every
//! operation meets a rule of the tolerance module's table; this one is such an
//! evaluator by construction. Each operation is computed from its f32 operands in
//! f64 (exactly for a product of two f32, to f64's precision otherwise) and the
//! result is then the f32 furthest from that value, in the chosen direction, that
//! still meets the rule:
//! - `+ − ×`: within u·|x| of the exact x (strictly): the correctly rounded value,
//!   or its other neighbour where that one too lies within u·|x| (near a tie, or in
//!   the upper part of a binade, where u·|x| approaches a whole ULP). An exact result
//!   stays exact, as IEEE arithmetic keeps it;
//! - `/`: within 5u·|x| (Vulkan's 2.5 ULP);
//! - `normalize` (the shader's `safe_normalize`, taken whole): a unit vector within
//!   [`tol::NORMALIZE_ERR`] (14u, Euclidean) of the exact unit vector of its f32
//!   argument, displaced along the vector or across it. That is the allowance the
//!   bound grants, a little more than Vulkan's rules give (7.5u, or 12.5u for an
//!   implementation that divides by the length);
//! - `dot`: three products and two sums, each as above;
//! - `pow(s, f)`: within the relative error the tolerance composes for
//!   exp2(f·log2 s): ln2·(f·E_log2 + |y|·u) + (3 + 2|y|)·2u, y = f·log2 s;
//! - what the host computes (the packing in [`crate::kernel::pack`]: positions, lights
//!   and the eye relative to the anchor, light directions, prescaled weights) is the
//!   library's own code,
//!   correctly rounded: the evaluator reads it as the shader does.
//!
//! Which neighbour each operation takes is the only freedom, so the search over
//! those choices ranges over legal results only. The search is a coordinate ascent
//! (each operation's choice in turn, kept when it moves the result further), so
//! what it finds is a lower bound on the worst a legal device does: enough to show
//! a term reached, never a proof that it cannot be.
//!
//! Scope: lights without falloff (directional and point), the plain light sums of
//! one chunk, every specular model, emission, ambient and per-pixel albedo, the
//! plain final combination (in f32's normal range the overflow-safe one rounds the
//! same). Other scenes get `None`.

use glam::DVec3;

use crate::cpu::reference;
use crate::gbuffer::PixelClass;
use crate::kernel::layout::{PackedLight, PackedParams};
use crate::kernel::pack::{self, Prescale};
use crate::plan::SpecularVariant;
use crate::tolerance::{self as tol, U};
use crate::{GBuffer, Plan, PlanOptions, Scene};

/// The evaluator's choices: for each operation, in evaluation order, which of its
/// legal results it returns (0 when none is set). It also records how many
/// choices each operation had, for the search.
#[derive(Clone, Debug, Default)]
pub struct Device {
    choices: Vec<u8>,
    options: Vec<u8>,
    next: usize,
    /// The choice of every operation not in `choices` (where the search starts).
    start: u8,
}

impl Device {
    fn choose(&mut self, options: u8) -> u8 {
        let k = self.next;
        self.next += 1;
        if self.options.len() <= k {
            self.options.resize(k + 1, 1);
        }
        self.options[k] = options;
        self.choices
            .get(k)
            .copied()
            .unwrap_or(self.start)
            .min(options - 1)
    }

    /// The f32 within `rel`·|x| of `x` (strictly) furthest from it in the chosen
    /// direction; the correctly rounded one when no other is.
    fn round(&mut self, x: f64, rel: f64) -> f32 {
        let up = self.choose(2) == 0;
        let nearest = x as f32;
        if !x.is_finite() || !nearest.is_finite() {
            return nearest;
        }
        let limit = rel * x.abs();
        let mut y = nearest;
        loop {
            let step = if up { y.next_up() } else { y.next_down() };
            if (f64::from(step) - x).abs() < limit {
                y = step;
            } else {
                return y;
            }
        }
    }

    fn add(&mut self, a: f32, b: f32) -> f32 {
        self.round(f64::from(a) + f64::from(b), U)
    }

    fn sub(&mut self, a: f32, b: f32) -> f32 {
        self.round(f64::from(a) - f64::from(b), U)
    }

    fn mul(&mut self, a: f32, b: f32) -> f32 {
        self.round(f64::from(a) * f64::from(b), U)
    }

    fn add3(&mut self, a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|k| self.add(a[k], b[k]))
    }

    fn sub3(&mut self, a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|k| self.sub(a[k], b[k]))
    }

    fn mul3(&mut self, a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|k| self.mul(a[k], b[k]))
    }

    fn scale3(&mut self, s: f32, v: [f32; 3]) -> [f32; 3] {
        self.mul3([s; 3], v)
    }

    fn dot(&mut self, a: [f32; 3], b: [f32; 3]) -> f32 {
        let p = self.mul3(a, b);
        let s = self.add(p[0], p[1]);
        self.add(s, p[2])
    }

    /// `safe_normalize`: the fallback for a vector shorter than the smallest normal
    /// f32 (or not finite), else a unit vector within [`tol::NORMALIZE_ERR`] of the
    /// exact one, displaced along ±v or across it (±t₁, ±t₂).
    fn normalize(&mut self, v: [f32; 3], fallback: [f32; 3]) -> [f32; 3] {
        let m = v.iter().fold(0.0f32, |m, c| m.max(c.abs()));
        let choice = self.choose(6);
        if !(f32::MIN_POSITIVE..=f32::MAX).contains(&m) {
            return fallback;
        }
        let vd = DVec3::new(v[0].into(), v[1].into(), v[2].into());
        let scaled = vd / f64::from(m);
        let unit = scaled / scaled.length();
        let (t1, t2) = unit.any_orthonormal_pair();
        let dir = [unit, -unit, t1, -t1, t2, -t2][usize::from(choice)];
        // The largest displacement whose f32 rounding stays within the allowance.
        for j in 0..64 {
            let k = tol::NORMALIZE_ERR * (1.0 - f64::from(j) / 64.0);
            let r = (unit + dir * k).as_vec3();
            if (r.as_dvec3() - unit).length() < tol::NORMALIZE_ERR {
                return r.to_array();
            }
        }
        unit.as_vec3().to_array()
    }

    /// `specular_power`: 1 for f = 0, 0 for s ≤ 0, 1 for s ≥ 1, else pow(s, f)
    /// within the tolerance's allowance for exp2(f·log2 s).
    fn power(&mut self, s: f32, f: f32) -> f32 {
        if f == 0.0 || s >= 1.0 {
            return 1.0;
        }
        if s <= 0.0 {
            return 0.0;
        }
        let s = f64::from(s);
        let f = f64::from(f);
        let log2 = s.log2();
        let e_log2 = if (0.5..=2.0).contains(&s) {
            tol::LOG2_ABS_ERR
        } else {
            3.0 * 2.0 * U * log2.abs()
        };
        let y = (f * log2).abs();
        let rel = std::f64::consts::LN_2 * (f * e_log2 + y * U) + (3.0 + 2.0 * y) * 2.0 * U;
        self.round(s.powf(f), rel)
    }
}

/// What the shader reads: the library's packing of a scene and a G-buffer.
pub struct Inputs {
    params: PackedParams,
    lights: Vec<PackedLight>,
    specular: SpecularVariant,
    diffuse: bool,
    ambient: bool,
    emission: bool,
    anchor: DVec3,
}

impl Inputs {
    /// The packing for `scene` on `g` (plain sums, no tiles), or `None` for a
    /// scene outside this evaluator's scope (falloff, per-pixel materials).
    pub fn new(scene: &Scene, g: &GBuffer) -> Option<Inputs> {
        let plan = Plan::for_gbuffer(
            scene,
            g,
            PlanOptions::new()
                .sums(crate::SumScheme::Plain)
                .culling(false),
        )
        .ok()?;
        let v = plan.variant();
        if v.falloff || v.material != 0 {
            return None;
        }
        let scale = Prescale::of(scene, &plan);
        let anchor = pack::anchor(scene, g);
        Some(Inputs {
            params: pack::params(scene, &plan, scale, anchor),
            lights: pack::lights(scene, &plan, scale, anchor),
            specular: v.specular,
            diffuse: v.diffuse,
            ambient: v.ambient,
            emission: v.emission,
            anchor,
        })
    }
}

/// What the light loop needs of one pixel (the shader's `Pixel`).
struct Pixel {
    n: [f32; 3],
    p: [f32; 3],
    e: [f32; 3],
    r_eye: [f32; 3],
    f: f32,
}

fn xyz(v: [f32; 4]) -> [f32; 3] {
    [v[0], v[1], v[2]]
}

/// The shader's `load_pixel`.
fn load_pixel(dev: &mut Device, inputs: &Inputs, g: &GBuffer, i: usize) -> Pixel {
    let n = dev.normalize(g.normals()[i], [0.0, 0.0, 1.0]);
    let p = g
        .positions()
        .map_or([0.0; 3], |ps| pack::relative(ps[i], inputs.anchor));
    let to_eye = dev.sub3(inputs.params.eye(), p);
    let e = dev.normalize(to_eye, n);
    let en = dev.dot(e, n);
    let twice = dev.mul(2.0, en);
    let scaled = dev.scale3(twice, n);
    let r_eye = dev.sub3(scaled, e);
    Pixel {
        n,
        p,
        e,
        r_eye,
        f: inputs.params.shininess,
    }
}

/// The running light sums of one pixel (plain sums, one chunk).
struct Sums {
    ambient: [f32; 3],
    diffuse: [f32; 3],
    specular: [f32; 3],
}

/// The shader's `add_light` for a light without falloff.
fn add_light(dev: &mut Device, inputs: &Inputs, px: &Pixel, light: &PackedLight, sums: &mut Sums) {
    let pw = dev.scale3(light.position[3], px.p);
    let to_light = dev.sub3(xyz(light.position), pw);
    let ldir = dev.normalize(to_light, px.n);
    let n_dot_l = dev.dot(px.n, ldir);
    if n_dot_l <= 0.0 {
        return;
    }
    if inputs.diffuse {
        let wn = dev.mul(1.0, n_dot_l);
        let x = dev.scale3(wn, xyz(light.diffuse));
        sums.diffuse = dev.add3(sums.diffuse, x);
    }
    if inputs.specular != SpecularVariant::None {
        let s = match inputs.specular {
            SpecularVariant::PhongLight => {
                let twice = dev.mul(2.0, n_dot_l);
                let scaled = dev.scale3(twice, px.n);
                let r_light = dev.sub3(scaled, ldir);
                dev.dot(r_light, px.e)
            }
            SpecularVariant::Blinn => {
                let hv = dev.add3(px.e, ldir);
                let h = dev.normalize(hv, px.n);
                dev.dot(px.n, h)
            }
            _ => dev.dot(px.r_eye, ldir),
        };
        let power = dev.power(s.max(0.0), px.f);
        let wp = dev.mul(1.0, power);
        let t = dev.scale3(wp, xyz(light.specular));
        sums.specular = dev.add3(sums.specular, t);
    }
}

/// The light sums' `total`: the (empty) block and compensation added in.
fn total(dev: &mut Device, sum: [f32; 3]) -> [f32; 3] {
    let with_block = dev.add3(sum, [0.0; 3]);
    dev.add3(with_block, [0.0; 3])
}

/// The shader's `finish`, its plain combination (first chunk).
fn finish(dev: &mut Device, inputs: &Inputs, g: &GBuffer, i: usize, sums: Sums) -> [f32; 3] {
    let p = &inputs.params;
    let c_obj = g.albedo().map_or([1.0; 3], |a| a[i]);
    let mut c = [0.0f32; 3];
    if inputs.emission {
        c = dev.add3(c, xyz(p.emission));
    }
    if inputs.ambient {
        let k = dev.scale3(p.scale[2], xyz(p.k_ambient));
        let kc = dev.mul3(k, c_obj);
        let term = dev.mul3(kc, sums.ambient);
        c = dev.add3(c, term);
    }
    if inputs.diffuse {
        let k = dev.scale3(p.scale[0], xyz(p.kd));
        let kc = dev.mul3(k, c_obj);
        let d = total(dev, sums.diffuse);
        let term = dev.mul3(kc, d);
        c = dev.add3(c, term);
    }
    if inputs.specular != SpecularVariant::None {
        let k = dev.scale3(p.scale[1], xyz(p.ks));
        let s = total(dev, sums.specular);
        let term = dev.mul3(k, s);
        c = dev.add3(c, term);
    }
    c
}

/// Pixel `i` of `g` as this device shades it (with its current choices); zero for a
/// pixel that is not a surface, as every backend writes.
pub fn shade_pixel(dev: &mut Device, inputs: &Inputs, g: &GBuffer, i: usize) -> [f32; 3] {
    dev.next = 0;
    if g.classify(i) != PixelClass::Surface {
        return [0.0; 3];
    }
    let px = load_pixel(dev, inputs, g, i);
    let mut sums = Sums {
        ambient: xyz(inputs.params.ambient),
        diffuse: [0.0; 3],
        specular: [0.0; 3],
    };
    for light in &inputs.lights {
        add_light(dev, inputs, &px, light, &mut sums);
    }
    finish(dev, inputs, g, i, sums)
}

/// The worst this device was driven to at one pixel and channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Worst {
    /// The value it computed there.
    pub value: f32,
    /// The f64 reference.
    pub reference: f64,
    /// The derived bound.
    pub bound: f64,
    /// |value − reference| / bound.
    pub ratio: f64,
}

/// Searches the device's choices for the result of pixel `i`, channel `channel`,
/// furthest from the reference (above it and below it, the worse kept): coordinate
/// ascent over every operation's choice, `passes` times over, from two starts. `None` when the scene
/// is outside the evaluator's scope or the pixel is not a surface.
pub fn worst(scene: &Scene, g: &GBuffer, i: usize, channel: usize, passes: usize) -> Option<Worst> {
    let inputs = Inputs::new(scene, g)?;
    if g.classify(i) != PixelClass::Surface {
        return None;
    }
    let r = reference::shade(scene, g);
    let (reference, bound) = (r.value[i][channel], r.bound[i][channel]);
    let mut best: Option<Worst> = None;
    // Two starts: every operation's first choice, and every one's second (a unit
    // vector shortened rather than lengthened, a rounding down). A cosine of 1 is
    // exact in the power, so reaching pow's allowance there needs two vectors
    // shortened at once, which no single step from the first start takes.
    for (sign, start) in [(1.0, 0), (-1.0, 0), (1.0, 1), (-1.0, 1)] {
        let mut dev = Device {
            start,
            ..Device::default()
        };
        let score = |dev: &mut Device| {
            let v = shade_pixel(dev, &inputs, g, i)[channel];
            (v, (f64::from(v) - reference) * sign)
        };
        let (mut value, mut top) = score(&mut dev);
        for _ in 0..passes {
            let mut moved = false;
            let mut k = 0;
            while k < dev.options.len() {
                let keep = dev.choices.get(k).copied().unwrap_or(start);
                for c in 0..dev.options[k] {
                    if c == keep {
                        continue;
                    }
                    let mut trial = dev.clone();
                    if trial.choices.len() <= k {
                        trial.choices.resize(k + 1, start);
                    }
                    trial.choices[k] = c;
                    let (v, s) = score(&mut trial);
                    if s > top {
                        (value, top, dev) = (v, s, trial);
                        moved = true;
                    }
                }
                k += 1;
            }
            if !moved {
                break;
            }
        }
        let w = Worst {
            value,
            reference,
            bound,
            ratio: (f64::from(value) - reference).abs() / bound,
        };
        if best.is_none_or(|b| w.ratio > b.ratio) {
            best = Some(w);
        }
    }
    best
}
