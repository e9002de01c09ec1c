//! Numerics on accepted scenes: exponents that do not fit f32 are refused, a cosine
//! of exactly 1 raised to any f32 exponent is 1 on every backend, coefficients that
//! round to subnormal f32 stay inside the bound, a bound that gives up says so, and
//! the diffuse term does not depend on how far the eye is.

use super::*;

use illum::cpu::reference;
use illum::scene::{Attenuation, Emitter, Falloff, Light, Material, Rgb, SpecularModel, Spot};
use illum::Image;

/// One pixel at the origin, normal +z, albedo one.
fn origin_pixel() -> GBuffer {
    GBuffer::new(
        1,
        1,
        vec![[0.0, 0.0, 1.0]],
        Some(vec![[0.0; 3]]),
        Some(vec![[1.0; 3]]),
    )
    .unwrap()
}

/// A point light one unit above the pixel with an OpenGL spot pointing straight down
/// at it (the pixel exactly on the axis: −L·ŝ = 1), of exponent `exponent`; diffuse
/// only, so the reference is 1.
fn spot_scene(exponent: f64) -> Scene {
    Scene {
        eye: [0.0, 0.0, 2.0],
        ambient: Rgb::ZERO,
        ambient_model: Default::default(),
        specular_model: SpecularModel::Phong,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb::ONE,
            ks: Rgb::ZERO,
            ..Material::default()
        },
        lights: vec![Light::Point {
            position: [0.0, 0.0, 1.0],
            emitter: Emitter::default(),
            falloff: Falloff {
                attenuation: Attenuation::None,
                spot: Some(Spot::OpenGl {
                    direction: [0.0, 0.0, -1.0],
                    cutoff_deg: 45.0,
                    exponent,
                }),
                range: None,
            },
        }],
    }
}

/// The eye and a directional light both straight above the pixel, so that Phong's
/// R_E·L and Blinn's N·H are exactly 1; specular only (ks = 1), shininess `f`.
fn mirror_scene(model: SpecularModel, f: f64) -> Scene {
    Scene {
        eye: [0.0, 0.0, 2.0],
        ambient: Rgb::ZERO,
        ambient_model: Default::default(),
        specular_model: model,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb::ONE,
            ks: Rgb::ONE,
            shininess: f,
            ..Material::default()
        },
        lights: vec![Light::Directional {
            direction: [0.0, 0.0, -1.0],
            emitter: Emitter::default(),
        }],
    }
}

const MODELS: [SpecularModel; 3] = [
    SpecularModel::Phong,
    SpecularModel::PhongLight,
    SpecularModel::Blinn,
];

#[test]
fn exponents_that_do_not_fit_f32_are_refused_with_their_key() {
    for e in [1e39, 1e300, f64::from(f32::MAX) * 1.000_001] {
        let err = spot_scene(e).validate().unwrap_err().to_string();
        assert!(err.contains("lights[0].spot.exponent"), "{e:e}: {err}");
        assert!(err.contains("f32"), "{e:e}: {err}");
        for model in MODELS {
            let err = mirror_scene(model, e).validate().unwrap_err().to_string();
            assert!(err.contains("material.shininess"), "{e:e}: {err}");
        }
    }
    spot_scene(f64::from(f32::MAX)).validate().unwrap();
    mirror_scene(SpecularModel::Blinn, f64::from(f32::MAX))
        .validate()
        .unwrap();
}

#[test]
fn a_refused_exponent_is_one_line_naming_the_key_on_the_command_line() {
    let dir = tempdir("numerics-exponent");
    let (gbuffer, scene) = (dir.join("g.exr"), dir.join("s.json"));
    io::exr::write_gbuffer(&gbuffer, &origin_pixel(), "", false).unwrap();
    std::fs::write(
        &scene,
        serde_json::to_string(&spot_scene(1.0))
            .unwrap()
            .replace("\"exponent\":1.0", "\"exponent\":1e39"),
    )
    .unwrap();
    let text = std::fs::read_to_string(&scene).unwrap();
    assert!(text.contains("1e39"), "{text}");
    for command in ["shade", "conform"] {
        let mut c = illum();
        c.arg(command)
            .arg("--gbuffer")
            .arg(&gbuffer)
            .arg("--scene")
            .arg(&scene);
        if command == "shade" {
            c.args(["--backend", "cpu", "--out"]).arg(dir.join("o.exr"));
        }
        let o = c.output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{command}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{command}: {err}");
        assert!(err.contains("lights[0].spot.exponent"), "{command}: {err}");
    }
}

/// Every f32 backend, planned and `--full`, on `scene` and `g`: the images.
fn every_image(gpu: &common::CheckedGpu, scene: &Scene, g: &GBuffer) -> Vec<(String, Image)> {
    let mut out = Vec::new();
    for backend in common::backends(gpu) {
        for full in [false, true] {
            let plan = Plan::for_gbuffer(scene, g, PlanOptions::new().full(full)).unwrap();
            let image = backend.shade(scene, g, &plan).unwrap().image;
            out.push((format!("{:?}, full {full}", backend.kind()), image));
        }
    }
    out
}

#[test]
fn a_cosine_of_exactly_one_to_any_f32_exponent_is_one_on_every_backend() {
    let gpu = common::gpu();
    let g = origin_pixel();
    let huge = [
        f64::from(f32::MAX),
        3.4e38,
        1e30,
        16_777_217.0,
        512.0,
        511.0,
    ];
    for e in huge {
        let scene = spot_scene(e);
        scene.validate().unwrap();
        assert_eq!(reference::shade(&scene, &g).value[0], [1.0; 3]);
        for (what, image) in every_image(&gpu, &scene, &g) {
            assert_eq!(image.pixels[0], [1.0; 3], "spot exponent {e:e}, {what}");
        }
        for model in MODELS {
            let scene = mirror_scene(model, e);
            // kd·(N·L) + ks·1^f.
            assert_eq!(reference::shade(&scene, &g).value[0], [2.0; 3]);
            for (what, image) in every_image(&gpu, &scene, &g) {
                assert_eq!(
                    image.pixels[0], [2.0; 3],
                    "{model:?}, shininess {e:e}, {what}"
                );
            }
        }
    }
    // The same exponents from the G-buffer's per-pixel shininess layer.
    for e in huge {
        let g = origin_pixel()
            .with_materials(MaterialLayers {
                shininess: Some(vec![e as f32]),
                ..Default::default()
            })
            .unwrap();
        for model in MODELS {
            let scene = mirror_scene(model, 3.0);
            for (what, image) in every_image(&gpu, &scene, &g) {
                assert_eq!(image.pixels[0], [2.0; 3], "{model:?}, layer {e:e}, {what}");
            }
        }
    }
}

/// A directional light straight down of intensity `intensity` on the one pixel,
/// diffuse only, kd = `kd`.
fn tiny_kd_scene(kd: f64, intensity: f64) -> Scene {
    Scene {
        eye: [0.0, 0.0, 2.0],
        ambient: Rgb::ZERO,
        ambient_model: Default::default(),
        specular_model: SpecularModel::Phong,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb::grey(kd),
            ks: Rgb::ZERO,
            ..Material::default()
        },
        lights: vec![Light::Directional {
            direction: [0.0, 0.0, -1.0],
            emitter: Emitter {
                intensity,
                ..Emitter::default()
            },
        }],
    }
}

/// Every backend within the bound, and the bound defined, on `scene`.
fn assert_conforms(gpu: &common::CheckedGpu, scene: &Scene, g: &GBuffer, what: &str) {
    let r = reference::shade(scene, g);
    for (backend, image) in every_image(gpu, scene, g) {
        let c = compare::compare(&image, &r);
        assert_eq!(c.channels_without_bound, 0, "{what}, {backend}: {c:?}");
        common::assert_within(&c, &format!("{what}, {backend}"));
    }
}

#[test]
fn coefficients_that_round_to_subnormal_f32_are_within_the_bound() {
    let gpu = common::gpu();
    let g = origin_pixel();
    for (kd, intensity) in [(1e-45, 1.0), (1e-45, 3e38), (2.2e-45, 1e30), (1e-40, 1e30)] {
        let scene = tiny_kd_scene(kd, intensity);
        scene.validate().unwrap();
        assert_conforms(
            &gpu,
            &scene,
            &g,
            &format!("kd {kd:e}, intensity {intensity:e}"),
        );
    }
}

#[test]
fn a_huge_spot_exponent_near_the_axis_keeps_a_defined_bound() {
    let gpu = common::gpu();
    // On the axis, and a pixel just off it (the exact power 0, a computed cosine of 1
    // may give 1: the bound must allow it, and stay a number).
    let g = GBuffer::new(
        2,
        1,
        vec![[0.0, 0.0, 1.0]; 2],
        Some(vec![[0.0; 3], [1e-4, 0.0, 0.0]]),
        Some(vec![[1.0; 3]; 2]),
    )
    .unwrap();
    for e in [3.4e38, f64::from(f32::MAX), 1e20] {
        let mut scene = spot_scene(e);
        // Colour channels of their own, one of them zero.
        if let Light::Point { emitter, .. } = &mut scene.lights[0] {
            emitter.color = Rgb([1.0, 0.5, 0.0]);
            emitter.ambient = Rgb([0.0, 0.25, 0.0]);
        }
        let r = reference::shade(&scene, &g);
        for b in r.bound.iter().flatten() {
            assert!(!b.is_nan(), "exponent {e:e}: bounds {:?}", r.bound);
        }
        assert_conforms(&gpu, &scene, &g, &format!("spot exponent {e:e}"));
    }
}

#[test]
fn conform_passes_valid_scenes_at_the_edges_of_f32() {
    let dir = tempdir("numerics-conform");
    let gbuffer = dir.join("g.exr");
    io::exr::write_gbuffer(&gbuffer, &origin_pixel(), "", false).unwrap();
    for (name, scene) in [
        ("kd", tiny_kd_scene(1e-45, 3e38)),
        ("spot", spot_scene(3.4e38)),
    ] {
        let path = dir.join(format!("{name}.json"));
        std::fs::write(&path, serde_json::to_string(&scene).unwrap()).unwrap();
        for full in [false, true] {
            let mut c = illum();
            c.arg("conform")
                .arg("--gbuffer")
                .arg(&gbuffer)
                .arg("--scene")
                .arg(&path);
            if full {
                c.arg("--full");
            }
            let o = c.output().unwrap();
            let out = String::from_utf8_lossy(&o.stdout);
            assert_eq!(
                o.status.code(),
                Some(0),
                "{name}, full {full}: {out}{}",
                stderr(&o)
            );
            assert!(out.contains("PASS"), "{name}: {out}");
        }
    }
}

#[test]
fn a_bound_that_gives_up_is_counted_never_failed() {
    let image = Image {
        width: 3,
        height: 1,
        pixels: vec![[0.5; 3], [f32::NAN; 3], [0.25; 3]],
    };
    let r = reference::Reference {
        width: 3,
        height: 1,
        value: vec![[0.5; 3], [0.5; 3], [0.5; 3]],
        bound: vec![[f64::NAN; 3], [f64::INFINITY; 3], [1.0; 3]],
    };
    let c = compare::compare(&image, &r);
    assert_eq!(c.channels_without_bound, 6, "{c:?}");
    assert_eq!(c.channels_over_bound, 0, "{c:?}");
    // A NaN where the reference is a number is wrong whatever the bound says.
    assert_eq!(c.class_mismatches, 3, "{c:?}");
    assert!(!c.within_tolerance());
    let without_nan = Image {
        pixels: vec![[0.5; 3], [0.75; 3], [0.25; 3]],
        ..image
    };
    let c = compare::compare(&without_nan, &r);
    assert!(c.within_tolerance(), "{c:?}");
    assert_eq!(c.channels_without_bound, 6);
}

/// A 16×16 patch of unit-sized, bumpy geometry near (3, −2, 1) under four point lights
/// a unit or two away, diffuse only, with the eye at `eye`.
fn diffuse_patch(eye: [f64; 3]) -> (Scene, GBuffer) {
    let (w, h) = (16u32, 16u32);
    let mut normals = Vec::new();
    let mut positions = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (x as f32 / w as f32, y as f32 / h as f32);
            let (nx, ny) = ((u * 7.0).sin() * 0.4, (v * 5.0).cos() * 0.4);
            normals.push([nx, ny, 1.0]);
            positions.push([3.0 + u, -2.0 + v, 1.0 + 0.1 * (u * v)]);
        }
    }
    let g = GBuffer::new(
        w,
        h,
        normals,
        Some(positions),
        Some(vec![[0.8, 0.6, 0.4]; (w * h) as usize]),
    )
    .unwrap();
    let lights = [
        [3.2, -1.7, 2.0],
        [4.1, -2.3, 1.6],
        [2.5, -0.9, 3.0],
        [3.6, -1.2, 1.3],
    ]
    .into_iter()
    .map(|position| Light::Point {
        position,
        emitter: Emitter::default(),
        falloff: Falloff::default(),
    })
    .collect();
    let scene = Scene {
        eye,
        ambient: Rgb::ZERO,
        ambient_model: Default::default(),
        specular_model: SpecularModel::Phong,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb::ONE,
            ks: Rgb::ZERO,
            ..Material::default()
        },
        lights,
    };
    (scene, g)
}

/// The largest relative difference between two images, pixel by pixel and channel by
/// channel, against max(|a|, 1e-3 × a's peak).
fn largest_relative_difference(a: &Image, b: &Image) -> f64 {
    let peak = a
        .pixels
        .iter()
        .flatten()
        .fold(0.0f32, |m, v| m.max(v.abs()));
    let floor = f64::from(peak) * 1e-3;
    a.pixels
        .iter()
        .flatten()
        .zip(b.pixels.iter().flatten())
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).abs() / f64::from(x.abs()).max(floor))
        .fold(0.0, f64::max)
}

#[test]
fn the_diffuse_term_does_not_depend_on_how_far_the_eye_is() {
    let gpu = common::gpu();
    let (near, g) = diffuse_patch([3.5, -1.5, 6.0]);
    let images = every_image(&gpu, &near, &g);
    for far in [1e5, 1e8, 1e30] {
        let (scene, g) = diffuse_patch([far, far, far]);
        scene.validate().unwrap();
        let r = reference::shade(&scene, &g);
        for ((what, base), (_, image)) in images.iter().zip(every_image(&gpu, &scene, &g)) {
            let what = format!("eye at {far:e}, {what}");
            let d = largest_relative_difference(base, &image);
            assert!(d <= 1e-4, "{what}: the image moved by {d:.3e} relative");
            let c = compare::compare(&image, &r);
            assert_eq!(c.channels_without_bound, 0, "{what}");
            common::assert_within(&c, &what);
        }
    }
}
