//! The plan: what one scene needs on one G-buffer, so that every backend does only
//! the work that can change the result.
//!
//! A [`Plan`] is made by one constructor from a validated scene and a G-buffer
//! ([`Plan::for_gbuffer`]), or from a scene and a G-buffer's description for inputs
//! the host cannot read ([`Plan::for_description`]). Its fields are private; the
//! choices a bench or test may override (sum scheme, culling, leaving nothing out)
//! go through [`PlanOptions`]. A plan remembers what it was made from, and every
//! backend calls [`Plan::check`] first: a plan used with another scene or G-buffer is
//! a [`PlanMismatch`] error, never a wrong image or an out-of-bounds read.

mod analyse;
mod overflow;
mod variant;

pub use variant::{
    falloff_bits, integer_shininess, AmbientSource, SpecularVariant, SumScheme, VariantKey,
    COMPENSATE_FROM_LIGHTS, MAX_INTEGER_SHININESS, SUM_BLOCK,
};

use crate::cull::TileLists;
use crate::error::{Error, PlanMismatch, Result};
use crate::gbuffer::{GBuffer, GBufferDesc, GBufferHeader};
use crate::scene::{Fingerprint, Scene};

/// Tiled culling is used when it removes at least this fraction of pixel-light pairs.
pub const CULL_WHEN_SAVING: f64 = 0.2;

/// The choices a caller may make instead of the plan. The default is production's
/// plan: leave out what is exactly zero, pick the sum scheme by light count, cull
/// when it pays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct PlanOptions {
    /// Leave nothing out: every term, channel and light (`--full`), for comparison.
    pub full: bool,
    /// The sum scheme to use instead of the plan's choice.
    pub sums: Option<SumScheme>,
    /// Whether tiled culling may be used. (Lights out of range of the whole
    /// G-buffer are dropped unless `full`: that never changes a bit either.)
    pub culling: bool,
    /// Form the final combination overflow-safe even where the plan proves the plain
    /// form cannot overflow (to test that the two agree).
    pub always_overflow_safe: bool,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            full: false,
            sums: None,
            culling: true,
            always_overflow_safe: false,
        }
    }
}

impl PlanOptions {
    /// Production's plan.
    pub fn new() -> PlanOptions {
        PlanOptions::default()
    }
    /// Leave nothing out (and cull nothing) when `full`.
    pub fn full(self, full: bool) -> PlanOptions {
        PlanOptions { full, ..self }
    }
    /// Add light sums up with `sums` instead of the plan's choice.
    pub fn sums(self, sums: SumScheme) -> PlanOptions {
        PlanOptions {
            sums: Some(sums),
            ..self
        }
    }
    /// Always form the final combination overflow-safe.
    pub fn always_overflow_safe(self, always_overflow_safe: bool) -> PlanOptions {
        PlanOptions {
            always_overflow_safe,
            ..self
        }
    }
    /// Allow (the default) or forbid tiled culling.
    pub fn culling(self, culling: bool) -> PlanOptions {
        PlanOptions { culling, ..self }
    }
}

/// What one scene needs on one G-buffer. Made by [`Plan::for_gbuffer`] or
/// [`Plan::for_description`]; read through its accessors.
#[derive(Clone, Debug)]
pub struct Plan {
    variant: VariantKey,
    lights: Vec<usize>,
    positions: bool,
    albedo: bool,
    left_out: Vec<String>,
    options: PlanOptions,
    scene: Fingerprint,
    gbuffer: GBufferDesc,
    /// The G-buffer data that range dropping or tiles were computed from, when they
    /// left anything out (then only that data may be shaded with this plan).
    content: Option<u64>,
    tiles: Option<TileLists>,
}

impl Plan {
    /// Validates `scene` and analyses it for `gbuffer`: its material layers can
    /// switch terms on, and its positions let lights out of range be left out,
    /// globally and per tile.
    pub fn for_gbuffer(scene: &Scene, gbuffer: &GBuffer, options: PlanOptions) -> Result<Plan> {
        let mut plan = Plan::for_description(scene, gbuffer.description(), options)?;
        // From the scene and the G-buffer alone, so every plan of the two agrees.
        plan.variant.safe_combine =
            options.always_overflow_safe || overflow::possible(scene, gbuffer.surface_maxima());
        if options.full || plan.lights.is_empty() {
            return Ok(plan);
        }
        if let Some((lo, hi)) = crate::cull::gbuffer_bounds(gbuffer) {
            let before = plan.lights.len();
            plan.lights = crate::cull::reaching_box(scene, &plan.lights, lo, hi);
            let dropped = before - plan.lights.len();
            if dropped > 0 {
                plan.left_out.push(format!("lights:{dropped} out of range"));
                plan.content = Some(gbuffer.content_id());
                plan.leave_out_unused_falloff(scene);
            }
        }
        if options.culling && plan.positions && plan.lights.len() >= 2 {
            let ambient_in_play = plan.variant.light_ambient;
            let tiles = crate::cull::build(scene, gbuffer, &plan.lights, ambient_in_play);
            let Some(tiles) = tiles else {
                return Ok(plan);
            };
            let saved = tiles.pixel_lights_unculled - tiles.pixel_lights;
            if saved as f64 >= CULL_WHEN_SAVING * tiles.pixel_lights_unculled as f64 && saved > 0 {
                plan.left_out.push(format!(
                    "pixel-lights:{saved} of {} culled by tile",
                    tiles.pixel_lights_unculled
                ));
                plan.variant.culled = true;
                plan.tiles = Some(tiles);
                plan.content = Some(gbuffer.content_id());
            }
        }
        Ok(plan)
    }

    /// When no light left in the plan has falloff (the ones that had are out of range),
    /// leaves out the falloff code and the per-light ambient sums. The same bits: a
    /// light without falloff weighs exactly 1 there, and its ambient part is already
    /// in the constant ambient (`kernel::pack`), so the per-light sums only added zeros.
    /// Likewise the attenuation and spot models that only left-out lights had: their
    /// branches are never taken by the lights left.
    fn leave_out_unused_falloff(&mut self, scene: &Scene) {
        if !self.variant.falloff {
            return;
        }
        if !self.lights.iter().any(|&i| scene.lights[i].has_falloff()) {
            self.variant.falloff = false;
            self.variant.light_ambient = false;
            self.variant.falloff_models = 0;
            self.left_out.retain(|w| !w.starts_with("falloff:"));
            self.left_out.push("falloff".to_string());
            return;
        }
        let kept = analyse::falloff_models(self.lights.iter().map(|&i| &scene.lights[i]));
        let dropped = self.variant.falloff_models & !kept;
        self.variant.falloff_models = kept;
        self.left_out.extend(analyse::falloff_model_names(dropped));
    }

    /// Validates `scene` and analyses it for a G-buffer described by `gbuffer`,
    /// without its data: what the scene's terms and material layers need, with no
    /// range dropping or tiles (they need positions the host can read), and the
    /// overflow-safe final combination (without the data, no bound on it).
    pub fn for_description(
        scene: &Scene,
        gbuffer: GBufferDesc,
        options: PlanOptions,
    ) -> Result<Plan> {
        let fingerprint = scene.checked_fingerprint()?;
        let a = analyse::analyse(scene, gbuffer.layers, options.full, options.sums);
        Ok(Plan {
            variant: a.variant,
            lights: a.lights,
            positions: a.positions,
            albedo: a.albedo,
            left_out: a.left_out,
            options,
            scene: fingerprint,
            gbuffer,
            content: None,
            tiles: None,
        })
    }

    /// Checks that this plan was made for `scene` and `gbuffer`, and that `gbuffer`
    /// has every channel the plan reads. Every backend calls it before shading.
    pub fn check(&self, scene: &Scene, gbuffer: &GBuffer) -> Result<()> {
        self.check_scene(scene)?;
        self.check_description(gbuffer.description())?;
        if self.content.is_some_and(|c| c != gbuffer.content_id()) {
            return Err(Error::PlanMismatch(PlanMismatch::Content));
        }
        missing_passes(
            (self.positions, self.albedo),
            gbuffer.origin(),
            &gbuffer.header(),
        )
    }

    /// Checks, from a G-buffer file's header alone, that it has every channel a plan
    /// of `scene` with `options` would read: the error [`Plan::check`] would give once
    /// the file was decoded, before a sample is. A plan's passes depend only on the
    /// scene and the material layers present (range dropping and tiles never change
    /// them), so the two checks agree.
    pub fn check_header(
        scene: &Scene,
        options: PlanOptions,
        origin: &str,
        header: &GBufferHeader,
    ) -> Result<()> {
        let a = analyse::analyse(scene, header.desc.layers, options.full, options.sums);
        missing_passes((a.positions, a.albedo), origin, header)
    }

    /// Checks that this plan was made for `scene`.
    pub fn check_scene(&self, scene: &Scene) -> Result<()> {
        if scene.fingerprint() != self.scene {
            return Err(Error::PlanMismatch(PlanMismatch::Scene));
        }
        Ok(())
    }

    /// Checks that this plan was made for a G-buffer like `gbuffer`.
    pub fn check_description(&self, gbuffer: GBufferDesc) -> Result<()> {
        let plan = self.gbuffer;
        if (plan.width, plan.height) != (gbuffer.width, gbuffer.height) {
            return Err(Error::PlanMismatch(PlanMismatch::Size {
                plan: (plan.width, plan.height),
                gbuffer: (gbuffer.width, gbuffer.height),
            }));
        }
        if plan.layers != gbuffer.layers {
            return Err(Error::PlanMismatch(PlanMismatch::Layers {
                plan: plan.layers,
                gbuffer: gbuffer.layers,
            }));
        }
        Ok(())
    }

    /// The shader variant the plan asks for (a backend may run it without culling;
    /// its result says what ran).
    pub fn variant(&self) -> VariantKey {
        self.variant
    }
    /// Indices into `scene.lights` of the lights evaluated per pixel.
    pub fn lights(&self) -> &[usize] {
        &self.lights
    }
    /// Whether positions are read.
    pub fn reads_positions(&self) -> bool {
        self.positions
    }
    /// Whether albedo is read.
    pub fn reads_albedo(&self) -> bool {
        self.albedo
    }
    /// What was left out, by name (`specular`, `ambient`, `positions`,
    /// `lights:3 out of range`, …).
    pub fn left_out(&self) -> &[String] {
        &self.left_out
    }
    /// Whether nothing may be left out (`--full`).
    pub fn is_full(&self) -> bool {
        self.options.full
    }
    /// The options the plan was made with.
    pub fn options(&self) -> PlanOptions {
        self.options
    }
    /// The G-buffer description the plan was made for.
    pub fn gbuffer(&self) -> GBufferDesc {
        self.gbuffer
    }
    /// Whether range dropping or tiles were computed from a G-buffer's data, so that
    /// only that data may be shaded with this plan (GPU-resident inputs cannot be
    /// checked against it: the engine's record path refuses such plans).
    pub fn depends_on_content(&self) -> bool {
        self.content.is_some()
    }
    /// Per-tile light lists, when culling pays ([`VariantKey::culled`]).
    pub fn tiles(&self) -> Option<&TileLists> {
        self.tiles.as_ref().filter(|_| self.variant.culled)
    }
}

/// The first of the passes a plan `reads` (positions, albedo) that `header` lacks.
fn missing_passes(reads: (bool, bool), origin: &str, header: &GBufferHeader) -> Result<()> {
    let missing = |channels, needed_for| Error::MissingChannel {
        origin: origin.to_string(),
        channels,
        needed_for,
    };
    if reads.0 && !header.positions {
        return Err(missing(
            "position (Position.X/Y/Z)",
            "its point lights or specular term",
        ));
    }
    if reads.1 && !header.albedo {
        return Err(missing(
            "albedo (DiffCol.R/G/B or Diffuse Color.R/G/B)",
            "its diffuse or ambient term",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::AmbientModel;

    #[test]
    fn every_plan_variant_is_valid_and_listed() {
        let all: std::collections::HashSet<_> = VariantKey::all().into_iter().collect();
        let scene = crate::demo::default_scene(2, 2).0;
        for layers in 0..32u8 {
            for full in [false, true] {
                for model in [AmbientModel::Diffuse, AmbientModel::Opengl] {
                    let mut s = scene.clone();
                    s.ambient_model = model;
                    let desc = GBufferDesc {
                        width: 2,
                        height: 2,
                        layers,
                    };
                    let plan = Plan::for_description(&s, desc, PlanOptions::new().full(full))
                        .expect("the demo scene is valid");
                    assert!(plan.variant.is_valid(), "{}", plan.variant);
                    let listed = VariantKey {
                        integer_shininess: 0,
                        ..plan.variant
                    };
                    assert!(all.contains(&listed), "{}", plan.variant);
                }
            }
        }
    }
}
