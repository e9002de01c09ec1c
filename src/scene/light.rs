//! Lights: what they emit and how their contribution falls off.

use serde::{Deserialize, Serialize};

use super::file::LightFile;
use super::Rgb;

/// What a light emits; shared by every kind of light.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Emitter {
    pub color: Rgb,
    pub intensity: f64,
    /// Diffuse intensity Id; defaults to `intensity`.
    pub diffuse: Option<Rgb>,
    /// Specular intensity Is; defaults to `intensity`.
    pub specular: Option<Rgb>,
    /// This light's ambient contribution a_i.
    pub ambient: Rgb,
}

impl Default for Emitter {
    fn default() -> Self {
        Emitter {
            color: Rgb::ONE,
            intensity: 1.0,
            diffuse: None,
            specular: None,
            ambient: Rgb::ZERO,
        }
    }
}

impl Emitter {
    /// Id, the diffuse intensity (without the light's colour).
    pub fn diffuse_intensity(&self) -> Rgb {
        self.diffuse.unwrap_or(Rgb::grey(self.intensity))
    }
    /// Is, the specular intensity (without the light's colour).
    pub fn specular_intensity(&self) -> Rgb {
        self.specular.unwrap_or(Rgb::grey(self.intensity))
    }
}

/// Distance attenuation of a point (or spot) light; d is the distance to the light,
/// clamped below at [`MIN_LIGHT_DISTANCE`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Attenuation {
    /// att = 1.
    #[default]
    None,
    /// OpenGL: att = 1 / (constant + linear·d + quadratic·d²).
    OpenGl {
        constant: f64,
        linear: f64,
        quadratic: f64,
    },
    /// glTF (KHR_lights_punctual): att = clamp(1 − (d/range)⁴, 0, 1) / d², or 1/d²
    /// without a range.
    Gltf { range: Option<f64> },
}

/// A spot cone around `direction` (where the spot points, normalised on use).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Spot {
    /// OpenGL: max(−L·ŝ, 0)^exponent inside the cone (−L·ŝ ≥ cos cutoff), 0 outside,
    /// 1 everywhere when cutoff = 180°.
    OpenGl {
        direction: [f64; 3],
        cutoff_deg: f64,
        exponent: f64,
    },
    /// glTF: the smooth cone of KHR_lights_punctual, t = clamp((−L·ŝ − cos outer) /
    /// max(cos inner − cos outer, 0.001), 0, 1), spot = t².
    Gltf {
        direction: [f64; 3],
        inner_deg: f64,
        outer_deg: f64,
    },
}

/// How a point light's contribution falls off. att and spot multiply the light's
/// diffuse, specular and ambient contributions; beyond `range` it contributes nothing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Falloff {
    pub attenuation: Attenuation,
    pub spot: Option<Spot>,
    pub range: Option<f64>,
}

impl Falloff {
    /// True when the light reaches everything at full strength (att = spot = 1).
    pub fn is_none(&self) -> bool {
        *self == Falloff::default()
    }

    /// The spot cone the light has, if any: an OpenGL cutoff of 180° is no cone at all
    /// (spot = 1 everywhere, OpenGL's rule).
    pub fn spot_cone(&self) -> Option<&Spot> {
        match &self.spot {
            Some(Spot::OpenGl {
                cutoff_deg: 180.0, ..
            }) => None,
            spot => spot.as_ref(),
        }
    }
}

/// Attenuation treats every distance below this as this (a pixel at the light gets a
/// large but finite weight).
pub const MIN_LIGHT_DISTANCE: f64 = 1e-6;

/// OpenGL attenuation's denominator kc + kl·d + kq·d² is taken as at least this, the
/// smallest normal f32: the weight then stays a finite f32 on every backend (a
/// spot's 0 never meets an infinity).
pub const MIN_ATTENUATION_DENOMINATOR: f64 = f32::MIN_POSITIVE as f64;

/// A light source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "LightFile", into = "LightFile")]
pub enum Light {
    Point {
        position: [f64; 3],
        emitter: Emitter,
        falloff: Falloff,
    },
    Directional {
        /// The direction the light travels; L = −normalize(direction).
        direction: [f64; 3],
        emitter: Emitter,
    },
}

impl Light {
    pub fn emitter(&self) -> &Emitter {
        match self {
            Light::Point { emitter, .. } | Light::Directional { emitter, .. } => emitter,
        }
    }
    pub fn emitter_mut(&mut self) -> &mut Emitter {
        match self {
            Light::Point { emitter, .. } | Light::Directional { emitter, .. } => emitter,
        }
    }

    /// Whether the light's contribution varies with distance or direction.
    pub fn has_falloff(&self) -> bool {
        matches!(self, Light::Point { falloff, .. } if !falloff.is_none())
    }
}

impl Spot {
    /// KHR_lights_punctual's smooth cone as t = clamp(cd·scale + offset, 0, 1), with
    /// cd = −L·ŝ: scale = 1 / max(cos inner − cos outer, 0.001), offset = −cos outer ·
    /// scale. `None` for OpenGL cones.
    pub fn gltf_terms(&self) -> Option<(f64, f64)> {
        match *self {
            Spot::Gltf {
                inner_deg,
                outer_deg,
                ..
            } => {
                let (ci, co) = (inner_deg.to_radians().cos(), outer_deg.to_radians().cos());
                let scale = 1.0 / (ci - co).max(0.001);
                if crate::mutants::on(crate::mutants::Mutant::GltfSpotFromInner) {
                    return Some((scale, -ci * scale));
                }
                Some((scale, -co * scale))
            }
            Spot::OpenGl { .. } => None,
        }
    }
}
