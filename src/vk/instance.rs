//! The Vulkan instance: loader, optional validation layer, debug messenger.

use std::ffi::{c_char, CStr};
use std::sync::Arc;

use ash::vk;

use super::canary::{self, Canary};
use crate::error::{Error, Result};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// Whether to run under the Khronos validation layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Validation {
    /// `ILLUM_VALIDATION=1` makes it required and `0` turns it off; otherwise on
    /// when the layer is installed in debug builds, off in release builds (the
    /// layer slows every call, and a shipped renderer or farm job has not asked
    /// for it).
    #[default]
    Auto,
    /// On; an error when the layer is missing. Tests use this.
    Required,
    Off,
}

/// An instance with, when validation is on, a messenger feeding a [`Canary`].
pub struct Instance {
    messenger: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    canary: Arc<Canary>,
    pub(super) raw: ash::Instance,
    pub(super) api_version: u32,
    /// Whether dropping this destroys `raw`: true when illum created it, or when a
    /// caller handed it over (`raw.rs`).
    destroy: bool,
    // Dropped last: the loader library must outlive every Vulkan object.
    _entry: ash::Entry,
}

impl Instance {
    /// Loads the Vulkan loader and creates an instance.
    pub fn new(validation: Validation) -> Result<Arc<Instance>> {
        // SAFETY: loading libvulkan runs its initialisers; that is the documented
        // way to use a run-time loaded loader, and nothing else is loaded here.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| Error::LoaderMissing {
            reason: e.to_string(),
        })?;
        // SAFETY: plain queries on a loaded entry.
        let loader_version = unsafe { entry.try_enumerate_instance_version() }
            .map_err(Error::vk("vkEnumerateInstanceVersion"))?
            .unwrap_or(vk::API_VERSION_1_0);
        if loader_version < vk::API_VERSION_1_1 {
            return Err(Error::LoaderTooOld {
                found: loader_version,
                needed: vk::API_VERSION_1_1,
            });
        }
        let api_version = loader_version.min(vk::API_VERSION_1_3);

        let env = std::env::var("ILLUM_VALIDATION").ok();
        let validation = match (validation, env.as_deref()) {
            (Validation::Auto, Some("0")) => Validation::Off,
            (Validation::Auto, Some("1")) => Validation::Required,
            (v, _) => v,
        };
        let layer_present = {
            // SAFETY: plain query on a loaded entry.
            let layers = unsafe { entry.enumerate_instance_layer_properties() }
                .map_err(Error::vk("vkEnumerateInstanceLayerProperties"))?;
            layers
                .iter()
                .any(|l| l.layer_name_as_c_str() == Ok(VALIDATION_LAYER))
        };
        let enable = match validation {
            Validation::Required if !layer_present => return Err(Error::ValidationLayerMissing),
            Validation::Required => true,
            Validation::Auto => layer_present && cfg!(debug_assertions),
            Validation::Off => false,
        };

        let canary = Arc::new(Canary::default());
        let app = vk::ApplicationInfo::default()
            .application_name(c"illum")
            .engine_name(c"illum")
            .api_version(api_version);
        let layers: Vec<*const c_char> = if enable {
            vec![VALIDATION_LAYER.as_ptr()]
        } else {
            vec![]
        };
        let extensions: Vec<*const c_char> = if enable {
            vec![ash::ext::debug_utils::NAME.as_ptr()]
        } else {
            vec![]
        };
        let mut messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                    | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(canary::callback))
            .user_data(Arc::as_ptr(&canary) as *mut _);
        let mut create_info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&extensions);
        if enable {
            // Also catches messages from vkCreateInstance/vkDestroyInstance themselves.
            create_info = create_info.push_next(&mut messenger_info);
        }
        // SAFETY: create_info and everything it points to live until the call returns.
        let raw = unsafe { entry.create_instance(&create_info, None) }
            .map_err(Error::vk("vkCreateInstance"))?;
        let messenger = if enable {
            let loader = ash::ext::debug_utils::Instance::new(&entry, &raw);
            // SAFETY: the canary behind user_data is owned by this Instance and is
            // dropped after the messenger is destroyed (see Drop).
            match unsafe { loader.create_debug_utils_messenger(&messenger_info, None) } {
                Ok(m) => Some((loader, m)),
                Err(result) => {
                    // SAFETY: no child object of `raw` exists yet.
                    unsafe { raw.destroy_instance(None) };
                    return Err(Error::Vulkan {
                        call: "vkCreateDebugUtilsMessengerEXT",
                        result,
                    });
                }
            }
        } else {
            None
        };
        Ok(Arc::new(Instance {
            messenger,
            canary,
            raw,
            api_version,
            destroy: true,
            _entry: entry,
        }))
    }

    /// A caller's instance (see `raw.rs`): no messenger of illum's; destroyed on drop
    /// only when `destroy`.
    pub(super) fn borrowed(
        entry: ash::Entry,
        raw: ash::Instance,
        api_version: u32,
        destroy: bool,
    ) -> Arc<Instance> {
        Arc::new(Instance {
            messenger: None,
            canary: Arc::new(Canary::default()),
            raw,
            api_version,
            destroy,
            _entry: entry,
        })
    }

    /// Whether the validation layer is on.
    pub fn validation_enabled(&self) -> bool {
        self.messenger.is_some()
    }

    /// The messages the validation layer reported on this instance.
    pub fn canary(&self) -> &Arc<Canary> {
        &self.canary
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // The messenger goes just before the instance, so that destroying the instance
        // is still reported to the canary.
        if let Some((loader, messenger)) = self.messenger.take() {
            // SAFETY: the messenger is this instance's and no other thread uses it.
            unsafe { loader.destroy_debug_utils_messenger(messenger, None) };
        }
        if !self.destroy {
            return;
        }
        // SAFETY: every child object holds an Arc<Instance> (devices; a device leaked
        // after a failed wait keeps its Arc for good), so none is alive now; a caller
        // who handed its instance over promised the same of its own objects.
        unsafe { self.raw.destroy_instance(None) };
    }
}

/// "1.3.230" from a packed Vulkan version.
pub fn version_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}
