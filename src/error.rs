//! One error type for the library. Each variant carries the context a user needs to
//! act on it: which file, which channel, which key, which light.
//!
//! Names in errors come from input files and command lines nobody checked: every
//! string an error displays goes through [`escaped`] (or [`escaped_within`]), so that
//! an error stays one line and no terminal escape reaches a terminal.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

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
    #[error(
        "no Vulkan device matches `{}`; devices found: {}",
        name(wanted),
        text(found)
    )]
    DeviceNotFound { wanted: String, found: String },

    /// `--device auto` under a scheduler's GPU assignment (`CUDA_VISIBLE_DEVICES`, …)
    /// that names no device here. Never answered by falling back to another device.
    #[error("{}; devices found: {}", text(message), text(found))]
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

    /// The Vulkan loader implements an older Vulkan than illum needs. Both versions are
    /// packed Vulkan versions (`vk::make_api_version`).
    #[error(
        "the Vulkan loader supports only Vulkan {}; illum needs Vulkan {}",
        crate::vk::version_string(*found),
        crate::vk::version_string(*needed)
    )]
    LoaderTooOld { found: u32, needed: u32 },

    /// Work needs more of a device limit than the device offers: `needed` against the
    /// device's `available`. The evaluator plans its passes within the limits, so this
    /// means a device below the limits illum relies on, or a bug in the plan.
    #[error("{}device limit {limit}: {needed} needed, the device allows {available}", site(*pass, *binding))]
    DeviceLimit {
        limit: Limit,
        needed: u64,
        available: u64,
        /// The dispatch it was found in, when it was one.
        pass: Option<usize>,
        /// The binding of that dispatch, when the limit is per binding.
        binding: Option<usize>,
    },

    /// A binding's offset is not a multiple of the device's alignment `limit`.
    #[error(
        "pass {pass}, binding {binding}: offset {offset} is not a multiple of {limit} = {alignment}"
    )]
    Misaligned {
        pass: usize,
        binding: usize,
        offset: u64,
        alignment: u64,
        limit: Limit,
    },

    /// A dispatch does not match the pipeline it was recorded with (a bug in illum,
    /// caught before any Vulkan call).
    #[error("{}{mismatch}", site(Some(*pass), *binding))]
    PassMismatch {
        pass: usize,
        binding: Option<usize>,
        mismatch: Mismatch,
    },

    /// A pipeline was asked for with an invalid interface (a bug in illum, caught before
    /// any Vulkan call).
    #[error("pipeline: {0}")]
    PipelineInterface(Mismatch),

    /// No memory type fits a buffer.
    #[error("no Vulkan memory type is host-visible for a {bytes}-byte buffer")]
    NoMemoryType { bytes: u64 },

    /// WGSL → SPIR-V compilation failed (a bug in illum, never user input).
    #[error("shader variant {}: {stage} failed: {}", name(variant), text(message))]
    Shader {
        variant: String,
        stage: &'static str,
        message: String,
    },

    /// WGSL given in place of illum's shader does not compile; `at` is the line and
    /// column (1-based) where naga found the error.
    #[error("{}: {}{stage} failed: {}", origin_name(origin), line_column(*at), text(message))]
    ShaderSource {
        origin: String,
        stage: &'static str,
        at: Option<(u32, u32)>,
        message: String,
    },

    /// A file could not be read or written.
    #[error("{}: {}", shown(path), text(&source.to_string()))]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },

    /// The scene is malformed: `key` is a path such as `lights[2].intensity`.
    #[error("{}: {}: {}", origin_name(origin), name(key), text(message))]
    Scene {
        origin: String,
        key: String,
        message: String,
    },

    /// The G-buffer is malformed.
    #[error("{}: {}", origin_name(origin), text(message))]
    GBuffer { origin: String, message: String },

    /// The G-buffer lacks channels the plan reads.
    #[error(
        "{}: no {channels} channels; this scene needs them for {needed_for}",
        origin_name(origin)
    )]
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

    /// An input claims more memory than its budget allows (see
    /// [`crate::io::exr::ReadOptions`]): nothing was allocated for it.
    #[error(
        "{}: {} claims {} of decoded samples, over the budget of {} \
         (--max-gbuffer-mib, or ReadOptions::max_bytes)",
        origin_name(origin),
        name(what),
        crate::error::bytes(*claimed),
        crate::error::bytes(*budget)
    )]
    Budget {
        origin: String,
        what: String,
        claimed: u64,
        budget: u64,
    },

    /// An input file is larger than its cap; it was not read.
    #[error("{}: {} bytes, over the cap of {} for {what}", shown(path), size, cap)]
    TooLarge {
        path: PathBuf,
        what: &'static str,
        size: u64,
        cap: u64,
    },

    /// An image file could not be decoded or encoded.
    #[error("{}: {}", shown(path), text(message))]
    Image { path: PathBuf, message: String },

    /// A caller's device lacks what illum needs (see `gpu::engine::requirements`).
    #[error("the device does not meet illum's requirements: {}", text(requirement))]
    DeviceUnsupported { requirement: String },

    /// A frame slot outside the engine's `frames_in_flight`.
    #[error("frame slot {slot} does not exist; the engine has {slots} frame slots")]
    FrameSlot { slot: usize, slots: usize },

    /// A caller's GPU buffer is missing or too small for what the plan reads.
    #[error("GPU input {input}: {}", text(message))]
    GpuInput {
        input: &'static str,
        message: String,
    },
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

impl Error {
    /// Whether the failure belongs to this attempt, not to the input or the machine: the
    /// device was lost or memory ran out. A new [`crate::gpu::Gpu`] may succeed where this
    /// one failed (a lost device stays lost).
    pub fn is_transient(&self) -> bool {
        use ash::vk::Result as R;
        matches!(
            self,
            Error::Vulkan {
                result: R::ERROR_DEVICE_LOST
                    | R::ERROR_OUT_OF_DEVICE_MEMORY
                    | R::ERROR_OUT_OF_HOST_MEMORY,
                ..
            }
        )
    }

    /// Whether this machine has no Vulkan illum can use: no loader, a loader older than
    /// Vulkan 1.1, no device, or none that matches the device asked for.
    pub fn is_no_device(&self) -> bool {
        matches!(
            self,
            Error::NoDevice
                | Error::DeviceNotFound { .. }
                | Error::AssignedDeviceMissing { .. }
                | Error::LoaderMissing { .. }
                | Error::LoaderTooOld { .. }
        )
    }
}

/// A Vulkan device limit, by its name in `VkPhysicalDeviceLimits`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Limit {
    MaxComputeWorkGroupCountX,
    MaxPushConstantsSize,
    MaxStorageBufferRange,
    MaxUniformBufferRange,
    MinStorageBufferOffsetAlignment,
    MinUniformBufferOffsetAlignment,
    MaxTexelBufferElements,
    MinTexelBufferOffsetAlignment,
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(match self {
            Limit::MaxComputeWorkGroupCountX => "maxComputeWorkGroupCount[0]",
            Limit::MaxPushConstantsSize => "maxPushConstantsSize",
            Limit::MaxStorageBufferRange => "maxStorageBufferRange",
            Limit::MaxUniformBufferRange => "maxUniformBufferRange",
            Limit::MinStorageBufferOffsetAlignment => "minStorageBufferOffsetAlignment",
            Limit::MinUniformBufferOffsetAlignment => "minUniformBufferOffsetAlignment",
            Limit::MaxTexelBufferElements => "maxTexelBufferElements",
            Limit::MinTexelBufferOffsetAlignment => "minTexelBufferOffsetAlignment",
        })
    }
}

/// How a dispatch or a pipeline interface is malformed, with the numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Mismatch {
    #[error("{given} bindings for a pipeline with {expected}")]
    BindingCount { given: usize, expected: usize },
    #[error("{given} bytes of push constants for a pipeline with {expected}")]
    PushConstantBytes { given: usize, expected: usize },
    #[error("{bytes} bytes of push constants is not a multiple of 4")]
    PushConstantsUnaligned { bytes: u32 },
    #[error("the code does not start with the SPIR-V magic number")]
    NotSpirv,
    #[error("no workgroups")]
    NoWorkgroups,
    #[error("the buffer belongs to another device")]
    ForeignBuffer,
    #[error("a buffer given for an image binding, or an image for a buffer binding")]
    BindingType,
    #[error("range {offset}+{range} is empty or outside a {size}-byte buffer")]
    OutsideBuffer { offset: u64, range: u64, size: u64 },
}

/// "line 20, column 33: " in front of a message, when the place is known.
fn line_column(at: Option<(u32, u32)>) -> String {
    at.map_or(String::new(), |(line, column)| {
        format!("line {line}, column {column}: ")
    })
}

/// "pass 3, binding 4: " (or less) in front of a message.
fn site(pass: Option<usize>, binding: Option<usize>) -> String {
    match (pass, binding) {
        (Some(p), Some(b)) => format!("pass {p}, binding {b}: "),
        (Some(p), None) => format!("pass {p}: "),
        (None, Some(b)) => format!("binding {b}: "),
        (None, None) => String::new(),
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

/// A byte count as people read it: "4294967296 bytes (4.0 GiB)".
pub(crate) fn bytes(n: u64) -> String {
    let mib = n as f64 / f64::from(1u32 << 20);
    if mib >= 1024.0 {
        format!("{n} bytes ({:.1} GiB)", mib / 1024.0)
    } else if mib >= 1.0 {
        format!("{n} bytes ({mib:.1} MiB)")
    } else {
        format!("{n} bytes")
    }
}

/// illum's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The most bytes [`escaped`] shows of one name (a key, a layer, a channel, a device):
/// enough for any name a person gave, while a hostile one (a 10 MB key) stays short.
pub const NAME_CAP: usize = 256;

/// The most bytes an error shows of a path or of a message that may quote names
/// (a parser's, a decoder's): a path as long as Linux allows (`PATH_MAX`) fits.
pub const TEXT_CAP: usize = 4096;

/// `text` as one printable line of at most [`NAME_CAP`] bytes (see [`escaped_within`]).
pub fn escaped(text: &str) -> Cow<'_, str> {
    escaped_within(text, NAME_CAP)
}

/// `text` as one printable line: control characters (C0, DEL, C1) as `\n`, `\r`,
/// `\t`, `\x1b` or `\u{9b}`, and the Unicode line separators and bidirectional
/// overrides, which reorder or break what a terminal shows, as `\u{202e}`; any other
/// character, `Vüé层🌈` say, as itself. Past `cap` bytes the rest is left out and a
/// marker says how long `text` was: `…(10485760 bytes in all)`. Backslashes are kept,
/// so escaping twice changes nothing.
pub fn escaped_within(text: &str, cap: usize) -> Cow<'_, str> {
    if text.len() <= cap && !text.chars().any(needs_escape) {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len().min(cap) + 32);
    for c in text.chars() {
        let before = out.len();
        push_escaped(&mut out, c);
        if out.len() > cap {
            out.truncate(before);
            out += &format!("…({} bytes in all)", text.len());
            break;
        }
    }
    Cow::Owned(out)
}

fn needs_escape(c: char) -> bool {
    c.is_control()
        || matches!(c, '\u{2028}' | '\u{2029}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}')
}

fn push_escaped(out: &mut String, c: char) {
    use std::fmt::Write;
    match c {
        '\n' => out.push_str("\\n"),
        '\r' => out.push_str("\\r"),
        '\t' => out.push_str("\\t"),
        c if needs_escape(c) && (c as u32) < 0x80 => {
            let _ = write!(out, "\\x{:02x}", c as u32);
        }
        c if needs_escape(c) => {
            let _ = write!(out, "\\u{{{:x}}}", c as u32);
        }
        c => out.push(c),
    }
}

/// A name, escaped and capped at [`NAME_CAP`].
fn name(text: &str) -> Cow<'_, str> {
    escaped(text)
}

/// A message or list that may quote names, escaped and capped at [`TEXT_CAP`].
fn text(text: &str) -> Cow<'_, str> {
    escaped_within(text, TEXT_CAP)
}

/// Where an error came from: a path (or "scene"), capped like one.
fn origin_name(origin: &str) -> Cow<'_, str> {
    escaped_within(origin, TEXT_CAP)
}

/// A path, escaped and capped at [`TEXT_CAP`].
fn shown(path: &Path) -> String {
    escaped_within(&path.display().to_string(), TEXT_CAP).into_owned()
}

/// `message` with each name it quotes between backticks capped at [`NAME_CAP`]:
/// serde's messages quote the key they refused (`unknown field `…``).
pub(crate) fn quoted_names_capped(message: &str) -> Cow<'_, str> {
    if message.len() <= NAME_CAP {
        return Cow::Borrowed(message);
    }
    let mut out = String::new();
    for (k, part) in message.split('`').enumerate() {
        if k > 0 {
            out.push('`');
        }
        // Odd parts are between backticks.
        if k % 2 == 1 {
            out += &escaped(part);
        } else {
            out += part;
        }
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped_and_other_text_kept() {
        assert_eq!(escaped("Vüé层🌈"), "Vüé层🌈");
        assert_eq!(escaped("a\nb\x1b[31mc\td\r"), "a\\nb\\x1b[31mc\\td\\r");
        assert_eq!(
            escaped("\u{7f}\u{9b}\u{202e}\0"),
            "\\x7f\\u{9b}\\u{202e}\\x00"
        );
        let once = escaped("x\ny").into_owned();
        assert_eq!(escaped(&once), once);
    }

    #[test]
    fn long_names_are_capped_with_their_length() {
        let long = "层".repeat(1000);
        let e = escaped(&long);
        assert!(e.len() <= NAME_CAP + 32, "{}", e.len());
        assert!(e.ends_with("…(3000 bytes in all)"), "{e}");
        assert!(e.starts_with("层层"));
        let msg = format!("unknown field `{}`, expected `eye`", "k".repeat(10_000));
        let m = quoted_names_capped(&msg);
        assert!(m.len() < 400 && m.ends_with("`, expected `eye`"), "{m}");
    }
}
