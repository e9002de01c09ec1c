//! The fast CPU backend and the shared packing are held as the shader is: each
//! deliberate fault of `illum::mutants` must make the suite's checks fail, and with
//! none on they pass. (The shader's own mutants are in `numerics.rs`.) One test, so
//! that no other test of this process runs while a mutant is on.

mod common;

use common::random::{self, Rng, SceneChoice};
use illum::compare;
use illum::cpu::reference;
use illum::mutants::{self, Mutant};
use illum::scene::SpecularModel;
use illum::{Backend, FastCpu};

/// The checks a mutant must fail: random scenes (with and without falloff, every
/// specular model) and the degenerate pixels within the bound of the reference, and
/// the falloffs against the oracle written from the GL and KHR texts.
fn suite(backend: &dyn Backend) -> Result<(), String> {
    let mut seed = 500;
    for model in [
        SpecularModel::Phong,
        SpecularModel::PhongLight,
        SpecularModel::Blinn,
    ] {
        for falloff in [false, true] {
            seed += 1;
            let mut rng = Rng::new(seed);
            let scene = random::scene(
                &mut rng,
                SceneChoice {
                    specular: Some(model),
                    falloff,
                    lights: Some(5),
                    ..Default::default()
                },
            );
            let g = random::gbuffer(&mut rng, 19, 17);
            let c = common::vs_reference(backend, &scene, &g);
            if !c.within_tolerance() {
                return Err(format!("{model:?}, falloff {falloff}: outside the bound"));
            }
            let formula = common::formula::shade(&scene, &g);
            let d =
                common::formula::max_rel_diff(&common::shade(backend, &scene, &g).pixels, &formula);
            if d > 1e-4 {
                return Err(format!(
                    "{model:?}, falloff {falloff}: {d:e} from the texts"
                ));
            }
        }
        let (scene, g) = common::degenerate_scene(model);
        let image = common::shade(backend, &scene, &g);
        let r = reference::shade(&scene, &g);
        if !compare::compare(&image, &r).within_tolerance() {
            return Err(format!("{model:?}: degenerate pixels outside the bound"));
        }
        common::check_conventions(&image, &r).map_err(|e| format!("{model:?}: {e}"))?;
    }
    Ok(())
}

#[test]
fn every_cpu_and_packing_mutant_fails_the_suite() {
    mutants::set(None);
    suite(&FastCpu).expect("the unmutated backend passes");
    let mut survivors = Vec::new();
    for mutant in Mutant::ALL {
        mutants::set(Some(mutant));
        let result = suite(&FastCpu);
        mutants::set(None);
        match result {
            Err(why) => eprintln!("{mutant:?} caught: {why}"),
            Ok(()) => survivors.push(mutant),
        }
    }
    assert!(
        survivors.is_empty(),
        "mutants that pass the suite: {survivors:?}"
    );
}
