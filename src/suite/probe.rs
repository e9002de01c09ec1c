//! The precision probe: measures, on a device, the rules [`crate::tolerance`] assumes.
//!
//! A compute shader (`shaders/probe.wgsl`) applies each operation to a sweep of inputs;
//! the host computes the exact result in f64 and the error the rule allows, and keeps
//! per operation the worst ULP error and the worst error/allowance ratio. A ratio over
//! 1 breaks the rule: the operation gets a QualityWarning, and a suite case that relies
//! on it and fails says so instead of a bare Fail.
//!
//! The allowances are the tolerance module's, not restated: `pow` is held to
//! [`tol::power`] itself, so the probe checks the very term the bound adds.

use std::sync::Arc;

use serde::Serialize;

use super::random::Rng;
use super::Status;
use crate::error::{Error, Result};
use crate::tolerance as tol;
use crate::vk::{self, BindingKind, Buffer, BufferRange, ComputePipeline, MemoryUse, Pass};

/// The probe's source.
pub const SOURCE: &str = include_str!("../../shaders/probe.wgsl");

/// An operation (or a class of behaviour) the bound relies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Op {
    Add,
    Sub,
    Mul,
    Div,
    InverseSqrt,
    Exp2,
    Log2,
    Pow,
    /// Results and inputs below the smallest normal f32: kept, or flushed to zero.
    Denormals,
    /// NaN and infinity bit patterns survive a load (the finiteness tests read bits),
    /// and a product beyond f32's range is an infinity.
    NanInf,
}

impl Op {
    pub const ALL: [Op; 10] = [
        Op::Add,
        Op::Sub,
        Op::Mul,
        Op::Div,
        Op::InverseSqrt,
        Op::Exp2,
        Op::Log2,
        Op::Pow,
        Op::Denormals,
        Op::NanInf,
    ];
    /// What every evaluation of the model relies on: the arithmetic and normalize.
    pub const BASIC: [Op; 5] = [Op::Add, Op::Sub, Op::Mul, Op::Div, Op::InverseSqrt];
    /// What a specular power or a spot exponent relies on.
    pub const POWER: [Op; 3] = [Op::Exp2, Op::Log2, Op::Pow];

    pub fn name(self) -> &'static str {
        match self {
            Op::Add => "add",
            Op::Sub => "sub",
            Op::Mul => "mul",
            Op::Div => "div",
            Op::InverseSqrt => "inverseSqrt",
            Op::Exp2 => "exp2",
            Op::Log2 => "log2",
            Op::Pow => "pow",
            Op::Denormals => "denormals",
            Op::NanInf => "nan-inf",
        }
    }

    /// The rule, as the bound uses it.
    pub fn rule(self) -> &'static str {
        match self {
            Op::Add | Op::Sub | Op::Mul => "correctly rounded (0.5 ULP)",
            Op::Div => "2.5 ULP for divisors in [2^-126, 2^126]",
            Op::InverseSqrt => "2 ULP",
            Op::Exp2 => "3 + 2|x| ULP",
            Op::Log2 => "3 ULP outside [0.5, 2], 2^-21 absolute inside",
            Op::Pow => "inherited from exp2(y·log2 x) (tolerance::power)",
            Op::Denormals => "kept or flushed to zero (2^-126 absolute)",
            Op::NanInf => "NaN/Inf bits survive loads; overflow gives infinity",
        }
    }

    /// The shader's operation code (`ops[i]` in the probe).
    fn code(self) -> u32 {
        match self {
            Op::Add => 0,
            Op::Sub => 1,
            Op::Mul | Op::Denormals => 2,
            Op::Div => 3,
            Op::InverseSqrt => 4,
            Op::Exp2 => 5,
            Op::Log2 => 6,
            Op::Pow => 7,
            Op::NanInf => 8,
        }
    }
}

/// One input of the sweep with the exact result and what the rule allows.
struct Sample {
    op: Op,
    /// The shader's operation (NanInf mixes loads and overflowing products).
    code: u32,
    x: f32,
    y: f32,
    exact: f64,
    /// Allowed |computed − exact|; for non-finite exact values, the class must match.
    allowed: f64,
    /// The ULP the error is counted in, when the rule is stated in ULPs.
    ulp: Option<f64>,
}

/// The worst sample of one operation.
#[derive(Clone, Debug, Serialize)]
pub struct Worst {
    pub x: f32,
    pub y: f32,
    pub computed: f32,
    pub exact: f64,
}

/// One operation's measurement.
#[derive(Clone, Debug, Serialize)]
pub struct OpResult {
    pub op: Op,
    pub rule: &'static str,
    pub samples: usize,
    /// The worst error in ULPs of the exact result, over the samples whose rule is
    /// stated in ULPs (`null` for the others).
    pub worst_ulp: Option<f64>,
    /// The worst error / allowance over every sample: over 1 breaks the rule.
    pub worst_ratio: f64,
    pub status: Status,
    pub worst: Option<Worst>,
    /// What a reader should know (denormals flushed, …).
    pub note: String,
}

/// The probe of one device.
#[derive(Clone, Debug, Serialize)]
pub struct ProbeResult {
    pub device: String,
    pub driver: String,
    pub ops: Vec<OpResult>,
}

impl ProbeResult {
    /// The operations among `ops` whose rule this device breaks.
    pub fn broken<'a>(&'a self, ops: &'a [Op]) -> impl Iterator<Item = &'a OpResult> + 'a {
        self.ops
            .iter()
            .filter(move |r| ops.contains(&r.op) && r.status != Status::Pass)
    }
}

/// f32's ULP at the magnitude of `v` (the subnormal spacing below the normal range).
pub fn ulp_f32(v: f64) -> f64 {
    let a = v.abs();
    if a < f32::MIN_POSITIVE as f64 {
        return 2f64.powi(-149);
    }
    2f64.powi(a.log2().floor() as i32 - 23)
}

/// A random f32 of random sign with a binary exponent in [lo, hi].
fn spread(rng: &mut Rng, lo: i32, hi: i32, signed: bool) -> f32 {
    let e = lo + rng.below((hi - lo + 1) as usize) as i32;
    let m = 1.0 + rng.unit();
    let s = if signed && rng.chance(0.5) { -1.0 } else { 1.0 };
    (s * m * 2f64.powi(e)) as f32
}

fn ulp_sample(op: Op, x: f32, y: f32, exact: f64, ulps: f64) -> Sample {
    let ulp = ulp_f32(exact);
    Sample {
        op,
        code: op.code(),
        x,
        y,
        exact,
        allowed: ulps * ulp,
        ulp: Some(ulp),
    }
}

fn arithmetic(rng: &mut Rng, out: &mut Vec<Sample>, n: usize) {
    for k in 0..n {
        let x = spread(rng, -20, 20, true);
        // Near cancellation for a quarter of the sums: the rounding matters most there.
        let y = if k % 4 == 0 {
            (-(x as f64) * (1.0 + rng.range(-1e-5, 1e-5))) as f32
        } else {
            spread(rng, -20, 20, true)
        };
        let (xd, yd) = (x as f64, y as f64);
        for (op, exact) in [(Op::Add, xd + yd), (Op::Sub, xd - yd), (Op::Mul, xd * yd)] {
            if exact != 0.0 {
                out.push(ulp_sample(op, x, y, exact, 0.5));
            }
        }
        let d = spread(rng, -60, 60, true);
        out.push(ulp_sample(Op::Div, x, d, xd / d as f64, 2.5));
        let r = spread(rng, -100, 100, false);
        out.push(ulp_sample(
            Op::InverseSqrt,
            r,
            0.0,
            1.0 / (r as f64).sqrt(),
            2.0,
        ));
    }
}

fn transcendental(rng: &mut Rng, out: &mut Vec<Sample>, n: usize) {
    for k in 0..n {
        let x = if k % 2 == 0 {
            rng.range(-100.0, 100.0) as f32
        } else {
            rng.range(-2.0, 2.0) as f32
        };
        let exact = (x as f64).exp2();
        out.push(ulp_sample(
            Op::Exp2,
            x,
            0.0,
            exact,
            3.0 + 2.0 * (x as f64).abs(),
        ));
        let l = if k % 2 == 0 {
            spread(rng, -100, 100, false)
        } else {
            rng.range(0.5, 2.0) as f32
        };
        let exact = (l as f64).log2();
        if (0.5..=2.0).contains(&l) {
            out.push(Sample {
                op: Op::Log2,
                code: Op::Log2.code(),
                x: l,
                y: 0.0,
                exact,
                allowed: tol::LOG2_ABS_ERR,
                ulp: None,
            });
        } else {
            out.push(ulp_sample(Op::Log2, l, 0.0, exact, 3.0));
        }
        // pow as the model uses it: a cosine in (0, 1], often close to 1, to a
        // shininess or spot exponent between 0.5 and 1e6.
        let s = if k % 2 == 0 {
            rng.range(0.0, 1.0).max(1e-3) as f32
        } else {
            (1.0 - 10f64.powf(rng.range(-7.0, -1.0))) as f32
        };
        let f = 10f64.powf(rng.range(-0.3, 6.0)) as f32;
        let exact = (s as f64).powf(f as f64);
        out.push(Sample {
            op: Op::Pow,
            code: Op::Pow.code(),
            x: s,
            y: f,
            exact,
            allowed: tol::power(s as f64, 0.0, f as f64),
            ulp: (exact >= f32::MIN_POSITIVE as f64).then(|| ulp_f32(exact)),
        });
    }
}

fn specials(rng: &mut Rng, out: &mut Vec<Sample>) {
    // Denormal inputs times one, and products that land below the normal range.
    for k in 0..256 {
        let bits = 1 + (rng.next_u64() % 0x7f_ffff) as u32;
        let x = f32::from_bits(bits | if k % 2 == 0 { 0 } else { 0x8000_0000 });
        let (y, exact) = if k % 3 == 0 {
            let y = 2f32.powi(-(rng.below(20) as i32) - 1);
            (y, x as f64 * y as f64)
        } else {
            (1.0, x as f64)
        };
        let tiny = spread(rng, -80, -64, true);
        for (x, y, exact) in [(x, y, exact), (tiny, tiny, tiny as f64 * tiny as f64)] {
            out.push(Sample {
                op: Op::Denormals,
                code: Op::Denormals.code(),
                x,
                y,
                exact,
                allowed: tol::FLUSH_FLOOR,
                ulp: None,
            });
        }
    }
    let loads = [
        f32::from_bits(0x7fc0_0000),
        f32::from_bits(0x7f80_0001),
        f32::from_bits(0xffc0_0001),
        f32::from_bits(0x7fff_ffff),
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
    ];
    for x in loads {
        out.push(Sample {
            op: Op::NanInf,
            code: Op::NanInf.code(),
            x,
            y: 0.0,
            exact: x as f64,
            allowed: 0.0,
            ulp: None,
        });
    }
    for (x, y) in [
        (3e38f32, 10.0f32),
        (-3e38, 10.0),
        (f32::MAX, 2.0),
        (1e30, 1e30),
    ] {
        out.push(Sample {
            op: Op::NanInf,
            code: Op::Mul.code(),
            x,
            y,
            exact: if (x < 0.0) != (y < 0.0) {
                f64::NEG_INFINITY
            } else {
                f64::INFINITY
            },
            allowed: 0.0,
            ulp: None,
        });
    }
}

/// The sweep: a fixed seed, so every device sees the same inputs.
fn samples() -> Vec<Sample> {
    let mut rng = Rng::new(0x5eed_0f0b);
    let mut out = Vec::new();
    arithmetic(&mut rng, &mut out, 2048);
    transcendental(&mut rng, &mut out, 2048);
    specials(&mut rng, &mut out);
    out
}

/// error / allowance of one sample (∞ when the class is wrong).
fn ratio(s: &Sample, got: f32) -> f64 {
    if s.op == Op::NanInf && s.code == Op::NanInf.code() {
        // A load: the bits must come back unchanged.
        return if got.to_bits() == (s.x).to_bits() {
            0.0
        } else {
            f64::INFINITY
        };
    }
    let g = got as f64;
    if !s.exact.is_finite() || !g.is_finite() {
        return if g == s.exact { 0.0 } else { f64::INFINITY };
    }
    let err = (g - s.exact).abs();
    if err == 0.0 {
        0.0
    } else if s.allowed > 0.0 {
        err / s.allowed
    } else {
        f64::INFINITY
    }
}

/// Judges the device's results against the samples, operation by operation.
fn judge(samples: &[Sample], results: &[f32]) -> Vec<OpResult> {
    Op::ALL
        .iter()
        .map(|&op| {
            let mut r = OpResult {
                op,
                rule: op.rule(),
                samples: 0,
                worst_ulp: None,
                worst_ratio: 0.0,
                status: Status::Pass,
                worst: None,
                note: String::new(),
            };
            let mut flushed = 0;
            for (s, &got) in samples.iter().zip(results).filter(|(s, _)| s.op == op) {
                r.samples += 1;
                let q = ratio(s, got);
                if let Some(ulp) = s.ulp {
                    let e = (got as f64 - s.exact).abs() / ulp;
                    let e = if e.is_nan() { f64::INFINITY } else { e };
                    r.worst_ulp = Some(r.worst_ulp.map_or(e, |w: f64| w.max(e)));
                }
                if op == Op::Denormals && got == 0.0 && s.exact != 0.0 {
                    flushed += 1;
                }
                if r.worst.is_none() || q > r.worst_ratio {
                    r.worst_ratio = q;
                    r.worst = Some(Worst {
                        x: s.x,
                        y: s.y,
                        computed: got,
                        exact: s.exact,
                    });
                }
            }
            if flushed > 0 {
                r.note = format!("{flushed} of {} results flushed to zero", r.samples);
            }
            if r.worst_ratio > 1.0 {
                r.status = Status::QualityWarning;
            }
            r
        })
        .collect()
}

/// Compiles the probe's WGSL to SPIR-V 1.3, as [`crate::shader`] compiles the model.
fn compile(source: &str) -> Result<Vec<u32>> {
    let fail = |stage: &'static str, message: String| Error::Shader {
        variant: "probe".into(),
        stage,
        message,
    };
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| fail("parse", e.emit_to_string(source)))?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::IMMEDIATES,
    )
    .validate(&module)
    .map_err(|e| fail("validate", e.emit_to_string(source)))?;
    let options = naga::back::spv::Options {
        lang_version: (1, 3),
        flags: naga::back::spv::WriterFlags::empty(),
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: "main".into(),
    };
    naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
        .map_err(|e| fail("SPIR-V output", e.to_string()))
}

/// An opened device to probe.
pub struct Probe {
    device: Arc<vk::Device>,
}

impl Probe {
    /// Opens the device `wanted` names (`--device` syntax) on an instance of its own.
    pub fn open(wanted: &str, validation: vk::Validation) -> Result<Probe> {
        let instance = vk::Instance::new(validation)?;
        Ok(Probe {
            device: vk::Device::new(instance, wanted)?,
        })
    }

    /// Takes every validation message reported on this probe's instance.
    pub fn take_validation_messages(&self) -> Vec<String> {
        self.device.instance().canary().drain()
    }

    /// Runs the sweep with the probe shader, or with `source` (another WGSL with the
    /// same interface, for testing that a broken rule is reported).
    pub fn run(&self, source: Option<&str>) -> Result<ProbeResult> {
        let samples = samples();
        let spirv = compile(source.unwrap_or(SOURCE))?;
        let kinds = [BindingKind::Storage; 4];
        let pipeline = ComputePipeline::new(&self.device, &spirv, c"main", &kinds, 16)?;
        let n = samples.len();
        let upload = |words: Vec<u32>| -> Result<Buffer> {
            let mut b = Buffer::new(&self.device, (n * 4) as u64, MemoryUse::Upload)?;
            b.bytes_mut()[..n * 4].copy_from_slice(bytemuck::cast_slice(&words));
            Ok(b)
        };
        let xs = upload(samples.iter().map(|s| s.x.to_bits()).collect())?;
        let ys = upload(samples.iter().map(|s| s.y.to_bits()).collect())?;
        let ops = upload(samples.iter().map(|s| s.code).collect())?;
        let out = Buffer::new(&self.device, (n * 4) as u64, MemoryUse::Readback)?;
        let push: Vec<u8> = bytemuck::cast_slice(&[n as u32, 0, 0, 0]).to_vec();
        let pass = Pass {
            bindings: [&xs, &ys, &ops, &out]
                .into_iter()
                .map(|b| BufferRange::whole(b).into())
                .collect(),
            push,
            groups: n.div_ceil(crate::shader::WORKGROUP_SIZE as usize) as u32,
        };
        vk::run(&pipeline, std::slice::from_ref(&pass))?;
        let results: Vec<f32> = out.bytes()[..n * 4]
            .chunks_exact(4)
            .map(|b| f32::from_bits(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            .collect();
        let info = self.device.info();
        Ok(ProbeResult {
            device: info.name.clone(),
            driver: info.driver.clone(),
            ops: judge(&samples, &results),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tolerance::U;

    #[test]
    fn exact_host_results_pass_and_off_by_a_rule_warns() {
        // The judge itself, without a device: the correctly rounded f32 results pass;
        // a result 3 ULP off in every add breaks "correctly rounded".
        let samples = samples();
        let host: Vec<f32> = samples
            .iter()
            .map(|s| if s.code == 8 { s.x } else { s.exact as f32 })
            .collect();
        for r in judge(&samples, &host) {
            assert_eq!(r.status, Status::Pass, "{:?}: {}", r.op, r.worst_ratio);
            assert!(r.samples > 0, "{:?} has no samples", r.op);
        }
        let off: Vec<f32> = samples
            .iter()
            .zip(&host)
            .map(|(s, &h)| {
                if s.op == Op::Add {
                    (h as f64 + 3.0 * ulp_f32(s.exact)) as f32
                } else {
                    h
                }
            })
            .collect();
        let judged = judge(&samples, &off);
        let add = judged.iter().find(|r| r.op == Op::Add).unwrap();
        assert_eq!(add.status, Status::QualityWarning);
        assert!(add.worst_ulp.unwrap() >= 2.5, "{:?}", add.worst_ulp);
        assert!(judged
            .iter()
            .filter(|r| r.op != Op::Add)
            .all(|r| r.status == Status::Pass));
        // The unit roundoff the allowances are built on is f32's.
        assert_eq!(U, 2f64.powi(-24));
    }
}
