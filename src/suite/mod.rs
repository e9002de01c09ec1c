//! The conformance suite behind `illum conform --suite`: a fixed list of cases,
//! generated in code, each shaded on a device through the path users run and held
//! against the f64 reference within the derived bound, plus a precision probe of the
//! rules that bound assumes ([`probe`]).
//!
//! A case is a scene and a G-buffer, built on demand (the 10,000-light case costs
//! nothing until it runs). Each case names:
//! - its family (one file here per family), for `--filter` and the summary table;
//! - the term of the bound that dominates it ([`Term`]), so that the worst error/bound
//!   ratio per term is a tightness figure: a term loosened by orders of magnitude shows
//!   as a ratio that collapses, a term tightened below what devices do shows as Fail;
//! - the precision rules it relies on ([`probe::Op`]), so that a device that breaks one
//!   gets a QualityWarning naming it instead of a bare Fail;
//! - what it claims to cover in the plan ([`Covers`]), checked when it runs, so that a
//!   planner change cannot quietly turn a culling case into an unculled one.

pub mod adversarial;
pub mod culling;
pub mod formula;
pub mod lights;
pub mod many;
pub mod materials;
pub mod opengl;
mod options;
pub mod probe;
pub mod random;
mod run;
pub mod stiff;
pub mod tight;

use serde::Serialize;

use crate::{GBuffer, PlanOptions, Scene, SumScheme};
pub use probe::{Op, Probe, ProbeResult};
pub use run::{run_case, run_cases, tightness, CaseResult, Status, Tightness, WorstPixel};

/// The term of the bound that dominates a case's error, for the tightness figure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Term {
    /// Rounding of N·L and the diffuse products.
    Diffuse,
    /// The specular cosine's vector errors (reflection and half vectors).
    Specular,
    /// `pow` at high shininess: Vulkan's log2 allowance times f.
    Power,
    /// L = l − p for geometry far from the eye.
    LightVector,
    /// Attenuation and spot cones: the spread over the distance and cosine errors.
    Falloff,
    /// The γ(n) sum term over many lights.
    Sum,
    /// Magnitudes near f32's limits: the power-of-two prescaling and the flush floor.
    Magnitude,
    /// Pixels whose only correct value is exact (background, invalid, culled).
    Exact,
}

impl Term {
    pub const ALL: [Term; 8] = [
        Term::Diffuse,
        Term::Specular,
        Term::Power,
        Term::LightVector,
        Term::Falloff,
        Term::Sum,
        Term::Magnitude,
        Term::Exact,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Term::Diffuse => "diffuse",
            Term::Specular => "specular",
            Term::Power => "power",
            Term::LightVector => "light-vector",
            Term::Falloff => "falloff",
            Term::Sum => "sum",
            Term::Magnitude => "magnitude",
            Term::Exact => "exact",
        }
    }
}

/// How the light sums of a case are evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sums {
    /// As the plan chooses (from 16 lights compensated, by light or by block of 8).
    Planned,
    /// Plain f32 sums whatever the light count (the bound holds for them too).
    Plain,
    /// Neumaier's compensated sums, light by light, whatever the plan would choose.
    Compensated,
}

/// What a case claims to exercise; checked against the plan and the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Covers {
    Nothing,
    /// The plan must use tiled culling.
    Culled,
    /// The plan must leave lights out as out of range of the whole G-buffer.
    RangeDropped,
    /// The plan must compensate the light sums light by light.
    Compensated,
    /// The plan must compensate the light sums block by block.
    CompensatedBlocks,
    /// The shader must read lights in subgroup groups; NotSupported on devices that
    /// cannot.
    Grouped,
    /// The plan must read per-pixel material layers.
    Layers,
}

/// What a case shades, and what it is held to beyond the bound.
pub struct Input {
    pub scene: Scene,
    pub gbuffer: GBuffer,
    pub sums: Sums,
    /// Also hold the image to the independent formula ([`formula::CONTRACT`]): it
    /// catches a mistake the reference shares with the backends (for scenes whose
    /// values stay ≲ 1 and that read no material layers).
    pub oracle: bool,
    /// Pixels whose values are conventions for degenerate vectors (a pixel at a
    /// light, at the eye, E = −L under Blinn). The bound cannot hold them, since a
    /// direction from a zero vector has no error analysis, so they must equal the
    /// reference up to rounding ([`CONVENTION_REL`]).
    pub conventions: Vec<usize>,
}

/// How close a convention pixel must come to the reference, relative to
/// max(|value|, 1e-3): a few hundred f32 roundings.
pub const CONVENTION_REL: f64 = 1e-5;

impl Input {
    pub fn new(scene: Scene, gbuffer: GBuffer) -> Input {
        Input {
            scene,
            gbuffer,
            sums: Sums::Planned,
            oracle: false,
            conventions: Vec::new(),
        }
    }

    /// The plan options of the case's choice of sums (production's plan otherwise).
    pub fn plan_options(&self) -> PlanOptions {
        match self.sums {
            Sums::Planned => PlanOptions::new(),
            Sums::Plain => PlanOptions::new().sums(SumScheme::Plain),
            Sums::Compensated => PlanOptions::new().sums(SumScheme::Compensated),
        }
    }

    /// Holds the case to the independent formula too.
    pub fn with_oracle(self) -> Input {
        Input {
            oracle: true,
            ..self
        }
    }
}

type Build = Box<dyn Fn() -> Input + Send + Sync>;

/// One case of the suite.
pub struct Case {
    /// `family/what`, unique.
    pub name: String,
    pub family: &'static str,
    pub term: Term,
    /// The probe operations this case's bound relies on.
    pub relies_on: Vec<Op>,
    pub covers: Covers,
    /// Hold the case to the independent formula too ([`Input::oracle`]).
    pub oracle: bool,
    build: Build,
}

impl Case {
    pub fn new(
        family: &'static str,
        what: impl std::fmt::Display,
        term: Term,
        build: impl Fn() -> Input + Send + Sync + 'static,
    ) -> Case {
        Case {
            name: format!("{family}/{what}"),
            family,
            term,
            relies_on: Op::BASIC.to_vec(),
            covers: Covers::Nothing,
            oracle: false,
            build: Box::new(build),
        }
    }

    /// Adds probe operations this case relies on beyond [`Op::BASIC`].
    pub fn relying_on(mut self, ops: &[Op]) -> Case {
        for op in ops {
            if !self.relies_on.contains(op) {
                self.relies_on.push(*op);
            }
        }
        self
    }

    pub fn covering(mut self, covers: Covers) -> Case {
        self.covers = covers;
        self
    }

    /// Builds the case's scene and G-buffer.
    pub fn input(&self) -> Input {
        let input = (self.build)();
        Input {
            oracle: input.oracle || self.oracle,
            ..input
        }
    }
}

/// Every case of the suite, in a fixed order.
pub fn cases() -> Vec<Case> {
    let mut all = Vec::new();
    // The families of ordinary scenes (values ≲ 1, no material layers) are held to the
    // independent formula as well as to the bound.
    for mut c in [
        options::cases(),
        lights::cases(),
        opengl::cases(),
        culling::cases(),
    ]
    .into_iter()
    .flatten()
    {
        c.oracle = true;
        all.push(c);
    }
    all.extend(materials::cases());
    all.extend(stiff::cases());
    all.extend(many::cases());
    all.extend(tight::cases());
    all
}

/// The cases whose name contains `pattern` (case-insensitive); every case for `None`.
/// A pattern of several words separated by `,` keeps a case matching any of them.
pub fn filtered(pattern: Option<&str>) -> Vec<Case> {
    let Some(pattern) = pattern else {
        return cases();
    };
    let words: Vec<String> = pattern
        .split(',')
        .map(|w| w.trim().to_lowercase())
        .filter(|w| !w.is_empty())
        .collect();
    cases()
        .into_iter()
        .filter(|c| {
            let name = c.name.to_lowercase();
            words.iter().any(|w| name.contains(w.as_str()))
        })
        .collect()
}

/// A scene's G-buffer with every pixel's albedo set to one (OpenGL has no albedo).
pub(crate) fn with_albedo_one(g: &GBuffer) -> GBuffer {
    rebuilt(
        g,
        g.positions().map(|p| p.to_vec()),
        Some(vec![[1.0; 3]; g.pixel_count()]),
    )
}

/// `g` with other positions and albedo (same size, same normals, same layers).
pub(crate) fn rebuilt(
    g: &GBuffer,
    positions: Option<Vec<[f32; 3]>>,
    albedo: Option<Vec<[f32; 3]>>,
) -> GBuffer {
    GBuffer::new(
        g.width(),
        g.height(),
        g.normals().to_vec(),
        positions,
        albedo,
    )
    .and_then(|n| n.with_materials(g.materials().clone()))
    .built()
}

/// The G-buffers of the suite are built in code, their channels sized by
/// construction: a size error there is a bug in the case, not bad input.
pub(crate) trait Built {
    fn built(self) -> GBuffer;
}

impl Built for crate::Result<GBuffer> {
    #[allow(
        clippy::expect_used,
        reason = "the suite sizes every channel of its G-buffers by construction"
    )]
    fn built(self) -> GBuffer {
        self.expect("a suite case sizes its G-buffer's channels by construction")
    }
}
