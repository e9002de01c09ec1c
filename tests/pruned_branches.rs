//! Leaving out the branches a variant's constants decide (`src/prune.rs`) changes no
//! bit: every case of the conformance suite, shaded on the test device with the pruned
//! modules (what illum runs) and with every branch (`Branches::All`, as naga's
//! `process_overrides` leaves them), gives the same image, bit for bit, through
//! production's plan.

mod common;

use std::collections::HashSet;

use common::{assert_same_bits, gpu, gpu_with};
use illum::gpu::GpuOptions;
use illum::shader::{Branches, LightLoop};
use illum::suite;
use illum::{Backend, Plan};

#[test]
fn pruned_modules_shade_every_suite_case_as_the_whole_module() {
    let pruned = gpu();
    let whole = gpu_with(GpuOptions {
        branches: Branches::All,
        ..GpuOptions::default()
    });
    // The loop itself, where the host path writes it out (a renderer's frames run it).
    let looped = |branches| GpuOptions {
        branches,
        unrolled_loops: false,
        ..GpuOptions::default()
    };
    let (pruned_looped, whole_looped) = (
        gpu_with(looped(Branches::Live)),
        gpu_with(looped(Branches::All)),
    );
    let mut looped_cases = 0;
    let mut variants = HashSet::new();
    let mut loops = HashSet::new();
    for case in suite::cases() {
        let input = case.input();
        let plan = Plan::for_gbuffer(&input.scene, &input.gbuffer, input.plan_options())
            .unwrap_or_else(|e| panic!("{}: plan: {e}", case.name));
        let shade = |gpu: &dyn Backend, what: &str| {
            gpu.shade(&input.scene, &input.gbuffer, &plan)
                .unwrap_or_else(|e| panic!("{} ({what}): {e}", case.name))
        };
        let a = shade(&pruned, "pruned");
        let b = shade(&whole, "every branch");
        assert_eq!(a.variant, b.variant, "{}", case.name);
        assert_eq!(a.light_loop, b.light_loop, "{}", case.name);
        assert_same_bits(&a.image.pixels, &b.image.pixels, &case.name);
        variants.insert(a.variant.map(|v| v.to_string()));
        loops.extend(a.light_loop);
        if matches!(a.light_loop, Some(LightLoop::Unrolled(_))) && looped_cases < 12 {
            looped_cases += 1;
            let a = shade(&pruned_looped, "pruned, looped");
            let b = shade(&whole_looped, "every branch, looped");
            assert_eq!(a.light_loop, Some(LightLoop::Each), "{}", case.name);
            assert_eq!(b.light_loop, Some(LightLoop::Each), "{}", case.name);
            assert_same_bits(&a.image.pixels, &b.image.pixels, &case.name);
            loops.extend(a.light_loop);
        }
    }
    eprintln!("{} variants, light loops {loops:?}", variants.len());
    // The cases reach many variants and the light loops below 260,000 lights.
    assert!(variants.len() >= 40, "{} variants", variants.len());
    for l in [LightLoop::Each, LightLoop::Grouped, LightLoop::GroupedLists] {
        assert!(loops.contains(&l), "no case ran {l:?}: {loops:?}");
    }
    let written_out = loops
        .iter()
        .filter(|l| matches!(l, LightLoop::Unrolled(_)))
        .count();
    assert!(
        written_out >= 3,
        "{written_out} light counts written out: {loops:?}"
    );
}
