//! WGSL → SPIR-V, at run time, with naga: parse → validate → `process_overrides` →
//! SPIR-V. naga emits no Vulkan specialisation constants, so each [`VariantKey`] is a
//! module of its own; callers cache the result by key.

use std::sync::OnceLock;

use crate::error::{Error, Result};
use crate::plan::VariantKey;

/// The one source of the GPU model.
pub const SOURCE: &str = include_str!("../shaders/shade.wgsl");
/// The compute entry point's name.
pub const ENTRY_POINT: &str = "main";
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
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::IMMEDIATES,
    )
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
        ("COMPENSATED", flag(key.compensated)),
        ("BLOCKED", flag(key.blocked)),
        ("FALLOFF", flag(key.falloff)),
        ("LIGHT_AMBIENT", flag(key.light_ambient)),
        ("MATERIAL", key.material as f64),
        ("AMBIENT_SOURCE", key.ambient_source.shader_code() as f64),
        ("CULLED", flag(key.culled)),
    ] {
        constants.insert(name.to_string(), value);
    }
    constants
}

/// Compiles the variant `key` to SPIR-V 1.3 words (Vulkan 1.1's version).
pub fn compile(key: &VariantKey) -> Result<Vec<u32>> {
    specialise(parsed()?, key)
}

/// Compiles `key` from another WGSL source with the same interface. For mutation
/// tests of the conformance check itself; illum's own shader is [`SOURCE`].
pub fn compile_source(source: &str, key: &VariantKey) -> Result<Vec<u32>> {
    let name = key.to_string();
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| err(&name, "parse", e.emit_to_string(source)))?;
    let info = validator()
        .validate(&module)
        .map_err(|e| err(&name, "validate", e.emit_to_string(source)))?;
    specialise(&Parsed { module, info }, key)
}

fn specialise(parsed: &Parsed, key: &VariantKey) -> Result<Vec<u32>> {
    let name = key.to_string();
    let constants = overrides(key);
    let (module, info) = naga::back::pipeline_constants::process_overrides(
        &parsed.module,
        &parsed.info,
        Some((naga::ShaderStage::Compute, ENTRY_POINT)),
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
        entry_point: ENTRY_POINT.to_string(),
    };
    let words = naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
        .map_err(|e| err(&name, "SPIR-V output", e))?;
    Ok(if key.compensated {
        crate::spirv::no_contraction(&words)
    } else {
        words
    })
}
