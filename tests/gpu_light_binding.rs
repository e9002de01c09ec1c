//! More lights than half of lavapipe's largest storage binding (2^27 bytes) holds: the
//! host path binds the lights it shades, not the room its light buffer keeps for more
//! (twice as many), which once made such a run fail at 524,289 lights.

mod common;

use common::random::{self, Rng, SceneChoice};
use common::{assert_same_bits, gpu};
use illum::scene::{Attenuation, Emitter, Falloff, Light, Rgb};
use illum::{Backend, GBuffer, Plan, PlanOptions};

fn ranged(position: [f64; 3], range: f64, intensity: f64, color: Rgb) -> Light {
    Light::Point {
        position,
        emitter: Emitter {
            color,
            intensity,
            ..Default::default()
        },
        falloff: Falloff {
            attenuation: Attenuation::Gltf { range: Some(range) },
            spot: None,
            range: Some(range),
        },
    }
}

#[test]
fn lights_beyond_half_the_storage_binding_shade_as_the_ones_that_reach() {
    // A floor at z = 0 with one pixel at z = 1: the G-buffer's box spans z in [0, 1].
    // 600,000 idle lights at z = 0.5 of range 0.3 reach the box, so the plan keeps
    // them, but no pixel (each is 0.5 away), so they add exact zeros; 200 small lights
    // over the floor light it. The image is the one of the 200 lights alone, bit for
    // bit: culled lists skip only exact zeros, and both scenes sum in one pass.
    let gpu = gpu();
    let mut rng = Rng::new(5);
    let (w, h) = (48u32, 32u32);
    let n = (w * h) as usize;
    let positions: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let (x, y) = ((i % w as usize) as f32, (i / w as usize) as f32);
            let z = if i == n / 2 { 1.0 } else { 0.0 };
            [x / w as f32 * 5.0 - 2.5, y / h as f32 * 5.0 - 2.5, z]
        })
        .collect();
    let g = GBuffer::new(
        w,
        h,
        vec![[0.0, 0.0, 1.0]; n],
        Some(positions),
        Some(vec![[0.7, 0.6, 0.5]; n]),
    )
    .unwrap();
    let mut lit = random::scene(&mut rng, SceneChoice::default());
    lit.lights = (0..200)
        .map(|_| {
            ranged(
                [
                    rng.range(-2.5, 2.5),
                    rng.range(-2.5, 2.5),
                    rng.range(0.05, 0.4),
                ],
                0.6,
                rng.range(0.5, 1.0),
                rng.rgb(0.5, 1.0),
            )
        })
        .collect();
    let mut crowded = lit.clone();
    crowded.lights.extend((0..600_000).map(|_| {
        ranged(
            [rng.range(-2.5, 2.5), rng.range(-2.5, 2.5), 0.5],
            0.3,
            0.25,
            Rgb::ONE,
        )
    }));
    let plan = Plan::for_gbuffer(&crowded, &g, PlanOptions::new()).unwrap();
    assert_eq!(plan.lights().len(), 600_200, "{:?}", plan.left_out());
    assert!(plan.variant().culled, "{}", plan.variant());
    let few = Plan::for_gbuffer(&lit, &g, PlanOptions::new()).unwrap();
    let crowded_image = gpu.shade(&crowded, &g, &plan).unwrap().image;
    let lit_image = gpu.shade(&lit, &g, &few).unwrap().image;
    assert!(crowded_image.pixels.iter().flatten().any(|&c| c > 0.0));
    assert_same_bits(
        &crowded_image.pixels,
        &lit_image.pixels,
        "with the idle lights and without",
    );
    assert!(gpu.take_validation_messages().is_empty());
}
