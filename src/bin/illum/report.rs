//! `conform`'s report: the summary text and the files of `--report DIR`.

use std::fmt::Write;
use std::path::Path;

use anyhow::{Context, Result};

use illum::compare::{self, Comparison};
use illum::{io, GBuffer, Run};

use crate::common;

pub fn summary_text(c: &Comparison, run: &Run, g: &GBuffer) -> String {
    summary_text_for(c, &run.device, &common::variant_name(run), g)
}

/// As [`summary_text`], for a run known by its device and variant names (the suite's
/// cases).
pub fn summary_text_for(c: &Comparison, device: &str, variant: &str, g: &GBuffer) -> String {
    let d = g.diagnostics();
    let mut s = String::new();
    let _ = writeln!(s, "device:          {device}");
    let _ = writeln!(
        s,
        "image:           {}x{} ({} background, {} invalid, {} non-unit normals)",
        g.width(),
        g.height(),
        d.background_pixels,
        d.invalid_pixels,
        d.non_unit_normals
    );
    let _ = writeln!(s, "variant:         {variant}");
    let _ = writeln!(s, "max abs error:   {:.3e}", c.max_abs_err);
    let _ = writeln!(s, "max rel error:   {:.3e}", c.max_rel_err);
    let _ = writeln!(s, "rel L2 error:    {:.3e}", c.rel_l2_err);
    let _ = writeln!(
        s,
        "tolerance:       per-channel derived bound (largest {:.3e}); worst error/bound = {:.3}",
        c.max_bound, c.max_bound_ratio
    );
    // A channel whose bound gave up is neither a pass the bound vouches for nor a
    // failure: said on the verdict's line, only where there is one.
    let unbounded = if c.channels_without_bound > 0 {
        format!(
            ", {} channels without a defined bound",
            c.channels_without_bound
        )
    } else {
        String::new()
    };
    let _ = writeln!(
        s,
        "result:          {} ({} channels over the bound, {} NaN/Inf class mismatches{unbounded})",
        if c.within_tolerance() { "PASS" } else { "FAIL" },
        c.channels_over_bound,
        c.class_mismatches
    );
    for (k, w) in c.worst.iter().take(5).enumerate() {
        let i = (w.y * g.width() + w.x) as usize;
        let pos = g.positions().map(|p| p[i]);
        let _ = writeln!(
            s,
            "worst #{}: pixel ({}, {}) channel {}: gpu {:.7e} ref {:.7e} err {:.2e} bound {:.2e}; N {:?} P {:?}",
            k + 1,
            w.x,
            w.y,
            ["R", "G", "B"][w.channel],
            w.computed,
            w.reference,
            w.abs_err,
            w.bound,
            g.normals()[i],
            pos
        );
    }
    s
}

/// Stages summary.txt, report.json, heatmap.png, heatmap.svg, histogram.svg and
/// mask.png in `dir` (created if missing), for the caller to commit.
/// The files [`stage`] writes into a report folder.
pub const FILES: [&str; 6] = [
    "summary.txt",
    "report.json",
    "heatmap.png",
    "heatmap.svg",
    "histogram.svg",
    "mask.png",
];

pub fn stage(dir: &Path, c: &Comparison, summary: &str, g: &GBuffer) -> Result<io::Outputs> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut outputs = io::Outputs::new();
    outputs.text(&dir.join("summary.txt"), summary)?;
    outputs.text(&dir.join("report.json"), &serde_json::to_string_pretty(c)?)?;
    let heat = compare::heatmap(c, g.width(), g.height());
    outputs.rgb8(&dir.join("heatmap.png"), g.width(), g.height(), &heat)?;
    outputs.text(
        &dir.join("heatmap.svg"),
        &heatmap_svg(g.width(), g.height(), "heatmap.png"),
    )?;
    outputs.text(&dir.join("histogram.svg"), &histogram_svg(c))?;
    common::stage_mask(&mut outputs, &dir.join("mask.png"), g)?;
    Ok(outputs)
}

/// An SVG page showing `heatmap.png` with its colour legend.
fn heatmap_svg(width: u32, height: u32, png_name: &str) -> String {
    let w = width.max(200);
    let bar_y = height + 16;
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{}' height='{}' font-family='sans-serif' font-size='11'>\n\
         <rect width='100%' height='100%' fill='white'/>\n\
         <image href='{png_name}' x='0' y='0' width='{width}' height='{height}' style='image-rendering:pixelated'/>\n\
         <defs><linearGradient id='within'><stop offset='0' stop-color='rgb(0,0,255)'/>\
         <stop offset='1' stop-color='rgb(255,255,0)'/></linearGradient></defs>\n",
        w + 20,
        height + 70
    );
    let bar_w = (w as f64 * 0.7).round();
    s += &format!(
        "<rect x='10' y='{bar_y}' width='{bar_w}' height='12' fill='url(#within)'/>\n\
         <rect x='{}' y='{bar_y}' width='{}' height='12' fill='rgb(255,0,0)'/>\n",
        10.0 + bar_w,
        (w as f64 * 0.2).round()
    );
    for (k, label) in ["1e-4", "1e-3", "1e-2", "1e-1", "1"].iter().enumerate() {
        let x = 10.0 + bar_w * k as f64 / 4.0;
        s += &format!(
            "<text x='{x}' y='{}' text-anchor='middle'>{label}</text>\n",
            bar_y + 26
        );
    }
    s += &format!(
        "<text x='{}' y='{}' text-anchor='middle'>over</text>\n\
         <text x='10' y='{}'>error / derived bound per pixel (log scale); black: exact or background</text>\n</svg>\n",
        10.0 + bar_w + w as f64 * 0.1,
        bar_y + 26,
        bar_y + 44
    );
    s
}

/// An SVG bar chart of [`compare::ratio_histogram`].
fn histogram_svg(c: &Comparison) -> String {
    let bins = compare::ratio_histogram(c);
    let max = bins.iter().map(|b| b.1).max().unwrap_or(0).max(1) as f64;
    let (bw, h) = (24.0, 200.0);
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{}' height='{}' font-family='sans-serif' font-size='10'>\n\
         <rect width='100%' height='100%' fill='white'/>\n\
         <text x='10' y='14' font-size='12'>pixels by log10(error / bound); the red line is the bound</text>\n",
        bins.len() as f64 * bw + 40.0,
        h + 70.0
    );
    for (k, (lo, n)) in bins.iter().enumerate() {
        let bh = if *n == 0 {
            0.0
        } else {
            ((*n as f64).ln_1p() / max.ln_1p() * h).max(1.0)
        };
        let x = 20.0 + k as f64 * bw;
        let colour = if *lo >= 0.0 {
            "rgb(220,40,40)"
        } else {
            "rgb(70,110,200)"
        };
        s += &format!(
            "<rect x='{x}' y='{}' width='{}' height='{bh}' fill='{colour}'><title>{n} pixels in [1e{lo}, 1e{})</title></rect>\n",
            30.0 + h - bh,
            bw - 2.0,
            lo + 0.5
        );
        if k % 2 == 0 {
            s += &format!("<text x='{x}' y='{}'>{lo}</text>\n", h + 44.0);
        }
    }
    let bound_x = 20.0 + 16.0 * bw;
    s += &format!(
        "<line x1='{bound_x}' y1='30' x2='{bound_x}' y2='{}' stroke='red'/>\n\
         <text x='20' y='{}'>log10(error / bound), bars on a log count scale</text>\n</svg>\n",
        30.0 + h,
        h + 60.0
    );
    s
}
