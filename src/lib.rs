//! illum shades G-buffers with the classic illumination model in a Vulkan compute
//! shader, and checks the result against an f64 reference.
//!
//! The data flows one way:
//! G-buffer + [`Scene`] → [`Plan`] (what this scene needs, checked) → a [`Backend`]
//! ([`gpu::Gpu`], [`FastCpu`], [`ReferenceCpu`]) → [`Run`] (the image and what ran).
//!
//! ```no_run
//! use illum::{demo, gpu::{Gpu, GpuOptions}, Backend, Plan, PlanOptions};
//! let (scene, gbuffer) = demo::default_scene(320, 180);
//! let plan = Plan::for_gbuffer(&scene, &gbuffer, PlanOptions::new())?; // validates the scene
//! let gpu = Gpu::new(GpuOptions::default())?;
//! let run = gpu.shade(&scene, &gbuffer, &plan)?;
//! println!("{} pixels in {:.1} ms, variant {:?}", run.image.pixels.len(), run.timings.total, run.variant);
//! # Ok::<(), illum::Error>(())
//! ```
//!
//! The library builds without the command line's dependencies
//! (`default-features = false`), and re-exports [`ash`] so that callers name the
//! same Vulkan bindings.

// No unwrap or expect outside tests: every input reaches the library through
// untrusted files, so each fallible step returns an error. The few sites whose
// failure is impossible by construction say why, in an `#[allow]` with a reason.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod backend;
pub mod compare;
pub mod cpu;
pub mod cull;
pub mod demo;
pub mod error;
pub mod frames;
pub mod gbuffer;
pub mod gpu;
pub mod io;
pub mod kernel;
pub mod mutants;
pub mod plan;
mod prune;
pub mod scene;
pub mod shader;
mod spirv;
pub mod suite;
mod threads;
pub mod tolerance;
mod vk;

pub use ash;
pub use backend::{Backend, BackendKind, FastCpu, ReferenceCpu, Run, Timings};
pub use error::{Error, PlanMismatch, Result};
pub use gbuffer::{Diagnostics, GBuffer, GBufferDesc, Image};
pub use plan::{Plan, PlanOptions, SumScheme, VariantKey};
pub use scene::Scene;
