//! `illum conform --suite`: the built-in cases and the precision probe on one device or
//! on every device, with CTS-style lines, a summary table, a JSON log and reports.

use std::fmt::Write as _;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;

use illum::gpu::{Gpu, GpuOptions, Validation};
use illum::suite::{self, probe::ProbeResult, CaseResult, Probe, Status, Term, Tightness};

use crate::{common, report};

pub struct Options<'a> {
    /// The fast CPU backend instead of the GPU (no probe, no device).
    pub cpu: bool,
    /// WGSL to shade with instead of illum's shader.
    pub shader: Option<String>,
    pub device: &'a str,
    pub report: Option<&'a Path>,
    pub json: Option<&'a Path>,
    pub filter: Option<&'a str>,
}

/// One device as the log names it.
#[derive(Serialize)]
struct DeviceEntry {
    name: String,
    driver: String,
    api_version: String,
    device_type: String,
    seconds: f64,
}

/// The JSON log: one object.
#[derive(Serialize)]
struct Log<'a> {
    devices: Vec<DeviceEntry>,
    cases: &'a [CaseResult],
    probe: Vec<ProbeEntry<'a>>,
    tightness: Vec<Tightness>,
    passed: bool,
}

/// One operation of one device's probe, flat.
#[derive(Serialize)]
struct ProbeEntry<'a> {
    device: &'a str,
    driver: &'a str,
    #[serde(flatten)]
    op: &'a suite::probe::OpResult,
}

/// `--device all`: every device with a compute queue, by index; else the one named.
fn devices(wanted: &str) -> Result<Vec<String>> {
    if !wanted.trim().eq_ignore_ascii_case("all") {
        return Ok(vec![wanted.to_string()]);
    }
    let found: Vec<String> = illum::gpu::list_devices()?
        .into_iter()
        .filter(|d| d.compute)
        .map(|d| d.index.to_string())
        .collect();
    anyhow::ensure!(!found.is_empty(), "no Vulkan device with a compute queue");
    Ok(found)
}

/// One line of standard output (an error, not a panic, when it is closed).
fn line(text: &str) -> Result<()> {
    common::out(&format!("{text}\n"))
}

fn ratio_text(r: f64) -> String {
    if r.is_finite() {
        format!("{r:.3}")
    } else {
        "inf".into()
    }
}

fn status_text(s: Status) -> &'static str {
    match s {
        Status::Pass => "Pass",
        Status::Fail => "Fail",
        Status::NotSupported => "NotSupported",
        Status::QualityWarning => "QualityWarning",
    }
}

fn print_probe(p: &ProbeResult) -> Result<()> {
    for r in &p.ops {
        let ulp = r
            .worst_ulp
            .map_or("-".to_string(), |u| format!("{u:.2} ULP"));
        line(&format!(
            "  probe {:<12} {:<14} worst {:>12}  error/allowed {:>7}  rule: {}{}",
            r.op.name(),
            status_text(r.status),
            ulp,
            ratio_text(r.worst_ratio),
            r.rule,
            if r.note.is_empty() {
                String::new()
            } else {
                format!(" ({})", r.note)
            }
        ))?;
    }
    Ok(())
}

/// Runs the cases on `backend`, printing each case's line as it finishes.
fn run_cases(
    backend: &dyn illum::Backend,
    driver: &str,
    probe: Option<&ProbeResult>,
    cases: &[suite::Case],
) -> Result<Vec<CaseResult>> {
    let mut results = Vec::with_capacity(cases.len());
    for case in cases {
        let r = suite::run_case(backend, driver, case, probe);
        line(&format!(
            "  {:<14} {:>8}  {}{}",
            status_text(r.status),
            ratio_text(r.worst_ratio),
            r.name,
            if r.note.is_empty() {
                String::new()
            } else {
                format!("  ({})", r.note)
            }
        ))?;
        results.push(r);
    }
    Ok(results)
}

/// What one device (or the CPU backend) gave.
struct DeviceRun {
    entry: DeviceEntry,
    probe: Option<ProbeResult>,
    results: Vec<CaseResult>,
}

/// The probe and the cases on one GPU.
fn run_device(wanted: &str, shader: Option<&str>, cases: &[suite::Case]) -> Result<DeviceRun> {
    let start = Instant::now();
    let gpu = Gpu::new(GpuOptions {
        device: wanted.to_string(),
        shader_source: shader.map(str::to_string),
        ..Default::default()
    })
    .with_context(|| format!("opening device {wanted}"))?;
    let info = gpu.info().clone();
    line(&format!(
        "== {} ({}, driver {})",
        info.name, info.device_type, info.driver
    ))?;
    let probe_device = Probe::open(wanted, Validation::Auto)?;
    let probe = probe_device.run(None)?;
    for m in probe_device.take_validation_messages() {
        eprintln!("illum: validation (probe): {m}");
    }
    print_probe(&probe)?;
    let results = run_cases(&gpu, &info.driver, Some(&probe), cases)?;
    let entry = DeviceEntry {
        name: info.name.clone(),
        driver: info.driver.clone(),
        api_version: info.api_version.clone(),
        device_type: info.device_type.to_string(),
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok(DeviceRun {
        entry,
        probe: Some(probe),
        results,
    })
}

/// The cases on the fast CPU backend: its arithmetic is Rust's IEEE f32, so there is
/// no probe.
fn run_cpu(cases: &[suite::Case]) -> Result<DeviceRun> {
    let start = Instant::now();
    let cpu = illum::FastCpu;
    let name = illum::Backend::device_name(&cpu);
    line(&format!("== {name}"))?;
    let results = run_cases(&cpu, "", None, cases)?;
    Ok(DeviceRun {
        entry: DeviceEntry {
            name,
            driver: String::new(),
            api_version: String::new(),
            device_type: "CPU backend".into(),
            seconds: start.elapsed().as_secs_f64(),
        },
        probe: None,
        results,
    })
}

/// Rows of `label | one cell per device`, columns padded to the widest cell.
fn table(title: &str, header: &[String], rows: &[(String, Vec<String>)]) -> String {
    let mut widths: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    let label_w = rows
        .iter()
        .map(|r| r.0.chars().count())
        .chain([title.chars().count()])
        .max()
        .unwrap_or(0);
    for (_, cells) in rows {
        for (k, c) in cells.iter().enumerate() {
            widths[k] = widths[k].max(c.chars().count());
        }
    }
    let mut s = format!("{title:<label_w$}");
    let end_line = |s: &mut String| {
        let kept = s.trim_end().len();
        s.truncate(kept);
        s.push('\n');
    };
    for (h, w) in header.iter().zip(&widths) {
        let _ = write!(s, " | {h:<w$}");
    }
    end_line(&mut s);
    for (label, cells) in rows {
        let _ = write!(s, "{label:<label_w$}");
        for (c, w) in cells.iter().zip(&widths) {
            let _ = write!(s, " | {c:<w$}");
        }
        end_line(&mut s);
    }
    s
}

fn counts(results: &[&CaseResult]) -> String {
    let n = |s: Status| results.iter().filter(|r| r.status == s).count();
    let mut cell = format!("{}/{} pass", n(Status::Pass), results.len());
    for (s, tag) in [
        (Status::Fail, "fail"),
        (Status::QualityWarning, "warn"),
        (Status::NotSupported, "n/s"),
    ] {
        if n(s) > 0 {
            let _ = write!(cell, ", {} {tag}", n(s));
        }
    }
    let worst = results
        .iter()
        .filter(|r| r.status == Status::Pass)
        .map(|r| r.worst_ratio)
        .fold(0.0f64, f64::max);
    let _ = write!(cell, " (worst {})", ratio_text(worst));
    cell
}

fn summary(
    devices: &[DeviceEntry],
    probes: &[Option<ProbeResult>],
    results: &[CaseResult],
    tight: &[Tightness],
) -> String {
    let header: Vec<String> = devices.iter().map(|d| d.name.clone()).collect();
    let mut families: Vec<&str> = Vec::new();
    for r in results {
        if !families.contains(&r.family) {
            families.push(r.family);
        }
    }
    let per = |pick: &dyn Fn(&CaseResult) -> bool| -> Vec<String> {
        devices
            .iter()
            .map(|d| {
                let rs: Vec<&CaseResult> = results
                    .iter()
                    .filter(|r| r.device == d.name && pick(r))
                    .collect();
                counts(&rs)
            })
            .collect()
    };
    let mut rows: Vec<(String, Vec<String>)> = families
        .iter()
        .map(|f| (f.to_string(), per(&|r: &CaseResult| r.family == *f)))
        .collect();
    rows.push(("all".into(), per(&|_| true)));
    let mut s = table("family", &header, &rows);
    s.push('\n');
    let rows: Vec<(String, Vec<String>)> = Term::ALL
        .iter()
        .map(|t| {
            let cells = devices
                .iter()
                .map(|d| {
                    tight
                        .iter()
                        .find(|x| x.device == d.name && x.term == *t)
                        .map_or("-".into(), |x| {
                            format!("{} ({})", ratio_text(x.worst_ratio), x.case)
                        })
                })
                .collect();
            (t.name().to_string(), cells)
        })
        .collect();
    s += &table("term: worst error/bound", &header, &rows);
    if probes.iter().all(Option::is_none) {
        return s;
    }
    s.push('\n');
    let rows: Vec<(String, Vec<String>)> = suite::Op::ALL
        .iter()
        .map(|op| {
            let cells = probes
                .iter()
                .map(|p| {
                    let found = p.as_ref().and_then(|p| p.ops.iter().find(|r| r.op == *op));
                    found.map_or("-".into(), |r| {
                        let ulp = r
                            .worst_ulp
                            .map_or(String::new(), |u| format!("{u:.2} ULP, "));
                        format!(
                            "{}{}x allowed, {}",
                            ulp,
                            ratio_text(r.worst_ratio),
                            status_text(r.status)
                        )
                    })
                })
                .collect();
            (op.name().to_string(), cells)
        })
        .collect();
    s += &table("probe", &header, &rows);
    s
}

/// A folder name for a case on a device.
fn case_dir(root: &Path, device: usize, name: &str) -> std::path::PathBuf {
    let clean: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    root.join(format!("device{device}")).join(clean)
}

fn write_reports(root: &Path, devices: &[DeviceEntry], results: &[CaseResult]) -> Result<usize> {
    let mut written = 0;
    for r in results {
        let (Some(c), Some(g)) = (&r.comparison, &r.gbuffer) else {
            continue;
        };
        let index = devices.iter().position(|d| d.name == r.device).unwrap_or(0);
        let dir = case_dir(root, index, &r.name);
        let mut text = format!(
            "case:            {}\nstatus:          {}\nnote:            {}\n",
            r.name,
            status_text(r.status),
            r.note
        );
        text += &report::summary_text_for(c, &r.device, &r.variant, g);
        report::stage(&dir, c, &text, g)?.commit()?;
        written += 1;
    }
    Ok(written)
}

pub fn run(o: &Options) -> Result<ExitCode> {
    let cases = suite::filtered(o.filter);
    anyhow::ensure!(
        !cases.is_empty(),
        "no case of the suite matches {:?}",
        o.filter.unwrap_or("")
    );
    let start = Instant::now();
    let all = o.device.trim().eq_ignore_ascii_case("all");
    let runs = if o.cpu {
        vec![run_cpu(&cases)?]
    } else {
        let mut runs = Vec::new();
        for wanted in devices(o.device)? {
            let mut run = run_device(&wanted, o.shader.as_deref(), &cases)?;
            if all {
                // Two boards of one model share a name: the index tells them apart.
                run.entry.name = format!("{wanted}: {}", run.entry.name);
                if let Some(p) = &mut run.probe {
                    p.device = run.entry.name.clone();
                }
                for r in &mut run.results {
                    r.device = run.entry.name.clone();
                }
            }
            runs.push(run);
        }
        runs
    };
    let mut entries: Vec<DeviceEntry> = Vec::new();
    let mut probes = Vec::new();
    let mut results = Vec::new();
    for run in runs {
        entries.push(run.entry);
        probes.push(run.probe);
        results.extend(run.results);
    }
    let tight = suite::tightness(&results);
    line("")?;
    common::out(&summary(&entries, &probes, &results, &tight))?;
    let passed = !results.iter().any(|r| r.status == Status::Fail);
    line(&format!(
        "\n{} cases on {} device(s) in {:.1} s: {}",
        cases.len(),
        entries.len(),
        start.elapsed().as_secs_f64(),
        if passed { "PASS" } else { "FAIL" }
    ))?;
    if let Some(dir) = o.report {
        let n = write_reports(dir, &entries, &results)?;
        line(&format!("{n} report(s) written under {}", dir.display()))?;
    }
    if let Some(path) = o.json {
        let probe = probes
            .iter()
            .flatten()
            .flat_map(|p| {
                p.ops.iter().map(move |op| ProbeEntry {
                    device: &p.device,
                    driver: &p.driver,
                    op,
                })
            })
            .collect();
        let log = Log {
            devices: entries,
            cases: &results,
            probe,
            tightness: tight,
            passed,
        };
        common::write_text(path, &serde_json::to_string_pretty(&log)?)?;
    }
    Ok(if passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
