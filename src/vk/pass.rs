//! One dispatch as the evaluator describes it, and the checks, in safe code, that make
//! recording it sound.

use std::sync::Arc;

use ash::vk;

use super::device::Device;
use super::image::ExternalImage;
use super::pipeline::{BindingKind, ComputePipeline};
use super::texel::TexelFormat;
use crate::error::{Error, Limit, Mismatch, Result};

/// A buffer a dispatch can bind: illum's own [`super::Buffer`], or a caller's
/// [`super::ExternalBuffer`].
pub trait BufferHandle: Sync {
    /// The handle.
    fn raw(&self) -> vk::Buffer;
    /// Bytes that may be bound, from offset 0.
    fn size(&self) -> u64;
    /// The device the buffer belongs to.
    fn device(&self) -> &Arc<Device>;
    /// A view of the buffer from `offset` as storage texels of `format`; `None` for a
    /// buffer that cannot be read so (a caller's, whose usage illum does not know).
    fn texel_view(&self, format: TexelFormat, offset: u64) -> Option<Result<vk::BufferView>> {
        let _ = (format, offset);
        None
    }
    /// Whether [`BufferHandle::texel_view`] can give views of this buffer.
    fn texel_readable(&self) -> bool {
        false
    }
}

/// A byte range of a buffer bound to one binding.
#[derive(Clone, Copy)]
pub struct BufferRange<'a> {
    pub buffer: &'a dyn BufferHandle,
    pub offset: u64,
    pub range: u64,
}

impl<'a> BufferRange<'a> {
    /// The whole buffer.
    pub fn whole(buffer: &'a dyn BufferHandle) -> BufferRange<'a> {
        BufferRange {
            buffer,
            offset: 0,
            range: buffer.size(),
        }
    }
}

/// What one binding of a dispatch holds.
#[derive(Clone, Copy)]
pub enum Binding<'a> {
    Buffer(BufferRange<'a>),
    Image(&'a ExternalImage),
    /// A range of one of illum's buffers read as storage texels of a format.
    TexelBuffer(BufferRange<'a>, TexelFormat),
}

impl<'a> From<BufferRange<'a>> for Binding<'a> {
    fn from(r: BufferRange<'a>) -> Binding<'a> {
        Binding::Buffer(r)
    }
}

/// One dispatch: its bindings (binding i = `bindings[i]`), push constants and
/// workgroup count along x.
pub struct Pass<'a> {
    pub bindings: Vec<Binding<'a>>,
    pub push: Vec<u8>,
    pub groups: u32,
}

/// Passes that [`Checked::new`] accepted for one pipeline. Holding one is what the
/// recording's `unsafe` blocks rely on: every buffer binding is an in-bounds, aligned
/// range of a live buffer of the pipeline's device, every image binding an image of it, within the device's range limits; the push
/// constants fill the pipeline's range exactly; the workgroup count is within the
/// device's limit.
pub(super) struct Checked<'p, 'a> {
    pub(super) pipeline: &'p ComputePipeline,
    pub(super) passes: &'p [Pass<'a>],
}

impl<'p, 'a> Checked<'p, 'a> {
    pub(super) fn new(pipeline: &'p ComputePipeline, passes: &'p [Pass<'a>]) -> Result<Self> {
        for (k, p) in passes.iter().enumerate() {
            check(p, pipeline, k)?;
        }
        Ok(Checked { pipeline, passes })
    }
}

fn check(pass: &Pass, pipeline: &ComputePipeline, k: usize) -> Result<()> {
    let device = &pipeline.device;
    let limits = device.limits();
    let mismatch = |binding, mismatch| {
        Err(Error::PassMismatch {
            pass: k,
            binding,
            mismatch,
        })
    };
    if pass.bindings.len() != pipeline.bindings.len() {
        return mismatch(
            None,
            Mismatch::BindingCount {
                given: pass.bindings.len(),
                expected: pipeline.bindings.len(),
            },
        );
    }
    if pass.push.len() != pipeline.push_size as usize {
        return mismatch(
            None,
            Mismatch::PushConstantBytes {
                given: pass.push.len(),
                expected: pipeline.push_size as usize,
            },
        );
    }
    if pass.groups == 0 {
        return mismatch(None, Mismatch::NoWorkgroups);
    }
    if pass.groups > limits.max_workgroup_count_x {
        return Err(Error::DeviceLimit {
            limit: Limit::MaxComputeWorkGroupCountX,
            needed: pass.groups.into(),
            available: limits.max_workgroup_count_x.into(),
            pass: Some(k),
            binding: None,
        });
    }
    for (b, (binding, kind)) in pass.bindings.iter().zip(&pipeline.bindings).enumerate() {
        let (r, unit) = match (binding, kind) {
            (Binding::Image(image), k) if k.is_image() => {
                if !Arc::ptr_eq(image.device(), device) {
                    return mismatch(Some(b), Mismatch::ForeignBuffer);
                }
                continue;
            }
            // A texel range is counted in texels, of which it must hold whole ones.
            (Binding::TexelBuffer(r, format), BindingKind::StorageTexelBuffer) => {
                (r, format.bytes())
            }
            (Binding::Buffer(r), BindingKind::Storage | BindingKind::Uniform) => (r, 1),
            _ => return mismatch(Some(b), Mismatch::BindingType),
        };
        if !Arc::ptr_eq(r.buffer.device(), device) {
            return mismatch(Some(b), Mismatch::ForeignBuffer);
        }
        if *kind == BindingKind::StorageTexelBuffer
            && !(limits.storage_texel_buffers && r.buffer.texel_readable())
        {
            return mismatch(Some(b), Mismatch::BindingType);
        }
        let (alignment, alignment_limit, max_range, range_limit) = match kind {
            BindingKind::Storage => (
                limits.min_storage_buffer_offset_alignment,
                Limit::MinStorageBufferOffsetAlignment,
                limits.max_storage_buffer_range,
                Limit::MaxStorageBufferRange,
            ),
            BindingKind::Uniform => (
                limits.min_uniform_buffer_offset_alignment,
                Limit::MinUniformBufferOffsetAlignment,
                limits.max_uniform_buffer_range,
                Limit::MaxUniformBufferRange,
            ),
            BindingKind::StorageTexelBuffer => (
                limits.min_texel_buffer_offset_alignment,
                Limit::MinTexelBufferOffsetAlignment,
                limits.max_texel_buffer_elements,
                Limit::MaxTexelBufferElements,
            ),
            BindingKind::SampledImage | BindingKind::StorageImage => continue,
        };
        if r.offset % alignment != 0 {
            return Err(Error::Misaligned {
                pass: k,
                binding: b,
                offset: r.offset,
                alignment,
                limit: alignment_limit,
            });
        }
        let size = r.buffer.size();
        if r.range == 0
            || !r.range.is_multiple_of(unit)
            || r.offset.checked_add(r.range).is_none_or(|end| end > size)
        {
            return mismatch(
                Some(b),
                Mismatch::OutsideBuffer {
                    offset: r.offset,
                    range: r.range,
                    size,
                },
            );
        }
        if r.range / unit > max_range {
            return Err(Error::DeviceLimit {
                limit: range_limit,
                needed: r.range / unit,
                available: max_range,
                pass: Some(k),
                binding: Some(b),
            });
        }
    }
    Ok(())
}
