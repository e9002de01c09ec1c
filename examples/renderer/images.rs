//! The renderer's images as illum reads and writes them: created with the usage the
//! contract asks for (`SAMPLED` inputs, a `STORAGE` output), filled from a host
//! buffer by a copy, left in the layout the contract names, and read back by a copy.

use illum::ash::vk;
use illum::gpu::engine::{GpuImage, ImageFormat};

use super::{App, HostBuffer};

/// An image with its memory and one view.
pub struct DeviceImage {
    pub image: vk::Image,
    pub memory: vk::DeviceMemory,
    pub view: vk::ImageView,
    pub format: ImageFormat,
    pub width: u32,
    pub height: u32,
}

impl DeviceImage {
    fn aspect(&self) -> vk::ImageAspectFlags {
        if self.format == ImageFormat::D32Float {
            vk::ImageAspectFlags::DEPTH
        } else {
            vk::ImageAspectFlags::COLOR
        }
    }

    /// As illum reads it (`SHADER_READ_ONLY_OPTIMAL`).
    pub fn sampled(&self) -> GpuImage {
        GpuImage::sampled(self.view, self.format, self.width, self.height)
    }

    /// As illum writes it (`GENERAL`).
    pub fn storage(&self) -> GpuImage {
        GpuImage::storage(self.view, self.format, self.width, self.height)
    }

    fn copy(&self) -> vk::BufferImageCopy {
        vk::BufferImageCopy::default()
            .image_subresource(vk::ImageSubresourceLayers {
                aspect_mask: self.aspect(),
                mip_level: 0,
                base_array_layer: 0,
                layer_count: 1,
            })
            .image_extent(vk::Extent3D {
                width: self.width,
                height: self.height,
                depth: 1,
            })
    }
}

impl App {
    /// A `width`×`height` image of `format` with `usage` (plus transfers), in
    /// device memory.
    pub fn device_image(
        &self,
        format: ImageFormat,
        usage: vk::ImageUsageFlags,
        width: u32,
        height: u32,
    ) -> DeviceImage {
        let d = &self.device;
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(format.vk())
            .extent(vk::Extent3D {
                width,
                height,
                depth: 1,
            })
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(usage | vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::TRANSFER_SRC);
        // SAFETY: valid create info; destroyed in `destroy_image`.
        let image = unsafe { d.create_image(&info, None) }.unwrap();
        // SAFETY: live image.
        let req = unsafe { d.get_image_memory_requirements(image) };
        let alloc = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(
                self.memory_type(req.memory_type_bits, vk::MemoryPropertyFlags::empty()),
            );
        // SAFETY: a memory type the image accepts; bound once.
        let memory = unsafe { d.allocate_memory(&alloc, None) }.unwrap();
        // SAFETY: fresh memory, large enough.
        unsafe { d.bind_image_memory(image, memory, 0) }.unwrap();
        let mut out = DeviceImage {
            image,
            memory,
            view: vk::ImageView::null(),
            format,
            width,
            height,
        };
        let view_info = vk::ImageViewCreateInfo::default()
            .image(image)
            .view_type(vk::ImageViewType::TYPE_2D)
            .format(format.vk())
            .subresource_range(range(out.aspect()));
        // SAFETY: live image with memory.
        out.view = unsafe { d.create_image_view(&view_info, None) }.unwrap();
        out
    }

    /// Records the copy of `texels` into `image` and leaves it in `layout`, its
    /// contents visible to compute-shader reads (the contract's "before").
    pub fn fill_image(
        &self,
        cb: vk::CommandBuffer,
        image: &DeviceImage,
        texels: &HostBuffer,
        layout: vk::ImageLayout,
    ) {
        self.transition(
            cb,
            image,
            (
                vk::ImageLayout::UNDEFINED,
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::AccessFlags::empty(),
            ),
            (
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_WRITE,
            ),
        );
        // SAFETY: `cb` is recording; the buffer holds the whole image's texels.
        unsafe {
            self.device.cmd_copy_buffer_to_image(
                cb,
                texels.buffer,
                image.image,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &[image.copy()],
            )
        };
        self.transition(
            cb,
            image,
            (
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_WRITE,
            ),
            (
                layout,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
            ),
        );
    }

    /// Records the copy of `image` (written by illum, in `GENERAL`) into `texels`,
    /// visible to the host after the fence (the contract's "after").
    pub fn read_image(&self, cb: vk::CommandBuffer, image: &DeviceImage, texels: &HostBuffer) {
        self.transition(
            cb,
            image,
            (
                vk::ImageLayout::GENERAL,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_WRITE,
            ),
            (
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_READ,
            ),
        );
        // SAFETY: `cb` is recording; the buffer has room for the whole image.
        unsafe {
            self.device.cmd_copy_image_to_buffer(
                cb,
                image.image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                texels.buffer,
                &[image.copy()],
            )
        };
        self.barrier(
            cb,
            (
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_WRITE,
            ),
            (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
        );
    }

    /// Records the copy of an attachment illum read (in `layout`) into `texels`, for
    /// the host after the fence, and back.
    pub fn read_attachment(
        &self,
        cb: vk::CommandBuffer,
        image: &DeviceImage,
        layout: vk::ImageLayout,
        texels: &HostBuffer,
    ) {
        let read_only = (
            layout,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::empty(),
        );
        let transfer = (
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_READ,
        );
        self.transition(cb, image, read_only, transfer);
        // SAFETY: `cb` is recording; the buffer has room for the whole image.
        unsafe {
            self.device.cmd_copy_image_to_buffer(
                cb,
                image.image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                texels.buffer,
                &[image.copy()],
            )
        };
        self.transition(cb, image, transfer, read_only);
        self.barrier(
            cb,
            (
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_WRITE,
            ),
            (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
        );
    }

    /// An image layout transition from `src` (layout, stage, access) to `dst`.
    pub fn transition(
        &self,
        cb: vk::CommandBuffer,
        image: &DeviceImage,
        src: (vk::ImageLayout, vk::PipelineStageFlags, vk::AccessFlags),
        dst: (vk::ImageLayout, vk::PipelineStageFlags, vk::AccessFlags),
    ) {
        let b = vk::ImageMemoryBarrier::default()
            .old_layout(src.0)
            .new_layout(dst.0)
            .src_access_mask(src.2)
            .dst_access_mask(dst.2)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image.image)
            .subresource_range(range(image.aspect()));
        // SAFETY: `cb` is recording; the image is live.
        unsafe {
            self.device.cmd_pipeline_barrier(
                cb,
                src.1,
                dst.1,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &[b],
            )
        };
    }

    pub fn destroy_image(&self, image: DeviceImage) {
        // SAFETY: the caller waited for every use of the image.
        unsafe {
            self.device.destroy_image_view(image.view, None);
            self.device.destroy_image(image.image, None);
            self.device.free_memory(image.memory, None);
        }
    }
}

fn range(aspect: vk::ImageAspectFlags) -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange {
        aspect_mask: aspect,
        base_mip_level: 0,
        level_count: 1,
        base_array_layer: 0,
        layer_count: 1,
    }
}
