//! The JSON forms of lights, attenuation and spots, and their conversions: what
//! the file says is checked here, so the in-memory types hold one meaning each.

use serde::{Deserialize, Serialize};

use super::{Attenuation, Emitter, Falloff, Light, Rgb, Spot};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
enum LightKind {
    Point,
    Directional,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
enum AttenuationModel {
    Opengl,
    Gltf,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AttenuationFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    model: Option<AttenuationModel>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    constant: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    linear: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    quadratic: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    range: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpotFile {
    direction: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cutoff_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    exponent: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    inner_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    outer_deg: Option<f64>,
}

impl TryFrom<AttenuationFile> for Attenuation {
    type Error = String;
    fn try_from(a: AttenuationFile) -> std::result::Result<Self, String> {
        let gl = a.constant.is_some() || a.linear.is_some() || a.quadratic.is_some();
        match a.model {
            Some(AttenuationModel::Gltf) if gl => Err(
                "attenuation: the gltf model takes only `range`, not constant/linear/quadratic"
                    .into(),
            ),
            Some(AttenuationModel::Gltf) => Ok(Attenuation::Gltf { range: a.range }),
            _ if a.range.is_some() => Err(
                "attenuation: `range` belongs to the gltf model (or to the light itself)".into(),
            ),
            Some(AttenuationModel::Opengl) | None if gl => Ok(Attenuation::OpenGl {
                constant: a.constant.unwrap_or(1.0),
                linear: a.linear.unwrap_or(0.0),
                quadratic: a.quadratic.unwrap_or(0.0),
            }),
            _ => Err("attenuation: give constant/linear/quadratic, or \"model\": \"gltf\"".into()),
        }
    }
}

impl From<Attenuation> for Option<AttenuationFile> {
    fn from(a: Attenuation) -> Self {
        match a {
            Attenuation::None => None,
            Attenuation::OpenGl {
                constant,
                linear,
                quadratic,
            } => Some(AttenuationFile {
                model: None,
                constant: Some(constant),
                linear: Some(linear),
                quadratic: Some(quadratic),
                range: None,
            }),
            Attenuation::Gltf { range } => Some(AttenuationFile {
                model: Some(AttenuationModel::Gltf),
                range,
                ..Default::default()
            }),
        }
    }
}

impl TryFrom<SpotFile> for Spot {
    type Error = String;
    fn try_from(f: SpotFile) -> std::result::Result<Self, String> {
        let gl = f.cutoff_deg.is_some() || f.exponent.is_some();
        let gltf = f.inner_deg.is_some() || f.outer_deg.is_some();
        match (gl, gltf) {
            (true, true) => Err(
                "spot: give cutoff_deg/exponent (OpenGL) or inner_deg/outer_deg (glTF), not both"
                    .into(),
            ),
            (true, false) => Ok(Spot::OpenGl {
                direction: f.direction,
                cutoff_deg: f
                    .cutoff_deg
                    .ok_or("spot: an OpenGL spot needs `cutoff_deg`")?,
                exponent: f.exponent.unwrap_or(0.0),
            }),
            (false, true) => Ok(Spot::Gltf {
                direction: f.direction,
                inner_deg: f.inner_deg.unwrap_or(0.0),
                outer_deg: f.outer_deg.ok_or("spot: a glTF spot needs `outer_deg`")?,
            }),
            (false, false) => Err(
                "spot: give cutoff_deg (OpenGL) or outer_deg (glTF) besides the direction".into(),
            ),
        }
    }
}

impl From<Spot> for SpotFile {
    fn from(s: Spot) -> SpotFile {
        match s {
            Spot::OpenGl {
                direction,
                cutoff_deg,
                exponent,
            } => SpotFile {
                direction,
                cutoff_deg: Some(cutoff_deg),
                exponent: Some(exponent),
                inner_deg: None,
                outer_deg: None,
            },
            Spot::Gltf {
                direction,
                inner_deg,
                outer_deg,
            } => SpotFile {
                direction,
                cutoff_deg: None,
                exponent: None,
                inner_deg: Some(inner_deg),
                outer_deg: Some(outer_deg),
            },
        }
    }
}

/// A light as written in the file: one flat object, strictly checked.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LightFile {
    #[serde(rename = "type")]
    kind: LightKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    position: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    direction: Option<[f64; 3]>,
    #[serde(default = "one")]
    color: Rgb,
    #[serde(default = "unit")]
    intensity: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    diffuse: Option<Rgb>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    specular: Option<Rgb>,
    #[serde(default)]
    ambient: Rgb,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    attenuation: Option<AttenuationFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    spot: Option<SpotFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    range: Option<f64>,
}

fn one() -> Rgb {
    Rgb::ONE
}
fn unit() -> f64 {
    1.0
}

impl TryFrom<LightFile> for Light {
    type Error = String;
    fn try_from(f: LightFile) -> std::result::Result<Light, String> {
        let emitter = Emitter {
            color: f.color,
            intensity: f.intensity,
            diffuse: f.diffuse,
            specular: f.specular,
            ambient: f.ambient,
        };
        let falloff = Falloff {
            attenuation: f
                .attenuation
                .map(Attenuation::try_from)
                .transpose()?
                .unwrap_or_default(),
            spot: f.spot.map(Spot::try_from).transpose()?,
            range: f.range,
        };
        match (f.kind, f.position, f.direction) {
            (LightKind::Point, Some(position), None) => Ok(Light::Point {
                position,
                emitter,
                falloff,
            }),
            (LightKind::Directional, None, Some(direction)) if falloff.is_none() => {
                Ok(Light::Directional { direction, emitter })
            }
            (LightKind::Directional, None, Some(_)) => Err(
                "a directional light has no attenuation, spot or range (use a point light)".into(),
            ),
            (LightKind::Point, _, Some(_)) => {
                Err("a point light has a `position`, not a `direction`".into())
            }
            (LightKind::Point, None, None) => Err("a point light needs a `position`".into()),
            (LightKind::Directional, Some(_), _) => {
                Err("a directional light has a `direction`, not a `position`".into())
            }
            (LightKind::Directional, None, None) => {
                Err("a directional light needs a `direction`".into())
            }
        }
    }
}

impl From<Light> for LightFile {
    fn from(l: Light) -> LightFile {
        let (kind, position, direction, e, falloff) = match l {
            Light::Point {
                position,
                emitter,
                falloff,
            } => (LightKind::Point, Some(position), None, emitter, falloff),
            Light::Directional { direction, emitter } => (
                LightKind::Directional,
                None,
                Some(direction),
                emitter,
                Falloff::default(),
            ),
        };
        LightFile {
            kind,
            position,
            direction,
            color: e.color,
            intensity: e.intensity,
            diffuse: e.diffuse,
            specular: e.specular,
            ambient: e.ambient,
            attenuation: falloff.attenuation.into(),
            spot: falloff.spot.map(SpotFile::from),
            range: falloff.range,
        }
    }
}
