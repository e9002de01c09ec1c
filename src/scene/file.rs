//! The JSON forms of lights, attenuation and spots, and their conversions: what
//! the file says is checked here, so the in-memory types hold one meaning each.

use serde::{Deserialize, Serialize};

use super::{Attenuation, Emitter, Falloff, Light, Rgb, Scene, Spot};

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

/// Below this size one thread parses the whole file: starting threads would cost more
/// than it saves.
const PARALLEL_BYTES: usize = 1 << 20;

/// The scene in `text`, its lights parsed in contiguous runs, one per core, and kept
/// in file order; `None` when the file is too small to pay, when its lights cannot be
/// split so, or on any error.
///
/// The runs start at guesses, `,` then `{` after each core's share of the text; each
/// run parses light after light up to the next run's start, and the guesses hold only
/// when each run ends exactly there, so the runs together are the one sequential
/// parse of the array. A file this accepts is one the key-tracking parse accepts with
/// the same values (the same parser reads the same text of each light and of the
/// rest), and one it refuses goes through that parse, for the error to name its key:
/// the fast path changes no result, only the time.
pub(super) fn parse_parallel(text: &str) -> Option<Scene> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    if text.len() < PARALLEL_BYTES || threads == 1 {
        return None;
    }
    let open = lights_array(text)?;
    let b = text.as_bytes();
    let mut starts = vec![open + 1];
    for k in 1..threads {
        let from = open + (text.len() - open) * k / threads;
        let guess = next_object_element(b, from.max(*starts.last()?))?;
        starts.push(guess + 1);
    }
    let runs: Vec<Option<(Vec<Vec<Light>>, usize)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..starts.len())
            .map(|k| {
                let (start, stop) = (starts[k], starts.get(k + 1).map(|&n| n - 1));
                crate::threads::spawn(s, move || parse_run(text, start, stop))
            })
            .collect();
        // A panic while parsing is a bug: it goes on as that panic.
        handles
            .into_iter()
            .map(crate::threads::Task::join)
            .collect()
    });
    let runs: Vec<(Vec<Vec<Light>>, usize)> = runs.into_iter().collect::<Option<_>>()?;
    let close = runs.last()?.1;
    let total = runs.iter().flat_map(|(run, _)| run).map(Vec::len).sum();
    // Block by block, so that only one block is held twice while the lights move.
    let mut lights = Vec::with_capacity(total);
    for block in runs.into_iter().flat_map(|(run, _)| run) {
        lights.extend(block);
    }
    let rest = format!("{}[]{}", &text[..open], &text[close..]);
    let mut scene: Scene = serde_json::from_str(&rest).ok()?;
    scene.lights = lights;
    Some(scene)
}

/// Lights per block of a run: the most held twice while the runs are joined.
const BLOCK: usize = 1 << 16;

/// The lights from the element that begins at `start` on, each followed by `,` or
/// the array's `]`, up to the `,` at `stop` (exactly: a run that steps over it started
/// from a wrong guess) or, without a stop, to the `]`, in blocks of [`BLOCK`]; and the
/// index past where the run ended.
fn parse_run(
    text: &str,
    mut start: usize,
    stop: Option<usize>,
) -> Option<(Vec<Vec<Light>>, usize)> {
    let b = text.as_bytes();
    let mut lights: Vec<Vec<Light>> = Vec::new();
    loop {
        let mut stream = serde_json::Deserializer::from_str(&text[start..]).into_iter::<Light>();
        let light = stream.next()?.ok()?;
        match lights.last_mut() {
            Some(block) if block.len() < BLOCK => block.push(light),
            _ => {
                let mut block = Vec::with_capacity(BLOCK);
                block.push(light);
                lights.push(block);
            }
        }
        let mut end = start + stream.byte_offset();
        while b.get(end)?.is_ascii_whitespace() {
            end += 1;
        }
        match (b[end], stop) {
            (b',', Some(stop)) if end == stop => return Some((lights, end)),
            (b',', Some(stop)) if end > stop => return None,
            (b',', _) => start = end + 1,
            (b']', None) => return Some((lights, end + 1)),
            _ => return None,
        }
    }
}

/// The index of the first `,` at or after `from` that whitespace and then `{` follow:
/// where, in a scene file, one light ends and the next begins (or not: the runs check).
fn next_object_element(b: &[u8], from: usize) -> Option<usize> {
    let mut i = from;
    loop {
        i += b.get(i..)?.iter().position(|&c| c == b',')?;
        let mut j = i + 1;
        while b.get(j).is_some_and(u8::is_ascii_whitespace) {
            j += 1;
        }
        if b.get(j) == Some(&b'{') {
            return Some(i);
        }
        i += 1;
    }
}

/// The index of the `[` that opens the top-level `"lights"` array, found by scanning
/// strings and brackets only; `None` when the text is not an object with such a key
/// spelled plainly. The array and the rest are then parsed in full, so a wrong answer
/// for malformed text fails there.
fn lights_array(text: &str) -> Option<usize> {
    let b = text.as_bytes();
    let skip_space = |mut i: usize| {
        while b.get(i).is_some_and(u8::is_ascii_whitespace) {
            i += 1;
        }
        i
    };
    // The index past the string whose opening quote is at `i`.
    let skip_string = |mut i: usize| -> Option<usize> {
        i += 1;
        loop {
            match *b.get(i)? {
                b'"' => return Some(i + 1),
                b'\\' => i += 2,
                _ => i += 1,
            }
        }
    };
    let mut i = skip_space(0);
    if b.get(i) != Some(&b'{') {
        return None;
    }
    i += 1;
    let mut depth = 1usize;
    loop {
        match *b.get(i)? {
            b'"' => {
                let end = skip_string(i)?;
                let after = skip_space(end);
                if depth == 1 && &b[i..end] == b"\"lights\"" && b.get(after) == Some(&b':') {
                    let value = skip_space(after + 1);
                    return (b.get(value) == Some(&b'[')).then_some(value);
                }
                i = end;
            }
            b'{' | b'[' => {
                depth += 1;
                i += 1;
            }
            b'}' | b']' => {
                depth = depth.checked_sub(1)?;
                i += 1;
            }
            _ => i += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast path is the one a large, well-formed file takes (the scene tests hold
    /// both paths to the same results, which a fast path never taken would pass too).
    #[test]
    fn a_large_file_parses_in_runs() {
        let mut scene = crate::demo::default_scene(2, 2).0;
        let light = scene.lights[0].clone();
        scene.lights = vec![light; 20_000];
        let text = serde_json::to_string(&scene).unwrap();
        assert!(text.len() >= PARALLEL_BYTES);
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(parse_parallel(&text).is_some(), threads > 1);
        if threads > 1 {
            assert_eq!(parse_parallel(&text).unwrap(), scene);
        }
        let open = text.find("\"lights\":[").unwrap() + 9;
        assert_eq!(lights_array(&text), Some(open));
        assert!(parse_parallel(&text.replacen("},{", "},,{", 1)).is_none());
        assert!(parse_parallel(&text[..text.len() - 1]).is_none());
    }
}
