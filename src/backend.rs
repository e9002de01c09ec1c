//! One interface for every backend, and one result that records what ran.
//!
//! The f64 reference ([`ReferenceCpu`]), the fast f32 CPU backend ([`FastCpu`]) and
//! the Vulkan backend ([`crate::gpu::Gpu`]) all implement [`Backend`]. Each checks
//! the plan against the scene and G-buffer it is given ([`Plan::check`]) before it
//! shades, and each returns a [`Run`]: the image, the variant that actually ran (a
//! GPU may drop tiled culling that does not fit its limits), the pixel-light pairs
//! evaluated and the stage times. Reports read the run, never the plan's intent.

use std::time::Instant;

use serde::Serialize;

use crate::error::Result;
use crate::gbuffer::{GBuffer, Image};
use crate::plan::{Plan, VariantKey};
use crate::scene::Scene;

/// Which backend shaded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum BackendKind {
    /// The Vulkan compute shader (f32).
    Gpu,
    /// The fast CPU backend (f32, SIMD, every core).
    Cpu,
    /// The f64 reference, the definition the others are held to.
    Reference,
}

/// Wall-clock time of each stage, in milliseconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    /// Preparing and uploading inputs (packing lights, eye-relative positions).
    pub upload: f64,
    /// Shader compilation and pipeline creation (0 when the variant was cached).
    pub compile: f64,
    pub compute: f64,
    pub readback: f64,
    pub total: f64,
    /// Making the plan (light assignment included): set by the caller that made it,
    /// 0 where the backend was handed a plan.
    pub plan: f64,
}

/// What one backend did.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct Run {
    /// Linear RGB radiance, row 0 at the top.
    pub image: Image,
    pub backend: BackendKind,
    /// The device or implementation that ran, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub device: String,
    /// The variant that ran: the plan's, less culling when the backend could not
    /// take it. `None` for the f64 reference, which evaluates every term and light.
    pub variant: Option<VariantKey>,
    /// Lights evaluated per pixel (before tiled culling).
    pub lights: usize,
    /// Pixel-light pairs evaluated: pixels × lights, or the tile lists' pairs when
    /// culled.
    pub pixel_lights: u64,
    /// Dispatches submitted (GPU: pixel passes × light chunks; 1 elsewhere).
    pub dispatches: usize,
    /// How the GPU's shader read the lights (`None` on the CPU backends).
    pub light_loop: Option<crate::shader::LightLoop>,
    pub timings: Timings,
}

/// A way to shade a G-buffer.
pub trait Backend {
    /// Which kind of backend this is.
    fn kind(&self) -> BackendKind;

    /// The device or implementation, as [`Run::device`] names it.
    fn device_name(&self) -> String;

    /// Shades `gbuffer` under `scene` as `plan` says. `plan` must have been made for
    /// `scene` and `gbuffer` ([`crate::Error::PlanMismatch`] otherwise).
    fn shade(&self, scene: &Scene, gbuffer: &GBuffer, plan: &Plan) -> Result<Run>;

    /// Takes the messages the driver's validation layer reported since the last
    /// call (none for the CPU backends).
    fn take_validation_messages(&self) -> Vec<String> {
        Vec::new()
    }
}

/// The fast f32 CPU backend ([`crate::cpu::fast`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct FastCpu;

impl Backend for FastCpu {
    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }
    fn device_name(&self) -> String {
        "cpu (f32 SIMD)".into()
    }
    fn shade(&self, scene: &Scene, gbuffer: &GBuffer, plan: &Plan) -> Result<Run> {
        crate::cpu::fast::shade(scene, gbuffer, plan)
    }
}

/// The f64 reference ([`crate::cpu::reference`]), its result rounded to f32. It
/// evaluates every term and light whatever the plan leaves out, so a comparison
/// with it also checks that leaving work out changed nothing; it reads only the
/// plan's channels.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReferenceCpu;

impl Backend for ReferenceCpu {
    fn kind(&self) -> BackendKind {
        BackendKind::Reference
    }
    fn device_name(&self) -> String {
        "cpu (f64 reference)".into()
    }
    fn shade(&self, scene: &Scene, gbuffer: &GBuffer, plan: &Plan) -> Result<Run> {
        plan.check(scene, gbuffer)?;
        let t = Instant::now();
        let r = crate::cpu::reference::shade(scene, gbuffer);
        let compute = t.elapsed().as_secs_f64() * 1e3;
        Ok(Run {
            image: r.to_image(),
            backend: BackendKind::Reference,
            device: self.device_name(),
            variant: None,
            lights: scene.lights.len(),
            pixel_lights: gbuffer.pixel_count() as u64 * scene.lights.len() as u64,
            dispatches: 1,
            light_loop: None,
            timings: Timings {
                compute,
                total: compute,
                ..Default::default()
            },
        })
    }
}
