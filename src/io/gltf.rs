//! Lights from glTF 2.0 files (`.gltf` JSON or `.glb` binary): the
//! KHR_lights_punctual extension, placed by their nodes' world transforms.
//!
//! A light shines down its node's local −Z. Point and spot lights get glTF's
//! attenuation (inverse square, windowed by `range` when given); spot cones use the
//! extension's smooth falloff. Intensities are used as given: candela for point and
//! spot lights, lux for directional ones, so a 1 cd point light at 1 unit lights a
//! surface as brightly as a 1 lx directional light.

use std::path::Path;

use glam::{DMat4, DQuat, DVec3};
use serde::Deserialize;

use crate::error::{Error, Result};
use crate::scene::{Attenuation, Emitter, Falloff, Light, Rgb, Spot};

#[derive(Deserialize)]
struct Root {
    #[serde(default)]
    scene: Option<usize>,
    #[serde(default)]
    scenes: Vec<SceneDef>,
    #[serde(default)]
    nodes: Vec<Node>,
    #[serde(default)]
    extensions: Option<RootExtensions>,
}

#[derive(Deserialize)]
struct SceneDef {
    #[serde(default)]
    nodes: Vec<usize>,
}

#[derive(Deserialize)]
struct RootExtensions {
    #[serde(rename = "KHR_lights_punctual")]
    punctual: Option<Punctual>,
}

#[derive(Deserialize)]
struct Punctual {
    lights: Vec<PunctualLight>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct PunctualLight {
    #[serde(rename = "type")]
    kind: String,
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    color: Option<[f64; 3]>,
    #[serde(default)]
    intensity: Option<f64>,
    #[serde(default)]
    range: Option<f64>,
    #[serde(default)]
    spot: Option<PunctualSpot>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct PunctualSpot {
    #[serde(default)]
    inner_cone_angle: Option<f64>,
    #[serde(default)]
    outer_cone_angle: Option<f64>,
}

#[derive(Deserialize)]
struct Node {
    #[serde(default)]
    children: Vec<usize>,
    #[serde(default)]
    matrix: Option<[f64; 16]>,
    #[serde(default)]
    translation: Option<[f64; 3]>,
    #[serde(default)]
    rotation: Option<[f64; 4]>,
    #[serde(default)]
    scale: Option<[f64; 3]>,
    #[serde(default)]
    extensions: Option<NodeExtensions>,
}

#[derive(Deserialize)]
struct NodeExtensions {
    #[serde(rename = "KHR_lights_punctual")]
    punctual: Option<NodeLight>,
}

#[derive(Deserialize)]
struct NodeLight {
    light: usize,
}

fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::Scene {
        origin: path.display().to_string(),
        key: "glTF".into(),
        message: message.into(),
    }
}

/// The JSON of a `.glb` container (or the whole file for `.gltf`).
fn json_text<'a>(path: &Path, bytes: &'a [u8]) -> Result<&'a [u8]> {
    if bytes.len() >= 4 && &bytes[..4] == b"glTF" {
        let word = |at: usize| -> Result<u32> {
            bytes
                .get(at..at + 4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .ok_or_else(|| bad(path, "truncated .glb header"))
        };
        if word(4)? != 2 {
            return Err(bad(
                path,
                format!("glb version {} (only 2 is glTF 2.0)", word(4)?),
            ));
        }
        let len = word(12)? as usize;
        if word(16)? != 0x4E4F_534A {
            return Err(bad(path, "the first .glb chunk is not JSON"));
        }
        return bytes
            .get(20..20 + len)
            .ok_or_else(|| bad(path, "truncated .glb JSON chunk"));
    }
    Ok(bytes)
}

/// The bytes `json_text` needs: the whole file for `.gltf` (capped at
/// [`super::JSON_CAP`]); for `.glb`, the container header and the JSON chunk only,
/// its stated length checked against the cap and the file before reading (the
/// binary chunk, meshes and textures, is never read).
fn read_json_part(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let io_error = |source| Error::Io {
        path: path.into(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io_error)?;
    let size = file.metadata().map_err(io_error)?.len();
    let mut head = Vec::with_capacity(20);
    (&mut file)
        .take(20)
        .read_to_end(&mut head)
        .map_err(io_error)?;
    if head.len() < 20 || &head[..4] != b"glTF" {
        return super::read_capped(path, super::JSON_CAP, "a glTF file");
    }
    let json = u64::from(u32::from_le_bytes([head[12], head[13], head[14], head[15]]));
    if json > super::JSON_CAP {
        return Err(Error::TooLarge {
            path: path.into(),
            what: "a .glb JSON chunk",
            size: json,
            cap: super::JSON_CAP,
        });
    }
    if 20 + json > size {
        return Err(bad(
            path,
            format!("the .glb JSON chunk claims {json} bytes; the file has {size}"),
        ));
    }
    file.take(json).read_to_end(&mut head).map_err(io_error)?;
    Ok(head)
}

fn local_matrix(n: &Node) -> DMat4 {
    if let Some(m) = n.matrix {
        return DMat4::from_cols_array(&m);
    }
    let t = n.translation.map_or(DVec3::ZERO, DVec3::from_array);
    let r = n.rotation.map_or(DQuat::IDENTITY, |q| {
        DQuat::from_xyzw(q[0], q[1], q[2], q[3]).normalize()
    });
    let s = n.scale.map_or(DVec3::ONE, DVec3::from_array);
    DMat4::from_scale_rotation_translation(s, r, t)
}

/// Reads every KHR_lights_punctual light placed in the file's default scene.
pub fn read_lights(path: &Path) -> Result<Vec<Light>> {
    let bytes = read_json_part(path)?;
    let text = json_text(path, &bytes)?;
    let de = &mut serde_json::Deserializer::from_slice(text);
    let root: Root = serde_path_to_error::deserialize(de)
        .map_err(|e| bad(path, format!("at {}: {}", e.path(), e.inner())))?;
    let defs = root
        .extensions
        .and_then(|e| e.punctual)
        .map(|p| p.lights)
        .unwrap_or_default();
    if defs.is_empty() {
        return Err(bad(path, "no KHR_lights_punctual lights in this file"));
    }
    let roots: Vec<usize> = if root.scenes.is_empty() {
        let mut is_child = vec![false; root.nodes.len()];
        for n in &root.nodes {
            for &c in &n.children {
                if let Some(slot) = is_child.get_mut(c) {
                    *slot = true;
                }
            }
        }
        (0..root.nodes.len()).filter(|&i| !is_child[i]).collect()
    } else {
        let s = root.scene.unwrap_or(0);
        root.scenes
            .get(s)
            .ok_or_else(|| bad(path, format!("scene {s} does not exist")))?
            .nodes
            .clone()
    };
    let mut lights = Vec::new();
    let mut stack: Vec<(usize, DMat4)> = roots.into_iter().map(|i| (i, DMat4::IDENTITY)).collect();
    // glTF's nodes form disjoint trees: a node reached twice is a cycle or a shared
    // child, and either would make this walk endless or exponential.
    let mut seen = vec![false; root.nodes.len()];
    while let Some((i, parent)) = stack.pop() {
        let node = root
            .nodes
            .get(i)
            .ok_or_else(|| bad(path, format!("node {i} does not exist")))?;
        if std::mem::replace(&mut seen[i], true) {
            return Err(bad(
                path,
                format!("node {i} is reached twice (a cycle, or a node with two parents)"),
            ));
        }
        let world = parent * local_matrix(node);
        if let Some(l) = node.extensions.as_ref().and_then(|e| e.punctual.as_ref()) {
            let def = defs.get(l.light).ok_or_else(|| {
                bad(
                    path,
                    format!("node {i} uses light {} of {}", l.light, defs.len()),
                )
            })?;
            lights.push(convert(path, def, l.light, &world)?);
        }
        for &c in &node.children {
            stack.push((c, world));
        }
    }
    if lights.is_empty() {
        return Err(bad(
            path,
            "lights are defined but no node of the scene uses one",
        ));
    }
    Ok(lights)
}

fn convert(path: &Path, def: &PunctualLight, index: usize, world: &DMat4) -> Result<Light> {
    let name = def.name.clone().unwrap_or_else(|| format!("light {index}"));
    let fail = |m: String| bad(path, format!("{name}: {m}"));
    let color = def.color.unwrap_or([1.0; 3]);
    let intensity = def.intensity.unwrap_or(1.0);
    if !color.iter().all(|c| c.is_finite() && *c >= 0.0) {
        return Err(fail(format!(
            "color must be finite and >= 0, got {color:?}"
        )));
    }
    if !(intensity.is_finite() && intensity >= 0.0) {
        return Err(fail(format!(
            "intensity must be finite and >= 0, got {intensity}"
        )));
    }
    if let Some(r) = def.range {
        if !(r.is_finite() && r > 0.0) {
            return Err(fail(format!("range must be > 0, got {r}")));
        }
    }
    let emitter = Emitter {
        color: Rgb(color),
        intensity,
        ..Default::default()
    };
    let position = world.transform_point3(DVec3::ZERO).to_array();
    let forward = world.transform_vector3(DVec3::NEG_Z);
    if !forward.is_finite() || forward.length() <= 0.0 {
        return Err(fail(
            "its node transform is degenerate (zero scale?)".into(),
        ));
    }
    let direction = forward.normalize().to_array();
    let falloff = |spot| Falloff {
        attenuation: Attenuation::Gltf { range: def.range },
        spot,
        range: def.range,
    };
    match def.kind.as_str() {
        "directional" => Ok(Light::Directional { direction, emitter }),
        "point" => Ok(Light::Point {
            position,
            emitter,
            falloff: falloff(None),
        }),
        "spot" => {
            let s = def.spot.as_ref();
            let inner = s.and_then(|s| s.inner_cone_angle).unwrap_or(0.0);
            let outer = s
                .and_then(|s| s.outer_cone_angle)
                .unwrap_or(std::f64::consts::FRAC_PI_4);
            if !(0.0..std::f64::consts::FRAC_PI_2 + 1e-12).contains(&outer)
                || !(0.0..outer).contains(&inner)
            {
                return Err(fail(format!(
                    "cone angles must satisfy 0 <= inner < outer <= pi/2, got {inner}, {outer}"
                )));
            }
            Ok(Light::Point {
                position,
                emitter,
                falloff: falloff(Some(Spot::Gltf {
                    direction,
                    inner_deg: inner.to_degrees(),
                    outer_deg: outer.to_degrees().min(90.0),
                })),
            })
        }
        other => Err(fail(format!(
            "unknown light type `{other}` (directional, point or spot)"
        ))),
    }
}
