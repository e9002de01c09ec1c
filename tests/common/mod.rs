//! Shared test helpers: a validated GPU, every backend a scenario runs on, seeded
//! random scenes, an independent f64 implementation of the formula.
#![allow(dead_code)]

pub mod formula;
pub mod mutants;
pub mod random;

use illum::compare::{self, Comparison};
use illum::cpu::reference;
use illum::gpu::{Gpu, GpuOptions, Validation};
use illum::scene::SpecularModel;
use illum::{Backend, BackendKind, FastCpu, GBuffer, Image, Plan, PlanOptions, Run, Scene};

/// A GPU evaluator under the validation layer. Dropping it fails the test if the
/// layer reported anything (the canary is per instance, so per test).
pub struct CheckedGpu {
    pub gpu: Gpu,
}

impl std::ops::Deref for CheckedGpu {
    type Target = Gpu;
    fn deref(&self) -> &Gpu {
        &self.gpu
    }
}

impl Drop for CheckedGpu {
    fn drop(&mut self) {
        let messages = self.gpu.take_validation_messages();
        if !messages.is_empty() && !std::thread::panicking() {
            panic!(
                "{} validation message(s):\n{}",
                messages.len(),
                messages.join("\n")
            );
        }
    }
}

impl Backend for CheckedGpu {
    fn kind(&self) -> BackendKind {
        self.gpu.kind()
    }
    fn device_name(&self) -> String {
        self.gpu.device_name()
    }
    fn shade(&self, scene: &Scene, g: &GBuffer, plan: &Plan) -> illum::Result<Run> {
        Backend::shade(&self.gpu, scene, g, plan)
    }
}

/// Every f32 backend a scenario runs on: the GPU under validation and the fast CPU
/// backend. Scenario tests loop over these, through the helpers below.
pub fn backends(gpu: &CheckedGpu) -> [&dyn Backend; 2] {
    [gpu, &FastCpu]
}

/// The device tests run on: `ILLUM_TEST_DEVICE`, else `auto`.
pub fn test_device() -> String {
    std::env::var("ILLUM_TEST_DEVICE").unwrap_or_else(|_| "auto".into())
}

/// Opens the test device with validation required. Fails loudly, listing the
/// devices found, when there is none: GPU tests never pass silently.
pub fn gpu_with(mut options: GpuOptions) -> CheckedGpu {
    options.device = test_device();
    options.validation = Validation::Required;
    match Gpu::new(options) {
        Ok(gpu) => {
            assert!(gpu.validation_enabled());
            CheckedGpu { gpu }
        }
        Err(e) => panic!(
            "GPU tests need a Vulkan device with the validation layer \
             (tools/run test installs lavapipe and the layer): {e}\ndevices found:\n{}",
            illum::gpu::describe_devices()
        ),
    }
}

pub fn gpu() -> CheckedGpu {
    gpu_with(GpuOptions::default())
}

/// Production's plan for `scene` on `g` (range dropping and tiled culling).
pub fn plan(scene: &Scene, g: &GBuffer) -> Plan {
    Plan::for_gbuffer(scene, g, PlanOptions::new()).expect("a valid scene")
}

/// Shades on `backend` with production's plan.
pub fn shade(backend: &dyn Backend, scene: &Scene, g: &GBuffer) -> Image {
    backend
        .shade(scene, g, &plan(scene, g))
        .unwrap_or_else(|e| panic!("{:?} shade: {e}", backend.kind()))
        .image
}

/// `backend` vs the f64 reference, with production's plan.
pub fn vs_reference(backend: &dyn Backend, scene: &Scene, g: &GBuffer) -> Comparison {
    let image = shade(backend, scene, g);
    compare::compare(&image, &reference::shade(scene, g))
}

/// Asserts that every backend is within the derived bound of the reference.
pub fn assert_every_backend_within(gpu: &CheckedGpu, scene: &Scene, g: &GBuffer, what: &str) {
    for b in backends(gpu) {
        assert_within(
            &vs_reference(b, scene, g),
            &format!("{:?}: {what}", b.kind()),
        );
    }
}

/// Panics at the first pixel where `a` and `b` differ, bit for bit (NaN by class).
pub fn assert_same_bits(a: &[[f32; 3]], b: &[[f32; 3]], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: pixel counts");
    let same = |x: f32, y: f32| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan());
    if let Some(i) = (0..a.len()).find(|&i| (0..3).any(|c| !same(a[i][c], b[i][c]))) {
        panic!(
            "{what}: the images differ at pixel {i}: {:?} vs {:?}",
            a[i], b[i]
        );
    }
}

/// Panics with the worst pixels when `c` is outside the derived tolerance.
pub fn assert_within(c: &Comparison, what: &str) {
    assert!(
        c.within_tolerance(),
        "{what}: {} channels over the bound, {} class mismatches, worst err/bound {:.3}, \
         max abs {:.3e}; worst: {:#?}",
        c.channels_over_bound,
        c.class_mismatches,
        c.max_bound_ratio,
        c.max_abs_err,
        &c.worst[..c.worst.len().min(3)]
    );
}

/// Names the backend in a failing test's output: hold it while testing `backend`.
pub struct On(BackendKind);

pub fn on(backend: &dyn Backend) -> On {
    On(backend.kind())
}

impl Drop for On {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("(while testing the {:?} backend)", self.0);
        }
    }
}

/// The degenerate vectors and their conventions: pixel 0 sits on a point light
/// (L = N), pixel 1 at the eye (E = N), and pixel 3, seen from behind its surface
/// and lit from the front, has E = −L for the second directional light (Blinn's
/// H = N). Pixel 2 is an ordinary one.
pub fn degenerate_scene(model: SpecularModel) -> (Scene, GBuffer) {
    illum::suite::stiff::degenerate(model)
}

/// The degenerate pixels of [`degenerate_scene`] take the conventions' values. The
/// bound cannot hold them (a direction from a zero vector has no error analysis), so
/// they are checked as the definitions they are: equal up to rounding.
pub fn check_conventions(image: &Image, r: &reference::Reference) -> Result<(), String> {
    for i in [0, 1, 3] {
        for k in 0..3 {
            let (got, want) = (image.pixels[i][k] as f64, r.value[i][k]);
            if (got - want).abs() > 1e-5 * want.abs().max(1e-3) {
                return Err(format!(
                    "pixel {i} channel {k}: {got} where the convention gives {want}"
                ));
            }
        }
    }
    Ok(())
}

/// Asserts the pairs `culled` reports evaluating against the plan's lists: those the
/// lists hold, and on the GPU's grouped list loop also the lights of a union that each
/// pixel of a subgroup mixing clusters shades beyond its own list (more than the lists
/// hold when `unions_expected`).
pub fn assert_pairs_evaluated(
    culled: &Run,
    tiles: &illum::cull::TileLists,
    unions_expected: bool,
    what: &str,
) {
    use illum::gpu::LightLoop;
    let grouped = matches!(
        culled.light_loop,
        Some(LightLoop::GroupedLists | LightLoop::GroupedLongLists)
    );
    if culled.backend == BackendKind::Gpu && grouped {
        assert!(culled.pixel_lights >= tiles.pixel_lights, "{what}");
        if unions_expected {
            assert!(
                culled.pixel_lights > tiles.pixel_lights,
                "{what}: no subgroup read a union"
            );
        }
    } else {
        assert_eq!(culled.pixel_lights, tiles.pixel_lights, "{what}");
    }
}

/// Asserts that some cluster's list skips a whole block of [`illum::plan::SUM_BLOCK`] lights and
/// that some list holds lights of two blocks (a block boundary inside it), so that a
/// block grouped by list position would differ from one by light index.
pub fn assert_blocks_skipped_and_split(tiles: &illum::cull::TileLists) {
    let block = |k: &u32| k / illum::plan::SUM_BLOCK;
    let lists = (0..tiles.ranges.len()).map(|c| tiles.list(c));
    let (mut skips, mut splits) = (false, false);
    for list in lists.filter(|l| !l.is_empty()) {
        let blocks: Vec<u32> = list.iter().map(block).collect();
        skips |= blocks[0] > 0 || blocks.windows(2).any(|w| w[1] > w[0] + 1);
        splits |= blocks.windows(2).any(|w| w[1] > w[0]);
    }
    assert!(skips, "no list skips a whole block");
    assert!(splits, "no list crosses a block boundary");
}
