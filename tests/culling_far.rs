//! Tiled culling decides from each tile's bounding sphere, so it must cull as well
//! far from the origin as near it: the sphere is the tile's, not one that grows with
//! the tile's distance from the origin.

use illum::scene::{Emitter, Falloff, Light, Scene, SpecularModel};
use illum::suite::stiff::plain_scene;
use illum::{Backend, FastCpu, GBuffer, Plan, PlanOptions};

/// Half the image faces +x, half −x, in a unit square centred on `at`; one
/// directional light from each side and a point light 5 units along +x.
fn facing_halves(at: [f32; 3]) -> (Scene, GBuffer) {
    let (w, h) = (64u32, 32u32);
    let normals = (0..w * h)
        .map(|i| {
            if i % w < w / 2 {
                [1.0, 0.0, 0.1]
            } else {
                [-1.0, 0.0, 0.1]
            }
        })
        .collect();
    let positions = (0..w * h)
        .map(|i| {
            [
                at[0] + (i % w) as f32 / w as f32 - 0.5,
                at[1] + (i / w) as f32 / h as f32 - 0.5,
                at[2],
            ]
        })
        .collect();
    let g = GBuffer::new(
        w,
        h,
        normals,
        Some(positions),
        Some(vec![[0.8; 3]; (w * h) as usize]),
    )
    .unwrap();
    let lights = vec![
        Light::Directional {
            direction: [-1.0, 0.0, 0.0],
            emitter: Emitter::default(),
        },
        Light::Directional {
            direction: [1.0, 0.0, 0.0],
            emitter: Emitter::default(),
        },
        Light::Point {
            position: [at[0] as f64 + 5.0, at[1] as f64, at[2] as f64],
            emitter: Emitter::default(),
            falloff: Falloff::default(),
        },
    ];
    let scene = Scene {
        eye: [at[0] as f64, at[1] as f64, at[2] as f64 + 5.0],
        ..plain_scene(lights, 8.0, SpecularModel::Phong)
    };
    (scene, g)
}

#[test]
fn lights_behind_a_tile_are_culled_as_well_far_from_the_origin() {
    for at in [
        [0.0, 0.0, 0.0],
        [-300.0, 0.0, 0.0],
        [300.0, -200.0, 100.0],
        [0.0, 0.0, 4096.0],
    ] {
        let (scene, g) = facing_halves(at);
        let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new()).unwrap();
        assert!(plan.variant().culled, "{at:?}: {:?}", plan.left_out());
        let tiles = plan.tiles().unwrap();
        // Every tile lies on one side. The +x half keeps the point light and the
        // directional light from +x; the −x half only the one from −x.
        let kept: u32 = tiles.ranges.iter().map(|r| r[1]).sum();
        assert_eq!(
            2 * kept,
            3 * tiles.ranges.len() as u32,
            "{at:?}: {:?}",
            tiles.ranges
        );
        let full = Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(true)).unwrap();
        let culled = FastCpu.shade(&scene, &g, &plan).unwrap().image;
        let all = FastCpu.shade(&scene, &g, &full).unwrap().image;
        assert!(
            culled.pixels == all.pixels,
            "{at:?}: culling changed the image"
        );
    }
}
