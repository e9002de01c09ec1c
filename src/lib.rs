//! illum shades G-buffers with the classic illumination model in a Vulkan compute
//! shader, and checks the result against an f64 reference.
//!
//! The data flows one way:
//! G-buffer + [`Scene`] → [`Plan`] (what this scene needs) → a backend
//! ([`gpu::Gpu`], [`cpu::reference`]) → [`Image`] + report.
//!
//! ```no_run
//! use illum::{demo, gpu::{Gpu, GpuOptions}, Plan};
//! let (scene, gbuffer) = demo::default_scene(320, 180);
//! let plan = Plan::for_gbuffer(&scene, &gbuffer, false); // what this scene needs
//! let gpu = Gpu::new(GpuOptions::default())?;
//! let run = gpu.shade(&scene, &gbuffer, &plan)?;
//! println!("{} pixels in {:.1} ms", run.image.pixels.len(), run.timings.total);
//! # Ok::<(), illum::Error>(())
//! ```

pub mod compare;
pub mod cpu;
pub mod cull;
pub mod demo;
pub mod error;
pub mod frames;
pub mod gbuffer;
pub mod gpu;
pub mod io;
pub mod plan;
pub mod scene;
pub mod shader;
mod spirv;
pub mod tolerance;
mod vk;

pub use error::{Error, Result};
pub use gbuffer::{Diagnostics, GBuffer, Image};
pub use plan::{Plan, VariantKey};
pub use scene::Scene;

/// Checks that `gbuffer` has every channel `plan` reads, and the material layers the
/// plan was made for.
pub fn require_channels(gbuffer: &GBuffer, plan: &Plan) -> Result<()> {
    if plan.layers_available != gbuffer.materials().present() {
        return Err(Error::GBuffer {
            origin: gbuffer.origin().to_string(),
            message: "the plan was made for a G-buffer with other material layers \
                      (use Plan::for_gbuffer)"
                .into(),
        });
    }
    let missing = |what: &str, channels: &str, why: &str| Error::GBuffer {
        origin: gbuffer.origin().to_string(),
        message: format!("no {what} channels ({channels}); this scene needs them for {why}"),
    };
    if plan.positions && gbuffer.positions().is_none() {
        return Err(missing(
            "position",
            "Position.X/Y/Z",
            "its point lights or specular term",
        ));
    }
    if plan.albedo && gbuffer.albedo().is_none() {
        return Err(missing(
            "albedo",
            "DiffCol.R/G/B or Diffuse Color.R/G/B",
            "its diffuse or ambient term",
        ));
    }
    Ok(())
}
