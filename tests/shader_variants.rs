//! CPU only: every variant a plan can request compiles from shaders/ to SPIR-V.

use illum::plan::VariantKey;
use illum::shader::{LightLoop, GROUPED_FROM_LIGHTS, LIGHT_GROUP};

#[test]
fn every_variant_compiles_to_spirv() {
    let all = VariantKey::all();
    assert!(all.len() > 1000, "{} variants", all.len());
    eprintln!("{} variants", all.len());
    let mut seen = std::collections::HashSet::new();
    let mut grouped = 0;
    for key in all {
        assert!(seen.insert(key), "duplicate variant {key}");
        let words = illum::shader::compile(&key).unwrap_or_else(|e| panic!("{key}: {e}"));
        assert_eq!(words[0], 0x0723_0203, "{key}: SPIR-V magic");
        assert_eq!(words[1], 0x0001_0300, "{key}: SPIR-V 1.3");
        // The grouped light loop, for every variant that can run it.
        if LightLoop::for_variant(&key, GROUPED_FROM_LIGHTS, LIGHT_GROUP, true)
            == LightLoop::Grouped
        {
            grouped += 1;
            let words = illum::shader::compile_loop(&key, LightLoop::Grouped)
                .unwrap_or_else(|e| panic!("{key}, grouped: {e}"));
            assert_eq!(words[1], 0x0001_0300, "{key}, grouped: SPIR-V 1.3");
        }
    }
    assert!(grouped > 1000, "{grouped} grouped variants");
}

/// SPIR-V's capability declarations: `OpCapability` (opcode 17) with its operand.
fn capabilities(words: &[u32]) -> Vec<u32> {
    let mut out = Vec::new();
    let mut at = 5;
    while at < words.len() {
        let (count, op) = ((words[at] >> 16) as usize, words[at] & 0xffff);
        if op == 17 {
            out.push(words[at + 1]);
        }
        at += count.max(1);
    }
    out
}

#[test]
fn only_the_grouped_loop_needs_subgroups() {
    // Devices without subgroup operations must still run every variant one light at
    // a time: that module may not declare a GroupNonUniform* capability (61..=66).
    let key = VariantKey::all()[0];
    let each = capabilities(&illum::shader::compile(&key).unwrap());
    assert!(
        each.iter().all(|c| !(61..=66).contains(c)),
        "one-at-a-time module declares {each:?}"
    );
    let grouped = capabilities(&illum::shader::compile_loop(&key, LightLoop::Grouped).unwrap());
    assert!(grouped.contains(&61), "grouped module declares {grouped:?}");
    let culled = VariantKey::all()
        .into_iter()
        .find(|k| k.culled)
        .expect("a culled variant");
    let each = capabilities(&illum::shader::compile(&culled).unwrap());
    assert!(
        each.iter().all(|c| !(61..=66).contains(c)),
        "culled one-at-a-time module declares {each:?}"
    );
    let lists =
        capabilities(&illum::shader::compile_loop(&culled, LightLoop::GroupedLists).unwrap());
    assert!(
        lists.contains(&61),
        "grouped list module declares {lists:?}"
    );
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
    let (scene, g) = illum::demo::default_scene(4, 4);
    for full in [false, true] {
        let options = illum::PlanOptions::new().full(full);
        let plan = illum::Plan::for_gbuffer(&scene, &g, options).unwrap();
        // The demo's shininess, 40, is taken by repeated squaring; the list holds each
        // variant with the exp2 power.
        assert_eq!(plan.variant().integer_shininess, 40);
        let listed = VariantKey {
            integer_shininess: 0,
            ..plan.variant()
        };
        assert!(all.contains(&listed));
    }
}
