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

mod targets;

use exr::block::reader::ChunksReader;
use exr::meta::BlockDescription;
use exr::prelude::*;

use crate::error::{Error as IllumError, Result};
use crate::gbuffer::{GBuffer, GBufferDesc, GBufferHeader, Image as RadianceImage, MaterialLayers};
use targets::Targets;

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
    /// Checked against the header before anything is allocated. The read holds f32
    /// samples of the passes illum uses only (never the file's own copy), so its peak
    /// memory is at most twice this figure (for half-float files).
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
/// `exr_check.rs`): an inconsistent header, one the file is too small to hold, one
/// over the budget, or a chunk table that does not match it is refused before the
/// decoder allocates anything.
///
/// The blocks are decompressed on every core and their lines written straight into
/// the G-buffer's per-pixel vectors: no channel is held a second time, and channels
/// illum does not read are skipped line by line.
pub fn read_gbuffer_with(
    path: &Path,
    layer: Option<&str>,
    options: &ReadOptions,
) -> Result<GBuffer> {
    read_gbuffer_for(path, layer, options, &|_, _| Ok(()))
}

/// [`read_gbuffer_with`] for a caller that knows what it will read: `required` gets
/// the file's name and what its header holds, before a sample is decoded or a pixel
/// allocated, and its error ends the read (the command line passes
/// [`crate::Plan::check_header`] for its scene, so a file that lacks a pass the scene
/// needs is refused at once, with the error shading would give).
pub fn read_gbuffer_for(
    path: &Path,
    layer: Option<&str>,
    options: &ReadOptions,
    required: &dyn Fn(&str, &GBufferHeader) -> Result<()>,
) -> Result<GBuffer> {
    if !path.exists() {
        return Err(IllumError::Io {
            path: path.into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    super::exr_check::check(path, options.max_bytes)?;
    let unreadable =
        |e: exr::error::Error| gbuffer_error(path, format!("not a readable OpenEXR file: {e}"));
    let file = std::fs::File::open(path).map_err(|source| IllumError::Io {
        path: path.into(),
        source,
    })?;
    let reader = exr::block::read(std::io::BufReader::new(file), false).map_err(unreadable)?;
    let headers = reader.headers();
    if headers.len() != 1 {
        return Err(gbuffer_error(
            path,
            format!(
                "{} parts; illum reads single-part files (Blender's multilayer EXR is one part)",
                headers.len()
            ),
        ));
    }
    let header = &headers[0];
    if header.deep {
        return Err(gbuffer_error(
            path,
            "deep data; a G-buffer has one sample per pixel",
        ));
    }
    let (width, height) = (header.layer_size.width(), header.layer_size.height());
    let names: Vec<String> = header.channels.list.iter().map(name).collect();
    let prefix = layer_prefix(path, &names, layer)?;
    let part = Part {
        path,
        prefix: &prefix,
        names: &names,
        channels: &header.channels.list,
    };
    let passes = Passes::find(&part)?;
    let origin = path.display().to_string();
    required(&origin, &passes.header(width as u32, height as u32))?;
    let block = match header.blocks {
        BlockDescription::Tiles(t) => (t.tile_size.x(), t.tile_size.y()),
        BlockDescription::ScanLines => (width, header.compression.scan_lines_per_block()),
    };
    let coverage = targets::Coverage::new((width, height), block);
    let mut targets = Targets::new(header.channels.list.len(), coverage, options.max_bytes);
    let slots = passes.allocate(&mut targets, width * height);
    let sample_types: Vec<SampleType> =
        header.channels.list.iter().map(|c| c.sample_type).collect();
    reader
        .filter_chunks(false, |_, _, block| block.level == Vec2(0, 0))
        .map_err(unreadable)?
        .decompress_parallel(false, |meta, block| {
            targets.insert(
                &meta.headers[0].channels,
                &sample_types,
                &block,
                width,
                height,
            )
        })
        .map_err(unreadable)?;
    if let Some(missing) = targets.coverage().first_missing() {
        return Err(gbuffer_error(path, format!("a corrupt file: {missing}")));
    }
    let located = |e: IllumError| match e {
        IllumError::GBuffer { message, .. } => gbuffer_error(path, message),
        other => other,
    };
    let (normals, positions, albedo, materials) = slots.take(targets);
    GBuffer::new(width as u32, height as u32, normals, positions, albedo)
        .map_err(located)?
        .with_origin(origin)
        .with_materials(materials)
        .map_err(located)
}

/// A channel's name as OpenEXR defines attribute text: UTF-8 (the exr crate's `Text`
/// shows it as Latin-1, so `Vüé层🌈` came out as mojibake and matched no `--layer`).
fn name(c: &ChannelDescription) -> String {
    super::exr_check::text(c.name.bytes())
}

/// The channel indices of every pass the file holds for the chosen layer.
struct Passes {
    normals: [usize; 3],
    positions: Option<[usize; 3]>,
    albedo: Option<[usize; 3]>,
    kd: Option<[usize; 3]>,
    ks: Option<[usize; 3]>,
    ka: Option<[usize; 3]>,
    emission: Option<[usize; 3]>,
    shininess: Option<usize>,
}

/// Each pass's destination slot in [`Targets`].
struct Slots {
    rgb: [Option<usize>; 7],
}

impl Passes {
    fn find(part: &Part) -> Result<Passes> {
        // The prefix came from a Normal channel, so the pass is there (or a part of
        // it, which `pass` refuses).
        let normals = part.pass(NORMAL.0, NORMAL.1)?.ok_or_else(|| {
            gbuffer_error(
                part.path,
                format!(
                    "missing channel {}{}.{}",
                    part.prefix, NORMAL.0, NORMAL.1[0]
                ),
            )
        })?;
        let mut shininess = None;
        for name in SHININESS_NAMES {
            if let Some(k) = part.find(&format!("{}{name}", part.prefix)) {
                shininess = Some(part.float(k)?);
                break;
            }
        }
        Ok(Passes {
            normals,
            positions: part.pass(POSITION.0, POSITION.1)?,
            albedo: part.first_of(&ALBEDO_NAMES)?,
            kd: part.first_of(&KD_NAMES)?,
            ks: part.first_of(&KS_NAMES)?,
            ka: part.first_of(&KA_NAMES)?,
            emission: part.first_of(&EMISSION_NAMES)?,
            shininess,
        })
    }

    fn header(&self, width: u32, height: u32) -> GBufferHeader {
        use crate::gbuffer::layer_bits::*;
        let bit = |present: bool, bit: u8| if present { bit } else { 0 };
        GBufferHeader {
            desc: GBufferDesc {
                width,
                height,
                layers: bit(self.kd.is_some(), KD)
                    | bit(self.ks.is_some(), KS)
                    | bit(self.ka.is_some(), KA)
                    | bit(self.emission.is_some(), EMISSION)
                    | bit(self.shininess.is_some(), SHININESS),
            },
            positions: self.positions.is_some(),
            albedo: self.albedo.is_some(),
        }
    }

    fn allocate(&self, targets: &mut Targets, pixels: usize) -> Slots {
        let mut rgb = |c: Option<[usize; 3]>| c.map(|c| targets.rgb(c, pixels));
        let slots = Slots {
            rgb: [
                rgb(Some(self.normals)),
                rgb(self.positions),
                rgb(self.albedo),
                rgb(self.kd),
                rgb(self.ks),
                rgb(self.ka),
                rgb(self.emission),
            ],
        };
        if let Some(k) = self.shininess {
            targets.scalar(k, pixels);
        }
        slots
    }
}

type Rgb = Vec<[f32; 3]>;

impl Slots {
    /// The decoded passes: normals, positions, albedo and the material layers.
    fn take(self, targets: Targets) -> (Rgb, Option<Rgb>, Option<Rgb>, MaterialLayers) {
        let Targets {
            mut rgb, scalar, ..
        } = targets;
        let [n, p, a, kd, ks, ka, e] = self
            .rgb
            .map(|slot| slot.map(|k| std::mem::take(&mut rgb[k])));
        let materials = MaterialLayers {
            kd,
            ks,
            ka,
            emission: e,
            shininess: scalar,
        };
        (n.unwrap_or_default(), p, a, materials)
    }
}

/// The channels of one layer of the file's one part.
struct Part<'a> {
    path: &'a Path,
    prefix: &'a str,
    /// The channels' names, decoded as UTF-8 ([`name`]).
    names: &'a [String],
    channels: &'a [ChannelDescription],
}

impl Part<'_> {
    fn find(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Channel `k`, which must hold floats, one sample per pixel.
    fn float(&self, k: usize) -> Result<usize> {
        let c = &self.channels[k];
        if c.sample_type == SampleType::U32 {
            return Err(gbuffer_error(
                self.path,
                format!(
                    "channel {} holds integers; G-buffer channels must be float",
                    self.names[k]
                ),
            ));
        }
        if c.sampling != Vec2(1, 1) {
            return Err(gbuffer_error(
                self.path,
                format!(
                    "channel {} is subsampled ({}x{}); G-buffer channels have a sample per pixel",
                    self.names[k],
                    c.sampling.x(),
                    c.sampling.y()
                ),
            ));
        }
        Ok(k)
    }

    /// A pass's three channels: None when none of them exist, an error when only
    /// some do.
    fn pass(&self, pass: &str, comps: [&str; 3]) -> Result<Option<[usize; 3]>> {
        let full: Vec<String> = comps
            .iter()
            .map(|c| format!("{}{pass}.{c}", self.prefix))
            .collect();
        let found: Vec<Option<usize>> = full.iter().map(|n| self.find(n)).collect();
        if found.iter().all(Option::is_none) {
            return Ok(None);
        }
        let mut out = [0; 3];
        for (k, (name, index)) in full.iter().zip(found).enumerate() {
            let index =
                index.ok_or_else(|| gbuffer_error(self.path, format!("missing channel {name}")))?;
            out[k] = self.float(index)?;
        }
        Ok(Some(out))
    }

    /// The first of the RGB passes `names` that the file has.
    fn first_of(&self, names: &[&str]) -> Result<Option<[usize; 3]>> {
        for name in names {
            if let Some(a) = self.pass(name, RGB)? {
                return Ok(Some(a));
            }
        }
        Ok(None)
    }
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
