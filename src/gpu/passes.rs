//! Splitting one evaluation into dispatches that respect the device's limits:
//! `maxComputeWorkGroupCount[0]` and `maxStorageBufferRange` bound the pixels of one
//! pass; the shader's uniform light array and `maxUniformBufferRange` bound the lights
//! of one chunk. Binding offsets must be multiples of `minStorageBufferOffsetAlignment`
//! (pixels) and `minUniformBufferOffsetAlignment` (lights), so pass and chunk sizes are
//! multiples of the matching unit.

use crate::kernel::layout::{
    PackedParams, LIGHT_STRIDE, PIXEL_STRIDE, SCALAR_STRIDE, UNIFORM_LIGHTS,
};
use crate::shader::WORKGROUP_SIZE;
use crate::vk::{
    Binding, BufferHandle, BufferRange, DeviceLimits, ExternalImage, Pass, TexelFormat,
};

/// A half-open range `[start, start + count)` of pixels or lights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    pub start: u64,
    pub count: u64,
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// The smallest count of `stride`-byte elements whose size is a multiple of `align`.
fn unit(stride: u64, align: u64) -> u64 {
    align / gcd(stride, align)
}

fn split(total: u64, max: u64, unit: u64) -> Vec<Span> {
    let step = (max / unit).max(1) * unit;
    let mut out = Vec::new();
    let mut start = 0;
    while start < total {
        let count = step.min(total - start);
        out.push(Span { start, count });
        start += count;
    }
    out
}

/// Pixel passes for `pixels` pixels; `forced` lowers the limit (tests use it to
/// exercise splitting on any device).
/// `texels`: the channels are read as storage texel buffers, whose views have a limit
/// and an offset alignment of their own.
pub fn pixel_passes(
    limits: &DeviceLimits,
    pixels: u64,
    forced: Option<u64>,
    texels: bool,
) -> Vec<Span> {
    let by_groups = limits.max_workgroup_count_x as u64 * WORKGROUP_SIZE as u64;
    let by_range = limits.max_storage_buffer_range / PIXEL_STRIDE;
    let mut max = by_groups.min(by_range).min(forced.unwrap_or(u64::MAX));
    // Every channel's offset aligned, shininess's 4-byte one too: Vulkan's alignments
    // are powers of two, so each unit divides the largest.
    let aligned = |align| unit(PIXEL_STRIDE, align).max(unit(SCALAR_STRIDE, align));
    let mut step = aligned(limits.min_storage_buffer_offset_alignment);
    if texels {
        max = max.min(limits.max_texel_buffer_elements);
        step = step.max(aligned(limits.min_texel_buffer_offset_alignment));
    }
    split(pixels, max, step)
}

/// Light chunks for `lights` lights (one empty chunk when there are none).
pub fn light_chunks(limits: &DeviceLimits, lights: u64, forced: Option<u64>) -> Vec<Span> {
    if lights == 0 {
        return vec![Span { start: 0, count: 0 }];
    }
    let by_range = limits.max_uniform_buffer_range / LIGHT_STRIDE;
    let max = by_range.min(UNIFORM_LIGHTS).min(forced.unwrap_or(u64::MAX));
    split(
        lights,
        max,
        unit(LIGHT_STRIDE, limits.min_uniform_buffer_offset_alignment),
    )
}

/// The per-pixel channels one evaluation reads, each in the shader's layout (one
/// `vec4` per pixel; shininess one `f32`): illum's upload buffers on the host path, the
/// caller's buffers on the record path.
pub(super) struct Channels<'a> {
    pub normals: &'a dyn BufferHandle,
    pub positions: Option<&'a dyn BufferHandle>,
    pub albedo: Option<&'a dyn BufferHandle>,
    pub kd: Option<&'a dyn BufferHandle>,
    pub ks: Option<&'a dyn BufferHandle>,
    pub ka: Option<&'a dyn BufferHandle>,
    pub emission: Option<&'a dyn BufferHandle>,
    pub shininess: Option<&'a dyn BufferHandle>,
    /// The pixel these buffers, and a radiance buffer bound with them, start at: the
    /// host path holds one chunk of the image at a time; the record path, all of it (0).
    pub first_pixel: u64,
}

/// The per-pixel channels read from the caller's images instead (record path only),
/// and the decode uniform those need (the reconstruction matrix, the 8-bit tables).
#[derive(Default)]
pub(super) struct ChannelImages<'a> {
    pub normals: Option<&'a ExternalImage>,
    pub positions: Option<&'a ExternalImage>,
    pub albedo: Option<&'a ExternalImage>,
    pub kd: Option<&'a ExternalImage>,
    pub ks: Option<&'a ExternalImage>,
    pub ka: Option<&'a ExternalImage>,
    pub emission: Option<&'a ExternalImage>,
    pub shininess: Option<&'a ExternalImage>,
    pub decode: Option<&'a dyn BufferHandle>,
}

/// Where the radiance goes: a buffer (one `vec4<f32>` per pixel) or the caller's
/// storage image.
#[derive(Clone, Copy)]
pub(super) enum Target<'a> {
    Buffer(&'a dyn BufferHandle),
    Image(&'a ExternalImage),
}

/// `b` as the record path binds it.
pub(super) fn handle<B: BufferHandle>(b: &Option<B>) -> Option<&dyn BufferHandle> {
    b.as_ref().map(|b| b as &dyn BufferHandle)
}

/// Everything one evaluation binds.
pub(super) struct Inputs<'a> {
    pub channels: Channels<'a>,
    pub images: ChannelImages<'a>,
    pub lights: Option<&'a dyn BufferHandle>,
    /// The tile ranges and the tile light lists, when the variant is culled.
    pub tiles: Option<(&'a dyn BufferHandle, &'a dyn BufferHandle)>,
    /// Stands in for every binding the variant does not read.
    pub unused: &'a dyn BufferHandle,
    pub radiance: Target<'a>,
    /// The channels in buffers are read as storage texel buffers
    /// (`InputLayout::texel_buffers`: all of them or none).
    pub texels: bool,
}

/// One dispatch per pixel pass and light chunk, light chunks innermost, with the
/// bindings in [`super::bindings::BINDING_KINDS`] order. `base` holds what every
/// dispatch shares.
pub(super) fn dispatches<'a>(
    inputs: &Inputs<'a>,
    pixel_spans: &[Span],
    light_spans: &[Span],
    base: PackedParams,
) -> Vec<Pass<'a>> {
    let unused = BufferRange::whole(inputs.unused);
    let mut work = Vec::new();
    for &ps in pixel_spans {
        for (k, &ls) in light_spans.iter().enumerate() {
            let params = PackedParams {
                pixel_count: ps.count as u32,
                light_count: ls.count as u32,
                first_chunk: (k == 0) as u32,
                pixel_base: ps.start as u32,
                ..base
            };
            // Tiled culling reads every light from the storage binding; otherwise
            // the chunk's lights come from the uniform one.
            let (chunk_range, all_range) = match inputs.lights {
                // The lights only: the buffer keeps room for more, and the binding's
                // range is what maxStorageBufferRange bounds.
                Some(b) if inputs.tiles.is_some() => (
                    unused,
                    BufferRange {
                        buffer: b,
                        offset: 0,
                        range: ((ls.start + ls.count) * LIGHT_STRIDE).clamp(1, b.size()),
                    },
                ),
                Some(b) if ls.count > 0 => (
                    BufferRange {
                        buffer: b,
                        offset: ls.start * LIGHT_STRIDE,
                        range: ls.count * LIGHT_STRIDE,
                    },
                    unused,
                ),
                _ => (unused, unused),
            };
            let c = &inputs.channels;
            let im = &inputs.images;
            let in_buffers = Span {
                start: ps.start - c.first_pixel,
                count: ps.count,
            };
            let pixel = |b, image: Option<&'a ExternalImage>, stride| match image {
                Some(image) => Binding::Image(image),
                None => {
                    let range = channel(b, inputs.unused, in_buffers, stride);
                    match TexelFormat::for_stride(stride).filter(|_| inputs.texels) {
                        Some(format) => Binding::TexelBuffer(range, format),
                        None => Binding::Buffer(range),
                    }
                }
            };
            let whole = |b: Option<&'a dyn BufferHandle>| {
                Binding::Buffer(BufferRange::whole(b.unwrap_or(inputs.unused)))
            };
            let radiance = match inputs.radiance {
                // Written, so never a texel buffer.
                Target::Buffer(b) => {
                    Binding::Buffer(channel(Some(b), inputs.unused, in_buffers, PIXEL_STRIDE))
                }
                Target::Image(image) => Binding::Image(image),
            };
            let mut bindings = vec![
                chunk_range.into(),
                pixel(Some(c.normals), im.normals, PIXEL_STRIDE),
                pixel(c.positions, im.positions, PIXEL_STRIDE),
                pixel(c.albedo, im.albedo, PIXEL_STRIDE),
                radiance,
                pixel(c.kd, im.kd, PIXEL_STRIDE),
                pixel(c.ks, im.ks, PIXEL_STRIDE),
                pixel(c.ka, im.ka, PIXEL_STRIDE),
                pixel(c.emission, im.emission, PIXEL_STRIDE),
                pixel(c.shininess, im.shininess, SCALAR_STRIDE),
                whole(inputs.tiles.map(|t| t.0)),
                whole(inputs.tiles.map(|t| t.1)),
                all_range.into(),
            ];
            if let Some(decode) = im.decode {
                bindings.push(whole(Some(decode)));
            }
            work.push(Pass {
                bindings,
                push: bytemuck::bytes_of(&params).to_vec(),
                groups: ps.count.div_ceil(WORKGROUP_SIZE as u64) as u32,
            });
        }
    }
    work
}

/// The pass's slice of a per-pixel channel, or the stand-in when it is not uploaded.
fn channel<'a>(
    b: Option<&'a dyn BufferHandle>,
    unused: &'a dyn BufferHandle,
    span: Span,
    stride: u64,
) -> BufferRange<'a> {
    match b {
        Some(b) => BufferRange {
            buffer: b,
            offset: span.start * stride,
            range: span.count * stride,
        },
        None => BufferRange::whole(unused),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(groups: u32, range: u64, align: u64) -> DeviceLimits {
        DeviceLimits {
            max_workgroup_count_x: groups,
            max_storage_buffer_range: range,
            min_storage_buffer_offset_alignment: align,
            max_uniform_buffer_range: range,
            min_uniform_buffer_offset_alignment: align,
            max_push_constants_size: 128,
            subgroup_size: 8,
            subgroup_shuffle: true,
            max_texel_buffer_elements: range / 16,
            min_texel_buffer_offset_alignment: align,
            storage_texel_buffers: true,
        }
    }

    fn covers(spans: &[Span], total: u64) -> bool {
        let mut next = 0;
        for s in spans {
            if s.start != next || s.count == 0 {
                return false;
            }
            next += s.count;
        }
        next == total
    }

    #[test]
    fn a_4k_image_needs_two_passes_at_65535_groups() {
        let l = limits(65535, 1 << 27, 16);
        let p = pixel_passes(&l, 3840 * 2160, None, false);
        assert_eq!(p.len(), 2);
        assert!(covers(&p, 3840 * 2160));
        assert!(p.iter().all(|s| s.count <= 65535 * 64));
    }

    #[test]
    fn offsets_respect_alignment_and_range() {
        for align in [1, 4, 16, 64, 256] {
            let l = limits(1000, 12_000, align);
            for (texels, forced) in [
                (false, None),
                (true, None),
                (false, Some(97)),
                (true, Some(97)),
            ] {
                let p = pixel_passes(&l, 123_457, forced, texels);
                assert!(covers(&p, 123_457));
                for s in &p {
                    // Shininess's offsets (4 bytes a pixel) too.
                    assert_eq!(s.start * SCALAR_STRIDE % align, 0, "{align} {texels}");
                    assert_eq!(s.start * PIXEL_STRIDE % align, 0);
                    assert!(s.count * PIXEL_STRIDE <= 12_000);
                    assert!(!texels || s.count <= l.max_texel_buffer_elements);
                }
            }
            let c = light_chunks(&l, 1001, None);
            assert!(covers(&c, 1001));
            for s in &c {
                assert_eq!(s.start * LIGHT_STRIDE % align, 0);
                assert!(s.count * LIGHT_STRIDE <= 12_000);
            }
        }
    }

    #[test]
    fn no_lights_is_one_empty_chunk() {
        let l = limits(65535, 1 << 27, 16);
        assert_eq!(light_chunks(&l, 0, None), vec![Span { start: 0, count: 0 }]);
    }
}
