//! Per-pixel material layers: each layer alone, all five at once under both ambient
//! models, and layers that vary from pixel to pixel.

use super::random::{self, Rng, SceneChoice};
use super::Built;
use super::{Case, Covers, Input, Op, Term};
use crate::gbuffer::MaterialLayers;
use crate::scene::AmbientModel;
use crate::GBuffer;

const FAMILY: &str = "materials";

fn layered(g: &GBuffer, layers: MaterialLayers) -> GBuffer {
    g.clone().with_materials(layers).built()
}

/// Random layers: `which` holds [`crate::gbuffer::layer_bits`].
pub fn random_layers(rng: &mut Rng, n: usize, which: u8) -> MaterialLayers {
    use crate::gbuffer::layer_bits::*;
    let mut rgb = |lo: f64, hi: f64| -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| [0; 3].map(|_: i32| rng.range(lo, hi) as f32))
            .collect()
    };
    let kd = (which & KD != 0).then(|| rgb(0.1, 0.9));
    let ks = (which & KS != 0).then(|| rgb(0.0, 0.6));
    let ka = (which & KA != 0).then(|| rgb(0.0, 0.5));
    let emission = (which & EMISSION != 0).then(|| rgb(0.0, 0.1));
    let shininess = (which & SHININESS != 0).then(|| {
        (0..n)
            .map(|i| [0.0f32, 1.0, 8.0, 40.0, 300.0][i % 5])
            .collect()
    });
    MaterialLayers {
        kd,
        ks,
        ka,
        emission,
        shininess,
    }
}

pub(super) fn cases() -> Vec<Case> {
    use crate::gbuffer::layer_bits::*;
    let mut out = Vec::new();
    let single = [
        ("kd", KD),
        ("ks", KS),
        ("ka", KA),
        ("emission", EMISSION),
        ("shininess", SHININESS),
    ];
    for (k, (name, bits)) in single.into_iter().enumerate() {
        out.push(Case::new(
            FAMILY,
            format!("layer-{name}"),
            Term::Specular,
            move || {
                let mut rng = Rng::new(60 + k as u64);
                // The ka layer is read under the OpenGL ambient model only.
                let scene = random::scene(
                    &mut rng,
                    SceneChoice {
                        ambient: Some(AmbientModel::Opengl),
                        ..Default::default()
                    },
                );
                let g = random::gbuffer(&mut rng, 19, 13);
                let layers = random_layers(&mut rng, g.pixel_count(), bits);
                Input::new(scene, layered(&g, layers))
            },
        ));
    }
    for ambient in [AmbientModel::Diffuse, AmbientModel::Opengl] {
        let what = match ambient {
            AmbientModel::Diffuse => "all-layers/ambient-diffuse",
            AmbientModel::Opengl => "all-layers/ambient-opengl",
        };
        out.push(Case::new(FAMILY, what, Term::Specular, move || {
            let mut rng = Rng::new(66);
            let scene = random::scene(
                &mut rng,
                SceneChoice {
                    ambient: Some(ambient),
                    lights: Some(4),
                    ..Default::default()
                },
            );
            let g = random::gbuffer(&mut rng, 23, 17);
            let layers = random_layers(&mut rng, g.pixel_count(), 31);
            Input::new(scene, layered(&g, layers))
        }));
    }
    for c in out.iter_mut() {
        c.covers = Covers::Layers;
        for op in Op::POWER {
            c.relies_on.push(op);
        }
    }
    out
}
