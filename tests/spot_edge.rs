//! A spot cone's edge is a step: where the exact cone cosine is just inside or just
//! outside the cutoff, an f32 evaluator may land on either side, and the bound must
//! allow the light's whole contribution there, on both sides. The pixels here sit on
//! the edge of a cone whose cutoff cosine rounds down to f32 (so the device sees a
//! slightly wider cone than the reference), densely enough that some pixel the
//! reference leaves dark is lit: a bound that spreads the weight over only one side
//! of the cosine's error interval fails on it.

mod common;

use common::{backends, gpu};
use illum::compare;
use illum::cpu::reference;
use illum::scene::{
    Attenuation, Emitter, Falloff, Light, Material, Rgb, Scene, SpecularModel, Spot,
};
use illum::suite::stiff::plain_scene;
use illum::{GBuffer, Plan, PlanOptions};

/// cos(56.8°) = 0.547563223…, which rounds down to f32 by 2.8e-8, half an ULP.
const CUTOFF_DEG: f64 = 56.8;

fn spot_edge() -> (Scene, GBuffer) {
    let lights = vec![Light::Point {
        position: [0.0, 0.0, 0.0],
        emitter: Emitter::default(),
        falloff: Falloff {
            attenuation: Attenuation::None,
            spot: Some(Spot::OpenGl {
                direction: [0.0, 0.0, -1.0],
                cutoff_deg: CUTOFF_DEG,
                exponent: 2.0,
            }),
            range: None,
        },
    }];
    let scene = Scene {
        material: Material {
            kd: Rgb::ONE,
            ks: Rgb::ZERO,
            ..Default::default()
        },
        ..plain_scene(lights, 1.0, SpecularModel::Phong)
    };
    // A plane one unit below the light, facing it: a pixel at (x, y, −1) has cone
    // cosine 1/√(1 + x² + y²). x runs over consecutive f32 values around the cutoff's
    // tan; small y values shift the cosine by fractions of an f32 step in between.
    let (w, h) = (64u32, 16u32);
    let edge = CUTOFF_DEG.to_radians().tan() as f32;
    let positions: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            let x = f32::from_bits((edge.to_bits() as i64 + (i % w) as i64 - w as i64 / 2) as u32);
            [x, (i / w) as f32 * 1e-4, -1.0]
        })
        .collect();
    let n = (w * h) as usize;
    let g = GBuffer::new(
        w,
        h,
        vec![[0.0, 0.0, 1.0]; n],
        Some(positions),
        Some(vec![[1.0; 3]; n]),
    )
    .unwrap();
    (scene, g)
}

#[test]
fn pixels_on_a_spot_edge_are_within_the_bound_on_either_side() {
    let gpu = gpu();
    let (scene, g) = spot_edge();
    let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new()).unwrap();
    let r = reference::shade(&scene, &g);
    let dark = r.value.iter().filter(|v| v[0] == 0.0).count();
    assert!(
        dark > 0 && dark < r.value.len(),
        "the pixels must straddle the edge: {dark} dark"
    );
    for backend in backends(&gpu) {
        let image = backend.shade(&scene, &g, &plan).unwrap().image;
        let c = compare::compare(&image, &r);
        common::assert_within(&c, &backend.device_name());
        // Some pixel the reference leaves dark is lit: the edge term is reached.
        let crossed = image
            .pixels
            .iter()
            .zip(&r.value)
            .filter(|(p, v)| v[0] == 0.0 && p[0] > 0.0)
            .count();
        eprintln!(
            "{}: {crossed} of {dark} dark pixels lit, worst error/bound {:.3}",
            backend.device_name(),
            c.max_bound_ratio
        );
        assert!(
            crossed > 0,
            "{}: no pixel crossed the edge",
            backend.device_name()
        );
    }
}
