//! `examples/deferred.rs`'s loop, held by CI: a rasterised G-buffer, illum recorded
//! into the same command buffers with frames in flight reading the attachments as
//! images, under validation with synchronisation validation; the last frame within the
//! reference's bound (with the depth term), `Gpu::shade` on the read-back G-buffer
//! within it too, and no device allocation after the first frame.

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

/// The same loop with other attachment formats, read as storage images: RGB10A2 is
/// not a storage format, so RGBA16F normals; RGBA32F albedo.
#[test]
fn the_deferred_example_passes_with_storage_image_inputs() {
    use illum::gpu::engine::ImageFormat;
    let report = run(&Options {
        width: 96,
        height: 54,
        lights: 16,
        frames: 3,
        frames_in_flight: 2,
        repeats: 1,
        normals: ImageFormat::Rgba16Float,
        albedo: ImageFormat::Rgba32Float,
        storage_inputs: true,
        ..Options::default()
    });
    assert!(report.messages.is_empty(), "{}", report.messages.join("\n"));
    assert!(report.within_tolerance, "{report:?}");
    assert!(report.passed());
}

/// RGB10A2 normals and 8-bit unorm albedo, sampled.
#[test]
fn the_deferred_example_passes_with_packed_attachments() {
    use illum::gpu::engine::ImageFormat;
    let report = run(&Options {
        width: 96,
        height: 54,
        lights: 16,
        frames: 3,
        frames_in_flight: 2,
        repeats: 1,
        normals: ImageFormat::Rgb10A2Unorm,
        albedo: ImageFormat::Rgba8Unorm,
        storage_inputs: false,
        ..Options::default()
    });
    assert!(report.messages.is_empty(), "{}", report.messages.join("\n"));
    assert!(report.within_tolerance, "{report:?}");
    assert!(report.passed());
}

/// Beyond one light chunk (512) of small ranged lights, as `--many-lights` runs it:
/// the frame recorded from the read-back G-buffer, culled on the GPU, holds the bits
/// of `Gpu::shade`'s host-culled image (both the unculled one's bits).
#[test]
fn the_deferred_example_culls_many_lights_to_the_host_paths_bits() {
    let report = run(&Options {
        width: 160,
        height: 90,
        lights: 700,
        frames: 2,
        frames_in_flight: 2,
        repeats: 1,
        ranged: true,
        many_lights: true,
        ..Options::default()
    });
    assert!(report.messages.is_empty(), "{}", report.messages.join("\n"));
    assert!(report.gpu_culled, "{report:?}");
    assert_eq!(report.checked_against, "host path bits");
    assert!(report.matches_host_path, "{report:?}");
    assert_eq!(report.allocations_after_warmup, 0, "{report:?}");
    assert!(report.passed());
}
