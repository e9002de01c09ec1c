//! OpenEXR: G-buffers in (Blender's multilayer naming), linear RGB images out.
//!
//! A G-buffer is one part with float channels named `<layer>.<pass>.<component>` as
//! Blender writes them (`ViewLayer.Normal.X`), or `<pass>.<component>` without a layer:
//! normals `Normal.X/Y/Z`, positions `Position.X/Y/Z`, albedo `DiffCol.R/G/B` or
//! `Diffuse Color.R/G/B`. Half and full floats are both read; row 0 is the top.
//!
//! Optional per-pixel material layers, each replacing the scene's coefficient:
//! `Kd.R/G/B`; `Ks.R/G/B` (or Blender's `GlossCol`/`Glossy Color`); `Ka.R/G/B`;
//! `Ke.R/G/B` emission (or Blender's `Emit`/`Emission`); `Shininess.V` (or `.X`).

use std::collections::BTreeSet;
use std::path::Path;

use exr::prelude::*;

use crate::error::{Error as IllumError, Result};
use crate::gbuffer::{GBuffer, Image as RadianceImage, MaterialLayers};

const NORMAL: (&str, [&str; 3]) = ("Normal", ["X", "Y", "Z"]);
const POSITION: (&str, [&str; 3]) = ("Position", ["X", "Y", "Z"]);
const ALBEDO_NAMES: [&str; 2] = ["DiffCol", "Diffuse Color"];
const RGB: [&str; 3] = ["R", "G", "B"];
/// Per-pixel material layers (each optional), first name is the one illum writes.
const KD_NAMES: [&str; 1] = ["Kd"];
const KS_NAMES: [&str; 3] = ["Ks", "GlossCol", "Glossy Color"];
const KA_NAMES: [&str; 1] = ["Ka"];
const EMISSION_NAMES: [&str; 3] = ["Ke", "Emit", "Emission"];
const SHININESS_NAMES: [&str; 2] = ["Shininess.V", "Shininess.X"];

fn gbuffer_error(path: &Path, message: impl Into<String>) -> IllumError {
    IllumError::GBuffer {
        origin: path.display().to_string(),
        message: message.into(),
    }
}

/// How much a read may allocate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReadOptions {
    /// The most bytes of decoded samples a G-buffer's header may claim: width × height
    /// × the sample size of every channel in the file (2 for half, 4 for float).
    /// Checked against the header before anything is allocated. The read holds these
    /// samples and, for the passes illum uses, f32 copies of them, so its peak memory
    /// is up to about three times this figure.
    pub max_bytes: u64,
}

impl ReadOptions {
    /// The default budget, 4 GiB: an 8K (7680×4320) G-buffer of 32 float channels
    /// (3.96 GiB) fits.
    pub const DEFAULT_MAX_BYTES: u64 = 4 << 30;
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            max_bytes: Self::DEFAULT_MAX_BYTES,
        }
    }
}

/// Reads a G-buffer. `layer` picks a view layer when the file has several.
pub fn read_gbuffer(path: &Path, layer: Option<&str>) -> Result<GBuffer> {
    read_gbuffer_with(path, layer, &ReadOptions::default())
}

/// [`read_gbuffer`] within `options`' budget. The header is checked first (see
/// `exr_check.rs`): an inconsistent header, one the file is too small to hold, or one
/// over the budget is refused before the decoder allocates anything.
pub fn read_gbuffer_with(
    path: &Path,
    layer: Option<&str>,
    options: &ReadOptions,
) -> Result<GBuffer> {
    if !path.exists() {
        return Err(IllumError::Io {
            path: path.into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    super::exr_check::check(path, options.max_bytes)?;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_file(path)
        .map_err(|e| gbuffer_error(path, format!("not a readable OpenEXR file: {e}")))?;
    if image.layer_data.len() != 1 {
        return Err(gbuffer_error(
            path,
            format!(
                "{} parts; illum reads single-part files (Blender's multilayer EXR is one part)",
                image.layer_data.len()
            ),
        ));
    }
    let part = &image.layer_data[0];
    let (width, height) = (part.size.width(), part.size.height());
    let channels = &part.channel_data.list;
    let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();

    let prefix = layer_prefix(path, &names, layer)?;
    let suffix = format!("{}.{}", NORMAL.0, NORMAL.1[0]);

    let find = |name: &str| channels.iter().find(|c| c.name.to_string() == name);
    let column = |full: &str| -> Result<&FlatSamples> {
        let c = find(full).ok_or_else(|| gbuffer_error(path, format!("missing channel {full}")))?;
        match &c.sample_data {
            FlatSamples::U32(_) => Err(gbuffer_error(
                path,
                format!("channel {full} holds integers; G-buffer channels must be float"),
            )),
            floats => Ok(floats),
        }
    };
    let samples = |full: &str| -> Result<Vec<f32>> {
        let c = column(full)?;
        Ok((0..c.len()).map(|i| sample_at(c, i)).collect())
    };
    // A pass: None when none of its channels exist, an error when only some do.
    let pass = |pass: &str, comps: [&str; 3]| -> Result<Option<Vec<[f32; 3]>>> {
        let full: Vec<String> = comps
            .iter()
            .map(|c| format!("{prefix}{pass}.{c}"))
            .collect();
        let present = full.iter().filter(|n| find(n).is_some()).count();
        if present == 0 {
            return Ok(None);
        }
        let [x, y, z] = [column(&full[0])?, column(&full[1])?, column(&full[2])?];
        Ok(Some(interleave(x, y, z)))
    };
    // The prefix came from a Normal channel, so the pass is there.
    let normals = pass(NORMAL.0, NORMAL.1)?
        .ok_or_else(|| gbuffer_error(path, format!("missing channel {prefix}{suffix}")))?;
    let positions = pass(POSITION.0, POSITION.1)?;
    let first_of = |names: &[&str]| -> Result<Option<Vec<[f32; 3]>>> {
        for name in names {
            if let Some(a) = pass(name, RGB)? {
                return Ok(Some(a));
            }
        }
        Ok(None)
    };
    let albedo = first_of(&ALBEDO_NAMES)?;
    let mut shininess = None;
    for name in SHININESS_NAMES {
        let full = format!("{prefix}{name}");
        if find(&full).is_some() {
            shininess = Some(samples(&full)?);
            break;
        }
    }
    let materials = MaterialLayers {
        kd: first_of(&KD_NAMES)?,
        ks: first_of(&KS_NAMES)?,
        ka: first_of(&KA_NAMES)?,
        emission: first_of(&EMISSION_NAMES)?,
        shininess,
    };
    let located = |e: IllumError| match e {
        IllumError::GBuffer { message, .. } => gbuffer_error(path, message),
        other => other,
    };
    GBuffer::new(width as u32, height as u32, normals, positions, albedo)
        .map_err(located)?
        .with_origin(path.display().to_string())
        .with_materials(materials)
        .map_err(located)
}

/// The layer prefix of the channels to read (`"ViewLayer."`, or `""` without one):
/// the one `layer` names, or the only one whose `Normal.X` is there.
fn layer_prefix(path: &Path, names: &[String], layer: Option<&str>) -> Result<String> {
    // Which layer prefix: from the names that end in Normal.X.
    let suffix = format!("{}.{}", NORMAL.0, NORMAL.1[0]);
    let prefixes: BTreeSet<String> = names
        .iter()
        .filter_map(|n| n.strip_suffix(&suffix))
        .filter(|p| p.is_empty() || p.ends_with('.'))
        .map(str::to_string)
        .collect();
    Ok(match layer {
        Some(l) => {
            let want = if l.is_empty() {
                String::new()
            } else {
                format!("{l}.")
            };
            if !prefixes.contains(&want) {
                return Err(gbuffer_error(
                    path,
                    format!(
                        "no layer `{l}` with a {suffix} channel; layers found: {}",
                        list(prefixes.iter().map(|p| p.trim_end_matches('.')))
                    ),
                ));
            }
            want
        }
        None => match prefixes.len() {
            0 => {
                return Err(gbuffer_error(
                    path,
                    format!(
                    "no normal channels (<layer>.Normal.X/Y/Z or Normal.X/Y/Z); channels found: {}",
                    list(names.iter().map(String::as_str))
                ),
                ))
            }
            1 => prefixes.into_iter().next().unwrap_or_default(),
            _ => {
                return Err(gbuffer_error(
                    path,
                    format!(
                        "several view layers ({}); choose one with --layer",
                        list(prefixes.iter().map(|p| p.trim_end_matches('.')))
                    ),
                ))
            }
        },
    })
}

/// Sample `i` of a float channel as f32.
fn sample_at(c: &FlatSamples, i: usize) -> f32 {
    match c {
        FlatSamples::F16(v) => v[i].to_f32(),
        FlatSamples::F32(v) => v[i],
        FlatSamples::U32(v) => v[i] as f32,
    }
}

/// Three channels as one vector per pixel (as long as the shortest: a length that
/// is not the pixel count is the G-buffer's to report).
fn interleave(x: &FlatSamples, y: &FlatSamples, z: &FlatSamples) -> Vec<[f32; 3]> {
    if let (FlatSamples::F32(a), FlatSamples::F32(b), FlatSamples::F32(c)) = (x, y, z) {
        return a
            .iter()
            .zip(b)
            .zip(c)
            .map(|((&a, &b), &c)| [a, b, c])
            .collect();
    }
    let n = x.len().min(y.len()).min(z.len());
    (0..n)
        .map(|i| [sample_at(x, i), sample_at(y, i), sample_at(z, i)])
        .collect()
}

fn list<'a>(items: impl Iterator<Item = &'a str>) -> String {
    let v: Vec<String> = items
        .map(|s| {
            if s.is_empty() {
                "(no layer)".to_string()
            } else {
                s.to_string()
            }
        })
        .collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

fn write_error(path: &Path) -> impl Fn(exr::error::Error) -> IllumError + '_ {
    move |e| IllumError::Image {
        path: path.into(),
        message: e.to_string(),
    }
}

/// Writes linear radiance as a float EXR with channels R, G, B, atomically.
pub fn write_image(path: &Path, image: &RadianceImage) -> Result<()> {
    super::write_atomically(path, |tmp| encode_image(tmp, path, image))
}

/// Encodes `image` as EXR at `tmp` (the empty temporary file of an atomic write);
/// errors name `path`, the destination.
///
/// Blocks are compressed in parallel but stored in increasing order: with the exr
/// crate's default (unspecified order) they land in the order they finish, so the same
/// image gave different files from run to run, and a farm could not compare its
/// outputs (or a cache its hashes) byte for byte.
///
/// The file is opened without truncating it. Truncating a file that exists makes ext4
/// (`auto_da_alloc`) write its data back synchronously when it is closed; that was a
/// disk round trip per frame, 10–15% of a batch of small frames.
pub(crate) fn encode_image(tmp: &Path, path: &Path, image: &RadianceImage) -> Result<()> {
    let w = image.width as usize;
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let p = image.pixels.get(y * w + x).copied().unwrap_or_default();
        (p[0], p[1], p[2])
    });
    let encoding = Encoding {
        line_order: LineOrder::Increasing,
        ..Encoding::FAST_LOSSLESS
    };
    let exr_image = Image::from_encoded_channels((w, image.height as usize), encoding, channels);
    let io_error = |source| IllumError::Io {
        path: path.into(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(tmp)
        .map_err(io_error)?;
    // The atomic write hands over an empty file; anything else is cut first.
    if file.metadata().map_err(io_error)?.len() > 0 {
        file.set_len(0).map_err(io_error)?;
    }
    exr_image
        .write()
        .to_unbuffered(file)
        .map_err(write_error(path))
}

/// Writes a G-buffer with Blender's channel names under `layer` (e.g. "ViewLayer";
/// empty for none), as half floats when `half`. Useful for exchanging test data.
pub fn write_gbuffer(path: &Path, g: &GBuffer, layer: &str, half: bool) -> Result<()> {
    super::write_atomically(path, |tmp| encode_gbuffer(tmp, path, g, layer, half))
}

/// Encodes a G-buffer as EXR at `tmp` (see [`write_gbuffer`]); errors name `path`.
pub(crate) fn encode_gbuffer(
    tmp: &Path,
    path: &Path,
    g: &GBuffer,
    layer: &str,
    half: bool,
) -> Result<()> {
    let prefix = if layer.is_empty() {
        String::new()
    } else {
        format!("{layer}.")
    };
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    let mut add = |pass: &str, comps: [&str; 3], data: &[[f32; 3]]| {
        for (k, comp) in comps.iter().enumerate() {
            let v: Vec<f32> = data.iter().map(|p| p[k]).collect();
            let samples = if half {
                FlatSamples::F16(v.iter().map(|&f| f16::from_f32(f)).collect())
            } else {
                FlatSamples::F32(v)
            };
            list.push(AnyChannel::new(
                format!("{prefix}{pass}.{comp}").as_str(),
                samples,
            ));
        }
    };
    add(NORMAL.0, NORMAL.1, g.normals());
    if let Some(p) = g.positions() {
        add(POSITION.0, POSITION.1, p);
    }
    if let Some(a) = g.albedo() {
        add(ALBEDO_NAMES[0], RGB, a);
    }
    let m = g.materials();
    for (name, layer) in [
        (KD_NAMES[0], &m.kd),
        (KS_NAMES[0], &m.ks),
        (KA_NAMES[0], &m.ka),
        (EMISSION_NAMES[0], &m.emission),
    ] {
        if let Some(l) = layer {
            add(name, RGB, l);
        }
    }
    if let Some(f) = &m.shininess {
        let samples = if half {
            FlatSamples::F16(f.iter().map(|&v| f16::from_f32(v)).collect())
        } else {
            FlatSamples::F32(f.clone())
        };
        list.push(AnyChannel::new(
            format!("{prefix}{}", SHININESS_NAMES[0]).as_str(),
            samples,
        ));
    }
    let image = Image::from_channels(
        (g.width() as usize, g.height() as usize),
        AnyChannels::sort(list),
    );
    image.write().to_file(tmp).map_err(write_error(path))
}
