//! One error type for the library. Each variant carries the context a user needs to
//! act on it: which file, which channel, which key, which light.

use std::path::PathBuf;

/// Everything that can go wrong in illum. New variants may be added, so match with
/// a wildcard arm.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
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

    /// The G-buffer lacks channels the plan reads.
    #[error("{origin}: no {channels} channels; this scene needs them for {needed_for}")]
    MissingChannel {
        origin: String,
        /// The channel names looked for, e.g. `Position.X/Y/Z`.
        channels: &'static str,
        /// The terms that read them.
        needed_for: &'static str,
    },

    /// A plan was used with a scene or G-buffer it was not made for.
    #[error("{0}; make the plan from the scene and G-buffer it shades (Plan::for_gbuffer)")]
    PlanMismatch(PlanMismatch),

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

/// How a plan and the scene or G-buffer it is used with disagree.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanMismatch {
    #[error("the plan was made for another scene (or this scene before it changed)")]
    Scene,
    #[error("the plan was made for a {plan:?} G-buffer, not {gbuffer:?}")]
    Size {
        plan: (u32, u32),
        gbuffer: (u32, u32),
    },
    #[error(
        "the plan was made for a G-buffer with material layers {plan:#07b}, not {gbuffer:#07b}"
    )]
    Layers { plan: u8, gbuffer: u8 },
    #[error(
        "the plan's range dropping or tiles were computed from another G-buffer's positions \
         and normals"
    )]
    Content,
}

/// illum's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
