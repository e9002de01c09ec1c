//! The γ(n) term of the specular sum at its worst, as `tight/sum-ties-plain` holds the
//! diffuse one: specular only, with N, E and every L along +z, so that every light's
//! power is exactly 1 and the plain f32 sum of one term of 1 and 499 of 2^-24 loses
//! each of the 499 at a tie. A specular sum term loosened (a magnitude summed wrongly,
//! a γ too large) drops the ratio below the floor; one tightened fails the bound.

mod common;

use common::{backends, gpu};
use illum::compare;
use illum::cpu::reference;
use illum::scene::Rgb;
use illum::suite::tight::{self, LightKind};
use illum::{Plan, PlanOptions, SumScheme};

#[test]
fn plain_specular_sums_use_their_whole_gamma_term() {
    let gpu = gpu();
    for kind in LightKind::ALL {
        let (mut scene, g) = tight::sum_ties(kind, 500);
        scene.material.kd = Rgb::ZERO;
        scene.material.ks = Rgb::ONE;
        scene.material.shininess = 1.0;
        let plain =
            Plan::for_gbuffer(&scene, &g, PlanOptions::new().sums(SumScheme::Plain)).unwrap();
        let r = reference::shade(&scene, &g);
        for backend in backends(&gpu) {
            let what = format!("{}, {}", backend.device_name(), kind.name());
            let c = compare::compare(&backend.shade(&scene, &g, &plain).unwrap().image, &r);
            common::assert_within(&c, &what);
            eprintln!("{what}: worst error/bound {:.3}", c.max_bound_ratio);
            // 499 u lost of a bound of about 650 u: γ(501)·Σ|terms| and the
            // specular cosine's and power's share (0.74 to 0.77 on lavapipe and the CPU
            // backend).
            assert!(c.max_bound_ratio > 0.7, "{what}: {:.3}", c.max_bound_ratio);
        }
    }
}
