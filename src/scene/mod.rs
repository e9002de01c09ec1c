//! The scene: viewer, material, lights and the model's options, as read from JSON.
//!
//! Parsing is strict: unknown keys are errors, and every error names the key
//! (`lights[2].intensity`), so a typo never silently falls back to a default.

mod file;
mod light;
mod validate;

pub use light::{
    Attenuation, Emitter, Falloff, Light, Spot, MIN_ATTENUATION_DENOMINATOR, MIN_LIGHT_DISTANCE,
};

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
        let scene = match file::parse_parallel(text) {
            Some(scene) => scene,
            None => Scene::parse_naming_key(text, origin)?,
        };
        scene.validate().map_err(|e| e.in_scene_file(origin))?;
        Ok(scene)
    }

    /// Parses `text`, or fails naming the key where it went wrong.
    fn parse_naming_key(text: &str, origin: &str) -> Result<Scene> {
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
        Ok(scene)
    }

    /// Reads a scene file.
    /// Regular files over [`crate::io::SCENE_JSON_CAP`] are refused before reading;
    /// other files (pipes, devices) are cut off at [`crate::io::JSON_CAP`].
    pub fn from_file(path: &std::path::Path) -> Result<Scene> {
        let cap = crate::io::scene_cap(path);
        let bytes = crate::io::read_capped(path, cap, "a scene file")?;
        let text = String::from_utf8(bytes).map_err(|e| Error::Io {
            path: path.into(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        })?;
        Scene::from_json(&text, &path.display().to_string())
    }

    /// The light's diffuse weight Id ⊙ d_i and specular weight Is ⊙ c_i.
    pub fn light_weights(&self, light: &Light) -> (Rgb, Rgb) {
        let e = light.emitter();
        let diffuse_color = if self.diffuse_light_color {
            e.color
        } else {
            Rgb::ONE
        };
        (
            e.diffuse_intensity().times(diffuse_color),
            e.specular_intensity().times(e.color),
        )
    }

    /// K_amb: kd under the "diffuse" ambient model, ka under "opengl".
    pub fn ambient_material(&self) -> Rgb {
        match self.ambient_model {
            AmbientModel::Diffuse => self.material.kd,
            AmbientModel::Opengl => self.material.ka,
        }
    }

    /// a + Σ a_i over the lights without falloff: the ambient light that is the same
    /// at every pixel.
    pub fn constant_ambient_light(&self) -> Rgb {
        self.lights
            .iter()
            .filter(|l| !l.has_falloff())
            .fold(self.ambient, |acc, l| acc.plus(l.emitter().ambient))
    }
}

/// A digest of a scene's every value, bit for bit. A plan keeps the one of the scene
/// it was made from, so that shading another scene (or this one, changed) with it is
/// an error rather than a wrong image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Fingerprint(u64);

struct Digest(std::collections::hash_map::DefaultHasher);

impl Digest {
    fn u(&mut self, v: u64) {
        std::hash::Hasher::write_u64(&mut self.0, v);
    }
    fn f(&mut self, v: f64) {
        self.u(v.to_bits());
    }
    fn fs(&mut self, v: &[f64]) {
        v.iter().for_each(|&x| self.f(x));
    }
    fn opt(&mut self, v: Option<f64>) {
        self.u(v.is_some() as u64);
        self.f(v.unwrap_or(0.0));
    }
    fn opt_rgb(&mut self, v: &Option<Rgb>) {
        self.u(v.is_some() as u64);
        self.fs(&v.unwrap_or_default().0);
    }
    fn light(&mut self, light: &Light) {
        let e = light.emitter();
        self.fs(&e.color.0);
        self.f(e.intensity);
        self.opt_rgb(&e.diffuse);
        self.opt_rgb(&e.specular);
        self.fs(&e.ambient.0);
        match light {
            Light::Directional { direction, .. } => {
                self.u(0);
                self.fs(direction);
            }
            Light::Point {
                position, falloff, ..
            } => {
                self.u(1);
                self.fs(position);
                self.falloff(falloff);
            }
        }
    }
    fn falloff(&mut self, f: &Falloff) {
        match f.attenuation {
            Attenuation::None => self.u(0),
            Attenuation::OpenGl {
                constant,
                linear,
                quadratic,
            } => {
                self.u(1);
                self.fs(&[constant, linear, quadratic]);
            }
            Attenuation::Gltf { range } => {
                self.u(2);
                self.opt(range);
            }
        }
        match f.spot {
            None => self.u(0),
            Some(Spot::OpenGl {
                direction,
                cutoff_deg,
                exponent,
            }) => {
                self.u(1);
                self.fs(&direction);
                self.fs(&[cutoff_deg, exponent]);
            }
            Some(Spot::Gltf {
                direction,
                inner_deg,
                outer_deg,
            }) => {
                self.u(2);
                self.fs(&direction);
                self.fs(&[inner_deg, outer_deg]);
            }
        }
        self.opt(f.range);
    }
}

impl Scene {
    /// This scene's [`Fingerprint`].
    pub fn fingerprint(&self) -> Fingerprint {
        let mut d = Digest(Default::default());
        d.fs(&self.eye);
        d.fs(&self.ambient.0);
        d.u(self.ambient_model as u64);
        d.u(self.specular_model as u64);
        d.u(self.diffuse_light_color as u64);
        let m = &self.material;
        for c in [m.kd, m.ks, m.ka, m.emission] {
            d.fs(&c.0);
        }
        d.f(m.shininess);
        d.u(self.lights.len() as u64);
        for digest in light_digests(&self.lights) {
            d.u(digest);
        }
        Fingerprint(std::hash::Hasher::finish(&d.0))
    }
}

/// Lights per digest of [`light_digests`]: fixed, so that a scene's fingerprint does
/// not depend on the machine's cores.
const LIGHTS_PER_DIGEST: usize = 1 << 14;

/// One digest per [`LIGHTS_PER_DIGEST`] lights, in order, formed on every core: a
/// million lights take some 80 ms on one.
fn light_digests(lights: &[Light]) -> Vec<u64> {
    let digest = |chunk: &[Light]| {
        let mut d = Digest(Default::default());
        chunk.iter().for_each(|light| d.light(light));
        std::hash::Hasher::finish(&d.0)
    };
    let chunks: Vec<&[Light]> = lights.chunks(LIGHTS_PER_DIGEST).collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    if chunks.len() < 2 || threads == 1 {
        return chunks.into_iter().map(digest).collect();
    }
    let per = chunks.len().div_ceil(threads);
    std::thread::scope(|s| {
        let handles: Vec<_> = chunks
            .chunks(per)
            .map(|run| s.spawn(move || run.iter().map(|c| digest(c)).collect::<Vec<u64>>()))
            .collect();
        handles
            .into_iter()
            // A panic while hashing is a bug: it goes on as that panic.
            .flat_map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    })
}
