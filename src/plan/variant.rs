//! The shader variants a plan can ask for: one key per specialisation of
//! `shaders/shade.wgsl`, which both f32 backends also follow.

use serde::Serialize;
use std::fmt;

/// How an f32 backend adds up the light sums. Every scheme is held to the same
/// derived bound; they differ in error and time (`illum bench`, BENCHMARKS.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SumScheme {
    /// Plain f32 sums.
    Plain,
    /// Neumaier's compensated sums (the plan's choice from
    /// [`COMPENSATE_FROM_LIGHTS`] lights where some light has a range or feeds no
    /// term).
    Compensated,
    /// Plain f32 partial sums of [`SUM_BLOCK`] lights, added into the total. A block
    /// is a fixed run of the scene's light indices, whichever lights the plan or a
    /// culled list leaves out.
    Blocked,
    /// Blocked sums whose block sums are added into the total by Neumaier's method
    /// (the plan's choice from [`COMPENSATE_FROM_LIGHTS`] lights where it lists every
    /// light of the scene).
    CompensatedBlocks,
}

impl SumScheme {
    pub const ALL: [SumScheme; 4] = [
        SumScheme::Plain,
        SumScheme::Compensated,
        SumScheme::Blocked,
        SumScheme::CompensatedBlocks,
    ];
}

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
    /// How light sums are added up.
    pub sums: SumScheme,
    /// Some light has attenuation, a spot cone or a range.
    pub falloff: bool,
    /// Some light with falloff has an ambient part (so ambient varies per pixel).
    pub light_ambient: bool,
    /// The attenuation and spot models the lights use ([`falloff_bits`]): the shader
    /// evaluates only these (`FALLOFF_MODELS`). Empty with falloff when the lights'
    /// only falloff is a range; [`falloff_bits::ALL`] for a plan that keeps everything.
    pub falloff_models: u8,
    /// Per-pixel material layers read ([`crate::gbuffer::layer_bits`]).
    pub material: u8,
    pub ambient_source: AmbientSource,
    /// Per-tile light lists ([`crate::cull`]) instead of every light at every pixel.
    pub culled: bool,
    /// The final combination is formed overflow-safe (mantissa and exponent, see
    /// `crate::cpu::combine`). Off when the plan proves that no product or sum of it
    /// can overflow f32; the plain products and sums are then the same numbers.
    pub safe_combine: bool,
    /// The scene's shininess f where the shader takes s^f by repeated squaring
    /// ([`integer_shininess`]): an integer in 1..=[`MAX_INTEGER_SHININESS`] with no
    /// shininess layer read; 0 where it takes exp2(f·log2 s).
    pub integer_shininess: u32,
}

/// The largest shininess taken by repeated squaring (nine squarings at most), on the
/// GPU and, pixel by pixel, on the fast CPU backend.
pub const MAX_INTEGER_SHININESS: u32 = 512;

/// `f` where s^f is taken by repeated squaring (an integer in
/// 1..=[`MAX_INTEGER_SHININESS`]), else 0. Within γ(f − 1) ≈ (f − 1)·u of s^f, inside
/// what the bound allows pow (the proof at `integer_power_v` in
/// `src/cpu/fast/math.rs`; Vulkan rounds products correctly, as the CPU does).
pub fn integer_shininess(f: f32) -> u32 {
    if (1.0..=MAX_INTEGER_SHININESS as f32).contains(&f) && f.fract() == 0.0 {
        f as u32
    } else {
        0
    }
}

/// The falloff models a variant evaluates ([`VariantKey::falloff_models`]), bits of the
/// shader's `FALLOFF_MODELS`.
pub mod falloff_bits {
    pub const OPENGL_ATTENUATION: u8 = 1;
    pub const GLTF_ATTENUATION: u8 = 2;
    pub const OPENGL_SPOT: u8 = 4;
    pub const GLTF_SPOT: u8 = 8;
    pub const ALL: u8 = OPENGL_ATTENUATION | GLTF_ATTENUATION | OPENGL_SPOT | GLTF_SPOT;
    /// Each bit with the name plans list it by when they leave it out.
    pub const NAMED: [(u8, &str); 4] = [
        (OPENGL_ATTENUATION, "opengl-attenuation"),
        (GLTF_ATTENUATION, "gltf-attenuation"),
        (OPENGL_SPOT, "opengl-spot"),
        (GLTF_SPOT, "gltf-spot"),
    ];
}

/// Lights per partial sum of a blocked variant: the GPU's light group
/// ([`crate::shader::LIGHT_GROUP`]), so that where the plan lists every light each
/// group of the grouped loop is one block ([`crate::shader::LightLoop::GroupedBlocks`]).
pub const SUM_BLOCK: u32 = 8;

/// Light counts from which the plan asks for compensated sums: below it, plain f32
/// sums already meet the tolerance's γ(n) term with room to spare. (The default is on
/// `illum bench`'s Pareto front of time, max relative and relative-L2 error at 1, 16,
/// 256 and 4,096 lights on both backends: BENCHMARKS.md.)
pub const COMPENSATE_FROM_LIGHTS: usize = 16;

impl VariantKey {
    /// Whether a plan can request this key: every flag that needs another is
    /// accompanied by it, and no layer is read that no term uses.
    pub fn is_valid(&self) -> bool {
        use crate::gbuffer::layer_bits::*;
        let has = |bit: u8| self.material & bit != 0;
        let specular = self.specular != SpecularVariant::None;
        (!self.light_ambient || (self.falloff && self.ambient))
            && self.falloff_models & !falloff_bits::ALL == 0
            && (self.falloff || self.falloff_models == 0)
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
            && self.integer_shininess <= MAX_INTEGER_SHININESS
            && (self.integer_shininess == 0 || (specular && !has(SHININESS)))
    }

    /// Every variant a plan can request, each with the exp2 power
    /// (`integer_shininess` 0): a plan's integer shininess is the same code with its
    /// own constant in the shader's loop of squarings.
    pub fn all() -> Vec<VariantKey> {
        let mut keys = Vec::new();
        for specular in [
            SpecularVariant::None,
            SpecularVariant::Phong,
            SpecularVariant::PhongLight,
            SpecularVariant::Blinn,
        ] {
            for (bits, sums) in (0..256u32).flat_map(|b| SumScheme::ALL.map(|s| (b, s))) {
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
                            sums,
                            falloff: bits & 32 != 0,
                            light_ambient: bits & 64 != 0,
                            // Every model: the subsets are the same code with some
                            // branches gone, tested against this set bit for bit
                            // (tests/many_lights.rs), not case by case.
                            falloff_models: if bits & 32 != 0 { falloff_bits::ALL } else { 0 },
                            material,
                            ambient_source,
                            culled: bits & 16 != 0,
                            safe_combine: bits & 128 != 0,
                            integer_shininess: 0,
                        };
                        if key.is_valid() {
                            keys.push(key);
                        }
                    }
                }
            }
        }
        keys
    }

    /// Whether some light sum takes Neumaier's steps (every light's, or every
    /// block's): the shader's float operations must then not be contracted.
    pub fn compensated(&self) -> bool {
        matches!(
            self.sums,
            SumScheme::Compensated | SumScheme::CompensatedBlocks
        )
    }

    /// Whether light sums are blocked (plainly or with compensated blocks).
    pub fn blocked(&self) -> bool {
        matches!(self.sums, SumScheme::Blocked | SumScheme::CompensatedBlocks)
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
        match self.sums {
            SumScheme::Plain => {}
            SumScheme::Compensated => f.write_str("-kahan")?,
            SumScheme::Blocked => f.write_str("-blocked")?,
            SumScheme::CompensatedBlocks => f.write_str("-kblocks")?,
        }
        if self.falloff {
            f.write_str(if self.light_ambient {
                "-falloff+amb"
            } else {
                "-falloff"
            })?;
            if self.falloff_models != falloff_bits::ALL {
                write!(f, ":{}", self.falloff_models)?;
            }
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
        if self.safe_combine {
            f.write_str("-safe")?;
        }
        if self.integer_shininess != 0 {
            write!(f, "-pow{}", self.integer_shininess)?;
        }
        Ok(())
    }
}
