//! Compiled pipelines, one per variant and light loop, shared by the host path and the
//! record path of one device.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::bindings::BINDING_KINDS;
use crate::error::Result;
use crate::kernel::layout::PackedParams;
use crate::plan::VariantKey;
use crate::shader::LightLoop;
use crate::vk::{self, ComputePipeline};

pub(super) struct Pipelines {
    device: Arc<vk::Device>,
    compiled: Mutex<HashMap<(VariantKey, LightLoop), Arc<ComputePipeline>>>,
    /// WGSL instead of `shaders/shade.wgsl` (mutation tests only).
    shader_source: Option<String>,
}

impl Pipelines {
    pub(super) fn new(device: &Arc<vk::Device>, shader_source: Option<String>) -> Pipelines {
        Pipelines {
            device: device.clone(),
            compiled: Mutex::new(HashMap::new()),
            shader_source,
        }
    }

    /// The pipeline of `key` with `light_loop`, compiled on first use (and whether it
    /// was compiled now).
    pub(super) fn get(
        &self,
        key: VariantKey,
        light_loop: LightLoop,
    ) -> Result<(Arc<ComputePipeline>, bool)> {
        let mut cache = self.compiled.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = cache.get(&(key, light_loop)) {
            return Ok((p.clone(), false));
        }
        let spirv = match &self.shader_source {
            Some(source) => crate::shader::compile_source(source, &key, light_loop)?,
            None => crate::shader::compile_loop(&key, light_loop)?,
        };
        #[allow(
            clippy::expect_used,
            reason = "entry points are constant identifiers of the shader"
        )]
        let entry = std::ffi::CString::new(light_loop.entry_point()).expect("no NUL in names");
        let pipeline = Arc::new(ComputePipeline::new(
            &self.device,
            &spirv,
            &entry,
            &BINDING_KINDS,
            std::mem::size_of::<PackedParams>() as u32,
        )?);
        cache.insert((key, light_loop), pipeline.clone());
        Ok((pipeline, true))
    }
}
