//! One error type for the library. Each variant carries the context a user needs to
//! act on it: which file, which channel, which key, which light.

use std::path::PathBuf;

/// Everything that can go wrong in illum.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The Vulkan loader library could not be loaded.
    #[error(
        "the Vulkan loader (libvulkan.so.1) could not be loaded: {reason}; install it with \
         `apt-get install libvulkan1 mesa-vulkan-drivers` (lavapipe runs Vulkan on the CPU)"
    )]
    LoaderMissing { reason: String },

    /// The loader works but no device (driver) is there.
    #[error(
        "no Vulkan device found; install a driver, e.g. `apt-get install mesa-vulkan-drivers` \
         for lavapipe (Vulkan on the CPU)"
    )]
    NoDevice,

    /// `--device` matched nothing.
    #[error("no Vulkan device matches `{wanted}`; devices found: {found}")]
    DeviceNotFound { wanted: String, found: String },

    /// `--device auto` under a scheduler's GPU assignment (`CUDA_VISIBLE_DEVICES`, …)
    /// that names no device here. Never answered by falling back to another device.
    #[error("{message}; devices found: {found}")]
    AssignedDeviceMissing { message: String, found: String },

    /// The validation layer was required (tests) but is not installed.
    #[error(
        "the Vulkan validation layer VK_LAYER_KHRONOS_validation is required but not installed; \
         install it with `apt-get install vulkan-validationlayers`"
    )]
    ValidationLayerMissing,

    /// A Vulkan call failed.
    #[error("Vulkan call {call} failed: {result}")]
    Vulkan {
        call: &'static str,
        result: ash::vk::Result,
    },

    /// The device cannot run the shader as planned.
    #[error("device limit: {0}")]
    DeviceLimit(String),

    /// No memory type fits a buffer.
    #[error("no Vulkan memory type is host-visible for a {bytes}-byte buffer")]
    NoMemoryType { bytes: u64 },

    /// WGSL → SPIR-V compilation failed (a bug in illum, never user input).
    #[error("shader variant {variant}: {stage} failed: {message}")]
    Shader {
        variant: String,
        stage: &'static str,
        message: String,
    },

    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    /// The scene is malformed: `key` is a path such as `lights[2].intensity`.
    #[error("{origin}: {key}: {message}")]
    Scene {
        origin: String,
        key: String,
        message: String,
    },

    /// The G-buffer is malformed.
    #[error("{origin}: {message}")]
    GBuffer { origin: String, message: String },

    /// An image file could not be decoded or encoded.
    #[error("{}: {message}", path.display())]
    Image { path: PathBuf, message: String },
}

impl Error {
    /// Wraps a Vulkan result with the name of the call that produced it.
    pub(crate) fn vk(call: &'static str) -> impl FnOnce(ash::vk::Result) -> Error {
        move |result| Error::Vulkan { call, result }
    }

    pub(crate) fn scene(key: impl Into<String>, message: impl Into<String>) -> Error {
        Error::Scene {
            origin: "scene".into(),
            key: key.into(),
            message: message.into(),
        }
    }

    /// Names the file a scene error came from.
    pub(crate) fn in_scene_file(self, origin: &str) -> Error {
        match self {
            Error::Scene { key, message, .. } => Error::Scene {
                origin: origin.into(),
                key,
                message,
            },
            other => other,
        }
    }
}

impl From<ash::vk::Result> for Error {
    fn from(result: ash::vk::Result) -> Self {
        Error::Vulkan {
            call: "vulkan",
            result,
        }
    }
}

/// illum's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
