//! The host path's buffers, kept between evaluations: each per-pixel channel, the tile
//! lists and the radiance. The per-pixel ones hold one chunk of pixels, which the
//! host path shades in turn, so they never hold a second copy of a whole G-buffer. A
//! buffer is replaced only when a chunk needs more than it holds, so shading frames
//! of one size allocates no device memory once warm.

use std::sync::Arc;

use super::passes::{self, handle, Span};
use super::tile_unions::{host_entry, HostLists};
use crate::error::Result;
use crate::gbuffer::{GBuffer, PixelClass};
use crate::kernel::layout::{PIXEL_FLOATS, PIXEL_STRIDE, SCALAR_STRIDE};
use crate::kernel::pack;
use crate::plan::Plan;
use crate::vk::{self, Buffer, BufferHandle, MemoryUse};

/// The buffers; the optional channels are `None` until a plan first reads them.
pub(super) struct Uploads {
    normals: Buffer,
    positions: Option<Buffer>,
    albedo: Option<Buffer>,
    kd: Option<Buffer>,
    ks: Option<Buffer>,
    ka: Option<Buffer>,
    emission: Option<Buffer>,
    shininess: Option<Buffer>,
    tile_ranges: Buffer,
    tile_indices: Buffer,
    pub radiance: Buffer,
}

/// `b`, replaced by a buffer of `bytes` when it holds less.
fn grown(b: &mut Buffer, device: &Arc<vk::Device>, bytes: u64, usage: MemoryUse) -> Result<()> {
    if b.size() < bytes {
        *b = Buffer::new(device, bytes, usage)?;
    }
    Ok(())
}

/// `slot`'s buffer with at least `bytes`, when `wanted`; allocated only when there is
/// none that large.
fn sized<'s>(
    slot: &'s mut Option<Buffer>,
    device: &Arc<vk::Device>,
    wanted: bool,
    bytes: u64,
    usage: MemoryUse,
) -> Result<Option<&'s mut Buffer>> {
    if !wanted {
        return Ok(None);
    }
    Ok(Some(match slot.take().filter(|b| b.size() >= bytes) {
        Some(b) => slot.insert(b),
        None => slot.insert(Buffer::new(device, bytes, usage)?),
    }))
}

/// Views mapped bytes as floats. Vulkan maps memory at least 4-byte aligned
/// (minMemoryMapAlignment ≥ 64), so the cast cannot fail.
fn as_f32(bytes: &mut [u8]) -> &mut [f32] {
    let usable = bytes.len() / 4 * 4;
    bytemuck::cast_slice_mut(&mut bytes[..usable])
}

fn fill_with<T: bytemuck::Pod>(b: &mut Buffer, data: &[T]) {
    let bytes: &[u8] = bytemuck::cast_slice(data);
    b.bytes_mut()[..bytes.len()].copy_from_slice(bytes);
}

impl Uploads {
    /// The buffers every evaluation binds, at their smallest; they grow on first use.
    pub(super) fn new(device: &Arc<vk::Device>) -> Result<Uploads> {
        let small = |usage| Buffer::new(device, 16, usage);
        Ok(Uploads {
            normals: small(MemoryUse::Upload)?,
            positions: None,
            albedo: None,
            kd: None,
            ks: None,
            ka: None,
            emission: None,
            shininess: None,
            tile_ranges: small(MemoryUse::Upload)?,
            tile_indices: small(MemoryUse::Upload)?,
            radiance: small(MemoryUse::Readback)?,
        })
    }

    /// Fills the tile lists, which every chunk of one evaluation binds whole, in the
    /// shader's layout (`tile_unions`).
    pub(super) fn fill_tiles(&mut self, device: &Arc<vk::Device>, lists: &HostLists) -> Result<()> {
        let up = MemoryUse::Upload;
        grown(
            &mut self.tile_ranges,
            device,
            lists.ranges.len() as u64 * 8,
            up,
        )?;
        fill_with(&mut self.tile_ranges, &lists.ranges);
        let bytes = lists.indices.len() as u64 * 4;
        grown(&mut self.tile_indices, device, bytes, up)?;
        fill_with(&mut self.tile_indices, &lists.indices);
        Ok(())
    }

    /// Fills the channels `plan` reads for the pixels of `chunk` (each channel's first
    /// element is the chunk's first pixel), with each pixel's depth cluster from
    /// `pixel_cluster` when the variant is culled, and sizes every buffer, the radiance
    /// included, for `capacity` pixels: the largest chunk of the evaluation, so that its
    /// chunks reuse one set of buffers. No GPU work may use the buffers now: the host
    /// path holds them for the whole of one evaluation, and waits for each chunk's
    /// submission before filling the next. Positions are made relative to `anchor`
    /// ([`pack::anchor`], computed once per evaluation).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn fill(
        &mut self,
        device: &Arc<vk::Device>,
        anchor: glam::DVec3,
        gbuffer: &GBuffer,
        plan: &Plan,
        pixel_cluster: Option<&[u32]>,
        chunk: Span,
        capacity: u64,
    ) -> Result<()> {
        use crate::gbuffer::layer_bits::*;
        let bits = plan.variant().material;
        let up = MemoryUse::Upload;
        let px = capacity * PIXEL_STRIDE;
        grown(&mut self.radiance, device, px, MemoryUse::Readback)?;
        grown(&mut self.normals, device, px, up)?;
        let normals = &mut self.normals;
        let positions = sized(&mut self.positions, device, plan.reads_positions(), px, up)?;
        let albedo = sized(&mut self.albedo, device, plan.reads_albedo(), px, up)?;
        let kd = sized(&mut self.kd, device, bits & KD != 0, px, up)?;
        let ks = sized(&mut self.ks, device, bits & KS != 0, px, up)?;
        let ka = sized(&mut self.ka, device, bits & KA != 0, px, up)?;
        let emission = sized(&mut self.emission, device, bits & EMISSION != 0, px, up)?;
        let shininess = sized(
            &mut self.shininess,
            device,
            bits & SHININESS != 0,
            capacity * SCALAR_STRIDE,
            up,
        )?;
        let layers = gbuffer.materials();
        let classes = gbuffer.classes();
        let first = chunk.start as usize;
        let pixels = first..first + chunk.count as usize;
        // Each channel is filled on its own thread: they are independent.
        std::thread::scope(|s| {
            let normals_task = crate::threads::spawn(s, || {
                let dst = as_f32(normals.bytes_mut());
                let n = gbuffer.normals();
                fill_span(dst, PIXEL_FLOATS, classes, n, pixels.clone(), |&v| v);
                if let Some(clusters) = pixel_cluster {
                    fill_clusters(dst, &clusters[pixels.clone()]);
                }
            });
            let positions_task = match (positions, gbuffer.positions()) {
                (Some(b), Some(ps)) => {
                    let pixels = pixels.clone();
                    Some(crate::threads::spawn(s, move || {
                        let dst = as_f32(b.bytes_mut());
                        fill_span(dst, PIXEL_FLOATS, classes, ps, pixels, |&p| {
                            pack::relative(p, anchor)
                        });
                    }))
                }
                _ => None,
            };
            let mut rgb_tasks = Vec::new();
            for (b, data) in [
                (albedo, gbuffer.albedo()),
                (kd, layers.kd.as_deref()),
                (ks, layers.ks.as_deref()),
                (ka, layers.ka.as_deref()),
                (emission, layers.emission.as_deref()),
            ] {
                if let (Some(b), Some(data)) = (b, data) {
                    let pixels = pixels.clone();
                    rgb_tasks.push(crate::threads::spawn(s, move || {
                        let dst = as_f32(b.bytes_mut());
                        fill_span(dst, PIXEL_FLOATS, classes, data, pixels, |&v| v);
                    }));
                }
            }
            let shininess_task = match (shininess, layers.shininess.as_deref()) {
                (Some(b), Some(data)) => {
                    let pixels = pixels.clone();
                    Some(crate::threads::spawn(s, move || {
                        fill_span(as_f32(b.bytes_mut()), 1, classes, data, pixels, |&v| [v]);
                    }))
                }
                _ => None,
            };
            normals_task.join();
            crate::threads::join_all(positions_task);
            crate::threads::join_all(rgb_tasks);
            crate::threads::join_all(shininess_task);
        });
        Ok(())
    }

    /// The channels `plan` reads, as the record path binds them (after [`Uploads::fill`]
    /// with the same plan for the chunk that starts at `first_pixel`).
    pub(super) fn channels(&self, plan: &Plan, first_pixel: u64) -> passes::Channels<'_> {
        use crate::gbuffer::layer_bits::*;
        let bits = plan.variant().material;
        fn when(b: &Option<Buffer>, wanted: bool) -> Option<&dyn BufferHandle> {
            handle(b).filter(|_| wanted)
        }
        passes::Channels {
            normals: &self.normals,
            positions: when(&self.positions, plan.reads_positions()),
            albedo: when(&self.albedo, plan.reads_albedo()),
            kd: when(&self.kd, bits & KD != 0),
            ks: when(&self.ks, bits & KS != 0),
            ka: when(&self.ka, bits & KA != 0),
            emission: when(&self.emission, bits & EMISSION != 0),
            shininess: when(&self.shininess, bits & SHININESS != 0),
            first_pixel,
        }
    }

    /// The tile lists filled by the last [`Uploads::fill`] that had them.
    pub(super) fn tiles(&self) -> (&dyn BufferHandle, &dyn BufferHandle) {
        (&self.tile_ranges, &self.tile_indices)
    }
}

/// Writes each pixel of `pixels` as [`pack::surface_value`] has it into `dst` (whose
/// first element is the first of `pixels`), `stride` floats per pixel: the rule
/// `pack`'s whole-image fills follow, over one chunk.
fn fill_span<T, const C: usize>(
    dst: &mut [f32],
    stride: usize,
    classes: &[PixelClass],
    src: &[T],
    pixels: std::ops::Range<usize>,
    value: impl Fn(&T) -> [f32; C],
) {
    // Zipped slices of the chunk rather than indices: no bounds check per pixel.
    let pixel = dst.chunks_exact_mut(stride);
    for ((out, class), v) in pixel.zip(&classes[pixels.clone()]).zip(&src[pixels]) {
        let value = pack::surface_value(std::slice::from_ref(class), 0, || value(v));
        out[..C].copy_from_slice(&value);
    }
}

/// Each pixel's cluster, as its entry of the shader's `tile_ranges`
/// ([`host_entry`]), in its normal's unused w, as a float the shader converts back
/// exactly (below 2^24: [`MAX_ENTRIES`]).
fn fill_clusters(normals: &mut [f32], pixel_cluster: &[u32]) {
    for (out, &c) in normals.chunks_exact_mut(PIXEL_FLOATS).zip(pixel_cluster) {
        out[3] = host_entry(c) as f32;
    }
}

/// Entries of `tile_ranges` whose index a float holds exactly.
pub(super) const MAX_ENTRIES: usize = 1 << 24;
