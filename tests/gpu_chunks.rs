//! The GPU backend's host path shades a G-buffer in chunks of pixels, each filled,
//! shaded and read back in turn through one set of buffers: whatever the chunk size,
//! the image is the same bit for bit, and within the reference's bound.

mod common;

use common::random::{self, Rng, SceneChoice};
use common::{assert_within, gpu_with};
use illum::compare;
use illum::cpu::reference;
use illum::gbuffer::MaterialLayers;
use illum::gpu::GpuOptions;
use illum::suite::culling::{small_lights, spread_gbuffer};
use illum::{Backend, GBuffer, Image, Plan, Scene};

/// Equal pixel for pixel, NaN matched by class (finite inputs give none, but a wrong
/// chunk offset could read what another evaluation left).
fn assert_same(a: &Image, b: &Image, what: &str) {
    assert_eq!(a.pixels.len(), b.pixels.len(), "{what}");
    for (i, (x, y)) in a.pixels.iter().zip(&b.pixels).enumerate() {
        let same = x
            .iter()
            .zip(y)
            .all(|(p, q)| p == q || (p.is_nan() && q.is_nan()));
        assert!(same, "{what}: pixel {i}: {x:?} against {y:?}");
    }
}

/// Material layers of every kind, random per pixel, so that every channel the host
/// path uploads goes through the chunks.
fn with_every_layer(rng: &mut Rng, g: GBuffer) -> GBuffer {
    let n = g.pixel_count();
    let mut rgb = |lo, hi| -> Option<Vec<[f32; 3]>> {
        Some(
            (0..n)
                .map(|_| rng.rgb(lo, hi).0.map(|c| c as f32))
                .collect(),
        )
    };
    let layers = MaterialLayers {
        kd: rgb(0.1, 1.0),
        ks: rgb(0.0, 1.0),
        ka: rgb(0.0, 0.5),
        emission: rgb(0.0, 0.2),
        shininess: None,
    };
    let shininess = Some((0..n).map(|_| rng.range(1.0, 64.0) as f32).collect());
    g.with_materials(MaterialLayers {
        shininess,
        ..layers
    })
    .unwrap()
}

/// Shades `plan` with chunks of `chunk` pixels (and passes of `pass`) and checks it
/// against one chunk of the whole image and against the reference.
fn chunked_equals_whole(scene: &Scene, g: &GBuffer, plan: &Plan, chunk: u64, pass: u64) {
    let whole = gpu_with(GpuOptions::default());
    let chunked = gpu_with(GpuOptions {
        max_pixels_per_chunk: Some(chunk),
        max_pixels_per_pass: Some(pass),
        ..Default::default()
    });
    let one = whole.shade(scene, g, plan).unwrap();
    assert_eq!(one.dispatches, 1, "a small G-buffer is one chunk");
    let run = chunked.shade(scene, g, plan).unwrap();
    let passes = (g.pixel_count() as u64).div_ceil(pass.min(chunk));
    assert!(
        run.dispatches as u64 >= passes,
        "{} dispatches for {passes} passes",
        run.dispatches
    );
    assert_same(&run.image, &one.image, "chunked against whole");
    // A second evaluation reuses the chunk buffers the first left filled.
    let again = chunked.shade(scene, g, plan).unwrap();
    assert_same(&again.image, &one.image, "chunked, second evaluation");
    assert_within(
        &compare::compare(&run.image, &reference::shade(scene, g)),
        "chunked",
    );
}

#[test]
fn chunks_of_every_channel_equal_one_chunk() {
    let mut rng = Rng::new(21);
    let scene = random::scene(
        &mut rng,
        SceneChoice {
            lights: Some(5),
            ..Default::default()
        },
    );
    let g = random::gbuffer(&mut rng, 53, 29);
    let g = with_every_layer(&mut rng, g);
    let plan = common::plan(&scene, &g);
    let bits = plan.variant().material;
    assert!(bits != 0, "the plan reads no material layer");
    // Chunks that end inside a pass's alignment unit and a last chunk shorter than the
    // others.
    chunked_equals_whole(&scene, &g, &plan, 200, 64);
    chunked_equals_whole(&scene, &g, &plan, 333, 1 << 20);
}

#[test]
fn culled_chunks_read_their_own_clusters() {
    let mut rng = Rng::new(22);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.lights = small_lights(&mut rng, 300, 0.6);
    let g = spread_gbuffer(&mut rng, 96, 64);
    let plan = common::plan(&scene, &g);
    assert!(plan.variant().culled, "{:?}", plan.left_out());
    chunked_equals_whole(&scene, &g, &plan, 1000, 1 << 20);
}

/// The host path reads its channels as storage texel buffers where the device allows:
/// the same buffers read another way, so the image is the storage buffers' bit for
/// bit, with every channel (shininess's R32F texels too), with the chunk and pass
/// offsets a texel view must align, with light chunks, and with a culled plan's
/// clusters in the normals' w.
#[test]
fn texel_buffers_give_the_storage_buffers_image_bit_for_bit() {
    use illum::shader::InputLayout;
    let both = |options: GpuOptions| {
        let texels = gpu_with(GpuOptions {
            texel_buffers: true,
            ..options.clone()
        });
        let buffers = gpu_with(GpuOptions {
            texel_buffers: false,
            ..options
        });
        assert_eq!(
            texels.input_layout(),
            InputLayout::texel_buffers(),
            "the test device is not a CPU device that reads texel buffers (lavapipe)"
        );
        assert_eq!(buffers.input_layout(), InputLayout::default());
        (texels, buffers)
    };
    let compare = |options: GpuOptions, scene: &Scene, g: &GBuffer, plan: &Plan, what: &str| {
        let (texels, buffers) = both(options);
        let a = texels.shade(scene, g, plan).unwrap();
        let b = buffers.shade(scene, g, plan).unwrap();
        assert_eq!(a.dispatches, b.dispatches, "{what}");
        assert_same(&a.image, &b.image, what);
    };

    let mut rng = Rng::new(23);
    let scene = random::scene(
        &mut rng,
        SceneChoice {
            lights: Some(7),
            ..Default::default()
        },
    );
    let g = random::gbuffer(&mut rng, 61, 37);
    let g = with_every_layer(&mut rng, g);
    let plan = common::plan(&scene, &g);
    assert!(plan.variant().material & 16 != 0, "no shininess layer");
    compare(GpuOptions::default(), &scene, &g, &plan, "every layer");
    let split = GpuOptions {
        max_pixels_per_chunk: Some(333),
        max_pixels_per_pass: Some(97),
        max_lights_per_chunk: Some(3),
        ..Default::default()
    };
    compare(split, &scene, &g, &plan, "chunks, passes and light chunks");

    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.lights = small_lights(&mut rng, 300, 0.6);
    let g = spread_gbuffer(&mut rng, 96, 64);
    let plan = common::plan(&scene, &g);
    assert!(plan.variant().culled, "{:?}", plan.left_out());
    compare(GpuOptions::default(), &scene, &g, &plan, "culled");
}
