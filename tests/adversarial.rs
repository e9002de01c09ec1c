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

/// The product that overflows: ks·S (specular) or kd·c_obj·S (diffuse).
#[derive(Clone, Copy, Debug)]
enum Product {
    Specular,
    Diffuse,
}

/// 64 identical point lights one unit above a pixel whose normal, E and every L are
/// +z, under OpenGL attenuation 1/(1 + 10⁻³·d): every light's N·L and specular power
/// are 1 and its falloff 1/1.001. The product (ks·S, or kd·c_obj·S with albedo 1) is
/// 1.02·f32::MAX (specular) or 1.005·f32::MAX (diffuse), and a negative emission of
/// 0.04·f32::MAX or 0.01·f32::MAX takes it back, so the radiance is finite while the
/// plain product is +Inf: only the overflow-safe combination gets it right. The
/// overflow proof has to see that from its bound on the light sum alone (2·Σ of the
/// falloff bounds, each taken at the distance floor of 10⁻⁶) times the coefficient:
/// the coefficient times the prescale, the emission, their sum with the other term's
/// bound and every other factor stay within its limit of f32::MAX / 16, since the 64
/// lights share the sum.
fn overflowing_product_scene(product: Product) -> (Scene, GBuffer) {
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
    let k = 1e30;
    let (over, back) = match product {
        Product::Specular => (1.02, 0.04),
        Product::Diffuse => (1.005, 0.01),
    };
    let is = over * max / (n as f64 * w * k);
    let (diffuse, specular, kd, ks) = match product {
        Product::Specular => (Rgb::ZERO, Rgb::grey(is), Rgb::ZERO, Rgb::grey(k)),
        Product::Diffuse => (Rgb::grey(is), Rgb::ZERO, Rgb::grey(k), Rgb::ZERO),
    };
    let light = Light::Point {
        position: [0.0, 0.0, 1.0],
        emitter: Emitter {
            diffuse: Some(diffuse),
            specular: Some(specular),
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
            kd,
            ks,
            ka: Rgb::ZERO,
            emission: Rgb::grey(-back * max),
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
    for product in [Product::Specular, Product::Diffuse] {
        a_product_overflows_in_a_finite_radiance(product);
    }
}

fn a_product_overflows_in_a_finite_radiance(product: Product) {
    let (scene, g) = overflowing_product_scene(product);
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
        let what = format!("{product:?}, {}", backend.device_name());
        let image = backend.shade(&scene, &g, &plan).expect("shades").image;
        for p in &image.pixels {
            assert!(p.iter().all(|c| c.is_finite()), "{what}: {p:?}");
        }
        let c = compare::compare(&image, &r);
        common::assert_within(&c, &what);
    }
    assert!(
        plan.variant().safe_combine,
        "{product:?}: the overflow proof let the plain combination through, where the product overflows"
    );
}

use illum::suite::adversarial;

/// A 1×1 G-buffer: normal, position and albedo one.
fn one_pixel(normal: [f32; 3], position: [f32; 3]) -> GBuffer {
    GBuffer::new(
        1,
        1,
        vec![normal],
        Some(vec![position]),
        Some(vec![[1.0; 3]]),
    )
    .expect("a 1×1 G-buffer")
}

/// One pixel at the origin with normal `n` and albedo one, the eye at `eye`·`n` and
/// one light along `n` (directional, or a point light at `n`): N, E and L all
/// parallel, where the unit vectors' errors along themselves go straight into every
/// cosine.
fn parallel(n: [f64; 3], eye: f64, point: bool, model: SpecularModel) -> (Scene, GBuffer) {
    let light = if point {
        Light::Point {
            position: n,
            emitter: Emitter::default(),
            falloff: Falloff::default(),
        }
    } else {
        Light::Directional {
            direction: n.map(|c| -c),
            emitter: Emitter::default(),
        }
    };
    let scene = Scene {
        eye: n.map(|c| eye * c),
        ambient: Rgb::ZERO,
        ambient_model: Default::default(),
        specular_model: model,
        diffuse_light_color: false,
        material: Material::default(),
        lights: vec![light],
    };
    (scene, one_pixel(n.map(|c| c as f32), [0.0; 3]))
}

/// A case built so that one term of the bound dominates, and the lowest worst
/// error/bound ratio the adversary must reach there.
struct TightCase {
    name: String,
    scene: Scene,
    g: GBuffer,
    floor: f64,
}

/// The terms' cases. A radiance of 0.75 (its f32 spacing u, not 2u as above 1) and
/// unit vectors with one component near 1 (products near a power of two, where a
/// rounding may go either way) leave the evaluator the most room.
fn tight_cases() -> Vec<TightCase> {
    let mut cases = Vec::new();
    for point in [false, true] {
        let kind = if point { "point" } else { "directional" };
        // Diffuse: N·L's error ε_N + ε_L + 4u and the products' roundings; along N ∥ L
        // the two normalize allowances add up whole, the roundings only where they
        // may go either way. Each floor sits a little under what the adversary
        // reaches (the figures are in docs/mutants.md).
        let (mut scene, g) = parallel([0.99, 0.12, 0.05], 2.0, point, SpecularModel::Phong);
        scene.material.kd = Rgb::grey(0.75);
        cases.push(TightCase {
            name: format!("diffuse/{kind}"),
            scene,
            g,
            floor: if point { 0.55 } else { 0.65 },
        });
        // Specular: the reflection vector's error (4ε_N of it along N) times the
        // power's slope f at a cosine of 1, and pow's own allowance.
        for (model, name, floor) in [
            (
                SpecularModel::Phong,
                "phong",
                if point { 0.76 } else { 0.8 },
            ),
            (
                SpecularModel::PhongLight,
                "phong-light",
                if point { 0.76 } else { 0.8 },
            ),
            (SpecularModel::Blinn, "blinn", 0.42),
        ] {
            let n = if model == SpecularModel::Blinn {
                [1.0, 0.0, 0.0]
            } else {
                [1.0, 0.1, 0.1]
            };
            let (mut scene, g) = parallel(n, 2.0, point, model);
            scene.material.kd = Rgb::ZERO;
            scene.material.ks = Rgb::grey(0.75);
            scene.material.shininess = 16.0;
            cases.push(TightCase {
                name: format!("{name}/{kind}"),
                scene,
                g,
                floor,
            });
        }
    }
    // Blinn's half vector with a point light whose L is known less well than E (the
    // eye 4 units out, the light 1: L_v's allowance 15u), so that the half vector's
    // allowance 2(ε_E + ε_L)/|E + L| is mostly ε_L's.
    let (mut scene, g) = parallel([1.0, 0.0, 0.0], 4.0, true, SpecularModel::Blinn);
    scene.material.kd = Rgb::ZERO;
    scene.material.ks = Rgb::grey(0.75);
    scene.material.shininess = 200.0;
    cases.push(TightCase {
        name: "blinn/point-far-eye".into(),
        scene,
        g,
        floor: 0.37,
    });
    // PhongLight's reflection of an L known only roughly (ε_L 0.05 and 0.2), where the
    // reflection allowance's cross terms in ε_L count: the pixel 4096 units from the eye
    // and the light d beside it across the line of sight, so that L_v = l − p keeps
    // only the few bits its upload roundings leave (ε_L ≈ 2u(|l| + |p|)/d). The eye sits
    // where l and p round half an ULP apart in opposite directions along x, across L_v,
    // which turns L by about 2^-11/d rather than lengthening it; N 15° off the line of
    // sight towards the light gives a cosine of 0.5 whose slope in that turn is cos 30°.
    for (d, floor) in [(0.02, 0.42), (0.005, 0.42)] {
        let ulp = 2.0f64.powi(-11);
        let p = [4096.0f32, 0.0, 0.0];
        let a = 15.0f64.to_radians();
        let scene = Scene {
            eye: [-0.49 * ulp, 0.0, 0.0],
            ambient: Rgb::ZERO,
            ambient_model: Default::default(),
            specular_model: SpecularModel::PhongLight,
            diffuse_light_color: false,
            material: Material {
                kd: Rgb::ZERO,
                ks: Rgb::grey(0.75),
                shininess: 1.0,
                ..Material::default()
            },
            lights: vec![Light::Point {
                position: [4096.0 + 0.02 * ulp, d, 0.0],
                emitter: Emitter::default(),
                falloff: Falloff::default(),
            }],
        };
        // A second pixel one ULP beyond −4096 spreads the positions' bounds about the
        // eye, which is then their anchor (`pack::anchor`): the coordinates are
        // eye-relative, 4096 + 0.49 and + 0.51 ULPs, rounding apart. (Alone, the pixel
        // would be the anchor, and L_v would be exact.)
        let g = GBuffer::new(
            2,
            1,
            vec![[-a.cos() as f32, a.sin() as f32, 0.0], [1.0, 0.0, 0.0]],
            Some(vec![p, [-4096.0 - ulp as f32, 0.0, 0.0]]),
            Some(vec![[1.0; 3]; 2]),
        )
        .expect("a 2×1 G-buffer");
        cases.push(TightCase {
            name: format!("phong-light/rough-l-{d}"),
            scene,
            g,
            floor,
        });
    }
    // A coefficient that rounds to a subnormal f32: kd just above 2^-150 becomes
    // 2^-149 on upload, almost twice itself, under a light bright enough (2^120) that
    // the radiance is a normal number. The bound's |kd|·M term then is nearly the whole
    // error; the rest (N·L's and the products' u) is a few u of it.
    for point in [false, true] {
        let (mut scene, g) = parallel([0.99, 0.12, 0.05], 2.0, point, SpecularModel::Phong);
        scene.material.kd = Rgb::grey(2f64.powi(-150) * (1.0 + 2f64.powi(-10)));
        scene.lights[0].emitter_mut().intensity = 2f64.powi(120);
        cases.push(TightCase {
            name: format!(
                "subnormal-kd/{}",
                if point { "point" } else { "directional" }
            ),
            scene,
            g,
            floor: 0.95,
        });
    }
    // A light whose δ is ambiguous: L exactly across N (N·L = 0, unlit in f64), so a
    // legal device may turn N and L towards each other and light it. The allowance is
    // then what that light can add at most: for the diffuse term its weight times
    // |N·L| + the cosine's error, for the specular term min(s + ds, 1 + ds)^f, where
    // s = 0.5 (Phong's R_E·L) and 0.866 (Blinn's N·H) lie far below 1 (a bound of the
    // whole weight there would leave the adversary a small fraction of it).
    for (name, model, kd, ks, shininess, floor) in [
        ("diffuse", SpecularModel::Phong, 0.75, 0.0, 0.0, 0.8),
        ("phong", SpecularModel::Phong, 0.0, 0.75, 4.0, 0.95),
        ("blinn", SpecularModel::Blinn, 0.0, 0.75, 16.0, 0.95),
    ] {
        let half = 0.75f64.sqrt();
        let scene = Scene {
            eye: [-1.0, 0.0, 2.0 * half],
            ambient: Rgb::ZERO,
            ambient_model: Default::default(),
            specular_model: model,
            diffuse_light_color: false,
            material: Material {
                kd: Rgb::grey(kd),
                ks: Rgb::grey(ks),
                shininess,
                ..Material::default()
            },
            lights: vec![Light::Directional {
                direction: [-1.0, 0.0, 0.0],
                emitter: Emitter::default(),
            }],
        };
        let g = one_pixel([0.0, 0.0, 1.0], [0.0; 3]);
        cases.push(TightCase {
            name: format!("ambiguous-delta/{name}"),
            scene,
            g,
            floor,
        });
    }
    cases
}

/// The adversary's worst error/bound ratio at a case's pixel, over its channels.
fn worst_ratio(scene: &Scene, g: &GBuffer, i: usize) -> f64 {
    (0..3)
        .map(|c| {
            let w = adversarial::worst(scene, g, i, c, 3).expect("a scene in the evaluator's scope");
            assert!(
                w.ratio <= 1.0,
                "a legal evaluator leaves the bound at pixel {i}, channel {c}: {w:?}\n{scene:#?}\n{g:?}"
            );
            w.ratio
        })
        .fold(0.0, f64::max)
}

#[test]
fn each_term_is_reached_by_a_legal_evaluator_and_never_exceeded() {
    let mut failed = Vec::new();
    for case in tight_cases() {
        let ratio = worst_ratio(&case.scene, &case.g, 0);
        eprintln!("tightness {:<24} worst error/bound {ratio:.3}", case.name);
        if ratio < case.floor {
            failed.push(format!("{}: {ratio:.3} < {}", case.name, case.floor));
        }
    }
    assert!(
        failed.is_empty(),
        "terms looser than a legal evaluator's error: {failed:?}"
    );
}

#[test]
fn random_scenes_keep_a_legal_evaluator_inside_the_bound() {
    use illum::suite::random::{self, Rng, SceneChoice};
    let mut top = 0.0f64;
    for seed in 0..24 {
        let mut rng = Rng::new(0xad5e_0000 + seed);
        let scene = random::scene(&mut rng, SceneChoice::default());
        let g = random::gbuffer(&mut rng, 2, 2);
        for i in 0..g.pixel_count() {
            if g.classify(i) == illum::gbuffer::PixelClass::Surface {
                top = top.max(worst_ratio(&scene, &g, i));
            }
        }
    }
    eprintln!("random scenes: worst error/bound {top:.3}");
}
