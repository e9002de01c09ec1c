//! The G-buffer: per-pixel world normal, world position and albedo, row 0 at the top.
//!
//! Pixels are classified once, on the host, so every backend treats them alike:
//! - *background*: the normal is exactly zero (what renderers write for the sky);
//! - *invalid*: a non-finite or vanishing (below the smallest normal f32) normal, a
//!   non-finite position or one beyond [`MAX_COORDINATE`], a non-finite albedo or
//!   material value, or a negative shininess.
//!
//! Both shade to exactly 0 and are counted; neither can put a NaN in the image.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::scene::MAX_COORDINATE;

/// One pixel's role.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelClass {
    Surface,
    Background,
    Invalid,
}

/// Counts reported with every shaded image.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Diagnostics {
    pub background_pixels: u64,
    pub invalid_pixels: u64,
    /// Surface pixels whose normal length differs from 1 by more than 1e-3 (they are
    /// normalised before use; anti-aliased edges of a real render look like this).
    pub non_unit_normals: u64,
}

/// Optional per-pixel material layers; each replaces the scene's coefficient of the
/// same name for every pixel.
#[derive(Clone, Debug, Default)]
pub struct MaterialLayers {
    pub kd: Option<Vec<[f32; 3]>>,
    pub ks: Option<Vec<[f32; 3]>>,
    pub ka: Option<Vec<[f32; 3]>>,
    pub emission: Option<Vec<[f32; 3]>>,
    pub shininess: Option<Vec<f32>>,
}

/// Which material layers a G-buffer holds (bits as the shader's `MATERIAL`).
pub mod layer_bits {
    pub const KD: u8 = 1;
    pub const KS: u8 = 2;
    pub const KA: u8 = 4;
    pub const EMISSION: u8 = 8;
    pub const SHININESS: u8 = 16;
}

impl MaterialLayers {
    /// The bits of the layers present.
    pub fn present(&self) -> u8 {
        use layer_bits::*;
        (self.kd.is_some() as u8 * KD)
            | (self.ks.is_some() as u8 * KS)
            | (self.ka.is_some() as u8 * KA)
            | (self.emission.is_some() as u8 * EMISSION)
            | (self.shininess.is_some() as u8 * SHININESS)
    }

    fn rgb_layers(&self) -> [(&'static str, Option<&Vec<[f32; 3]>>); 4] {
        [
            ("kd", self.kd.as_ref()),
            ("ks", self.ks.as_ref()),
            ("ka", self.ka.as_ref()),
            ("emission", self.emission.as_ref()),
        ]
    }
}

/// A G-buffer in memory. Positions and albedo may be absent when a scene needs them
/// not (see [`crate::plan::Plan`]); a backend reports a clear error when they are
/// needed but missing.
#[derive(Clone, Debug)]
pub struct GBuffer {
    width: u32,
    height: u32,
    normals: Vec<[f32; 3]>,
    positions: Option<Vec<[f32; 3]>>,
    albedo: Option<Vec<[f32; 3]>>,
    materials: MaterialLayers,
    /// Where the data came from, for error messages.
    origin: String,
    /// Every pixel's class, the counts and the surface maxima, computed together on
    /// first use (every backend and the plan ask for some of them).
    summary: std::sync::OnceLock<Summary>,
    /// Names this data: fresh for every G-buffer built, shared by its clones (the
    /// data never changes after construction).
    content: u64,
}

/// The largest component magnitude of each channel over a G-buffer's surface pixels
/// (0 for an absent channel; infinite when a surface pixel holds an infinity).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SurfaceMaxima {
    pub albedo: f64,
    pub kd: f64,
    pub ks: f64,
    pub ka: f64,
    pub emission: f64,
}

/// What one pass over the pixels finds: each pixel's class, the counts reported with
/// every image, and the surface maxima.
#[derive(Clone, Debug)]
struct Summary {
    classes: Vec<PixelClass>,
    diagnostics: Diagnostics,
    maxima: SurfaceMaxima,
}

impl SurfaceMaxima {
    fn max(&self, o: &SurfaceMaxima) -> SurfaceMaxima {
        SurfaceMaxima {
            albedo: self.albedo.max(o.albedo),
            kd: self.kd.max(o.kd),
            ks: self.ks.max(o.ks),
            ka: self.ka.max(o.ka),
            emission: self.emission.max(o.emission),
        }
    }
}

/// What a G-buffer is without its data: its size and which material layers it holds.
/// A plan for GPU-resident inputs is made from this.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GBufferDesc {
    pub width: u32,
    pub height: u32,
    /// [`layer_bits`] of the material layers present.
    pub layers: u8,
}

/// What a G-buffer file holds, as its header says before any sample is read: the
/// description a plan is made from, and which of the optional passes are there. Lets
/// a reader refuse a file that lacks what the scene needs before decoding it
/// ([`crate::plan::Plan::check_header`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GBufferHeader {
    pub desc: GBufferDesc,
    pub positions: bool,
    pub albedo: bool,
}

fn next_content_id() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl GBuffer {
    /// Builds a G-buffer, checking that every channel holds `width * height` pixels.
    pub fn new(
        width: u32,
        height: u32,
        normals: Vec<[f32; 3]>,
        positions: Option<Vec<[f32; 3]>>,
        albedo: Option<Vec<[f32; 3]>>,
    ) -> Result<GBuffer> {
        let origin = "G-buffer".to_string();
        let pixels = width as u64 * height as u64;
        if width == 0 || height == 0 {
            return Err(Error::GBuffer {
                origin,
                message: format!("image is empty ({width}x{height})"),
            });
        }
        let check = |name: &str, len: usize| -> Result<()> {
            if len as u64 != pixels {
                return Err(Error::GBuffer {
                    origin: origin.clone(),
                    message: format!(
                        "size mismatch: {name} has {len} pixels, {width}x{height} needs {pixels}"
                    ),
                });
            }
            Ok(())
        };
        check("normals", normals.len())?;
        if let Some(p) = &positions {
            check("positions", p.len())?;
        }
        if let Some(a) = &albedo {
            check("albedo", a.len())?;
        }
        Ok(GBuffer {
            width,
            height,
            normals,
            positions,
            albedo,
            materials: MaterialLayers::default(),
            origin,
            summary: std::sync::OnceLock::new(),
            content: next_content_id(),
        })
    }

    /// Adds per-pixel material layers, checking their sizes.
    pub fn with_materials(mut self, materials: MaterialLayers) -> Result<GBuffer> {
        let pixels = self.pixel_count();
        let mismatch = |name: &str, len: usize| Error::GBuffer {
            origin: self.origin.clone(),
            message: format!(
                "size mismatch: material layer {name} has {len} pixels, {}x{} needs {pixels}",
                self.width, self.height
            ),
        };
        for (name, layer) in materials.rgb_layers() {
            if let Some(l) = layer {
                if l.len() != pixels {
                    return Err(mismatch(name, l.len()));
                }
            }
        }
        if let Some(l) = &materials.shininess {
            if l.len() != pixels {
                return Err(mismatch("shininess", l.len()));
            }
        }
        self.materials = materials;
        self.summary = std::sync::OnceLock::new();
        self.content = next_content_id();
        Ok(self)
    }

    pub fn materials(&self) -> &MaterialLayers {
        &self.materials
    }

    /// Names the source (a file path) used in later error messages.
    pub fn with_origin(mut self, origin: impl Into<String>) -> GBuffer {
        self.origin = origin.into();
        self
    }

    pub fn origin(&self) -> &str {
        &self.origin
    }
    /// Identifies this G-buffer's data: two G-buffers share it only when one is a
    /// clone of the other. A plan that depends on the data (range dropping, tiles)
    /// checks it.
    pub fn content_id(&self) -> u64 {
        self.content
    }
    pub fn description(&self) -> GBufferDesc {
        GBufferDesc {
            width: self.width,
            height: self.height,
            layers: self.materials.present(),
        }
    }
    /// The description and the optional passes present, as a header would say them.
    pub fn header(&self) -> GBufferHeader {
        GBufferHeader {
            desc: self.description(),
            positions: self.positions.is_some(),
            albedo: self.albedo.is_some(),
        }
    }
    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    pub fn pixel_count(&self) -> usize {
        self.normals.len()
    }
    pub fn normals(&self) -> &[[f32; 3]] {
        &self.normals
    }
    pub fn positions(&self) -> Option<&[[f32; 3]]> {
        self.positions.as_deref()
    }
    pub fn albedo(&self) -> Option<&[[f32; 3]]> {
        self.albedo.as_deref()
    }

    /// The role of pixel `i` (row-major, row 0 at the top).
    pub fn classify(&self, i: usize) -> PixelClass {
        self.classes()[i]
    }

    /// The largest component magnitude of each channel over the surface pixels (what
    /// a backend reads; every other pixel reads 0). A plan bounds the final
    /// combination's products with these.
    pub fn surface_maxima(&self) -> &SurfaceMaxima {
        &self.summary().maxima
    }

    /// Every pixel's class, row-major.
    pub fn classes(&self) -> &[PixelClass] {
        &self.summary().classes
    }

    /// Classes, counts and maxima in one pass over the pixels, every core taking a
    /// contiguous share.
    fn summary(&self) -> &Summary {
        self.summary.get_or_init(|| {
            let n = self.pixel_count();
            let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
            let mut classes = vec![PixelClass::Background; n];
            let per = n.div_ceil(threads).max(1);
            let parts: Vec<(Diagnostics, SurfaceMaxima)> = std::thread::scope(|s| {
                let handles: Vec<_> = classes
                    .chunks_mut(per)
                    .enumerate()
                    .map(|(k, part)| {
                        crate::threads::spawn(s, move || self.summarise(k * per, part))
                    })
                    .collect();
                handles
                    .into_iter()
                    .map(crate::threads::Task::join)
                    .collect()
            });
            let mut diagnostics = Diagnostics::default();
            let mut maxima = SurfaceMaxima::default();
            for (d, m) in parts {
                diagnostics.background_pixels += d.background_pixels;
                diagnostics.invalid_pixels += d.invalid_pixels;
                diagnostics.non_unit_normals += d.non_unit_normals;
                maxima = maxima.max(&m);
            }
            Summary {
                classes,
                diagnostics,
                maxima,
            }
        })
    }

    /// Classifies the pixels from `first` on into `out`, counting them and taking the
    /// surface maxima on the way (while each pixel's data is in cache).
    fn summarise(&self, first: usize, out: &mut [PixelClass]) -> (Diagnostics, SurfaceMaxima) {
        let mut d = Diagnostics::default();
        let mut m = SurfaceMaxima::default();
        let largest = |data: Option<&Vec<[f32; 3]>>, i: usize, into: &mut f64| {
            if let Some(v) = data {
                for x in v[i] {
                    *into = into.max(f64::from(x.abs()));
                }
            }
        };
        let layers = &self.materials;
        for (j, c) in out.iter_mut().enumerate() {
            let i = first + j;
            *c = self.classify_uncached(i);
            match c {
                PixelClass::Background => d.background_pixels += 1,
                PixelClass::Invalid => d.invalid_pixels += 1,
                PixelClass::Surface => {
                    let n = self.normals[i].map(|c| c as f64);
                    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                    if (len - 1.0).abs() > 1e-3 {
                        d.non_unit_normals += 1;
                    }
                    largest(self.albedo.as_ref(), i, &mut m.albedo);
                    largest(layers.kd.as_ref(), i, &mut m.kd);
                    largest(layers.ks.as_ref(), i, &mut m.ks);
                    largest(layers.ka.as_ref(), i, &mut m.ka);
                    largest(layers.emission.as_ref(), i, &mut m.emission);
                }
            }
        }
        (d, m)
    }

    fn classify_uncached(&self, i: usize) -> PixelClass {
        let n = self.normals[i];
        if n == [0.0; 3] || n == [-0.0; 3] || n.iter().all(|&c| c == 0.0) {
            return PixelClass::Background;
        }
        let largest = n.iter().fold(0.0f32, |m, c| m.max(c.abs()));
        if !n.iter().all(|c| c.is_finite()) || largest < f32::MIN_POSITIVE {
            return PixelClass::Invalid;
        }
        if let Some(p) = &self.positions {
            if p[i]
                .iter()
                .any(|c| !c.is_finite() || c.abs() as f64 > MAX_COORDINATE)
            {
                return PixelClass::Invalid;
            }
        }
        if let Some(a) = &self.albedo {
            if a[i].iter().any(|c| !c.is_finite()) {
                return PixelClass::Invalid;
            }
        }
        for (_, layer) in self.materials.rgb_layers() {
            if layer.is_some_and(|l| l[i].iter().any(|c| !c.is_finite())) {
                return PixelClass::Invalid;
            }
        }
        if let Some(f) = &self.materials.shininess {
            if !(f[i].is_finite() && f[i] >= 0.0) {
                return PixelClass::Invalid;
            }
        }
        PixelClass::Surface
    }

    /// Counts of background, invalid and non-unit-normal pixels.
    pub fn diagnostics(&self) -> Diagnostics {
        self.summary().diagnostics.clone()
    }

    /// An RGB8 picture of the pixel classes: surface grey, background black, invalid
    /// red, non-unit normals yellow.
    pub fn class_mask(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.pixel_count() * 3);
        for i in 0..self.pixel_count() {
            let px = match self.classify(i) {
                PixelClass::Background => [0, 0, 0],
                PixelClass::Invalid => [230, 30, 30],
                PixelClass::Surface => {
                    let n = self.normals[i].map(|c| c as f64);
                    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                    if (len - 1.0).abs() > 1e-3 {
                        [240, 210, 0]
                    } else {
                        [128, 128, 128]
                    }
                }
            };
            out.extend_from_slice(&px);
        }
        out
    }

    /// The pixel coordinates of index `i`, for messages.
    pub fn xy(&self, i: usize) -> (u32, u32) {
        (
            (i % self.width as usize) as u32,
            (i / self.width as usize) as u32,
        )
    }
}

/// A shaded image: linear radiance, RGB, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[f32; 3]>,
}
