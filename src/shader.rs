//! WGSL → SPIR-V, at run time, with naga: parse → validate → `process_overrides` →
//! SPIR-V. naga emits no Vulkan specialisation constants, so each [`VariantKey`] is a
//! module of its own; callers cache the result by key.

use std::sync::OnceLock;

use crate::error::{Error, Result};
use crate::plan::{SumScheme, VariantKey};

/// The one source of the GPU model.
pub const SOURCE: &str = include_str!("../shaders/shade.wgsl");
/// The entry point that reads one light at a time.
pub const ENTRY_POINT: &str = "main";
/// The entry point that reads the lights in groups, shuffled across the subgroup.
pub const GROUPED_ENTRY_POINT: &str = "main_grouped";
/// The entry point that reads culled lists in groups where a subgroup shades one list.
pub const GROUPED_LIST_ENTRY_POINT: &str = "main_list_grouped";
/// Lights per group of [`GROUPED_ENTRY_POINT`] (`LIGHT_GROUP` in the shader): the
/// smallest subgroup size it runs with.
pub const LIGHT_GROUP: u32 = 8;
// A group of the grouped loop is one block of blocked sums (LightLoop::GroupedBlocks).
const _: () = assert!(LIGHT_GROUP == crate::plan::SUM_BLOCK);

/// Which of a variant's branches go to the driver.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Branches {
    /// Only those its override constants leave live (`crate::prune`): what illum runs.
    #[default]
    Live,
    /// Every branch, as `process_overrides` leaves them: for tests that hold the
    /// pruned modules to these bit for bit.
    All,
}

/// How a variant's light loop reads the lights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LightLoop {
    /// Every invocation reads each light ([`ENTRY_POINT`]).
    Each,
    /// Each invocation of a subgroup reads one light of a group and shuffles it to the
    /// others ([`GROUPED_ENTRY_POINT`]): for variants without culling, with at least
    /// [`GROUPED_FROM_LIGHTS`] lights, on devices with subgroups of at least
    /// [`LIGHT_GROUP`] invocations that can shuffle.
    Grouped,
    /// Culled variants: where every surface pixel of a subgroup shades the same list,
    /// each invocation reads one light of a group of it and shuffles it to the others
    /// ([`GROUPED_LIST_ENTRY_POINT`]); elsewhere each invocation reads its own list.
    /// On devices with subgroups of at least [`LIGHT_GROUP`] invocations that can
    /// shuffle, up to [`SHORT_LISTS_UP_TO`] lights.
    GroupedLists,
    /// [`LightLoop::GroupedLists`] whose lists' loops take 16 lights an iteration
    /// before 4 (the shader's `LONG_LISTS`): beyond [`SHORT_LISTS_UP_TO`] lights, so
    /// that a list of up to [`LONG_LISTS_UP_TO`] shades whole on lavapipe. Not below:
    /// lavapipe runs a loop's body once more, masked, as it leaves, and 16 lights of it
    /// cost a frame of short lists 1.2–1.3×.
    GroupedLongLists,
    /// [`LightLoop::Grouped`] for blocked sums where the chunk's blocks are its runs of
    /// [`SUM_BLOCK`](crate::plan::SUM_BLOCK) = [`LIGHT_GROUP`] lights from its start
    /// (the plan lists every light of the scene in order, each chunk starts at a
    /// multiple of the block): each group is a block, flushed as it ends (the shader's
    /// `GROUPS_ARE_BLOCKS`), the same partial sums as the block-by-block loop, which
    /// on lavapipe runs each block's group loop once more, masked, as it leaves (1.25×
    /// the instructions of plain sums at 256 lights, where this loop takes 1.06× with
    /// compensated blocks).
    /// Chosen by the plan's work (`gpu::record`), never by [`LightLoop::for_variant`].
    GroupedBlocks,
    /// [`LightLoop::Each`] written out for a chunk of this many lights, 1 to
    /// [`UNROLLED_UP_TO`] (the shader's `UNROLLED_LIGHTS`): no loop, and the lights
    /// and push constants read before the first branch, where lavapipe reads a uniform
    /// once for all lanes rather than lane by lane. The same lights in the same order
    /// with the same arithmetic as `Each`, so the same image bit for bit. For variants
    /// without culling whose lights are one chunk ([`LightLoop::unrolled`]): the host
    /// path's choice, whose light count is fixed per evaluation, and a renderer's that
    /// opts in (`EngineOptions::unrolled_loops`; its count may change every frame,
    /// and each count is a pipeline of its own).
    Unrolled(u32),
}

/// The most lights [`LightLoop::Unrolled`] writes out: below
/// [`GROUPED_FROM_LIGHTS`], from where the grouped loop reads them (`UNROLLED_UP_TO`
/// in the shader, which holds this many lights).
pub const UNROLLED_UP_TO: usize = 15;
const _: () = assert!(UNROLLED_UP_TO < GROUPED_FROM_LIGHTS);

/// The longest list the culled loops take whole at 4 lights an iteration (lavapipe
/// ends an invocation's loops after 65535 iterations in all; the margin is for the
/// loops' last lights).
pub const SHORT_LISTS_UP_TO: u64 = 4 * 65_000;
/// The longest at 16 lights an iteration ([`LightLoop::GroupedLongLists`]).
pub const LONG_LISTS_UP_TO: u64 = 16 * 65_000;

/// Light counts from which grouped reads pay: on lavapipe the grouped entry point
/// costs about 1,500–1,800 more x86 instructions per 8 pixels whatever the light count
/// (valgrind, 64×64), and saves about 140 per 8 pixel-lights.
pub const GROUPED_FROM_LIGHTS: usize = 16;

impl LightLoop {
    /// The loop for `key` with `lights` lights on a device with these subgroup
    /// properties.
    pub fn for_variant(
        key: &VariantKey,
        lights: usize,
        subgroup_size: u32,
        shuffle: bool,
    ) -> LightLoop {
        let can_group = shuffle && subgroup_size >= LIGHT_GROUP;
        if can_group && key.culled && lights as u64 > SHORT_LISTS_UP_TO {
            LightLoop::GroupedLongLists
        } else if can_group && key.culled {
            LightLoop::GroupedLists
        } else if can_group && lights >= GROUPED_FROM_LIGHTS {
            LightLoop::Grouped
        } else {
            LightLoop::Each
        }
    }

    /// This loop, or for [`LightLoop::Each`] over `lights` lights of a variant without
    /// culling, 1 to [`UNROLLED_UP_TO`] of them, the loop written out.
    pub fn unrolled(self, key: &VariantKey, lights: usize) -> LightLoop {
        match self {
            LightLoop::Each if !key.culled && (1..=UNROLLED_UP_TO).contains(&lights) => {
                LightLoop::Unrolled(lights as u32)
            }
            other => other,
        }
    }

    pub fn entry_point(self) -> &'static str {
        match self {
            LightLoop::Each | LightLoop::Unrolled(_) => ENTRY_POINT,
            LightLoop::Grouped | LightLoop::GroupedBlocks => GROUPED_ENTRY_POINT,
            LightLoop::GroupedLists | LightLoop::GroupedLongLists => GROUPED_LIST_ENTRY_POINT,
        }
    }

    /// The longest culled list this loop shades whole on every device.
    pub fn longest_list(self) -> u64 {
        match self {
            LightLoop::GroupedLongLists => LONG_LISTS_UP_TO,
            _ => SHORT_LISTS_UP_TO,
        }
    }
}
/// Invocations per workgroup, as written in the shader's `@workgroup_size`.
pub const WORKGROUP_SIZE: u32 = 64;

struct Parsed {
    module: naga::Module,
    info: naga::valid::ModuleInfo,
}

fn err(variant: &str, stage: &'static str, message: impl ToString) -> Error {
    Error::Shader {
        variant: variant.to_string(),
        stage,
        message: message.to_string(),
    }
}

fn validator() -> naga::valid::Validator {
    use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet};
    let mut v = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        Capabilities::IMMEDIATES | Capabilities::SUBGROUP,
    );
    // Only the grouped entry points use them, and the SPIR-V of ENTRY_POINT declares no
    // subgroup capability (naga writes the chosen entry point only).
    v.subgroup_stages(ShaderStages::COMPUTE)
        .subgroup_operations(
            SubgroupOperationSet::BASIC
                | SubgroupOperationSet::VOTE
                | SubgroupOperationSet::SHUFFLE,
        );
    v
}

fn parsed() -> Result<&'static Parsed> {
    static PARSED: OnceLock<std::result::Result<Parsed, String>> = OnceLock::new();
    PARSED
        .get_or_init(|| {
            let module = naga::front::wgsl::parse_str(SOURCE)
                .map_err(|e| e.emit_to_string_with_path(SOURCE, "shaders/shade.wgsl"))?;
            let info = validator()
                .validate(&module)
                .map_err(|e| e.emit_to_string_with_path(SOURCE, "shaders/shade.wgsl"))?;
            Ok(Parsed { module, info })
        })
        .as_ref()
        .map_err(|m| err("(all)", "parse/validate", m))
}

/// Checks that `source`, WGSL given in place of illum's shader
/// ([`crate::gpu::GpuOptions::shader_source`]), parses and validates as written, so
/// that a mistake in it is one error with its line before anything runs, not a
/// failure of every variant compiled from it. `origin` names it in the error.
pub fn check_source(source: &str, origin: &str) -> Result<()> {
    let at = |l: Option<naga::SourceLocation>| l.map(|l| (l.line_number, l.line_position));
    let module = naga::front::wgsl::parse_str(source).map_err(|e| Error::ShaderSource {
        origin: origin.into(),
        stage: "parse",
        at: at(e.location(source)),
        message: e.message().into(),
    })?;
    validator()
        .validate(&module)
        .map_err(|e| Error::ShaderSource {
            origin: origin.into(),
            stage: "validation",
            at: at(e.location(source)),
            message: error_chain(e.as_inner()),
        })?;
    Ok(())
}

/// An error and its sources, one after another on one line.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut next = e.source();
    while let Some(cause) = next {
        text += &format!(": {cause}");
        next = cause.source();
    }
    text
}

/// The parsed, validated module before specialisation (for layout checks).
pub fn module() -> Result<&'static naga::Module> {
    Ok(&parsed()?.module)
}

/// The override values that select `key`.
pub fn overrides(key: &VariantKey) -> naga::back::PipelineConstants {
    let flag = |b: bool| if b { 1.0 } else { 0.0 };
    let mut constants = naga::back::PipelineConstants::default();
    for (name, value) in [
        ("SPECULAR", key.specular.shader_code() as f64),
        ("DIFFUSE", flag(key.diffuse)),
        ("AMBIENT", flag(key.ambient)),
        ("EMISSION", flag(key.emission)),
        ("POSITIONS", flag(key.positions)),
        ("COMPENSATED", flag(key.sums == SumScheme::Compensated)),
        ("BLOCKED", flag(key.blocked())),
        (
            "COMPENSATED_BLOCKS",
            flag(key.sums == SumScheme::CompensatedBlocks),
        ),
        ("FALLOFF", flag(key.falloff)),
        ("FALLOFF_MODELS", key.falloff_models as f64),
        ("LIGHT_AMBIENT", flag(key.light_ambient)),
        ("MATERIAL", key.material as f64),
        ("AMBIENT_SOURCE", key.ambient_source.shader_code() as f64),
        ("CULLED", flag(key.culled)),
        ("SAFE_COMBINE", flag(key.safe_combine)),
        ("INTEGER_SHININESS", key.integer_shininess as f64),
        (
            "SHININESS_FLOOR",
            match key.integer_shininess {
                0 => 0.0,
                n => crate::tolerance::integer_power_floor(n) as f64,
            },
        ),
    ] {
        constants.insert(name.to_string(), value);
    }
    constants
}

/// Compiles the variant `key`, one light at a time, to SPIR-V 1.3 words (Vulkan
/// 1.1's version).
pub fn compile(key: &VariantKey) -> Result<Vec<u32>> {
    compile_loop(key, LightLoop::Each)
}

/// Compiles the variant `key` with the light loop `light_loop`.
pub fn compile_loop(key: &VariantKey, light_loop: LightLoop) -> Result<Vec<u32>> {
    specialise(parsed()?, key, light_loop, Branches::Live)
}

/// Compiles `key` from another WGSL source with the same interface. For mutation
/// tests of the conformance check itself; illum's own shader is [`SOURCE`].
pub fn compile_source(source: &str, key: &VariantKey, light_loop: LightLoop) -> Result<Vec<u32>> {
    compile_text(source, key, light_loop, Branches::Live)
}

/// Parses `text` and compiles `key` from it with `light_loop` and `branches`.
fn compile_text(
    text: &str,
    key: &VariantKey,
    light_loop: LightLoop,
    branches: Branches,
) -> Result<Vec<u32>> {
    specialise(&parse(&key.to_string(), text)?, key, light_loop, branches)
}

/// Parses and validates `text`, errors named `name`.
fn parse(name: &str, text: &str) -> Result<Parsed> {
    let module = naga::front::wgsl::parse_str(text)
        .map_err(|e| err(name, "parse", e.emit_to_string(text)))?;
    let info = validator()
        .validate(&module)
        .map_err(|e| err(name, "validate", e.emit_to_string(text)))?;
    Ok(Parsed { module, info })
}

/// `entry` of `parsed` with its overrides set to `constants`, and only the branches
/// they leave live unless `branches` asks for all (`crate::prune`).
fn specialised(
    name: &str,
    parsed: &Parsed,
    entry: &str,
    constants: &naga::back::PipelineConstants,
    branches: Branches,
) -> Result<(naga::Module, naga::valid::ModuleInfo)> {
    let (module, info) = naga::back::pipeline_constants::process_overrides(
        &parsed.module,
        &parsed.info,
        Some((naga::ShaderStage::Compute, entry)),
        constants,
    )
    .map_err(|e| err(name, "process_overrides", e))?;
    if branches == Branches::All {
        return Ok((module.into_owned(), info.into_owned()));
    }
    let mut module = module.into_owned();
    crate::prune::decided_branches(&mut module);
    naga::compact::compact(&mut module, naga::compact::KeepUnused::No);
    let info = validator()
        .validate(&module)
        .map_err(|e| err(name, "validate the pruned module", format!("{e:?}")))?;
    Ok((module, info))
}

/// SPIR-V for `entry` of `parsed` with its overrides set to `constants`.
fn to_spirv(
    name: &str,
    parsed: &Parsed,
    entry: &str,
    constants: &naga::back::PipelineConstants,
    branches: Branches,
) -> Result<Vec<u32>> {
    let (module, info) = specialised(name, parsed, entry, constants, branches)?;
    let options = naga::back::spv::Options {
        lang_version: (1, 3),
        flags: naga::back::spv::WriterFlags::empty(),
        // Every loop is bounded (by a push constant or a list's length); naga's loop
        // guard only costs.
        force_loop_bounding: false,
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: entry.to_string(),
    };
    naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
        .map_err(|e| err(name, "SPIR-V output", e))
}

/// The override values that select `key` with `light_loop`.
fn loop_overrides(key: &VariantKey, light_loop: LightLoop) -> naga::back::PipelineConstants {
    let mut constants = overrides(key);
    let long = light_loop == LightLoop::GroupedLongLists;
    constants.insert("LONG_LISTS".to_string(), if long { 1.0 } else { 0.0 });
    let blocks = light_loop == LightLoop::GroupedBlocks;
    constants.insert(
        "GROUPS_ARE_BLOCKS".to_string(),
        if blocks { 1.0 } else { 0.0 },
    );
    let unrolled = match light_loop {
        LightLoop::Unrolled(n) => n,
        _ => 0,
    };
    constants.insert("UNROLLED_LIGHTS".to_string(), f64::from(unrolled));
    constants
}

fn specialise(
    parsed: &Parsed,
    key: &VariantKey,
    light_loop: LightLoop,
    branches: Branches,
) -> Result<Vec<u32>> {
    let name = match light_loop {
        LightLoop::Each => key.to_string(),
        LightLoop::Grouped => format!("{key} (grouped lights)"),
        LightLoop::GroupedBlocks => format!("{key} (grouped lights, a block a group)"),
        LightLoop::GroupedLists => format!("{key} (grouped list lights)"),
        LightLoop::GroupedLongLists => format!("{key} (grouped long list lights)"),
        LightLoop::Unrolled(n) => format!("{key} ({n} lights written out)"),
    };
    let constants = loop_overrides(key, light_loop);
    let words = to_spirv(
        &name,
        parsed,
        light_loop.entry_point(),
        &constants,
        branches,
    )?;
    Ok(if key.compensated() {
        crate::spirv::no_contraction(&words)
    } else {
        words
    })
}

/// The texel formats illum reads a caller's images in (and writes its output in).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ImageFormat {
    /// `R32G32B32A32_SFLOAT`: exact f32 channels.
    Rgba32Float,
    /// `R16G16B16A16_SFLOAT`: every f16 is an f32, so reading is exact.
    Rgba16Float,
    /// `R32_SFLOAT` (shininess).
    R32Float,
    /// `A2B10G10R10_UNORM_PACK32` (R in the low bits), a normal stored as 0.5·n + 0.5,
    /// alpha 0 marking background.
    Rgb10A2Unorm,
    /// `R8G8B8A8_UNORM`.
    Rgba8Unorm,
    /// `R8G8B8A8_SRGB`.
    Rgba8Srgb,
    /// `D32_SFLOAT` depth, for positions reconstructed with the inverse view-projection.
    D32Float,
}

impl ImageFormat {
    pub const ALL: [ImageFormat; 7] = [
        ImageFormat::Rgba32Float,
        ImageFormat::Rgba16Float,
        ImageFormat::R32Float,
        ImageFormat::Rgb10A2Unorm,
        ImageFormat::Rgba8Unorm,
        ImageFormat::Rgba8Srgb,
        ImageFormat::D32Float,
    ];

    /// The Vulkan format of the view.
    pub fn vk(self) -> ash::vk::Format {
        use ash::vk::Format as F;
        match self {
            ImageFormat::Rgba32Float => F::R32G32B32A32_SFLOAT,
            ImageFormat::Rgba16Float => F::R16G16B16A16_SFLOAT,
            ImageFormat::R32Float => F::R32_SFLOAT,
            ImageFormat::Rgb10A2Unorm => F::A2B10G10R10_UNORM_PACK32,
            ImageFormat::Rgba8Unorm => F::R8G8B8A8_UNORM,
            ImageFormat::Rgba8Srgb => F::R8G8B8A8_SRGB,
            ImageFormat::D32Float => F::D32_SFLOAT,
        }
    }

    /// Bytes per texel.
    pub fn texel_bytes(self) -> usize {
        match self {
            ImageFormat::Rgba32Float => 16,
            ImageFormat::Rgba16Float => 8,
            _ => 4,
        }
    }

    /// The WGSL storage-texture format, for the formats illum writes.
    fn storage_name(self) -> Option<&'static str> {
        match self {
            ImageFormat::Rgba32Float => Some("rgba32float"),
            ImageFormat::Rgba16Float => Some("rgba16float"),
            ImageFormat::R32Float => Some("r32float"),
            _ => None,
        }
    }
}

/// Where one per-pixel channel comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Source {
    /// A storage buffer, one `vec4<f32>` per pixel (shininess: one `f32`).
    #[default]
    Buffer,
    /// An image of this format (a sampled image read with `textureLoad`; the output: a
    /// storage image).
    Image(ImageFormat),
    /// An input image of this format read as a storage image (RGBA32F, RGBA16F, R32F).
    StorageImage(ImageFormat),
    /// The buffer's layout read as a storage texel buffer: one RGBA32F texel per pixel
    /// (shininess: R32F), at the pixel's index in the chunk (`vk::TexelFormat`).
    TexelBuffer,
}

/// Where each per-pixel channel of one evaluation comes from and goes to. The
/// default is every channel in buffers, the shader's own text.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct InputLayout {
    pub normals: Source,
    /// A [`ImageFormat::D32Float`] image here means reconstruction from depth.
    pub positions: Source,
    pub albedo: Source,
    /// kd, ks, ka, emission, shininess.
    pub layers: [Source; 5],
    pub output: Source,
}

/// The channels of the inputs section: name, binding, WGSL loader, whether scalar.
const CHANNELS: [(&str, u32, &str, bool); 8] = [
    ("normals", 1, "load_normal", false),
    ("positions", 2, "load_position", false),
    ("albedo", 3, "load_albedo", false),
    ("kd_layer", 5, "load_kd", false),
    ("ks_layer", 6, "load_ks", false),
    ("ka_layer", 7, "load_ka", false),
    ("emission_layer", 8, "load_emission", false),
    ("shininess_layer", 9, "load_shininess", true),
];

/// The binding of the decode uniform (the reconstruction matrix and the 8-bit tables).
pub const DECODE_BINDING: u32 = 13;

impl InputLayout {
    /// Every channel's source, in [`CHANNELS`] order.
    fn sources(&self) -> [Source; 8] {
        let l = self.layers;
        [
            self.normals,
            self.positions,
            self.albedo,
            l[0],
            l[1],
            l[2],
            l[3],
            l[4],
        ]
    }

    /// The layout that binds the most images: every channel, and the output.
    pub fn most_images() -> InputLayout {
        let image = Source::Image(ImageFormat::Rgba32Float);
        InputLayout {
            normals: image,
            positions: Source::Image(ImageFormat::D32Float),
            albedo: Source::Image(ImageFormat::Rgba8Unorm),
            layers: [image; 5],
            output: image,
        }
    }

    /// The host path's channels read as storage texel buffers: the same buffers and
    /// layout as [`InputLayout::default`], another way of reading them (lavapipe
    /// gathers texels where it loops over lanes for storage-buffer loads).
    pub fn texel_buffers() -> InputLayout {
        InputLayout {
            normals: Source::TexelBuffer,
            positions: Source::TexelBuffer,
            albedo: Source::TexelBuffer,
            layers: [Source::TexelBuffer; 5],
            output: Source::Buffer,
        }
    }

    /// Whether any channel is read as a storage texel buffer.
    pub fn reads_texel_buffers(&self) -> bool {
        self.sources().contains(&Source::TexelBuffer)
    }

    /// naga's SPIR-V of a module with this layout's inputs section, made what the
    /// layout binds: its texel channels, WGSL 1D storage images, made texel buffers.
    fn finish_spirv(&self, words: Vec<u32>) -> Vec<u32> {
        if self.reads_texel_buffers() {
            crate::spirv::texel_buffers(&words)
        } else {
            words
        }
    }

    /// Whether positions are reconstructed from depth.
    pub fn reconstructs_positions(&self) -> bool {
        self.positions == Source::Image(ImageFormat::D32Float)
    }

    /// Whether the shader reads the decode uniform: for depth, and for 8-bit channels.
    pub fn reads_decode(&self) -> bool {
        self.sources().iter().any(|s| {
            matches!(
                s,
                Source::Image(
                    ImageFormat::Rgba8Unorm | ImageFormat::Rgba8Srgb | ImageFormat::D32Float
                )
            )
        })
    }

    /// The binding kinds of the layout's descriptor set, binding 0 first.
    pub fn binding_kinds(&self) -> Vec<crate::vk::BindingKind> {
        use crate::vk::BindingKind as K;
        let mut kinds = crate::gpu::bindings::BINDING_KINDS.to_vec();
        for ((_, binding, _, _), source) in CHANNELS.iter().zip(self.sources()) {
            match source {
                Source::Image(_) => kinds[*binding as usize] = K::SampledImage,
                Source::StorageImage(_) => kinds[*binding as usize] = K::StorageImage,
                Source::TexelBuffer => kinds[*binding as usize] = K::StorageTexelBuffer,
                Source::Buffer => {}
            }
        }
        if self.output != Source::Buffer {
            kinds[4] = K::StorageImage;
        }
        if self.reads_decode() {
            kinds.push(K::Uniform);
        }
        kinds
    }

    /// The WGSL of the inputs section for this layout.
    /// `with_output`: whether it declares the output (binding 4) and its functions.
    fn section(&self, with_output: bool) -> Result<String> {
        use std::fmt::Write;
        let bad = |m: String| err("(inputs)", "input layout", m);
        let mut s = String::from(
            "// --- Inputs (written by src/shader.rs for this input layout) ---\n\
             fn pixel_xy(i: u32) -> vec2<i32> {\n    let pixel = params.pixel_base + i;\n    \
             return vec2<i32>(i32(pixel % params.width), i32(pixel / params.width));\n}\n",
        );
        // The host's clusters travel in the normals' w, as in the shader's own text.
        s.push_str(if self.normals == Source::TexelBuffer {
            "fn pixel_cluster(i: u32) -> u32 {\n    if (params.tile_size == 0u) {\n        \
             return u32(textureLoad(normals, i32(i)).w);\n    }\n    \
             let xy = vec2<u32>(pixel_xy(i));\n    return tile_pixel_cluster(xy.x, xy.y);\n}\n"
        } else {
            "fn pixel_cluster(i: u32) -> u32 {\n    let xy = vec2<u32>(pixel_xy(i));\n    \
             return tile_pixel_cluster(xy.x, xy.y);\n}\n"
        });
        if self.reads_decode() {
            let _ = write!(
                s,
                "struct Decode {{\n    view: mat4x4<f32>,\n    unorm8: array<vec4<f32>, 64>,\n    \
                 srgb8: array<vec4<f32>, 64>,\n}}\n\
                 @group(0) @binding({DECODE_BINDING}) var<uniform> decode: Decode;\n\
                 fn unorm8(c: vec3<f32>) -> vec3<f32> {{\n    \
                 let k = vec3<u32>(clamp(round(c * 255.0), vec3<f32>(0.0), vec3<f32>(255.0)));\n    \
                 return vec3<f32>(decode.unorm8[k.x / 4u][k.x % 4u], decode.unorm8[k.y / 4u][k.y % 4u], decode.unorm8[k.z / 4u][k.z % 4u]);\n}}\n\
                 fn srgb8(c: vec3<f32>) -> vec3<f32> {{\n    \
                 let e = select(1.055 * pow(max(c, vec3<f32>(0.0031308)), vec3<f32>(1.0 / 2.4)) - 0.055, 12.92 * c, c <= vec3<f32>(0.0031308));\n    \
                 let k = vec3<u32>(clamp(round(e * 255.0), vec3<f32>(0.0), vec3<f32>(255.0)));\n    \
                 return vec3<f32>(decode.srgb8[k.x / 4u][k.x % 4u], decode.srgb8[k.y / 4u][k.y % 4u], decode.srgb8[k.z / 4u][k.z % 4u]);\n}}\n"
            );
        }
        for ((name, binding, loader, scalar), source) in CHANNELS.iter().zip(self.sources()) {
            let (ty, swizzle) = if *scalar {
                ("f32", "x")
            } else {
                ("vec3<f32>", "xyz")
            };
            let format = match source {
                Source::Buffer => {
                    let element = if *scalar { "f32" } else { "Texel" };
                    let read = if *scalar { "" } else { ".v" };
                    let _ = write!(
                        s,
                        "@group(0) @binding({binding}) var<storage, read> {name}: array<{element}>;\n\
                         fn {loader}(i: u32) -> {ty} {{\n    return {name}[i]{read};\n}}\n"
                    );
                    continue;
                }
                Source::TexelBuffer => {
                    let format = if *scalar { "r32float" } else { "rgba32float" };
                    // A 1D storage image in WGSL, which has no texel buffers; the
                    // SPIR-V is made a texel buffer after (`spirv::texel_buffers`).
                    let _ = write!(
                        s,
                        "@group(0) @binding({binding}) var {name}: texture_storage_1d<{format}, read>;\n\
                         fn {loader}(i: u32) -> {ty} {{\n    return textureLoad({name}, i32(i)).{swizzle};\n}}\n"
                    );
                    continue;
                }
                Source::StorageImage(f) => {
                    let Some(storage) = f.storage_name() else {
                        return Err(bad(format!("{name} cannot be a storage image of {f:?}")));
                    };
                    let _ = write!(
                        s,
                        "@group(0) @binding({binding}) var {name}: texture_storage_2d<{storage}, read>;\n\
                         fn {loader}(i: u32) -> {ty} {{\n    return textureLoad({name}, pixel_xy(i)).{swizzle};\n}}\n"
                    );
                    continue;
                }
                Source::Image(f) => f,
            };
            let body = match (format, *name) {
                (ImageFormat::Rgba32Float | ImageFormat::Rgba16Float, _)
                | (ImageFormat::R32Float, "shininess_layer") => {
                    format!("return textureLoad({name}, pixel_xy(i), 0).{swizzle};")
                }
                // The integer vector 2k - 1023 points where 0.5·n + 0.5 = k/1023 does;
                // every step is exact, so the normal is what the host decodes.
                (ImageFormat::Rgb10A2Unorm, "normals") => format!(
                    "let t = textureLoad({name}, pixel_xy(i), 0);\n    \
                     let n = 2.0 * round(t.xyz * 1023.0) - 1023.0;\n    \
                     return select(n, vec3<f32>(0.0), round(t.w * 3.0) == 0.0);"
                ),
                (ImageFormat::Rgba8Unorm, _) if !*scalar => {
                    format!("return unorm8(textureLoad({name}, pixel_xy(i), 0).xyz);")
                }
                (ImageFormat::Rgba8Srgb, _) if !*scalar => {
                    format!("return srgb8(textureLoad({name}, pixel_xy(i), 0).xyz);")
                }
                // P - eye = (q.xyz / q.w), q = M (x + 0.5, y + 0.5, depth, 1), with the
                // eye and the pixel-to-NDC mapping folded into M on the host in f64.
                (ImageFormat::D32Float, "positions") => format!(
                    "let xy = pixel_xy(i);\n    \
                     let d = textureLoad({name}, xy, 0);\n    \
                     let m = decode.view;\n    \
                     let q = ((m[0] * (f32(xy.x) + 0.5) + m[1] * (f32(xy.y) + 0.5)) + m[2] * d) + m[3];\n    \
                     return q.xyz / q.w;"
                ),
                (f, name) => return Err(bad(format!("{name} cannot be read from {f:?}"))),
            };
            let texture = if format == ImageFormat::D32Float {
                "texture_depth_2d"
            } else {
                "texture_2d<f32>"
            };
            let _ = write!(
                s,
                "@group(0) @binding({binding}) var {name}: {texture};\n\
                 fn {loader}(i: u32) -> {ty} {{\n    {body}\n}}\n"
            );
        }
        if !with_output {
            return Ok(s);
        }
        match self.output {
            Source::TexelBuffer => {
                return Err(bad("the output cannot be a texel buffer".to_string()))
            }
            Source::StorageImage(f) => {
                return Err(bad(format!(
                    "the output is a storage image of {f:?}: give it as Source::Image"
                )))
            }
            Source::Buffer => s.push_str(
                "@group(0) @binding(4) var<storage, read_write> radiance: array<vec4<f32>>;\n\
                 fn load_radiance(i: u32) -> vec3<f32> {\n    return radiance[i].xyz;\n}\n\
                 fn store3(i: u32, c: vec3<f32>) {\n    radiance[i] = vec4<f32>(c, 0.0);\n}\n",
            ),
            Source::Image(f) => {
                let Some(format) = f.storage_name() else {
                    return Err(bad(format!("the output cannot be written as {f:?}")));
                };
                let _ = write!(
                    s,
                    "@group(0) @binding(4) var radiance: texture_storage_2d<{format}, read_write>;\n\
                     fn load_radiance(i: u32) -> vec3<f32> {{\n    return textureLoad(radiance, pixel_xy(i)).xyz;\n}}\n\
                     fn store3(i: u32, c: vec3<f32>) {{\n    textureStore(radiance, pixel_xy(i), vec4<f32>(c, 0.0));\n}}\n"
                );
            }
        }
        Ok(s)
    }

    /// `source` with its inputs section written for this layout.
    pub fn apply(&self, source: &str) -> Result<String> {
        self.apply_with(source, true)
    }

    /// As [`InputLayout::apply`], without the output: the culling passes read the
    /// inputs only, and bind their own buffer where the output would be.
    pub fn apply_inputs(&self, source: &str) -> Result<String> {
        self.apply_with(source, false)
    }

    fn apply_with(&self, source: &str, with_output: bool) -> Result<String> {
        const BEGIN: &str = "// --- Inputs:";
        const END: &str = "// --- End of inputs ---";
        let (Some(begin), Some(end)) = (source.find(BEGIN), source.find(END)) else {
            return Err(err(
                "(inputs)",
                "input layout",
                "the shader has no inputs section",
            ));
        };
        Ok(format!(
            "{}{}{}",
            &source[..begin],
            self.section(with_output)?,
            &source[end..]
        ))
    }
}

/// Compiles `key` with `light_loop` for the inputs `layout`, from `source` (illum's
/// own shader when `None`), with `branches`. Parsed modules are kept per layout.
pub fn compile_for(
    key: &VariantKey,
    light_loop: LightLoop,
    layout: &InputLayout,
    source: Option<&str>,
    branches: Branches,
) -> Result<Vec<u32>> {
    let words = compile_layout(key, light_loop, layout, source, branches)?;
    Ok(layout.finish_spirv(words))
}

fn compile_layout(
    key: &VariantKey,
    light_loop: LightLoop,
    layout: &InputLayout,
    source: Option<&str>,
    branches: Branches,
) -> Result<Vec<u32>> {
    if *layout == InputLayout::default() {
        return match source {
            Some(s) => compile_text(s, key, light_loop, branches),
            None => specialise(parsed()?, key, light_loop, branches),
        };
    }
    let text = layout.apply(source.unwrap_or(SOURCE))?;
    if source.is_some() {
        return compile_text(&text, key, light_loop, branches);
    }
    type Cache = std::sync::Mutex<std::collections::HashMap<InputLayout, std::sync::Arc<Parsed>>>;
    static PARSED_LAYOUTS: OnceLock<Cache> = OnceLock::new();
    let cache = PARSED_LAYOUTS.get_or_init(Default::default);
    let cached = cache
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .get(layout)
        .cloned();
    let parsed = match cached {
        Some(p) => p,
        None => {
            let p = std::sync::Arc::new(parse(&key.to_string(), &text)?);
            cache
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .insert(*layout, p.clone());
            p
        }
    };
    specialise(&parsed, key, light_loop, branches)
}

/// The GPU's tiled culling for the record path (`src/gpu/gpu_cull.rs`).
pub const CULL_SOURCE: &str = include_str!("../shaders/cull.wgsl");
/// [`CULL_SOURCE`]'s entry point that bounds each tile's surface positions.
pub const TILE_BOUNDS_ENTRY_POINT: &str = "tile_bounds";
/// [`CULL_SOURCE`]'s entry point that builds each tile's light list.
pub const ASSIGN_ENTRY_POINT: &str = "assign";

/// Where a shared section begins and ends, in [`SOURCE`] and in [`CULL_SOURCE`].
const SHARED_BEGIN: &str = "// --- Shared:";
const SHARED_END: &str = "// --- End of shared ---";

/// [`CULL_SOURCE`] with [`SOURCE`]'s shared section (the `Light` and `Params` structs)
/// written into its own: one definition of what every pass of a frame reads.
pub fn cull_source() -> Result<String> {
    let section = |source: &'static str, name| {
        let begin = source.find(SHARED_BEGIN);
        let end = source.find(SHARED_END);
        match (begin, end) {
            (Some(b), Some(e)) if b < e => Ok((b, e)),
            _ => Err(err(name, "shared section", "no shared section")),
        }
    };
    let (b, e) = section(SOURCE, "shade.wgsl")?;
    let shared = &SOURCE[b..e];
    let (cb, ce) = section(CULL_SOURCE, "cull.wgsl")?;
    Ok(format!(
        "{}{}{}",
        &CULL_SOURCE[..cb],
        shared,
        &CULL_SOURCE[ce..]
    ))
}

/// Compiles `entry` of [`CULL_SOURCE`] with its inputs section written for `layout`, so
/// that it reads the pixels with the shading's own loaders.
pub fn compile_cull(layout: &InputLayout, entry: &str) -> Result<Vec<u32>> {
    let name = format!("cull {entry}");
    let text = layout.apply_inputs(&cull_source()?)?;
    let parsed = parse(&name, &text)?;
    let words = to_spirv(&name, &parsed, entry, &Default::default(), Branches::Live)?;
    Ok(layout.finish_spirv(words))
}

#[cfg(test)]
mod cull_tests {
    use super::*;

    #[test]
    fn the_cull_passes_compile_for_buffers_and_images() {
        for layout in [InputLayout::default(), InputLayout::most_images()] {
            for entry in [TILE_BOUNDS_ENTRY_POINT, ASSIGN_ENTRY_POINT] {
                if let Err(e) = compile_cull(&layout, entry) {
                    panic!("{e}");
                }
            }
        }
    }
}

#[cfg(test)]
mod prune_tests {
    use super::*;

    fn module(key: &VariantKey, light_loop: LightLoop, branches: Branches) -> naga::Module {
        let constants = loop_overrides(key, light_loop);
        let entry = light_loop.entry_point();
        let parsed = parsed().unwrap();
        specialised("test", parsed, entry, &constants, branches)
            .unwrap_or_else(|e| panic!("{key} {light_loop:?}: {e}"))
            .0
    }

    fn function_names(m: &naga::Module) -> std::collections::BTreeSet<String> {
        m.functions
            .iter()
            .filter_map(|(_, f)| f.name.clone())
            .collect()
    }

    fn loops(key: &VariantKey) -> &'static [LightLoop] {
        if key.culled {
            &[
                LightLoop::Each,
                LightLoop::GroupedLists,
                LightLoop::GroupedLongLists,
            ]
        } else if key.blocked() {
            &[
                LightLoop::Each,
                LightLoop::Unrolled(11),
                LightLoop::Grouped,
                LightLoop::GroupedBlocks,
            ]
        } else {
            &[LightLoop::Each, LightLoop::Unrolled(3), LightLoop::Grouped]
        }
    }

    /// A spread sample of the variants, with each light loop they run: the pruned
    /// module keeps no decided `if` and no function the whole one lacks.
    #[test]
    fn no_decided_branch_is_left() {
        let all = VariantKey::all();
        let mut pruned_any = 0;
        for key in all.iter().step_by(29) {
            for &light_loop in loops(key) {
                let pruned = module(key, light_loop, Branches::Live);
                let whole = module(key, light_loop, Branches::All);
                assert_eq!(
                    crate::prune::decided_left(&pruned),
                    0,
                    "{key} {light_loop:?}"
                );
                assert!(
                    crate::prune::decided_left(&whole) > 0,
                    "{key} {light_loop:?}"
                );
                let (kept, had) = (function_names(&pruned), function_names(&whole));
                assert!(kept.is_subset(&had), "{key} {light_loop:?}");
                pruned_any += usize::from(kept.len() < had.len());
            }
        }
        assert!(pruned_any > 0);
    }

    /// What the override leaves out is gone: a variant without culling has none of the
    /// list loops, one with culling keeps them, and only `LONG_LISTS` the long ones.
    #[test]
    fn each_variant_keeps_the_loops_its_constants_choose() {
        let all = VariantKey::all();
        let plain = all.iter().find(|k| !k.culled).unwrap();
        let culled = all.iter().find(|k| k.culled).unwrap();
        let has = |key, light_loop, branches, name: &str| {
            function_names(&module(key, light_loop, branches)).contains(name)
        };
        assert!(!has(
            plain,
            LightLoop::Each,
            Branches::Live,
            "add_cluster_lights"
        ));
        assert!(has(
            plain,
            LightLoop::Each,
            Branches::All,
            "add_cluster_lights"
        ));
        assert!(has(
            culled,
            LightLoop::Each,
            Branches::Live,
            "add_cluster_lights"
        ));
        let long = |light_loop| {
            let m = module(culled, light_loop, Branches::Live);
            count_calls(m, "add_grouped_list", "add_listed_group")
        };
        assert!(long(LightLoop::GroupedLongLists) > long(LightLoop::GroupedLists));
    }

    /// Calls to `callee` in the body of the function `caller`.
    fn count_calls(mut m: naga::Module, caller: &str, callee: &str) -> usize {
        let target = m
            .functions
            .iter()
            .find(|(_, f)| f.name.as_deref() == Some(callee))
            .map(|(h, _)| h);
        let Some(target) = target else { return 0 };
        let (_, f) = m
            .functions
            .iter_mut()
            .find(|(_, f)| f.name.as_deref() == Some(caller))
            .unwrap_or_else(|| panic!("no {caller}"));
        fn calls(block: &mut naga::Block, target: naga::Handle<naga::Function>) -> usize {
            block
                .iter_mut()
                .map(|s| {
                    let here =
                        matches!(*s, naga::Statement::Call { function, .. } if function == target);
                    let inside: usize = crate::prune::nested_blocks(s)
                        .into_iter()
                        .map(|b| calls(b, target))
                        .sum();
                    usize::from(here) + inside
                })
                .sum()
        }
        calls(&mut f.body, target)
    }
}
