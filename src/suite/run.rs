//! Running the cases on one device: shade through the user's path, hold the image
//! against the reference, and turn the comparison into a CTS-style status.

use std::time::Instant;

use serde::Serialize;

use super::{Case, Covers, Input, ProbeResult, Term};
use crate::compare::{self, Comparison};
use crate::cpu::reference::{self, Reference};
use crate::shader::LightLoop;
use crate::{Backend, GBuffer, Image, Plan, SumScheme};

/// A case's result, named as in Vulkan's CTS.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Status {
    Pass,
    Fail,
    /// The device lacks what the case needs (e.g. subgroup shuffles).
    NotSupported,
    /// Outside the bound, on a device that breaks a precision rule the case relies on
    /// (or, for a probe operation, the rule broken).
    QualityWarning,
}

/// The worst channel of a case, with the pixel's inputs.
#[derive(Clone, Debug, Serialize)]
pub struct WorstPixel {
    pub x: u32,
    pub y: u32,
    pub channel: usize,
    pub computed: f32,
    pub reference: f64,
    pub bound: f64,
    pub normal: [f32; 3],
    pub position: Option<[f32; 3]>,
    pub albedo: Option<[f32; 3]>,
}

/// One case on one device.
#[derive(Clone, Debug, Serialize)]
pub struct CaseResult {
    pub name: String,
    pub family: &'static str,
    pub term: Term,
    pub device: String,
    pub driver: String,
    pub status: Status,
    /// max |computed − reference| / bound over every channel (≤ 1 within);
    /// `null` in JSON when a NaN or infinity is of the wrong class.
    pub worst_ratio: f64,
    pub max_abs: f64,
    pub max_rel: f64,
    pub rel_l2: f64,
    pub channels_over_bound: u64,
    pub class_mismatches: u64,
    pub worst_pixel: Option<WorstPixel>,
    pub relies_on: Vec<&'static str>,
    pub variant: String,
    pub lights: usize,
    pub pixels: usize,
    pub millis: f64,
    /// Why the status is what it is, when it is not a plain pass.
    pub note: String,
    #[serde(skip)]
    pub comparison: Option<Comparison>,
    #[serde(skip)]
    pub gbuffer: Option<GBuffer>,
}

/// The worst error/bound ratio of one term class on one device: how close an honest
/// device comes to that term of the bound.
#[derive(Clone, Debug, Serialize)]
pub struct Tightness {
    pub device: String,
    pub term: Term,
    pub worst_ratio: f64,
    pub case: String,
}

/// Runs `cases` on `backend` (whose driver is `driver`, for the log); `probe` (of the
/// same device) turns a Fail that relies on a broken rule into a QualityWarning.
pub fn run_cases(
    backend: &dyn Backend,
    driver: &str,
    cases: &[Case],
    probe: Option<&ProbeResult>,
) -> Vec<CaseResult> {
    cases
        .iter()
        .map(|c| run_case(backend, driver, c, probe))
        .collect()
}

/// What came of shading a case.
struct Shaded {
    image: Image,
    plan: Plan,
    light_loop: Option<LightLoop>,
    culled: bool,
    /// The variant that ran (the run's, not the plan's intent).
    ran: String,
}

/// The one place the suite calls the planner and a backend: the path `illum shade`
/// takes (production's plan), with the case's choice of sums.
fn shade(backend: &dyn Backend, input: &Input) -> crate::Result<Shaded> {
    let plan = Plan::for_gbuffer(&input.scene, &input.gbuffer, input.plan_options())?;
    let run = backend.shade(&input.scene, &input.gbuffer, &plan)?;
    Ok(Shaded {
        image: run.image,
        light_loop: run.light_loop,
        culled: run.variant.is_some_and(|v| v.culled),
        ran: run
            .variant
            .map_or_else(|| "reference".into(), |v| v.to_string()),
        plan,
    })
}

/// Checks what the case claims to cover: Err(status, why) when it does not hold.
fn check_covers(covers: Covers, s: &Shaded) -> Result<(), (Status, String)> {
    let v = s.plan.variant();
    let fail = |why: &str| Err((Status::Fail, why.to_string()));
    match covers {
        Covers::Nothing => Ok(()),
        Covers::Culled if !v.culled => fail("the plan did not cull by tile"),
        Covers::Culled if !s.culled => Err((
            Status::NotSupported,
            "the device could not take the tile lists".into(),
        )),
        Covers::RangeDropped
            if !s
                .plan
                .left_out()
                .iter()
                .any(|w| w.ends_with("out of range")) =>
        {
            fail("the plan dropped no light as out of range")
        }
        Covers::Compensated if v.sums != SumScheme::Compensated => {
            fail("the plan did not compensate")
        }
        Covers::CompensatedBlocks if v.sums != SumScheme::CompensatedBlocks => {
            fail("the plan did not compensate by blocks")
        }
        // The CPU backends have no light loop to choose: nothing to check there.
        Covers::Grouped
            if s.light_loop
                .is_some_and(|l| !matches!(l, LightLoop::Grouped | LightLoop::GroupedBlocks)) =>
        {
            Err((
                Status::NotSupported,
                "the device cannot read lights in subgroup groups (needs subgroups of 8 \
                 with shuffles)"
                    .into(),
            ))
        }
        Covers::Layers if v.material == 0 => fail("the plan read no material layer"),
        _ => Ok(()),
    }
}

/// The checks a case asks for besides the bound: the conventions of degenerate
/// pixels, and the independent formula.
fn check_beyond_bound(input: &Input, image: &Image, r: &Reference) -> Result<(), String> {
    for &i in &input.conventions {
        for k in 0..3 {
            let (got, want) = (image.pixels[i][k] as f64, r.value[i][k]);
            if (got - want).abs() > super::CONVENTION_REL * want.abs().max(1e-3) {
                return Err(format!(
                    "pixel {i} channel {k}: {got} where the convention for degenerate \
                     vectors gives {want}"
                ));
            }
        }
    }
    if input.oracle {
        let formula = super::formula::shade(&input.scene, &input.gbuffer);
        let d = super::formula::max_rel_diff(&image.pixels, &formula);
        if d > super::formula::CONTRACT {
            return Err(format!(
                "{d:.2e} from the independent formula (the contract is {:e})",
                super::formula::CONTRACT
            ));
        }
    }
    Ok(())
}

/// The reference as an f32 evaluator must round it: a value whose whole bound
/// interval lies beyond f32's range can only be an infinity.
fn in_f32(mut r: Reference) -> Reference {
    for (v, b) in r.value.iter_mut().zip(&r.bound) {
        for k in 0..3 {
            if v[k].is_finite() && v[k].abs() - b[k] > f32::MAX as f64 {
                v[k] = f64::INFINITY.copysign(v[k]);
            }
        }
    }
    r
}

fn worst_pixel(c: &Comparison, g: &GBuffer) -> Option<WorstPixel> {
    let w = c.worst.first()?;
    let i = (w.y * g.width() + w.x) as usize;
    Some(WorstPixel {
        x: w.x,
        y: w.y,
        channel: w.channel,
        computed: w.computed,
        reference: w.reference,
        bound: w.bound,
        normal: g.normals()[i],
        position: g.positions().map(|p| p[i]),
        albedo: g.albedo().map(|a| a[i]),
    })
}

pub fn run_case(
    backend: &dyn Backend,
    driver: &str,
    case: &Case,
    probe: Option<&ProbeResult>,
) -> CaseResult {
    let start = Instant::now();
    let input = case.input();
    let mut result = CaseResult {
        name: case.name.clone(),
        family: case.family,
        term: case.term,
        device: backend.device_name(),
        driver: driver.to_string(),
        status: Status::Pass,
        worst_ratio: 0.0,
        max_abs: 0.0,
        max_rel: 0.0,
        rel_l2: 0.0,
        channels_over_bound: 0,
        class_mismatches: 0,
        worst_pixel: None,
        relies_on: case.relies_on.iter().map(|o| o.name()).collect(),
        variant: String::new(),
        lights: input.scene.lights.len(),
        pixels: input.gbuffer.pixel_count(),
        millis: 0.0,
        note: String::new(),
        comparison: None,
        gbuffer: None,
    };
    match shade(backend, &input) {
        Err(e) => {
            result.status = Status::Fail;
            result.note = format!("error: {e}");
        }
        Ok(shaded) => {
            result.variant = shaded.ran.clone();
            let r = in_f32(reference::shade(&input.scene, &input.gbuffer));
            let c = compare::compare(&shaded.image, &r);
            result.worst_ratio = if c.class_mismatches > 0 {
                f64::INFINITY
            } else {
                c.max_bound_ratio
            };
            result.max_abs = c.max_abs_err;
            result.max_rel = c.max_rel_err;
            result.rel_l2 = c.rel_l2_err;
            result.channels_over_bound = c.channels_over_bound;
            result.class_mismatches = c.class_mismatches;
            result.worst_pixel = worst_pixel(&c, &input.gbuffer);
            if !c.within_tolerance() {
                result.status = Status::Fail;
                result.note = format!(
                    "{} channels over the bound, {} NaN/Inf class mismatches",
                    c.channels_over_bound, c.class_mismatches
                );
                let broken: Vec<&str> = probe
                    .map(|p| p.broken(&case.relies_on).map(|o| o.op.name()).collect())
                    .unwrap_or_default();
                if !broken.is_empty() {
                    result.status = Status::QualityWarning;
                    result.note += &format!(
                        "; relies on {}, whose rule this device breaks (see the probe)",
                        broken.join(", ")
                    );
                }
            } else if let Err(why) = check_beyond_bound(&input, &shaded.image, &r) {
                result.status = Status::Fail;
                result.note = why;
            } else if let Err((status, why)) = check_covers(case.covers, &shaded) {
                result.status = status;
                result.note = why;
            } else if c.channels_without_bound > 0 {
                result.note = format!(
                    "{} channels without a defined bound",
                    c.channels_without_bound
                );
            }
            if result.status != Status::Pass {
                result.comparison = Some(c);
                result.gbuffer = Some(input.gbuffer.clone());
            }
        }
    }
    let messages = backend.take_validation_messages();
    if !messages.is_empty() {
        result.status = Status::Fail;
        result.note = format!(
            "{} validation message(s): {}",
            messages.len(),
            messages.join(" | ")
        );
    }
    result.millis = start.elapsed().as_secs_f64() * 1e3;
    result
}

/// Per device and term class, the worst ratio among the cases that passed.
pub fn tightness(results: &[CaseResult]) -> Vec<Tightness> {
    let mut out: Vec<Tightness> = Vec::new();
    for r in results.iter().filter(|r| r.status == Status::Pass) {
        match out
            .iter_mut()
            .find(|t| t.device == r.device && t.term == r.term)
        {
            Some(t) if t.worst_ratio >= r.worst_ratio => {}
            Some(t) => {
                t.worst_ratio = r.worst_ratio;
                t.case = r.name.clone();
            }
            None => out.push(Tightness {
                device: r.device.clone(),
                term: r.term,
                worst_ratio: r.worst_ratio,
                case: r.name.clone(),
            }),
        }
    }
    out.sort_by(|a, b| (&a.device, a.term).cmp(&(&b.device, b.term)));
    out
}
