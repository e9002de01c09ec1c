//! A caller's image views as a dispatch binds them: sampled images the shader reads
//! with `textureLoad` (no sampler, no filtering), and storage images it writes.

use std::sync::Arc;

use ash::vk;

use super::device::Device;

/// A caller's image view and the layout it is in while the recorded work runs.
pub struct ExternalImage {
    view: vk::ImageView,
    layout: vk::ImageLayout,
    device: Arc<Device>,
}

impl ExternalImage {
    /// # Safety
    /// `view` is a live 2D image view of `device`, of one mip level and one layer, whose
    /// image was created with the usage its binding needs (`SAMPLED` for a sampled
    /// image, `STORAGE` for a storage image); the image is in `layout` while the work
    /// that binds it runs, and the view stays alive until that work completed.
    pub unsafe fn new(
        device: &Arc<Device>,
        view: vk::ImageView,
        layout: vk::ImageLayout,
    ) -> ExternalImage {
        ExternalImage {
            view,
            layout,
            device: device.clone(),
        }
    }

    pub fn view(&self) -> vk::ImageView {
        self.view
    }

    pub fn layout(&self) -> vk::ImageLayout {
        self.layout
    }

    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }
}
