//! What serde cannot check: finiteness, signs, ranges, zero directions.

use super::{Attenuation, Falloff, Light, Rgb, Scene, Spot, MAX_COORDINATE};
use crate::error::{Error, Result};

impl Scene {
    /// Checks values serde cannot: finiteness, signs, zero directions. The lights are
    /// checked in runs on every core; the error is the one for the first bad value
    /// in the scene's order, as a check one value after another finds it.
    pub fn validate(&self) -> Result<()> {
        self.check_globals()?;
        super::per_run(&self.lights, check_lights)
            .into_iter()
            .collect()
    }

    /// Everything but the lights.
    pub(super) fn check_globals(&self) -> Result<()> {
        check_point(Key::Scene("eye"), &self.eye)?;
        check_rgb(Key::Scene("ambient"), &self.ambient)?;
        let m = &self.material;
        check_rgb(Key::Scene("material.kd"), &m.kd)?;
        check_rgb(Key::Scene("material.ks"), &m.ks)?;
        check_rgb(Key::Scene("material.ka"), &m.ka)?;
        check_rgb(Key::Scene("material.emission"), &m.emission)?;
        check_exponent(Key::Scene("material.shininess"), m.shininess)
    }
}

/// The lights of `run`, the first of which is the scene's light `first`.
pub(super) fn check_lights(first: usize, run: &[Light]) -> Result<()> {
    for (k, light) in run.iter().enumerate() {
        check_light(first + k, light)?;
    }
    Ok(())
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
            check_exponent(key("spot.exponent"), exponent)?;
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

/// An exponent (shininess, an OpenGL spot's): finite, at least 0, and within f32's
/// range, since both f32 backends raise a cosine to it in f32. One that does not fit
/// would round to +Inf, where a cosine of exactly 1 gives exp2(∞·0) = NaN
/// (`crate::tolerance`'s overflow semantics).
fn check_exponent(key: Key, v: f64) -> Result<()> {
    if !v.is_finite() || v < 0.0 || v > f32::MAX as f64 {
        return Err(Error::scene(
            key.name(),
            format!("must be a finite number >= 0 that fits in f32, got {v}"),
        ));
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

#[cfg(test)]
mod tests {
    use crate::scene::{Emitter, Light, Scene};

    /// 40,000 valid lights (three runs of the parallel check) but where `bad` says.
    fn scene(bad: &[(usize, Light)]) -> Scene {
        let mut scene = crate::demo::default_scene(2, 2).0;
        scene.lights = (0..40_000)
            .map(|k| Light::Directional {
                direction: [k as f64, -1.0, 0.0],
                emitter: Emitter::default(),
            })
            .collect();
        for (k, light) in bad {
            scene.lights[*k] = light.clone();
        }
        scene
    }

    fn error(scene: &Scene) -> String {
        scene.validate().unwrap_err().to_string()
    }

    #[test]
    fn the_first_bad_light_is_named_whichever_run_holds_it() {
        let zero = Light::Directional {
            direction: [0.0; 3],
            emitter: Emitter::default(),
        };
        let mut nan = zero.clone();
        *nan.emitter_mut() = Emitter {
            intensity: f64::NAN,
            ..Default::default()
        };
        if let Light::Directional { direction, .. } = &mut nan {
            *direction = [0.0, -1.0, 0.0];
        }
        let one_run = scene(&[(20_000, nan.clone()), (20_001, zero.clone())]);
        assert!(error(&one_run).contains("lights[20000].intensity"));
        let two_runs = scene(&[(35_000, nan.clone()), (17_000, zero.clone())]);
        assert!(error(&two_runs).contains("lights[17000].direction"));
        let mut and_eye = two_runs.clone();
        and_eye.eye = [f64::INFINITY, 0.0, 0.0];
        assert!(error(&and_eye).contains("eye"));
        // The plan's one pass that validates and digests reports the same errors.
        for s in [&one_run, &two_runs, &and_eye] {
            let e = s.checked_fingerprint().unwrap_err().to_string();
            assert_eq!(e, error(s));
        }
        let good = scene(&[]);
        assert!(good.validate().is_ok());
        assert_eq!(good.checked_fingerprint().unwrap(), good.fingerprint());
    }
}
