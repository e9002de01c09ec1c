//! The bound against a hostile but conforming evaluator (`illum::suite::adversarial`):
//! every operation's error as large as the rules allow, in the direction that hurts.
//! Soundness: that evaluator stays inside the bound. Tightness: on inputs where one
//! term dominates, it gets close to that term, so that a term tightened below what a
//! legal device may do fails here. And the overflow proof held against a scene whose
//! plain final combination overflows while its true result is finite.

mod common;

use common::{backends, gpu};
use illum::compare;
use illum::cpu::reference;
use illum::scene::{Attenuation, Emitter, Falloff, Light, Material, Rgb, Scene, SpecularModel};
use illum::tolerance;
use illum::{GBuffer, Plan, PlanOptions};

/// 64 identical point lights one unit above a pixel whose normal, E and every L are
/// +z, under OpenGL attenuation 1/(1 + 10⁻³·d): every light's specular power is 1
/// and its falloff 1/1.001. ks·S is 1.02·f32::MAX, the emission −0.04·f32::MAX, so the
/// radiance (0.98·f32::MAX) is finite while the product ks·S is not: only the
/// overflow-safe combination gets it right. The overflow proof must see that: ks times
/// the prescale is within f32::MAX / 16 (each light's weight is 1/64 of the sum), so
/// only its bound on the light sum (2·Σ falloff bounds, the falloff at the distance
/// floor 10⁻⁶) says the product can overflow.
fn partial_overflow_scene() -> (Scene, GBuffer) {
    let n = 64;
    let falloff = Falloff {
        attenuation: Attenuation::OpenGl {
            constant: 1.0,
            linear: 1e-3,
            quadratic: 0.0,
        },
        spot: None,
        range: None,
    };
    let w = 1.0 / 1.001;
    let max = f64::from(f32::MAX);
    let ks = 1e30;
    let is = 1.02 * max / (n as f64 * w * ks);
    let light = Light::Point {
        position: [0.0, 0.0, 1.0],
        emitter: Emitter {
            diffuse: Some(Rgb::ZERO),
            specular: Some(Rgb::grey(is)),
            ..Default::default()
        },
        falloff,
    };
    let scene = Scene {
        eye: [0.0, 0.0, 2.0],
        ambient: Rgb::ZERO,
        ambient_model: Default::default(),
        specular_model: SpecularModel::Phong,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb::ZERO,
            ks: Rgb::grey(ks),
            ka: Rgb::ZERO,
            emission: Rgb::grey(-0.04 * max),
            shininess: 8.0,
        },
        lights: vec![light; n],
    };
    let g = GBuffer::new(
        2,
        2,
        vec![[0.0, 0.0, 1.0]; 4],
        Some(vec![[0.0; 3]; 4]),
        Some(vec![[1.0; 3]; 4]),
    )
    .expect("a 2×2 G-buffer with every channel sized");
    (scene, g)
}

#[test]
fn a_product_that_overflows_in_a_finite_radiance_is_combined_safely() {
    let (scene, g) = partial_overflow_scene();
    scene.validate().expect("the scene is valid");
    let r = reference::shade(&scene, &g);
    for (v, b) in r.value.iter().zip(&r.bound) {
        for (c, e) in v.iter().zip(b) {
            assert!(
                c.abs() + e < tolerance::F32_OVERFLOW,
                "the radiance {c:e} ± {e:e} is meant to be finite"
            );
            assert!(*c > 0.9 * f64::from(f32::MAX), "radiance {c:e}");
        }
    }
    let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new()).expect("a valid scene");
    let gpu = gpu();
    for backend in backends(&gpu) {
        let what = backend.device_name();
        let image = backend.shade(&scene, &g, &plan).expect("shades").image;
        for p in &image.pixels {
            assert!(p.iter().all(|c| c.is_finite()), "{what}: {p:?}");
        }
        let c = compare::compare(&image, &r);
        common::assert_within(&c, &what);
    }
    assert!(
        plan.variant().safe_combine,
        "the overflow proof let the plain combination through, where ks·S overflows"
    );
}
