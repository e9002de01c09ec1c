//! `examples/deferred.rs`'s loop, held by CI: a rasterised G-buffer, illum recorded
//! into the same command buffers with frames in flight, under validation with
//! synchronisation validation; the last frame within the reference's bound, the same
//! bits as `Gpu::shade`, and no device allocation after the first frame.

#[path = "../examples/renderer/mod.rs"]
mod renderer;

use renderer::deferred::{run, Options};

#[test]
fn the_deferred_example_passes_on_its_own_device() {
    let report = run(&Options {
        width: 160,
        height: 90,
        lights: 16,
        frames: 6,
        frames_in_flight: 3,
        repeats: 1,
        ..Options::default()
    });
    assert!(report.messages.is_empty(), "{}", report.messages.join("\n"));
    assert!(report.sync_validation);
    assert!(report.within_tolerance, "{report:?}");
    assert!(report.matches_host_path, "{report:?}");
    assert_eq!(report.allocations_after_warmup, 0, "{report:?}");
    let pixels = 160 * 90;
    assert!(
        report.background_pixels > 0 && report.background_pixels < pixels / 2,
        "the G-buffer pass drew nothing sensible: {report:?}"
    );
    assert!(report.passed());
}
