//! The scene: viewer, material, lights and the model's options, as read from JSON.
//!
//! Parsing is strict: unknown keys are errors, and every error names the key
//! (`lights[2].intensity`), so a typo never silently falls back to a default.

use serde::{Deserialize, Serialize};
use std::fmt;

use crate::error::{Error, Result};

/// Largest coordinate magnitude accepted anywhere. Keeps every difference of two
/// coordinates finite in f32 and inside the range where Vulkan bounds the error of
/// division (|y| in [2^-126, 2^126]).
pub const MAX_COORDINATE: f64 = 1e30;

/// An RGB triple, written in JSON as a number (grey) or `[r, g, b]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(into = "[f64; 3]")]
pub struct Rgb(pub [f64; 3]);

impl Rgb {
    pub const ZERO: Rgb = Rgb([0.0; 3]);
    pub const ONE: Rgb = Rgb([1.0; 3]);

    pub fn grey(v: f64) -> Rgb {
        Rgb([v; 3])
    }
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|&c| c == 0.0)
    }
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|c| c.is_finite())
    }
    pub fn times(self, o: Rgb) -> Rgb {
        Rgb([self.0[0] * o.0[0], self.0[1] * o.0[1], self.0[2] * o.0[2]])
    }
    pub fn plus(self, o: Rgb) -> Rgb {
        Rgb([self.0[0] + o.0[0], self.0[1] + o.0[1], self.0[2] + o.0[2]])
    }
    pub fn scale(self, s: f64) -> Rgb {
        Rgb(self.0.map(|c| c * s))
    }
}

impl From<Rgb> for [f64; 3] {
    fn from(c: Rgb) -> Self {
        c.0
    }
}

impl Default for Rgb {
    fn default() -> Self {
        Rgb::ZERO
    }
}

impl<'de> Deserialize<'de> for Rgb {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct RgbVisitor;
        impl<'de> serde::de::Visitor<'de> for RgbVisitor {
            type Value = Rgb;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or an array [r, g, b]")
            }
            fn visit_f64<E>(self, v: f64) -> std::result::Result<Rgb, E> {
                Ok(Rgb::grey(v))
            }
            fn visit_i64<E>(self, v: i64) -> std::result::Result<Rgb, E> {
                Ok(Rgb::grey(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> std::result::Result<Rgb, E> {
                Ok(Rgb::grey(v as f64))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> std::result::Result<Rgb, A::Error> {
                let mut c = [0.0; 3];
                for (k, slot) in c.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(k, &self))?;
                }
                if seq.next_element::<f64>()?.is_some() {
                    return Err(serde::de::Error::invalid_length(4, &self));
                }
                Ok(Rgb(c))
            }
        }
        d.deserialize_any(RgbVisitor)
    }
}

/// Which coefficient scales the ambient term.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AmbientModel {
    /// K_amb = kd (the course model: ambient light is diffusely reflected).
    #[default]
    Diffuse,
    /// K_amb = ka (OpenGL's separate ambient coefficient).
    Opengl,
}

/// Which vector pair the specular highlight is measured with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SpecularModel {
    /// max(R_E·L, 0), R_E = 2(E·N)N − E.
    #[default]
    #[serde(rename = "phong")]
    Phong,
    /// max(R_L·E, 0), R_L = 2(L·N)N − L.
    #[serde(rename = "phong-light")]
    PhongLight,
    /// max(N·H, 0), H = (E+L)/|E+L|.
    #[serde(rename = "blinn")]
    Blinn,
}

/// The surface's coefficients, uniform over the image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    pub kd: Rgb,
    pub ks: Rgb,
    pub ka: Rgb,
    pub emission: Rgb,
    pub shininess: f64,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            kd: Rgb::ONE,
            ks: Rgb::ZERO,
            ka: Rgb::ZERO,
            emission: Rgb::ZERO,
            shininess: 1.0,
        }
    }
}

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
}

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
struct LightFile {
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

/// Everything but the G-buffer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The viewer; E = normalize(eye − P).
    pub eye: [f64; 3],
    #[serde(default)]
    pub ambient: Rgb,
    #[serde(default)]
    pub ambient_model: AmbientModel,
    #[serde(default)]
    pub specular_model: SpecularModel,
    /// When true, the light's colour tints the diffuse term too.
    #[serde(default)]
    pub diffuse_light_color: bool,
    #[serde(default)]
    pub material: Material,
    #[serde(default)]
    pub lights: Vec<Light>,
}

impl Scene {
    /// Parses and validates a scene from JSON text. `origin` names the source in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Scene> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let scene: Scene = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            Error::Scene {
                origin: origin.into(),
                key: if key == "." {
                    "(top level)".into()
                } else {
                    key
                },
                message: e.into_inner().to_string(),
            }
        })?;
        scene.validate().map_err(|e| e.in_scene_file(origin))?;
        Ok(scene)
    }

    /// Reads a scene file.
    /// Files over [`crate::io::JSON_CAP`] are refused before reading.
    pub fn from_file(path: &std::path::Path) -> Result<Scene> {
        let bytes = crate::io::read_capped(path, crate::io::JSON_CAP, "a scene file")?;
        let text = String::from_utf8(bytes).map_err(|e| Error::Io {
            path: path.into(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        })?;
        Scene::from_json(&text, &path.display().to_string())
    }

    /// Checks values serde cannot: finiteness, signs, zero directions.
    pub fn validate(&self) -> Result<()> {
        check_point("eye", &self.eye)?;
        check_rgb("ambient", &self.ambient)?;
        let m = &self.material;
        check_rgb("material.kd", &m.kd)?;
        check_rgb("material.ks", &m.ks)?;
        check_rgb("material.ka", &m.ka)?;
        check_rgb("material.emission", &m.emission)?;
        if !m.shininess.is_finite() || m.shininess < 0.0 {
            return Err(Error::scene(
                "material.shininess",
                format!("must be a finite number >= 0, got {}", m.shininess),
            ));
        }
        for (i, light) in self.lights.iter().enumerate() {
            let key = |k: &str| format!("lights[{i}].{k}");
            match light {
                Light::Point {
                    position, falloff, ..
                } => {
                    check_point(&key("position"), position)?;
                    check_falloff(&key(""), falloff)?;
                }
                Light::Directional { direction, .. } => {
                    check_direction(&key("direction"), direction)?;
                }
            }
            let e = light.emitter();
            check_rgb(&key("color"), &e.color)?;
            if !e.intensity.is_finite() || e.intensity.abs() > f32::MAX as f64 {
                return Err(Error::scene(
                    key("intensity"),
                    format!("must be finite and fit in f32, got {}", e.intensity),
                ));
            }
            if let Some(d) = &e.diffuse {
                check_rgb(&key("diffuse"), d)?;
            }
            if let Some(s) = &e.specular {
                check_rgb(&key("specular"), s)?;
            }
            check_rgb(&key("ambient"), &e.ambient)?;
        }
        Ok(())
    }
}

fn check_falloff(prefix: &str, f: &Falloff) -> Result<()> {
    let key = |k: &str| format!("{prefix}{k}");
    let non_negative = |k: &str, v: f64| -> Result<()> {
        if !v.is_finite() || v < 0.0 {
            return Err(Error::scene(
                key(k),
                format!("must be finite and >= 0, got {v}"),
            ));
        }
        Ok(())
    };
    let positive = |k: &str, v: f64| -> Result<()> {
        if !v.is_finite() || v <= 0.0 {
            return Err(Error::scene(
                key(k),
                format!("must be finite and > 0, got {v}"),
            ));
        }
        Ok(())
    };
    if let Some(r) = f.range {
        positive("range", r)?;
    }
    match f.attenuation {
        Attenuation::None => {}
        Attenuation::OpenGl {
            constant,
            linear,
            quadratic,
        } => {
            non_negative("attenuation.constant", constant)?;
            non_negative("attenuation.linear", linear)?;
            non_negative("attenuation.quadratic", quadratic)?;
            if constant == 0.0 && linear == 0.0 && quadratic == 0.0 {
                return Err(Error::scene(
                    key("attenuation"),
                    "constant, linear and quadratic are all 0 (division by zero)",
                ));
            }
        }
        Attenuation::Gltf { range } => {
            if let Some(r) = range {
                positive("attenuation.range", r)?;
            }
        }
    }
    match f.spot {
        None => {}
        Some(Spot::OpenGl {
            direction,
            cutoff_deg,
            exponent,
        }) => {
            check_direction(&key("spot.direction"), &direction)?;
            if !(cutoff_deg.is_finite() && (0.0..=90.0).contains(&cutoff_deg)
                || cutoff_deg == 180.0)
            {
                return Err(Error::scene(
                    key("spot.cutoff_deg"),
                    format!("must be in [0, 90] or exactly 180 (as in OpenGL), got {cutoff_deg}"),
                ));
            }
            non_negative("spot.exponent", exponent)?;
        }
        Some(Spot::Gltf {
            direction,
            inner_deg,
            outer_deg,
        }) => {
            check_direction(&key("spot.direction"), &direction)?;
            if !(outer_deg.is_finite() && outer_deg > 0.0 && outer_deg <= 90.0) {
                return Err(Error::scene(
                    key("spot.outer_deg"),
                    format!("must be in (0, 90], got {outer_deg}"),
                ));
            }
            if !(inner_deg.is_finite() && inner_deg >= 0.0 && inner_deg < outer_deg) {
                return Err(Error::scene(
                    key("spot.inner_deg"),
                    format!("must be in [0, outer_deg), got {inner_deg}"),
                ));
            }
        }
    }
    Ok(())
}

fn check_direction(key: &str, d: &[f64; 3]) -> Result<()> {
    check_point(key, d)?;
    if d.iter().all(|&c| c == 0.0) {
        return Err(Error::scene(key, "must not be zero"));
    }
    Ok(())
}

fn check_point(key: &str, p: &[f64; 3]) -> Result<()> {
    if p.iter().any(|c| !c.is_finite() || c.abs() > MAX_COORDINATE) {
        return Err(Error::scene(
            key,
            format!("coordinates must be finite and within ±{MAX_COORDINATE:e}, got {p:?}"),
        ));
    }
    Ok(())
}

fn check_rgb(key: &str, c: &Rgb) -> Result<()> {
    // f32 is what every fast backend stores; a value that does not fit is an error
    // here, not an infinity later.
    if !c.is_finite() || c.0.iter().any(|v| v.abs() > f32::MAX as f64) {
        return Err(Error::scene(
            key,
            format!("must be finite and fit in f32, got {:?}", c.0),
        ));
    }
    Ok(())
}
