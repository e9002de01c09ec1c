//! Scene analysis: what this scene needs, so that every backend does only the work
//! that can change the result.
//!
//! A term is left out only when it is exactly zero for every pixel (a zero
//! coefficient, or no light that feeds it); a light only when it contributes exactly
//! zero to every term. Leaving such work out changes nothing but the time. `full`
//! plans keep everything, for comparison.

use serde::Serialize;
use std::fmt;

use crate::scene::{AmbientModel, Light, Rgb, Scene, SpecularModel};

/// Which specular formula the shader variant evaluates, if any.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum SpecularVariant {
    None,
    Phong,
    PhongLight,
    Blinn,
}

impl SpecularVariant {
    /// The value of the shader's `SPECULAR` override.
    pub fn shader_code(self) -> u32 {
        match self {
            SpecularVariant::None => 0,
            SpecularVariant::Phong => 1,
            SpecularVariant::PhongLight => 2,
            SpecularVariant::Blinn => 3,
        }
    }
}

/// Identifies one specialisation of `shaders/shade.wgsl`; pipelines are cached by it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct VariantKey {
    pub specular: SpecularVariant,
    pub diffuse: bool,
    pub ambient: bool,
    pub emission: bool,
    pub positions: bool,
    /// Compensated light sums (see [`COMPENSATE_FROM_LIGHTS`]).
    pub compensated: bool,
}

/// Light counts from which the plan asks for compensated sums: below it, plain f32
/// sums already meet the tolerance's γ(n) term with room to spare.
pub const COMPENSATE_FROM_LIGHTS: usize = 16;

impl VariantKey {
    /// Every variant a plan can request.
    pub fn all() -> Vec<VariantKey> {
        let mut keys = Vec::new();
        for specular in [
            SpecularVariant::None,
            SpecularVariant::Phong,
            SpecularVariant::PhongLight,
            SpecularVariant::Blinn,
        ] {
            for bits in 0..32u32 {
                keys.push(VariantKey {
                    specular,
                    diffuse: bits & 1 != 0,
                    ambient: bits & 2 != 0,
                    emission: bits & 4 != 0,
                    positions: bits & 8 != 0,
                    compensated: bits & 16 != 0,
                });
            }
        }
        keys
    }

    /// Whether the variant reads the albedo channel.
    pub fn reads_albedo(&self) -> bool {
        self.diffuse || self.ambient
    }
}

impl fmt::Display for VariantKey {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        let spec = match self.specular {
            SpecularVariant::None => "nospec",
            SpecularVariant::Phong => "phong",
            SpecularVariant::PhongLight => "phonglight",
            SpecularVariant::Blinn => "blinn",
        };
        write!(
            f,
            "{spec}-d{}-a{}-e{}-p{}{}",
            self.diffuse as u8,
            self.ambient as u8,
            self.emission as u8,
            self.positions as u8,
            if self.compensated { "-kahan" } else { "" }
        )
    }
}

/// What one scene needs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Plan {
    pub variant: VariantKey,
    /// Indices into `scene.lights` of the lights evaluated per pixel.
    pub lights: Vec<usize>,
    /// Whether positions are uploaded and read.
    pub positions: bool,
    /// Whether albedo is uploaded and read.
    pub albedo: bool,
    /// What was left out, by name (`specular`, `ambient`, `positions`, …).
    pub left_out: Vec<String>,
    /// True when nothing may be left out (`--full`).
    pub full: bool,
}

/// The light's diffuse weight Id ⊙ d_i and specular weight Is ⊙ c_i.
pub fn light_weights(scene: &Scene, light: &Light) -> (Rgb, Rgb) {
    let e = light.emitter();
    let diffuse_color = if scene.diffuse_light_color {
        e.color
    } else {
        Rgb::ONE
    };
    (
        e.diffuse_intensity().times(diffuse_color),
        e.specular_intensity().times(e.color),
    )
}

/// K_amb ⊙ (a + Σ a_i): the constant ambient coefficient.
pub fn ambient_coefficient(scene: &Scene) -> Rgb {
    let k_amb = match scene.ambient_model {
        AmbientModel::Diffuse => scene.material.kd,
        AmbientModel::Opengl => scene.material.ka,
    };
    let total = scene
        .lights
        .iter()
        .fold(scene.ambient, |acc, l| acc.plus(l.emitter().ambient));
    k_amb.times(total)
}

fn scene_specular(model: SpecularModel) -> SpecularVariant {
    match model {
        SpecularModel::Phong => SpecularVariant::Phong,
        SpecularModel::PhongLight => SpecularVariant::PhongLight,
        SpecularModel::Blinn => SpecularVariant::Blinn,
    }
}

impl Plan {
    /// Analyses `scene`; with `full`, nothing is left out.
    pub fn new(scene: &Scene, full: bool) -> Plan {
        let m = &scene.material;
        if full {
            return Plan {
                variant: VariantKey {
                    specular: scene_specular(scene.specular_model),
                    diffuse: true,
                    ambient: true,
                    emission: true,
                    positions: true,
                    compensated: scene.lights.len() >= COMPENSATE_FROM_LIGHTS,
                },
                lights: (0..scene.lights.len()).collect(),
                positions: true,
                albedo: true,
                left_out: Vec::new(),
                full: true,
            };
        }
        let mut left_out = Vec::new();
        let mut lights = Vec::new();
        let mut any_diffuse = false;
        let mut any_specular = false;
        let mut any_point = false;
        for (i, light) in scene.lights.iter().enumerate() {
            let (d, s) = light_weights(scene, light);
            let feeds_diffuse = !m.kd.is_zero() && !d.is_zero();
            let feeds_specular = !m.ks.is_zero() && !s.is_zero();
            if feeds_diffuse || feeds_specular {
                lights.push(i);
                any_diffuse |= feeds_diffuse;
                any_specular |= feeds_specular;
                any_point |= matches!(light, Light::Point { .. });
            }
        }
        let dropped = scene.lights.len() - lights.len();
        if dropped > 0 {
            left_out.push(format!("lights:{dropped} zero intensity"));
        }
        let ambient = !ambient_coefficient(scene).is_zero();
        let emission = !m.emission.is_zero();
        let specular = if any_specular {
            scene_specular(scene.specular_model)
        } else {
            SpecularVariant::None
        };
        let positions = any_specular || any_point;
        let variant = VariantKey {
            specular,
            diffuse: any_diffuse,
            ambient,
            emission,
            positions,
            compensated: lights.len() >= COMPENSATE_FROM_LIGHTS,
        };
        for (kept, name) in [
            (any_specular, "specular"),
            (any_diffuse, "diffuse"),
            (ambient, "ambient"),
            (emission, "emission"),
            (positions, "positions"),
            (variant.reads_albedo(), "albedo"),
        ] {
            if !kept {
                left_out.push(name.to_string());
            }
        }
        Plan {
            variant,
            lights,
            positions,
            albedo: variant.reads_albedo(),
            left_out,
            full: false,
        }
    }
}
