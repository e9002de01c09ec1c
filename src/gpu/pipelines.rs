//! Compiled pipelines, one per variant, light loop and input layout, shared by the host path and the
//! record path of one device.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::Result;
use crate::kernel::layout::PackedParams;
use crate::plan::VariantKey;
use crate::shader::{Branches, InputLayout, LightLoop};
use crate::vk::{self, ComputePipeline};

pub(super) struct Pipelines {
    device: Arc<vk::Device>,
    compiled: Mutex<HashMap<(VariantKey, LightLoop, InputLayout), Arc<ComputePipeline>>>,
    /// WGSL instead of `shaders/shade.wgsl` (mutation tests only).
    shader_source: Option<String>,
    branches: Branches,
}

impl Pipelines {
    pub(super) fn new(
        device: &Arc<vk::Device>,
        shader_source: Option<String>,
        branches: Branches,
    ) -> Pipelines {
        Pipelines {
            device: device.clone(),
            compiled: Mutex::new(HashMap::new()),
            shader_source,
            branches,
        }
    }

    /// The pipeline of `key` with `light_loop` reading `layout`, compiled on first use
    /// (and whether it was compiled now).
    pub(super) fn get_for(
        &self,
        key: VariantKey,
        light_loop: LightLoop,
        layout: InputLayout,
    ) -> Result<(Arc<ComputePipeline>, bool)> {
        let mut cache = self.compiled.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = cache.get(&(key, light_loop, layout)) {
            return Ok((p.clone(), false));
        }
        let source = self.shader_source.as_deref();
        let spirv = crate::shader::compile_for(&key, light_loop, &layout, source, self.branches)?;
        #[allow(
            clippy::expect_used,
            reason = "entry points are constant identifiers of the shader"
        )]
        let entry = std::ffi::CString::new(light_loop.entry_point()).expect("no NUL in names");
        let pipeline = Arc::new(ComputePipeline::new(
            &self.device,
            &spirv,
            &entry,
            &layout.binding_kinds(),
            std::mem::size_of::<PackedParams>() as u32,
        )?);
        cache.insert((key, light_loop, layout), pipeline.clone());
        Ok((pipeline, true))
    }
}
