//! Collects every validation message of one instance, so a test can fail on them.

use std::ffi::c_void;
use std::sync::Mutex;

use ash::vk;

/// The messages the validation layer reported, in order, until drained.
#[derive(Debug, Default)]
pub struct Canary {
    messages: Mutex<Vec<String>>,
}

impl Canary {
    /// Takes the messages collected so far.
    pub fn drain(&self) -> Vec<String> {
        std::mem::take(&mut *self.messages.lock().unwrap_or_else(|p| p.into_inner()))
    }

    fn push(&self, message: String) {
        self.messages
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(message);
    }
}

/// The debug-utils callback. `user_data` is the `Canary` owned by the instance, which
/// outlives the messenger (the messenger is destroyed first).
pub(super) unsafe extern "system" fn callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user_data: *mut c_void,
) -> vk::Bool32 {
    if data.is_null() || user_data.is_null() {
        return vk::FALSE;
    }
    // SAFETY: the layer passes a valid callback-data struct for the duration of the
    // call, and user_data is the `Canary` the instance registered and keeps alive.
    let (data, canary) = unsafe { (&*data, &*(user_data as *const Canary)) };
    // SAFETY: the layer's message is null-terminated for the duration of the call.
    let message = unsafe { data.message_as_c_str() }
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    canary.push(format!("[{severity:?} {types:?}] {message}"));
    vk::FALSE
}

impl super::Device {
    /// Test hook for the canary: creates a buffer with no usage flags, which the
    /// validation layer must report (VUID-VkBufferCreateInfo-usage-requiredbitmask).
    #[cfg(test)]
    pub(crate) fn misuse_for_canary_test(&self) {
        let info = vk::BufferCreateInfo::default()
            .size(64)
            .usage(vk::BufferUsageFlags::empty())
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: deliberately invalid usage flags; drivers accept the call (the usage
        // is only a hint to them), and the layer only reports it.
        if let Ok(b) = unsafe { self.raw.create_buffer(&info, None) } {
            // SAFETY: the buffer was just created, has no memory and is not in use.
            unsafe { self.raw.destroy_buffer(b, None) };
        }
    }
}
