//! The pipeline cache: one per device wrapper, filled by every pipeline illum creates on
//! it, seeded from and saved to bytes the caller keeps between runs, so that a frame
//! never pays a compile the last run already paid.

use ash::vk;

use super::device::Device;
use crate::error::{Error, Result};

/// Bytes of `VkPipelineCacheHeaderVersionOne`.
const HEADER_BYTES: usize = 32;

/// Whether `data` starts with a well-formed version-one header. The driver checks the
/// vendor, device and cache UUID itself and ignores data of another device, but the
/// header's own fields must be sound for the call to be valid; anything else (a
/// truncated or foreign file) starts an empty cache instead.
fn well_formed(data: &[u8]) -> bool {
    let word = |i: usize| {
        data.get(i..i + 4)
            .and_then(|b| b.try_into().ok())
            .map(u32::from_ne_bytes)
    };
    data.len() >= HEADER_BYTES
        && word(0) == Some(HEADER_BYTES as u32)
        && word(4) == Some(vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32)
}

/// A new pipeline cache on `raw`, seeded with `initial` when it is well formed.
pub(super) fn create(raw: &ash::Device, initial: &[u8]) -> Result<vk::PipelineCache> {
    let seed: &[u8] = if well_formed(initial) { initial } else { &[] };
    let info = vk::PipelineCacheCreateInfo::default().initial_data(seed);
    // SAFETY: the create info and its data outlive the call; the data is empty or has
    // a well-formed header; the cache is destroyed with its device wrapper (`destroy`).
    unsafe { raw.create_pipeline_cache(&info, None) }.map_err(Error::vk("vkCreatePipelineCache"))
}

/// Destroys the device's cache, if it has one; from `Device`'s Drop only.
pub(super) fn destroy(device: &Device) {
    if device.pipeline_cache == vk::PipelineCache::null() {
        return;
    }
    // SAFETY: called from the device wrapper's Drop, so no pipeline of illum's is
    // being created with the cache; the cache is illum's own object.
    unsafe {
        device
            .raw
            .destroy_pipeline_cache(device.pipeline_cache, None)
    };
}

impl Device {
    /// The pipeline cache's contents, to seed the next run with (empty when the device
    /// has no cache).
    pub fn pipeline_cache_data(&self) -> Result<Vec<u8>> {
        if self.pipeline_cache == vk::PipelineCache::null() {
            return Ok(Vec::new());
        }
        // SAFETY: the cache is this device's and live; Vulkan synchronises reads of a
        // cache with its use in pipeline creation internally.
        unsafe { self.raw.get_pipeline_cache_data(self.pipeline_cache) }
            .map_err(Error::vk("vkGetPipelineCacheData"))
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn only_well_formed_headers_seed_the_cache() {
        let mut header = vec![0u8; 32];
        header[0..4].copy_from_slice(&32u32.to_ne_bytes());
        header[4..8].copy_from_slice(&1u32.to_ne_bytes());
        assert!(super::well_formed(&header));
        assert!(!super::well_formed(&header[..31]));
        header[0] = 16;
        assert!(!super::well_formed(&header));
        assert!(!super::well_formed(b"not a cache"));
    }
}
