//! What the engine tests share: the renderer's G-buffer buffers, the demo moved to an
//! eye at the origin, and the check that the validation layer said nothing.

use illum::ash::vk;
use illum::gpu::engine::GpuInputs;
use illum::kernel::layout::PIXEL_STRIDE;
use illum::kernel::pack;
use illum::scene::Light;
use illum::{GBuffer, Scene};

use crate::renderer::{App, HostBuffer};

/// Fails the test with every message the validation layer gave since the last call.
pub fn assert_quiet(app: &App) {
    let messages = app.take_messages();
    assert!(
        messages.is_empty(),
        "{} validation message(s):\n{}",
        messages.len(),
        messages.join("\n")
    );
}

/// The renderer's G-buffer buffers, written the way its own pass would.
pub struct Inputs {
    pub normals: HostBuffer,
    pub positions: HostBuffer,
    pub albedo: HostBuffer,
}

impl Inputs {
    /// The engine's inputs from these buffers (normals, positions, albedo), writing `out`.
    pub fn gpu_inputs(&self, out: &HostBuffer) -> GpuInputs {
        GpuInputs::new(self.normals.gpu(), out.gpu())
            .positions(self.positions.gpu())
            .albedo(self.albedo.gpu())
    }

    /// The buffers, to destroy with the app's other objects.
    pub fn into_buffers(self) -> [HostBuffer; 3] {
        [self.normals, self.positions, self.albedo]
    }
}

pub fn upload(app: &App, scene: &Scene, g: &GBuffer) -> Inputs {
    let bytes = g.pixel_count() as u64 * PIXEL_STRIDE;
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let mut i = Inputs {
        normals: app.host_buffer(bytes, usage),
        positions: app.host_buffer(bytes, usage),
        albedo: app.host_buffer(bytes, usage),
    };
    pack::fill_normals(i.normals.floats_mut(), g);
    pack::fill_positions(i.positions.floats_mut(), g, scene.eye);
    pack::fill_rgb(i.albedo.floats_mut(), g, g.albedo());
    i
}

/// The demo's scene and G-buffer moved so that the eye is the origin: the positions
/// are then the eye-relative ones an image holds, and the host path uploads exactly
/// the values the images decode to.
pub fn eye_relative(width: u32, height: u32) -> (Scene, GBuffer) {
    let (mut scene, g) = illum::demo::default_scene(width, height);
    let eye = glam::DVec3::from_array(scene.eye);
    for l in &mut scene.lights {
        if let Light::Point { position, .. } = l {
            *position = (glam::DVec3::from_array(*position) - eye).to_array();
        }
    }
    scene.eye = [0.0; 3];
    let rel = g
        .positions()
        .unwrap()
        .iter()
        .map(|p| {
            (glam::DVec3::from_array(p.map(f64::from)) - eye)
                .as_vec3()
                .to_array()
        })
        .collect();
    let g = GBuffer::new(
        width,
        height,
        g.normals().to_vec(),
        Some(rel),
        g.albedo().map(<[_]>::to_vec),
    )
    .unwrap();
    (scene, g)
}
