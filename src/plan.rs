//! Scene analysis: what this scene needs, so that every backend does only the work
//! that can change the result.
//!
//! A term is left out only when it is exactly zero for every pixel (a zero
//! coefficient, or no light that feeds it); a light only when it contributes exactly
//! zero to every term. Leaving such work out changes nothing but the time. `full`
//! plans keep everything, for comparison.

use serde::Serialize;
use std::fmt;

use crate::scene::{AmbientModel, Light, Scene, SpecularModel};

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

/// Where the ambient coefficient K_amb comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum AmbientSource {
    /// The scene's kd or ka (a push constant).
    Constant,
    /// The per-pixel kd layer (ambient model "diffuse").
    KdLayer,
    /// The per-pixel ka layer (ambient model "opengl").
    KaLayer,
}

impl AmbientSource {
    pub fn shader_code(self) -> u32 {
        match self {
            AmbientSource::Constant => 0,
            AmbientSource::KdLayer => 1,
            AmbientSource::KaLayer => 2,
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
    /// Blocked light sums: plain f32 partial sums of [`SUM_BLOCK`] lights, added into
    /// the total (an alternative to compensation that `illum bench` measures).
    pub blocked: bool,
    /// Some light has attenuation, a spot cone or a range.
    pub falloff: bool,
    /// Some light with falloff has an ambient part (so ambient varies per pixel).
    pub light_ambient: bool,
    /// Per-pixel material layers read ([`crate::gbuffer::layer_bits`]).
    pub material: u8,
    pub ambient_source: AmbientSource,
    /// Per-tile light lists ([`crate::cull`]) instead of every light at every pixel.
    pub culled: bool,
}

/// Lights per partial sum of a blocked variant.
pub const SUM_BLOCK: u32 = 32;

/// Light counts from which the plan asks for compensated sums: below it, plain f32
/// sums already meet the tolerance's γ(n) term with room to spare.
pub const COMPENSATE_FROM_LIGHTS: usize = 16;

impl VariantKey {
    /// Whether a plan can request this key: every flag that needs another is
    /// accompanied by it, and no layer is read that no term uses.
    pub fn is_valid(&self) -> bool {
        use crate::gbuffer::layer_bits::*;
        let has = |bit: u8| self.material & bit != 0;
        let specular = self.specular != SpecularVariant::None;
        !(self.compensated && self.blocked)
            && (!self.light_ambient || (self.falloff && self.ambient))
            && self.material < 32
            && match self.ambient_source {
                AmbientSource::Constant => !has(KA),
                AmbientSource::KdLayer => self.ambient && has(KD) && !has(KA),
                AmbientSource::KaLayer => self.ambient && has(KA),
            }
            && (!has(KD) || self.diffuse || self.ambient_source == AmbientSource::KdLayer)
            && (!has(KS) || specular)
            && (!has(SHININESS) || specular)
            && (!has(EMISSION) || self.emission)
    }

    /// Every variant a plan can request.
    pub fn all() -> Vec<VariantKey> {
        let mut keys = Vec::new();
        for specular in [
            SpecularVariant::None,
            SpecularVariant::Phong,
            SpecularVariant::PhongLight,
            SpecularVariant::Blinn,
        ] {
            for bits in 0..1024u32 {
                for material in 0..32u8 {
                    for ambient_source in [
                        AmbientSource::Constant,
                        AmbientSource::KdLayer,
                        AmbientSource::KaLayer,
                    ] {
                        let key = VariantKey {
                            specular,
                            diffuse: bits & 1 != 0,
                            ambient: bits & 2 != 0,
                            emission: bits & 4 != 0,
                            positions: bits & 8 != 0,
                            compensated: bits & 16 != 0,
                            falloff: bits & 32 != 0,
                            light_ambient: bits & 64 != 0,
                            material,
                            ambient_source,
                            culled: bits & 256 != 0,
                            blocked: bits & 512 != 0,
                        };
                        if bits & 128 == 0 && key.is_valid() {
                            keys.push(key);
                        }
                    }
                }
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
            "{spec}-d{}-a{}-e{}-p{}",
            self.diffuse as u8, self.ambient as u8, self.emission as u8, self.positions as u8,
        )?;
        if self.compensated {
            f.write_str("-kahan")?;
        }
        if self.blocked {
            f.write_str("-blocked")?;
        }
        if self.falloff {
            f.write_str(if self.light_ambient {
                "-falloff+amb"
            } else {
                "-falloff"
            })?;
        }
        if self.material != 0 {
            write!(f, "-m{}", self.material)?;
        }
        match self.ambient_source {
            AmbientSource::Constant => {}
            AmbientSource::KdLayer => f.write_str("-kamb:kd")?,
            AmbientSource::KaLayer => f.write_str("-kamb:ka")?,
        }
        if self.culled {
            f.write_str("-tiled")?;
        }
        Ok(())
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
    /// The material layers of the G-buffer this plan was made for.
    pub layers_available: u8,
    /// Per-tile light lists, when culling pays ([`VariantKey::culled`]).
    #[serde(skip)]
    pub tiles: Option<crate::cull::TileLists>,
}

/// Tiled culling is used when it removes at least this fraction of pixel-light pairs.
pub const CULL_WHEN_SAVING: f64 = 0.2;

fn scene_specular(model: SpecularModel) -> SpecularVariant {
    match model {
        SpecularModel::Phong => SpecularVariant::Phong,
        SpecularModel::PhongLight => SpecularVariant::PhongLight,
        SpecularModel::Blinn => SpecularVariant::Blinn,
    }
}

impl Plan {
    /// Analyses `scene` for a G-buffer without material layers; with `full`,
    /// nothing is left out.
    pub fn new(scene: &Scene, full: bool) -> Plan {
        Plan::with_layers(scene, 0, full)
    }

    /// Analyses `scene` for `gbuffer`: its material layers can switch terms on, and
    /// its positions let lights out of range be left out, globally and per tile.
    pub fn for_gbuffer(scene: &Scene, gbuffer: &crate::GBuffer, full: bool) -> Plan {
        let mut plan = Plan::with_layers(scene, gbuffer.materials().present(), full);
        if full || plan.lights.is_empty() {
            return plan;
        }
        if let Some((lo, hi)) = crate::cull::gbuffer_bounds(gbuffer) {
            let before = plan.lights.len();
            plan.lights
                .retain(|&i| crate::cull::reaches_box(&scene.lights[i], lo, hi));
            let dropped = before - plan.lights.len();
            if dropped > 0 {
                plan.left_out.push(format!("lights:{dropped} out of range"));
            }
        }
        if plan.positions && plan.lights.len() >= 2 {
            let ambient_in_play = plan.variant.light_ambient;
            let tiles = crate::cull::build(scene, gbuffer, &plan.lights, ambient_in_play);
            let saved = tiles.pixel_lights_unculled - tiles.pixel_lights;
            if saved as f64 >= CULL_WHEN_SAVING * tiles.pixel_lights_unculled as f64 && saved > 0 {
                plan.left_out.push(format!(
                    "pixel-lights:{saved} of {} culled by tile",
                    tiles.pixel_lights_unculled
                ));
                plan.variant.culled = true;
                plan.tiles = Some(tiles);
            }
        }
        plan
    }

    /// Analyses `scene` for a G-buffer holding the material layers `layers`.
    pub fn with_layers(scene: &Scene, layers: u8, full: bool) -> Plan {
        use crate::gbuffer::layer_bits::*;
        let m = &scene.material;
        let has = |bit: u8| layers & bit != 0;
        let kd_any = !m.kd.is_zero() || has(KD);
        let ks_any = !m.ks.is_zero() || has(KS);
        let k_amb_any = match scene.ambient_model {
            AmbientModel::Diffuse => kd_any,
            AmbientModel::Opengl => !m.ka.is_zero() || has(KA),
        };
        let ambient_source = |ambient: bool| match scene.ambient_model {
            AmbientModel::Diffuse if ambient && has(KD) => AmbientSource::KdLayer,
            AmbientModel::Opengl if ambient && has(KA) => AmbientSource::KaLayer,
            _ => AmbientSource::Constant,
        };
        // By the scene's light count, so that planned and --full runs sum alike.
        let compensated = scene.lights.len() >= COMPENSATE_FROM_LIGHTS;
        if full {
            let variant = VariantKey {
                specular: scene_specular(scene.specular_model),
                diffuse: true,
                ambient: true,
                emission: true,
                positions: true,
                compensated,
                blocked: false,
                falloff: true,
                light_ambient: true,
                material: layers
                    & if scene.ambient_model == AmbientModel::Opengl {
                        KD | KS | KA | EMISSION | SHININESS
                    } else {
                        KD | KS | EMISSION | SHININESS
                    },
                ambient_source: ambient_source(true),
                culled: false,
            };
            return Plan {
                variant,
                lights: (0..scene.lights.len()).collect(),
                positions: true,
                albedo: true,
                left_out: Vec::new(),
                full: true,
                layers_available: layers,
                tiles: None,
            };
        }
        let mut left_out = Vec::new();
        let mut lights = Vec::new();
        let (mut any_diffuse, mut any_specular, mut any_point) = (false, false, false);
        let (mut any_falloff, mut any_light_ambient) = (false, false);
        for (i, light) in scene.lights.iter().enumerate() {
            let (d, s) = scene.light_weights(light);
            let feeds_diffuse = kd_any && !d.is_zero();
            let feeds_specular = ks_any && !s.is_zero();
            let falloff = light.has_falloff();
            let feeds_ambient = falloff && k_amb_any && !light.emitter().ambient.is_zero();
            if feeds_diffuse || feeds_specular || feeds_ambient {
                lights.push(i);
                any_diffuse |= feeds_diffuse;
                any_specular |= feeds_specular;
                any_point |= matches!(light, Light::Point { .. });
                any_falloff |= falloff;
                any_light_ambient |= feeds_ambient;
            }
        }
        let dropped = scene.lights.len() - lights.len();
        if dropped > 0 {
            left_out.push(format!("lights:{dropped} zero intensity"));
        }
        let ambient = k_amb_any && (!scene.constant_ambient_light().is_zero() || any_light_ambient);
        let emission = !m.emission.is_zero() || has(EMISSION);
        let specular = if any_specular {
            scene_specular(scene.specular_model)
        } else {
            SpecularVariant::None
        };
        let positions = any_specular || any_point;
        let source = ambient_source(ambient);
        let mut material = 0;
        for (bit, used) in [
            (KD, any_diffuse || source == AmbientSource::KdLayer),
            (KS, any_specular),
            (KA, source == AmbientSource::KaLayer),
            (EMISSION, emission),
            (SHININESS, any_specular),
        ] {
            if has(bit) && used {
                material |= bit;
            }
        }
        let variant = VariantKey {
            specular,
            diffuse: any_diffuse,
            ambient,
            emission,
            positions,
            compensated,
            blocked: false,
            falloff: any_falloff,
            light_ambient: any_light_ambient && ambient,
            material,
            ambient_source: source,
            culled: false,
        };
        for (kept, name) in [
            (any_specular, "specular"),
            (any_diffuse, "diffuse"),
            (ambient, "ambient"),
            (emission, "emission"),
            (positions, "positions"),
            (variant.reads_albedo(), "albedo"),
            (any_falloff, "falloff"),
        ] {
            if !kept {
                left_out.push(name.to_string());
            }
        }
        for (bit, name) in [
            (KD, "material:kd"),
            (KS, "material:ks"),
            (KA, "material:ka"),
            (EMISSION, "material:emission"),
            (SHININESS, "material:shininess"),
        ] {
            if has(bit) && material & bit == 0 {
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
            layers_available: layers,
            tiles: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_plan_variant_is_valid_and_listed() {
        let all: std::collections::HashSet<_> = VariantKey::all().into_iter().collect();
        let scene = crate::demo::default_scene(2, 2).0;
        for layers in 0..32u8 {
            for full in [false, true] {
                for model in [AmbientModel::Diffuse, AmbientModel::Opengl] {
                    let mut s = scene.clone();
                    s.ambient_model = model;
                    let plan = Plan::with_layers(&s, layers, full);
                    assert!(plan.variant.is_valid(), "{}", plan.variant);
                    assert!(all.contains(&plan.variant), "{}", plan.variant);
                }
            }
        }
    }
}
