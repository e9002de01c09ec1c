//! Scene JSON: the contract's keys and defaults, and errors that name the key.

use illum::scene::{AmbientModel, Light, Scene, SpecularModel};
use illum::Error;

fn parse(text: &str) -> Result<Scene, Error> {
    Scene::from_json(text, "test.json")
}

fn error_text(text: &str) -> String {
    parse(text).expect_err("should be rejected").to_string()
}

#[test]
fn the_full_contract_parses() {
    let s = parse(
        r#"{ "eye": [0, 1, 5], "ambient": [0.1, 0.2, 0.3], "ambient_model": "opengl",
             "specular_model": "phong-light", "diffuse_light_color": true,
             "material": { "kd": 0.8, "ks": [0.1, 0.2, 0.3], "ka": 0.2, "emission": 0.01,
                           "shininess": 12.5 },
             "lights": [
               { "type": "point", "position": [1, 2, 3], "color": [1, 0.5, 0.25],
                 "intensity": 2, "diffuse": 0.5, "specular": [1, 1, 0], "ambient": 0.1 },
               { "type": "directional", "direction": [0, -1, 0] } ] }"#,
    )
    .unwrap();
    assert_eq!(s.ambient_model, AmbientModel::Opengl);
    assert_eq!(s.specular_model, SpecularModel::PhongLight);
    assert_eq!(s.material.ks.0, [0.1, 0.2, 0.3]);
    assert_eq!(s.material.kd.0, [0.8; 3]);
    match &s.lights[0] {
        Light::Point { emitter, .. } => {
            assert_eq!(emitter.diffuse_intensity().0, [0.5; 3]);
            assert_eq!(emitter.specular_intensity().0, [1.0, 1.0, 0.0]);
            assert_eq!(emitter.ambient.0, [0.1; 3]);
        }
        other => panic!("{other:?}"),
    }
    match &s.lights[1] {
        Light::Directional { emitter, .. } => {
            assert_eq!(emitter.color.0, [1.0; 3]);
            assert_eq!(emitter.intensity, 1.0);
            assert_eq!(emitter.diffuse_intensity().0, [1.0; 3]);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn defaults() {
    let s = parse(r#"{ "eye": [0, 0, 0] }"#).unwrap();
    assert_eq!(s.ambient.0, [0.0; 3]);
    assert_eq!(s.ambient_model, AmbientModel::Diffuse);
    assert_eq!(s.specular_model, SpecularModel::Phong);
    assert!(!s.diffuse_light_color);
    assert!(s.lights.is_empty());
}

#[test]
fn a_scene_survives_a_round_trip() {
    let scene = illum::demo::default_scene(2, 2).0;
    let text = serde_json::to_string(&scene).unwrap();
    assert_eq!(parse(&text).unwrap(), scene);
}

#[test]
fn unknown_keys_are_named() {
    let e = error_text(r#"{ "eye": [0,0,0], "ambiant": 0.1 }"#);
    assert!(e.contains("ambiant"), "{e}");
    let e = error_text(r#"{ "eye": [0,0,0], "material": { "shine": 3 } }"#);
    assert!(e.contains("shine") && e.contains("material"), "{e}");
    let e = error_text(
        r#"{ "eye": [0,0,0], "lights": [ {"type": "point", "position": [0,0,1]},
             {"type": "point", "position": [0,0,1], "colour": [1,1,1]} ] }"#,
    );
    assert!(e.contains("colour"), "{e}");
    assert!(e.contains("test.json"), "{e}");
}

#[test]
fn bad_values_are_named() {
    let e = error_text(r#"{ "eye": [0,0,0], "material": { "shininess": -1 } }"#);
    assert!(e.contains("material.shininess"), "{e}");
    let e = error_text(r#"{ "eye": [0,0,0], "ambient": NaN }"#);
    assert!(e.contains("test.json"), "{e}");
    let e = error_text(r#"{ "eye": [0,0,1e999] }"#);
    assert!(e.contains("eye"), "{e}");
    let e = error_text(
        r#"{ "eye": [0,0,0], "lights": [ {"type": "directional", "direction": [0,0,0]} ] }"#,
    );
    assert!(e.contains("lights[0].direction"), "{e}");
    let e = error_text(
        r#"{ "eye": [0,0,0], "lights": [ {"type": "point", "position": [0,0,0], "intensity": 1e300} ] }"#,
    );
    assert!(e.contains("lights[0]"), "{e}");
    let e = error_text(r#"{ "eye": [0,0,0], "lights": [ {"type": "spot"} ] }"#);
    assert!(e.contains("spot"), "{e}");
    let e = error_text(r#"{ "eye": [0,0,0], "ambient": [1, 2] }"#);
    assert!(e.contains("ambient"), "{e}");
    let e = error_text(r#"{ "lights": [] }"#);
    assert!(e.contains("eye"), "{e}");
}

/// A scene of `count` lights of every kind and falloff, in a file well over the size
/// from which the reader parses the lights on every core.
fn many_lights(count: usize) -> Scene {
    let lights = (0..count)
        .map(|i| {
            let f = i as f64;
            let light = serde_json::json!(match i % 4 {
                0 => serde_json::json!({"type": "point", "position": [f * 1e-3, 0.25, -f],
                    "intensity": 0.5, "range": 2.0,
                    "attenuation": {"model": "gltf", "range": 1.5}}),
                1 => serde_json::json!({"type": "point", "position": [0.0, f, 1.0],
                    "color": [0.25, 0.5, 1.0], "ambient": 0.01,
                    "attenuation": {"constant": 1.0, "quadratic": 0.5},
                    "spot": {"direction": [0.0, -1.0, 0.0], "cutoff_deg": 30.0, "exponent": 2.0}}),
                2 => serde_json::json!({"type": "point", "position": [1.0, 2.0, f],
                    "diffuse": [0.1, 0.2, 0.3], "specular": 0.7,
                    "spot": {"direction": [0.0, 0.0, -1.0], "inner_deg": 10.0, "outer_deg": 20.0}}),
                _ => serde_json::json!({"type": "directional", "direction": [f, -1.0, 0.0]}),
            });
            serde_json::from_value(light).unwrap()
        })
        .collect();
    Scene {
        lights,
        ..illum::demo::default_scene(2, 2).0
    }
}

#[test]
fn a_large_scene_parses_the_same_in_any_layout() {
    let scene = many_lights(8000);
    let compact = serde_json::to_string(&scene).unwrap();
    assert!(compact.len() > 1 << 20, "{} bytes", compact.len());
    let pretty = serde_json::to_string_pretty(&scene).unwrap();
    // The lights first, the rest after them.
    let mut value = serde_json::to_value(&scene).unwrap();
    let lights = value.as_object_mut().unwrap().remove("lights").unwrap();
    let rest = serde_json::to_string(&value).unwrap();
    let first = format!("{{\"lights\": {lights}, {}", &rest[1..]);
    for text in [compact, pretty, first] {
        // What one pass of the same parser reads, value for value.
        let whole: Scene = serde_json::from_str(&text).unwrap();
        let parsed = parse(&text).unwrap();
        assert_eq!(parsed.lights.len(), 8000);
        assert!(
            parsed == whole,
            "the scene differs from one read in one pass"
        );
    }
}

#[test]
fn a_large_scene_names_the_key_of_any_error() {
    let text = serde_json::to_string(&many_lights(8000)).unwrap();
    // Where light `k`'s object opens.
    let light = |k: usize| text.match_indices("{\"type\"").nth(k).unwrap().0;
    let edit =
        |at: usize, cut: usize, with: &str| format!("{}{with}{}", &text[..at], &text[at + cut..]);
    let e = error_text(&edit(light(6002) + 1, 0, "\"colour\":1,"));
    assert!(
        e.contains("lights[6002].colour") && e.contains("test.json"),
        "{e}"
    );
    let e = error_text(&edit(
        light(5001) + 1,
        "\"type\":\"point\"".len(),
        "\"type\":7",
    ));
    assert!(e.contains("lights[5001].type"), "{e}");
    let at = light(7998) + text[light(7998)..].find("\"intensity\":").unwrap();
    let e = error_text(&edit(at, "\"intensity\":1.0".len(), "\"intensity\":1e300"));
    assert!(e.contains("lights[7998].intensity"), "{e}");
    // Text like where one light ends and the next begins, inside a string.
    let e = error_text(&edit(light(6000) + 8, "\"point\"".len(), "\"point, {\""));
    assert!(e.contains("lights[6000].type"), "{e}");
    // A blank element, and the file cut short.
    let e = error_text(&edit(light(4600) - 1, 1, ",,"));
    assert!(e.contains("lights[4600]"), "{e}");
    let e = error_text(&text[..text.len() - 2]);
    assert!(e.contains("test.json") && e.contains("EOF"), "{e}");
}

#[test]
fn the_fingerprint_of_many_lights_tells_every_light() {
    let scene = many_lights(40_000);
    assert_eq!(scene.fingerprint(), scene.clone().fingerprint());
    let mut changed = scene.clone();
    changed.lights[35_000].emitter_mut().intensity = 0.25;
    assert_ne!(changed.fingerprint(), scene.fingerprint());
    let mut swapped = scene.clone();
    swapped.lights.swap(100, 20_100);
    assert_ne!(swapped.fingerprint(), scene.fingerprint());
    let mut shorter = scene.clone();
    shorter.lights.pop();
    assert_ne!(shorter.fingerprint(), scene.fingerprint());
}
