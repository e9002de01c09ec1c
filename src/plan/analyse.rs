//! The scene analysis: which terms, channels and lights a scene needs. A term is
//! left out only when it is exactly zero for every pixel; a light only when it
//! contributes exactly zero to every term.

use super::variant::{
    falloff_bits, integer_shininess, AmbientSource, SpecularVariant, SumScheme, VariantKey,
    COMPENSATE_FROM_LIGHTS,
};
use crate::scene::{AmbientModel, Attenuation, Light, Scene, SpecularModel, Spot};

/// The content-independent part of a plan.
pub(super) struct Analysis {
    pub variant: VariantKey,
    pub lights: Vec<usize>,
    pub positions: bool,
    pub albedo: bool,
    pub left_out: Vec<String>,
}

fn scene_specular(model: SpecularModel) -> SpecularVariant {
    match model {
        SpecularModel::Phong => SpecularVariant::Phong,
        SpecularModel::PhongLight => SpecularVariant::PhongLight,
        SpecularModel::Blinn => SpecularVariant::Blinn,
    }
}

/// The plan's light sums for `scene` whose lights feed a term where `feeds` says:
/// plain below [`COMPENSATE_FROM_LIGHTS`] lights; from there, compensated blocks where
/// the plan lists every light of the scene at its own index (no light is left out as
/// feeding nothing, none has a range to be dropped or culled by), so that the GPU's
/// grouped loop adds a block per group of lights (`LightLoop::GroupedBlocks`: 1.6×
/// fewer instructions than compensated sums at 256 lights on lavapipe, for the same
/// relative-L2 error to two digits, BENCHMARKS.md); else Neumaier's steps light by
/// light, as culled lists and lists with gaps would test for a block's end at every
/// light.
fn default_sums(scene: &Scene, feeds: impl Fn(&Light) -> bool) -> SumScheme {
    let listed_whole = || {
        scene.lights.iter().all(|light| {
            let ranged = matches!(light, Light::Point { falloff, .. } if falloff.range.is_some());
            !ranged && feeds(light)
        })
    };
    if scene.lights.len() < COMPENSATE_FROM_LIGHTS {
        SumScheme::Plain
    } else if listed_whole() {
        SumScheme::CompensatedBlocks
    } else {
        SumScheme::Compensated
    }
}

/// The variant's [`VariantKey::integer_shininess`]: the scene's shininess where the
/// specular term takes it by repeated squaring, for planned and --full runs alike.
fn integer_power(scene: &Scene, specular: SpecularVariant, material: u8) -> u32 {
    use crate::gbuffer::layer_bits::SHININESS;
    if specular == SpecularVariant::None || material & SHININESS != 0 {
        0
    } else {
        integer_shininess(scene.material.shininess as f32)
    }
}

/// What `scene` needs on a G-buffer holding the material layers `layers`, before
/// anything that depends on the G-buffer's content (range dropping, tiles).
pub(super) fn analyse(scene: &Scene, layers: u8, full: bool, sums: Option<SumScheme>) -> Analysis {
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
    // Which terms each light feeds; a light that feeds none is left out.
    let feeds = |light: &Light| {
        let (d, s) = scene.light_weights(light);
        let ambient = light.has_falloff() && k_amb_any && !light.emitter().ambient.is_zero();
        (kd_any && !d.is_zero(), ks_any && !s.is_zero(), ambient)
    };
    // By the scene alone, so that planned and --full runs sum alike.
    let sums = sums.unwrap_or_else(|| default_sums(scene, |l| feeds(l) != (false, false, false)));
    if full {
        let specular = scene_specular(scene.specular_model);
        let material = layers
            & if scene.ambient_model == AmbientModel::Opengl {
                KD | KS | KA | EMISSION | SHININESS
            } else {
                KD | KS | EMISSION | SHININESS
            };
        let variant = VariantKey {
            specular,
            diffuse: true,
            ambient: true,
            emission: true,
            positions: true,
            sums,
            falloff: true,
            light_ambient: true,
            falloff_models: falloff_bits::ALL,
            material,
            ambient_source: ambient_source(true),
            culled: false,
            safe_combine: true,
            integer_shininess: integer_power(scene, specular, material),
        };
        return Analysis {
            variant,
            lights: (0..scene.lights.len()).collect(),
            positions: true,
            albedo: true,
            left_out: Vec::new(),
        };
    }
    let mut left_out = Vec::new();
    let mut lights: Vec<usize> = Vec::new();
    let (mut any_diffuse, mut any_specular, mut any_point) = (false, false, false);
    let (mut any_falloff, mut any_light_ambient) = (false, false);
    for (i, light) in scene.lights.iter().enumerate() {
        let (feeds_diffuse, feeds_specular, feeds_ambient) = feeds(light);
        let falloff = light.has_falloff();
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
        sums,
        falloff: any_falloff,
        light_ambient: any_light_ambient && ambient,
        falloff_models: falloff_models(lights.iter().map(|&i| &scene.lights[i])),
        material,
        ambient_source: source,
        culled: false,
        safe_combine: true,
        integer_shininess: integer_power(scene, specular, material),
    };
    left_out.extend(left_out_names(&variant, layers));
    Analysis {
        variant,
        lights,
        positions,
        albedo: variant.reads_albedo(),
        left_out,
    }
}

/// The attenuation and spot models ([`falloff_bits`]) some of `lights` use: the codes
/// `kernel::pack` gives them.
pub(super) fn falloff_models<'a>(lights: impl IntoIterator<Item = &'a Light>) -> u8 {
    let mut models = 0;
    for light in lights {
        let Light::Point { falloff, .. } = light else {
            continue;
        };
        models |= match falloff.attenuation {
            Attenuation::None => 0,
            Attenuation::OpenGl { .. } => falloff_bits::OPENGL_ATTENUATION,
            Attenuation::Gltf { .. } => falloff_bits::GLTF_ATTENUATION,
        };
        models |= match falloff.spot_cone() {
            None => 0,
            Some(Spot::OpenGl { .. }) => falloff_bits::OPENGL_SPOT,
            Some(Spot::Gltf { .. }) => falloff_bits::GLTF_SPOT,
        };
    }
    models
}

/// The left-out names of the falloff models in `models`.
pub(super) fn falloff_model_names(models: u8) -> impl Iterator<Item = String> {
    falloff_bits::NAMED
        .into_iter()
        .filter(move |(bit, _)| models & bit != 0)
        .map(|(_, name)| format!("falloff:{name}"))
}

/// The names of the terms, channels and layers `variant` leaves out of a G-buffer
/// with the material `layers`.
fn left_out_names(variant: &VariantKey, layers: u8) -> Vec<String> {
    use crate::gbuffer::layer_bits::*;
    let mut left_out = Vec::new();
    for (kept, name) in [
        (variant.specular != SpecularVariant::None, "specular"),
        (variant.diffuse, "diffuse"),
        (variant.ambient, "ambient"),
        (variant.emission, "emission"),
        (variant.positions, "positions"),
        (variant.reads_albedo(), "albedo"),
        (variant.falloff, "falloff"),
    ] {
        if !kept {
            left_out.push(name.to_string());
        }
    }
    if variant.falloff {
        left_out.extend(falloff_model_names(
            falloff_bits::ALL & !variant.falloff_models,
        ));
    }
    for (bit, name) in [
        (KD, "material:kd"),
        (KS, "material:ks"),
        (KA, "material:ka"),
        (EMISSION, "material:emission"),
        (SHININESS, "material:shininess"),
    ] {
        if layers & bit != 0 && variant.material & bit == 0 {
            left_out.push(name.to_string());
        }
    }
    left_out
}
