//! WGSL → SPIR-V, at run time, with naga: parse → validate → `process_overrides` →
//! SPIR-V. naga emits no Vulkan specialisation constants, so each [`VariantKey`] is a
//! module of its own; callers cache the result by key.

use std::sync::OnceLock;

use crate::error::{Error, Result};
use crate::plan::VariantKey;

/// The one source of the GPU model.
pub const SOURCE: &str = include_str!("../shaders/shade.wgsl");
/// The entry point that reads one light at a time.
pub const ENTRY_POINT: &str = "main";
/// The entry point that reads the lights in groups, shuffled across the subgroup.
pub const GROUPED_ENTRY_POINT: &str = "main_grouped";
/// Lights per group of [`GROUPED_ENTRY_POINT`] (`LIGHT_GROUP` in the shader): the
/// smallest subgroup size it runs with.
pub const LIGHT_GROUP: u32 = 8;

/// How a variant's light loop reads the lights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LightLoop {
    /// Every invocation reads each light ([`ENTRY_POINT`]).
    Each,
    /// Each invocation of a subgroup reads one light of a group and shuffles it to the
    /// others ([`GROUPED_ENTRY_POINT`]): for variants without falloff or culling, with
    /// at least [`GROUPED_FROM_LIGHTS`] lights, on devices with subgroups of at least
    /// [`LIGHT_GROUP`] invocations that can shuffle.
    Grouped,
}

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
        if shuffle
            && subgroup_size >= LIGHT_GROUP
            && lights >= GROUPED_FROM_LIGHTS
            && !key.falloff
            && !key.culled
        {
            LightLoop::Grouped
        } else {
            LightLoop::Each
        }
    }

    pub fn entry_point(self) -> &'static str {
        match self {
            LightLoop::Each => ENTRY_POINT,
            LightLoop::Grouped => GROUPED_ENTRY_POINT,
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
    // Only GROUPED_ENTRY_POINT uses them, and the SPIR-V of ENTRY_POINT declares no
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
        ("COMPENSATED", flag(key.compensated())),
        ("BLOCKED", flag(key.blocked())),
        ("FALLOFF", flag(key.falloff)),
        ("LIGHT_AMBIENT", flag(key.light_ambient)),
        ("MATERIAL", key.material as f64),
        ("AMBIENT_SOURCE", key.ambient_source.shader_code() as f64),
        ("CULLED", flag(key.culled)),
        ("SAFE_COMBINE", flag(key.safe_combine)),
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
    specialise(parsed()?, key, light_loop)
}

/// Compiles `key` from another WGSL source with the same interface. For mutation
/// tests of the conformance check itself; illum's own shader is [`SOURCE`].
pub fn compile_source(source: &str, key: &VariantKey, light_loop: LightLoop) -> Result<Vec<u32>> {
    let name = key.to_string();
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| err(&name, "parse", e.emit_to_string(source)))?;
    let info = validator()
        .validate(&module)
        .map_err(|e| err(&name, "validate", e.emit_to_string(source)))?;
    specialise(&Parsed { module, info }, key, light_loop)
}

fn specialise(parsed: &Parsed, key: &VariantKey, light_loop: LightLoop) -> Result<Vec<u32>> {
    let name = match light_loop {
        LightLoop::Each => key.to_string(),
        LightLoop::Grouped => format!("{key} (grouped lights)"),
    };
    let entry = light_loop.entry_point();
    let constants = overrides(key);
    let (module, info) = naga::back::pipeline_constants::process_overrides(
        &parsed.module,
        &parsed.info,
        Some((naga::ShaderStage::Compute, entry)),
        &constants,
    )
    .map_err(|e| err(&name, "process_overrides", e))?;
    let options = naga::back::spv::Options {
        lang_version: (1, 3),
        flags: naga::back::spv::WriterFlags::empty(),
        // The light loop is bounded by a push constant; naga's loop guard only costs.
        force_loop_bounding: false,
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: entry.to_string(),
    };
    let words = naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
        .map_err(|e| err(&name, "SPIR-V output", e))?;
    Ok(if key.compensated() {
        crate::spirv::no_contraction(&words)
    } else {
        words
    })
}
