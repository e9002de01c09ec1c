//! The host path's buffers, kept between evaluations: each per-pixel channel, the tile
//! lists and the radiance. A buffer is replaced only when a G-buffer needs more than
//! it holds, so shading frames of one size allocates no device memory once warm.

use std::sync::Arc;

use super::passes::{self, handle};
use crate::cull::TileLists;
use crate::error::Result;
use crate::gbuffer::GBuffer;
use crate::kernel::layout::{PIXEL_STRIDE, SCALAR_STRIDE};
use crate::kernel::pack;
use crate::plan::Plan;
use crate::scene::Scene;
use crate::vk::{self, Buffer, BufferHandle, MemoryUse};

/// The buffers; `None` until a plan first needs one.
#[derive(Default)]
pub(super) struct Uploads {
    normals: Option<Buffer>,
    positions: Option<Buffer>,
    albedo: Option<Buffer>,
    kd: Option<Buffer>,
    ks: Option<Buffer>,
    ka: Option<Buffer>,
    emission: Option<Buffer>,
    shininess: Option<Buffer>,
    tile_ranges: Option<Buffer>,
    tile_indices: Option<Buffer>,
    pub radiance: Option<Buffer>,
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
    if slot.as_ref().is_none_or(|b| b.size() < bytes) {
        *slot = Some(Buffer::new(device, bytes, usage)?);
    }
    Ok(slot.as_mut())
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
    /// Fills the channels `plan` reads, the tile lists when given, and sizes the
    /// radiance. No GPU work may use the buffers now: the host path holds them for the
    /// whole of one evaluation, whose submission ended before it returns.
    pub(super) fn fill(
        &mut self,
        device: &Arc<vk::Device>,
        scene: &Scene,
        gbuffer: &GBuffer,
        plan: &Plan,
        tiles: Option<&TileLists>,
    ) -> Result<()> {
        use crate::gbuffer::layer_bits::*;
        let pixels = gbuffer.pixel_count() as u64;
        let bits = plan.variant().material;
        let up = MemoryUse::Upload;
        let px = pixels * PIXEL_STRIDE;
        sized(&mut self.radiance, device, true, px, MemoryUse::Readback)?;
        if let Some(t) = tiles {
            let r = sized(
                &mut self.tile_ranges,
                device,
                true,
                t.ranges.len() as u64 * 8,
                up,
            )?;
            fill_with(r.expect("wanted"), &t.ranges);
            let i = sized(
                &mut self.tile_indices,
                device,
                true,
                t.indices.len() as u64 * 4,
                up,
            )?;
            fill_with(i.expect("wanted"), &t.indices);
        }
        let normals = sized(&mut self.normals, device, true, px, up)?.expect("wanted");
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
            pixels * SCALAR_STRIDE,
            up,
        )?;
        let layers = gbuffer.materials();
        // Each channel is filled on its own thread (they are independent), after the
        // pixel classes they all read are computed (on every core).
        gbuffer.classes();
        std::thread::scope(|s| {
            s.spawn(|| pack::fill_normals(as_f32(normals.bytes_mut()), gbuffer));
            if let Some(b) = positions {
                s.spawn(|| pack::fill_positions(as_f32(b.bytes_mut()), gbuffer, scene.eye));
            }
            for (b, data) in [
                (albedo, gbuffer.albedo()),
                (kd, layers.kd.as_deref()),
                (ks, layers.ks.as_deref()),
                (ka, layers.ka.as_deref()),
                (emission, layers.emission.as_deref()),
            ] {
                if let Some(b) = b {
                    s.spawn(move || pack::fill_rgb(as_f32(b.bytes_mut()), gbuffer, data));
                }
            }
            if let Some(b) = shininess {
                let data = layers.shininess.as_deref();
                s.spawn(move || pack::fill_scalar(as_f32(b.bytes_mut()), gbuffer, data));
            }
        });
        Ok(())
    }

    /// The channels `plan` reads, as the record path binds them (after [`Uploads::fill`]
    /// with the same plan).
    pub(super) fn channels(&self, plan: &Plan) -> passes::Channels<'_> {
        use crate::gbuffer::layer_bits::*;
        let bits = plan.variant().material;
        fn when(b: &Option<Buffer>, wanted: bool) -> Option<&dyn BufferHandle> {
            handle(b).filter(|_| wanted)
        }
        passes::Channels {
            normals: self.normals.as_ref().expect("filled"),
            positions: when(&self.positions, plan.reads_positions()),
            albedo: when(&self.albedo, plan.reads_albedo()),
            kd: when(&self.kd, bits & KD != 0),
            ks: when(&self.ks, bits & KS != 0),
            ka: when(&self.ka, bits & KA != 0),
            emission: when(&self.emission, bits & EMISSION != 0),
            shininess: when(&self.shininess, bits & SHININESS != 0),
        }
    }

    /// The tile lists filled by the last [`Uploads::fill`] that had them.
    pub(super) fn tiles(&self) -> Option<(&dyn BufferHandle, &dyn BufferHandle)> {
        Some((handle(&self.tile_ranges)?, handle(&self.tile_indices)?))
    }
}
