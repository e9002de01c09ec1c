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
