//! The conformance suite (`illum conform --suite`) on the test device: it passes the
//! real shader, fails every shader mutant, reports broken precision rules as
//! QualityWarnings, and its bounds are tight where the cases are built to be.

mod common;

use std::time::Instant;

use common::mutants::{Breaks, MUTANTS};
use common::{gpu, gpu_with, test_device};
use illum::compare;
use illum::cpu::reference;
use illum::gpu::{Gpu, GpuOptions, Validation};
use illum::suite::tight::{self, LightKind};
use illum::suite::{self, Case, CaseResult, Op, Probe, ProbeResult, Status, Term};
use illum::{FastCpu, Plan, PlanOptions, SumScheme};

fn probe() -> ProbeResult {
    probe_with(None)
}

fn probe_with(source: Option<&str>) -> ProbeResult {
    let p = Probe::open(&test_device(), Validation::Required).expect("probe device");
    let result = p.run(source).expect("probe run");
    let messages = p.take_validation_messages();
    assert!(messages.is_empty(), "probe: {messages:?}");
    result
}

/// The suite on the GPU itself (not through the test wrapper), so that a validation
/// message fails the case it came from.
fn run_on(gpu: &Gpu, cases: &[Case], probe: Option<&ProbeResult>) -> Vec<CaseResult> {
    suite::run_cases(gpu, &gpu.info().driver, cases, probe)
}

fn failures(results: &[CaseResult]) -> Vec<String> {
    results
        .iter()
        .filter(|r| r.status != Status::Pass)
        .map(|r| format!("{} {:?} {}: {}", r.name, r.status, r.worst_ratio, r.note))
        .collect()
}

#[test]
fn the_whole_suite_passes_on_the_test_device_within_a_minute() {
    let start = Instant::now();
    let gpu = gpu();
    let probe = probe();
    for op in &probe.ops {
        assert!(op.samples > 0, "{:?} has no samples", op.op);
        assert_eq!(op.status, Status::Pass, "{op:?}");
    }
    let cases = suite::cases();
    let mut names = std::collections::HashSet::new();
    for c in &cases {
        assert!(names.insert(c.name.clone()), "duplicate case {}", c.name);
    }
    let results = run_on(&gpu, &cases, Some(&probe));
    let bad = failures(&results);
    assert!(
        bad.is_empty(),
        "{} cases did not pass:\n{}",
        bad.len(),
        bad.join("\n")
    );
    let seconds = start.elapsed().as_secs_f64();
    eprintln!("{} cases and the probe in {seconds:.1} s", cases.len());
    assert!(seconds < 60.0, "the suite took {seconds:.1} s");
    // Every family the suite promises, and a figure for every term class.
    for family in [
        "options",
        "lights",
        "opengl",
        "materials",
        "culling",
        "stiff",
        "many",
        "tight",
    ] {
        assert!(
            results.iter().any(|r| r.family == family),
            "no {family} case"
        );
    }
    let t = suite::tightness(&results);
    for term in Term::ALL {
        assert!(
            t.iter().any(|x| x.term == term),
            "no tightness figure for {term:?}"
        );
    }
    // The log serialises (non-finite ratios become null).
    serde_json::to_string(&results).unwrap();
}

#[test]
fn the_suite_fails_every_shader_mutant() {
    let cases = suite::cases();
    for m in &MUTANTS {
        let mutant = gpu_with(GpuOptions {
            shader_source: Some(m.source()),
            // Below 16 lights the host path writes the one-at-a-time loop out: its
            // mutants need the loop itself, as a renderer's recorded frames run it.
            unrolled_loops: m.breaks != Breaks::Each,
            ..Default::default()
        });
        let results = run_on(&mutant, &cases, None);
        let failed: Vec<&CaseResult> = results
            .iter()
            .filter(|r| r.status == Status::Fail)
            .collect();
        for r in &failed {
            // A real miss of the bound, not an error or a validation message.
            assert!(
                r.channels_over_bound + r.class_mismatches > 0,
                "{}: {} failed for another reason: {}",
                m.name,
                r.name,
                r.note
            );
        }
        assert!(
            results.iter().all(|r| r.status != Status::QualityWarning),
            "{}: no probe, so no QualityWarning",
            m.name
        );
        eprintln!(
            "{}: {} of {} cases fail",
            m.name,
            failed.len(),
            results.len()
        );
        assert!(
            !failed.is_empty(),
            "{}: the suite passed the mutant",
            m.name
        );
        if m.breaks == Breaks::Grouped {
            assert!(
                failed
                    .iter()
                    .any(|r| r.name == "options/grouped-light-loop"),
                "{}: the grouped-loop case passed",
                m.name
            );
        }
    }
}

#[test]
fn a_device_that_breaks_a_rule_gets_quality_warnings_naming_it() {
    // A probe whose additions are 4 ULP off: the probe warns on `add`, and the cases
    // that then miss their bound (a mutant shader stands in for the broken adder)
    // name the rule instead of failing.
    let sloppy = suite::probe::SOURCE.replace(
        "case 0u: { r = x + y; }",
        "case 0u: { r = (x + y) * 1.0000005; }",
    );
    assert_ne!(
        sloppy,
        suite::probe::SOURCE,
        "the probe edit does not apply"
    );
    let broken = probe_with(Some(&sloppy));
    for op in &broken.ops {
        let want = if op.op == Op::Add {
            Status::QualityWarning
        } else {
            Status::Pass
        };
        assert_eq!(op.status, want, "{op:?}");
    }
    let add = broken.ops.iter().find(|o| o.op == Op::Add).unwrap();
    assert!(add.worst_ulp.unwrap() > 2.0, "{add:?}");
    let mutant = gpu_with(GpuOptions {
        shader_source: Some(MUTANTS[0].source()),
        ..Default::default()
    });
    let cases = suite::filtered(Some("options/"));
    let results = run_on(&mutant, &cases, Some(&broken));
    let warned: Vec<&CaseResult> = results
        .iter()
        .filter(|r| r.status == Status::QualityWarning)
        .collect();
    assert!(!warned.is_empty(), "{:?}", failures(&results));
    assert!(results.iter().all(|r| r.status != Status::Fail));
    for r in warned {
        assert!(r.note.contains("relies on add"), "{}: {}", r.name, r.note);
    }
}

/// The ratio a tight case must reach on a device with correctly rounded `+ − ×` (the
/// constructions rely on ties rounding to even), and why. A term of the bound loosened
/// past the floor fails here; one tightened below the realised error fails the case.
const FLOORS: [(&str, f64); 5] = [
    // 499 ties, each rounding away u: (n − 1)/(n + 1 + the other terms' 35): 0.93.
    ("tight/sum-ties-plain", 0.85),
    // One ULP of the two the light-vector term allows: 0.5 at most, since the host's
    // conversions to f32 are correctly rounded (the term counts a ULP as 2u).
    ("tight/light-vector-ties", 0.45),
    // The same rounding through the reflection vector and s^4: 0.34 here.
    ("tight/specular-ties", 0.25),
    // The same rounding through cones whose spread dominates the bound: 0.18, 0.31.
    ("tight/spot-cone-ties/opengl", 0.12),
    ("tight/spot-cone-ties/gltf", 0.2),
];

#[test]
fn tight_cases_come_close_to_their_term_of_the_bound() {
    let gpu = gpu();
    let names: Vec<&str> = FLOORS.iter().map(|f| f.0).collect();
    let cases: Vec<_> = suite::cases()
        .into_iter()
        .filter(|c| names.contains(&c.name.as_str()))
        .collect();
    assert_eq!(cases.len(), FLOORS.len());
    let results = run_on(&gpu, &cases, None);
    for r in &results {
        let floor = FLOORS.iter().find(|f| f.0 == r.name).unwrap().1;
        eprintln!(
            "{}: worst error/bound {:.3} (floor {floor})",
            r.name, r.worst_ratio
        );
        assert_eq!(r.status, Status::Pass, "{}: {}", r.name, r.note);
        assert!(
            r.worst_ratio >= floor,
            "{}: {:.3} < {floor}: the bound's term is looser than it was",
            r.name,
            r.worst_ratio
        );
    }
}

/// The shader with a normalize that uses Vulkan's allowance: 6u more length error
/// than it rounds to, which the bound's 14u per normalize (7.5u for the rules, room for
/// a division) still admits. A legal device that the suite must pass.
fn worst_legal_shader() -> String {
    let exact = "let r = s * inverseSqrt(dot(s, s));";
    let source = illum::shader::SOURCE;
    assert_eq!(source.matches(exact).count(), 1, "the edit does not apply");
    // 1.00000036 is the f32 1 + 3·2^-23 = 1 + 6u.
    source.replace(exact, "let r = s * (inverseSqrt(dot(s, s)) * 1.00000036);")
}

#[test]
fn a_device_that_uses_its_normalize_allowance_passes_and_meets_the_vector_terms() {
    // Soundness for every legal device, not only an accurate one: the whole suite
    // passes. Tightness where honest rounding cannot show it: the reflection case
    // (0.05 with the real shader) reaches 0.26 of its bound.
    let sloppy = gpu_with(GpuOptions {
        shader_source: Some(worst_legal_shader()),
        ..Default::default()
    });
    let results = run_on(&sloppy, &suite::cases(), None);
    let bad = failures(&results);
    assert!(
        bad.is_empty(),
        "{} cases did not pass:\n{}",
        bad.len(),
        bad.join("\n")
    );
    let reflection = results
        .iter()
        .find(|r| r.name == "tight/reflection")
        .unwrap();
    eprintln!("tight/reflection: {:.3}", reflection.worst_ratio);
    assert!(
        reflection.worst_ratio >= 0.2,
        "tight/reflection: {:.3} < 0.2: the reflection term is looser than it was",
        reflection.worst_ratio
    );
}

#[test]
fn the_suite_passes_on_the_fast_cpu_backend_too() {
    // Same cases, same bound, no probe (the CPU's arithmetic is IEEE by construction).
    let results = suite::run_cases(&FastCpu, "", &suite::cases(), None);
    let bad = failures(&results);
    assert!(
        bad.is_empty(),
        "{} cases did not pass:\n{}",
        bad.len(),
        bad.join("\n")
    );
}

#[test]
fn compensated_sums_beat_plain_ones_on_every_backend_and_light_kind() {
    // The ties lose 499 u in plain sums; Neumaier light by light keeps every one, and
    // compensated blocks (the plan's choice here: every light is listed) all but the
    // first block's other 7: 499/7 = 71 times less.
    let gpu = gpu();
    for kind in LightKind::ALL {
        let (scene, g) = tight::sum_ties(kind, 500);
        let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new()).unwrap();
        assert_eq!(
            plan.variant().sums,
            SumScheme::CompensatedBlocks,
            "{}",
            kind.name()
        );
        assert_eq!(plan.variant().falloff, kind == LightKind::PointWithFalloff);
        let with = |sums| Plan::for_gbuffer(&scene, &g, PlanOptions::new().sums(sums)).unwrap();
        let (plain, by_light) = (with(SumScheme::Plain), with(SumScheme::Compensated));
        let r = reference::shade(&scene, &g);
        for backend in common::backends(&gpu) {
            let what = format!("{}, {}", backend.device_name(), kind.name());
            let image = |plan: &Plan| backend.shade(&scene, &g, plan).unwrap().image;
            let p = compare::compare(&image(&plain), &r);
            common::assert_within(&p, &what);
            assert!(
                p.max_bound_ratio > 0.85,
                "{what}: plain only {}",
                p.max_bound_ratio
            );
            for (plan, times) in [(&by_light, 100.0), (&plan, 50.0)] {
                let c = compare::compare(&image(plan), &r);
                common::assert_within(&c, &what);
                let sums = plan.variant().sums;
                eprintln!(
                    "{what}: max abs error {sums:?} {:.3e}, plain {:.3e}",
                    c.max_abs_err, p.max_abs_err
                );
                assert!(
                    c.max_abs_err * times < p.max_abs_err,
                    "{what}: {sums:?} {:e} vs plain {:e}",
                    c.max_abs_err,
                    p.max_abs_err
                );
            }
        }
    }
}

fn illum(args: &[&str]) -> (i32, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_illum"))
        .args(args)
        .env("ILLUM_VALIDATION", "1")
        .output()
        .expect("run illum");
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.code().unwrap_or(-1), text)
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("illum-suite-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_cli_prints_a_line_per_case_and_writes_the_json_log() {
    let dir = temp_dir("log");
    let json = dir.join("suite.json");
    let device = test_device();
    let (code, out) = illum(&[
        "conform",
        "--suite",
        "--device",
        &device,
        "--filter",
        "tight/,stiff/grazing",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains("Pass") && out.contains("tight/sum-ties-plain"),
        "{out}"
    );
    assert!(out.contains("term: worst error/bound"), "{out}");
    let log: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cases = log["cases"].as_array().unwrap();
    let expected = suite::filtered(Some("tight/,stiff/grazing")).len();
    assert!(expected > 1);
    assert_eq!(cases.len(), expected, "{log:#}");
    for c in cases {
        for key in [
            "name",
            "device",
            "driver",
            "status",
            "worst_ratio",
            "max_abs",
            "max_rel",
        ] {
            assert!(!c[key].is_null(), "{key} missing in {c:#}");
        }
        assert!(c["worst_pixel"]["normal"].is_array(), "{c:#}");
        assert_eq!(c["status"], "Pass");
    }
    let probe = log["probe"].as_array().unwrap();
    assert_eq!(probe.len(), Op::ALL.len());
    for p in probe {
        for key in ["device", "op", "rule", "worst_ratio", "status"] {
            assert!(!p[key].is_null(), "{key} missing in {p:#}");
        }
    }
    assert!(log["tightness"].as_array().unwrap().len() >= 4);
}

#[test]
fn the_cli_exits_1_on_a_wrong_shader_with_reports_and_2_on_errors() {
    let dir = temp_dir("mutant");
    let shader = dir.join("mutant.wgsl");
    std::fs::write(&shader, MUTANTS[0].source()).unwrap();
    let report = dir.join("report");
    let device = test_device();
    let (code, out) = illum(&[
        "conform",
        "--suite",
        "--device",
        &device,
        "--filter",
        "options/phong/",
        "--shader",
        shader.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("Fail"), "{out}");
    let written: Vec<_> = std::fs::read_dir(report.join("device0")).unwrap().collect();
    assert!(!written.is_empty());
    for d in written {
        let d = d.unwrap().path();
        for f in [
            "summary.txt",
            "report.json",
            "heatmap.png",
            "histogram.svg",
            "mask.png",
        ] {
            assert!(d.join(f).is_file(), "{} has no {f}", d.display());
        }
    }
    let (code, out) = illum(&[
        "conform",
        "--suite",
        "--device",
        &device,
        "--filter",
        "no-such-case",
    ]);
    assert_eq!(code, 2, "{out}");
    assert!(out.contains("no case of the suite matches"), "{out}");
    let (code, out) = illum(&["conform", "--suite", "--device", "no-such-device"]);
    assert_eq!(code, 2, "{out}");
}

#[test]
fn a_case_the_device_cannot_run_is_not_supported_rather_than_failed() {
    // Without grouped reads (as on a device without subgroup shuffles) the grouped-loop
    // case cannot test what it is for; its image is still checked.
    let gpu = gpu_with(GpuOptions {
        light_groups: false,
        ..Default::default()
    });
    let cases = suite::filtered(Some("options/grouped-light-loop"));
    assert_eq!(cases.len(), 1);
    let r = &run_on(&gpu, &cases, None)[0];
    assert_eq!(r.status, Status::NotSupported, "{}", r.note);
    assert!(r.note.contains("subgroup"), "{}", r.note);
    assert!(r.worst_ratio <= 1.0, "{}", r.worst_ratio);
}

#[test]
fn the_cli_runs_every_device_and_the_cpu_backend() {
    let (code, out) = illum(&[
        "conform",
        "--suite",
        "--device",
        "all",
        "--filter",
        "tight/sum",
    ]);
    assert_eq!(code, 0, "{out}");
    // Every device is labelled by its index in the tables.
    assert!(
        out.lines()
            .any(|l| l.starts_with("family |") && l.contains(": ")),
        "{out}"
    );
    let (code, out) = illum(&[
        "conform",
        "--suite",
        "--backend",
        "cpu",
        "--filter",
        "stiff/",
    ]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains("cpu (f32 SIMD)") && !out.contains("probe add"),
        "{out}"
    );
}
