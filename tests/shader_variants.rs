//! CPU only: every variant a plan can request compiles from shaders/ to SPIR-V.

use illum::plan::VariantKey;

#[test]
fn every_variant_compiles_to_spirv() {
    let all = VariantKey::all();
    assert!(all.len() > 1000, "{} variants", all.len());
    eprintln!("{} variants", all.len());
    let mut seen = std::collections::HashSet::new();
    for key in all {
        assert!(seen.insert(key), "duplicate variant {key}");
        let words = illum::shader::compile(&key).unwrap_or_else(|e| panic!("{key}: {e}"));
        assert_eq!(words[0], 0x0723_0203, "{key}: SPIR-V magic");
        assert_eq!(words[1], 0x0001_0300, "{key}: SPIR-V 1.3");
    }
}

#[test]
fn each_variant_is_its_own_module() {
    // naga emits no specialisation constants: the overrides are baked in, so two keys
    // never share a module (and a cache keyed by VariantKey is sound).
    let mut modules = std::collections::HashMap::new();
    for key in VariantKey::all() {
        let words = illum::shader::compile(&key).unwrap();
        if let Some(other) = modules.insert(words, key) {
            panic!("{key} and {other} compiled to the same SPIR-V");
        }
    }
}

#[test]
fn plans_request_only_listed_variants() {
    let all = VariantKey::all();
    let scene = illum::demo::default_scene(4, 4).0;
    for full in [false, true] {
        let plan = illum::Plan::new(&scene, full);
        assert!(all.contains(&plan.variant));
    }
}
