//! The embedded default scene: a ray-cast G-buffer of three spheres on a floor, lit
//! by a directional light and two coloured point lights. No input files needed.

use glam::DVec3;

use crate::gbuffer::GBuffer;
use crate::scene::{Emitter, Light, Material, Rgb, Scene, SpecularModel};

struct Sphere {
    center: DVec3,
    radius: f64,
    albedo: [f32; 3],
}

/// The demo's scene and a `width`×`height` G-buffer for it.
pub fn default_scene(width: u32, height: u32) -> (Scene, GBuffer) {
    let eye = DVec3::new(0.0, 1.6, 6.0);
    let scene = Scene {
        eye: eye.to_array(),
        ambient: Rgb([0.04, 0.05, 0.07]),
        ambient_model: Default::default(),
        specular_model: SpecularModel::Phong,
        diffuse_light_color: true,
        material: Material {
            kd: Rgb::grey(0.9),
            ks: Rgb::grey(0.5),
            shininess: 40.0,
            ..Default::default()
        },
        lights: vec![
            Light::Directional {
                direction: [-0.4, -1.0, -0.5],
                emitter: emitter([1.0, 0.95, 0.85], 0.7),
            },
            Light::Point {
                position: [-2.5, 2.0, 2.0],
                emitter: emitter([0.3, 0.5, 1.0], 0.9),
                falloff: Default::default(),
            },
            Light::Point {
                position: [2.2, 1.2, 1.5],
                emitter: emitter([1.0, 0.45, 0.2], 0.8),
                falloff: Default::default(),
            },
        ],
    };
    let spheres = [
        Sphere {
            center: DVec3::new(-1.4, 0.7, 0.0),
            radius: 0.7,
            albedo: [0.85, 0.2, 0.2],
        },
        Sphere {
            center: DVec3::new(0.3, 1.0, -0.8),
            radius: 1.0,
            albedo: [0.9, 0.9, 0.9],
        },
        Sphere {
            center: DVec3::new(1.6, 0.5, 0.6),
            radius: 0.5,
            albedo: [0.2, 0.6, 0.25],
        },
    ];
    let target = DVec3::new(0.0, 0.7, 0.0);
    let forward = (target - eye).normalize();
    let right = forward.cross(DVec3::Y).normalize();
    let up = right.cross(forward);
    let aspect = width as f64 / height as f64;
    let half_h = (25f64).to_radians().tan();
    let count = (width * height) as usize;
    let (mut normals, mut positions, mut albedo) = (
        vec![[0.0f32; 3]; count],
        vec![[0.0f32; 3]; count],
        vec![[0.0f32; 3]; count],
    );
    for y in 0..height {
        for x in 0..width {
            let u = ((x as f64 + 0.5) / width as f64 * 2.0 - 1.0) * half_h * aspect;
            let v = (1.0 - (y as f64 + 0.5) / height as f64 * 2.0) * half_h;
            let dir = (forward + u * right + v * up).normalize();
            let mut best: Option<(f64, DVec3, [f32; 3])> = None;
            for s in &spheres {
                let oc = eye - s.center;
                let b = oc.dot(dir);
                let disc = b * b - (oc.length_squared() - s.radius * s.radius);
                if disc > 0.0 {
                    let t = -b - disc.sqrt();
                    if t > 0.0 && best.is_none_or(|(bt, _, _)| t < bt) {
                        let p = eye + t * dir;
                        best = Some((t, (p - s.center) / s.radius, s.albedo));
                    }
                }
            }
            if dir.y < 0.0 {
                let t = -eye.y / dir.y;
                if best.is_none_or(|(bt, _, _)| t < bt) && t < 60.0 {
                    let p = eye + t * dir;
                    let checker = ((p.x.floor() + p.z.floor()) as i64).rem_euclid(2) == 0;
                    let a = if checker {
                        [0.75, 0.72, 0.65]
                    } else {
                        [0.35, 0.33, 0.3]
                    };
                    best = Some((t, DVec3::Y, a));
                }
            }
            if let Some((t, n, a)) = best {
                let i = (y * width + x) as usize;
                normals[i] = n.as_vec3().to_array();
                positions[i] = (eye + t * dir).as_vec3().to_array();
                albedo[i] = a;
            }
        }
    }
    #[allow(
        clippy::expect_used,
        reason = "the channels are made width × height long just above"
    )]
    let gbuffer = GBuffer::new(width, height, normals, Some(positions), Some(albedo))
        .expect("sizes match by construction")
        .with_origin("demo G-buffer");
    (scene, gbuffer)
}

fn emitter(color: [f64; 3], intensity: f64) -> Emitter {
    Emitter {
        color: Rgb(color),
        intensity,
        ..Default::default()
    }
}
