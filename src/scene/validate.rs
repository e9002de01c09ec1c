//! What serde cannot check: finiteness, signs, ranges, zero directions.

use super::{Attenuation, Falloff, Light, Rgb, Scene, Spot, MAX_COORDINATE};
use crate::error::{Error, Result};

impl Scene {
    /// Checks values serde cannot: finiteness, signs, zero directions.
    pub fn validate(&self) -> Result<()> {
        check_point(Key::Scene("eye"), &self.eye)?;
        check_rgb(Key::Scene("ambient"), &self.ambient)?;
        let m = &self.material;
        check_rgb(Key::Scene("material.kd"), &m.kd)?;
        check_rgb(Key::Scene("material.ks"), &m.ks)?;
        check_rgb(Key::Scene("material.ka"), &m.ka)?;
        check_rgb(Key::Scene("material.emission"), &m.emission)?;
        if !m.shininess.is_finite() || m.shininess < 0.0 {
            return Err(Error::scene(
                "material.shininess",
                format!("must be a finite number >= 0, got {}", m.shininess),
            ));
        }
        for (i, light) in self.lights.iter().enumerate() {
            check_light(i, light)?;
        }
        Ok(())
    }
}

/// A key, spelled out only when an error names it: formatting one per field of a
/// million lights would cost more than checking them.
#[derive(Clone, Copy)]
enum Key<'a> {
    Scene(&'a str),
    Light(usize, &'a str),
}

impl Key<'_> {
    fn name(self) -> String {
        match self {
            Key::Scene(k) => k.into(),
            Key::Light(i, k) => format!("lights[{i}].{k}"),
        }
    }
}

fn check_light(i: usize, light: &Light) -> Result<()> {
    let key = |k| Key::Light(i, k);
    match light {
        Light::Point {
            position, falloff, ..
        } => {
            check_point(key("position"), position)?;
            check_falloff(i, falloff)?;
        }
        Light::Directional { direction, .. } => {
            check_direction(key("direction"), direction)?;
        }
    }
    let e = light.emitter();
    check_rgb(key("color"), &e.color)?;
    if !e.intensity.is_finite() || e.intensity.abs() > f32::MAX as f64 {
        return Err(Error::scene(
            key("intensity").name(),
            format!("must be finite and fit in f32, got {}", e.intensity),
        ));
    }
    if let Some(d) = &e.diffuse {
        check_rgb(key("diffuse"), d)?;
    }
    if let Some(s) = &e.specular {
        check_rgb(key("specular"), s)?;
    }
    check_rgb(key("ambient"), &e.ambient)
}

fn check_falloff(light: usize, f: &Falloff) -> Result<()> {
    let key = |k| Key::Light(light, k);
    let non_negative = |k: &'static str, v: f64| -> Result<()> {
        if !v.is_finite() || v < 0.0 {
            return Err(Error::scene(
                key(k).name(),
                format!("must be finite and >= 0, got {v}"),
            ));
        }
        Ok(())
    };
    let positive = |k: &'static str, v: f64| -> Result<()> {
        if !v.is_finite() || v <= 0.0 {
            return Err(Error::scene(
                key(k).name(),
                format!("must be finite and > 0, got {v}"),
            ));
        }
        Ok(())
    };
    if let Some(r) = f.range {
        positive("range", r)?;
    }
    match f.attenuation {
        Attenuation::None => {}
        Attenuation::OpenGl {
            constant,
            linear,
            quadratic,
        } => {
            non_negative("attenuation.constant", constant)?;
            non_negative("attenuation.linear", linear)?;
            non_negative("attenuation.quadratic", quadratic)?;
            if constant == 0.0 && linear == 0.0 && quadratic == 0.0 {
                return Err(Error::scene(
                    key("attenuation").name(),
                    "constant, linear and quadratic are all 0 (division by zero)",
                ));
            }
        }
        Attenuation::Gltf { range } => {
            if let Some(r) = range {
                positive("attenuation.range", r)?;
            }
        }
    }
    match f.spot {
        None => {}
        Some(Spot::OpenGl {
            direction,
            cutoff_deg,
            exponent,
        }) => {
            check_direction(key("spot.direction"), &direction)?;
            if !(cutoff_deg.is_finite() && (0.0..=90.0).contains(&cutoff_deg)
                || cutoff_deg == 180.0)
            {
                return Err(Error::scene(
                    key("spot.cutoff_deg").name(),
                    format!("must be in [0, 90] or exactly 180 (as in OpenGL), got {cutoff_deg}"),
                ));
            }
            non_negative("spot.exponent", exponent)?;
        }
        Some(Spot::Gltf {
            direction,
            inner_deg,
            outer_deg,
        }) => {
            check_direction(key("spot.direction"), &direction)?;
            if !(outer_deg.is_finite() && outer_deg > 0.0 && outer_deg <= 90.0) {
                return Err(Error::scene(
                    key("spot.outer_deg").name(),
                    format!("must be in (0, 90], got {outer_deg}"),
                ));
            }
            if !(inner_deg.is_finite() && inner_deg >= 0.0 && inner_deg < outer_deg) {
                return Err(Error::scene(
                    key("spot.inner_deg").name(),
                    format!("must be in [0, outer_deg), got {inner_deg}"),
                ));
            }
        }
    }
    Ok(())
}

fn check_direction(key: Key, d: &[f64; 3]) -> Result<()> {
    check_point(key, d)?;
    if d.iter().all(|&c| c == 0.0) {
        return Err(Error::scene(key.name(), "must not be zero"));
    }
    Ok(())
}

fn check_point(key: Key, p: &[f64; 3]) -> Result<()> {
    if p.iter().any(|c| !c.is_finite() || c.abs() > MAX_COORDINATE) {
        return Err(Error::scene(
            key.name(),
            format!("coordinates must be finite and within ±{MAX_COORDINATE:e}, got {p:?}"),
        ));
    }
    Ok(())
}

fn check_rgb(key: Key, c: &Rgb) -> Result<()> {
    // f32 is what every fast backend stores; a value that does not fit is an error
    // here, not an infinity later.
    if !c.is_finite() || c.0.iter().any(|v| v.abs() > f32::MAX as f64) {
        return Err(Error::scene(
            key.name(),
            format!("must be finite and fit in f32, got {:?}", c.0),
        ));
    }
    Ok(())
}
