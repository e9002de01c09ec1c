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
            // Capped here, not only when shown: a 10 MB key would be held twice more.
            Error::Scene {
                origin: origin.into(),
                key: if key == "." {
                    "(top level)".into()
                } else {
                    crate::error::escaped(&key).into_owned()
                },
                message: crate::error::quoted_names_capped(&e.into_inner().to_string())
                    .into_owned(),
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

/// A mix of 64-bit words. Each step is a bijection of the state for a fixed word and
/// of the word for a fixed state (a rotation, an xor, a product with an odd constant),
/// and so is the finish: two sequences of words of one length that differ in one word
/// always digest differently.
struct Digest(u64);

impl Digest {
    fn new() -> Digest {
        Digest(0x243F_6A88_85A3_08D3)
    }
    fn u(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(26) ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
    /// splitmix64's finish: the high bits the products leave mixed reach the low ones.
    fn finish(&self) -> u64 {
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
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
        self.digest(per_run(&self.lights, |_, run| digest_run(run)))
    }

    /// Validates the scene ([`Scene::validate`], the same error for the same scene) and
    /// forms its [`Fingerprint`] in the same pass over its lights: what a plan needs of
    /// a scene it cannot know was validated.
    pub(crate) fn checked_fingerprint(&self) -> Result<Fingerprint> {
        self.check_globals()?;
        let runs = per_run(&self.lights, |first, run| {
            validate::check_lights(first, run)?;
            Ok(digest_run(run))
        });
        Ok(self.digest(runs.into_iter().collect::<Result<Vec<u64>>>()?))
    }

    /// The digest of everything but the lights, then of the lights' runs.
    fn digest(&self, runs: Vec<u64>) -> Fingerprint {
        let mut d = Digest::new();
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
        for digest in runs {
            d.u(digest);
        }
        Fingerprint(d.finish())
    }
}

/// Lights per run of [`per_run`]: fixed, so that a scene's fingerprint does not depend
/// on the machine's cores.
const LIGHTS_PER_RUN: usize = 1 << 14;

/// A run of lights' digest: four digests, light `k` into the `k % 4`th, so that the
/// chains of products run side by side, then the four into one.
fn digest_run(run: &[Light]) -> u64 {
    let mut lanes = [Digest::new(), Digest::new(), Digest::new(), Digest::new()];
    for (k, light) in run.iter().enumerate() {
        lanes[k % 4].light(light);
    }
    let mut d = Digest::new();
    lanes.iter().for_each(|lane| d.u(lane.finish()));
    d.finish()
}

/// `work` on each run of [`LIGHTS_PER_RUN`] lights (with the index of its first), in
/// order, the runs shared out over every core: a million lights take some 40 ms on one
/// to validate, and as long to digest.
fn per_run<T: Send>(lights: &[Light], work: impl Fn(usize, &[Light]) -> T + Sync) -> Vec<T> {
    let runs: Vec<(usize, &[Light])> = lights
        .chunks(LIGHTS_PER_RUN)
        .enumerate()
        .map(|(k, run)| (k * LIGHTS_PER_RUN, run))
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    if runs.len() < 2 || threads == 1 {
        return runs
            .into_iter()
            .map(|(first, run)| work(first, run))
            .collect();
    }
    let per = runs.len().div_ceil(threads);
    let work = &work;
    std::thread::scope(|s| {
        let handles: Vec<_> = runs
            .chunks(per)
            .map(|share| {
                crate::threads::spawn(s, move || {
                    share
                        .iter()
                        .map(|&(first, run)| work(first, run))
                        .collect::<Vec<T>>()
                })
            })
            .collect();
        handles
            .into_iter()
            // A panic while validating or hashing is a bug: it goes on as that panic.
            .flat_map(crate::threads::Task::join)
            .collect()
    })
}
