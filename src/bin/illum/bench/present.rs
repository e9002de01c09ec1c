//! How `illum bench` presents its rows: Markdown tables, scaling fits, the Pareto
//! front and the error-against-time plot.

use super::measure::{Machine, Row, Variant};

/// Least-squares slope of log(y) against log(x): how cost grows with work.
pub fn fitted_exponent(points: &[(f64, f64)]) -> f64 {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = pts.len() as f64;
    if n < 2.0 {
        return f64::NAN;
    }
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let var: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    cov / var
}

/// Rows on the Pareto front of (time, max relative error, relative-L2 error): no
/// other row is at least as good in all three and better in one, among rows of one
/// backend that shade the same image (size, light count, image class). Rows that ran
/// the same shader variant (`default` and the scheme it picked) are two measurements
/// of one configuration: neither counts against the other.
pub fn pareto(rows: &[Row]) -> Vec<bool> {
    let class = |r: &Row| Variant::parse(&r.variant).map(Variant::image_class);
    rows.iter()
        .map(|a| {
            !rows.iter().any(|b| {
                b.backend == a.backend
                    && b.shader_variant != a.shader_variant
                    && b.width == a.width
                    && b.height == a.height
                    && b.lights == a.lights
                    && class(b) == class(a)
                    && b.ms <= a.ms
                    && b.max_rel_err <= a.max_rel_err
                    && b.rel_l2_err <= a.rel_l2_err
                    && (b.ms < a.ms || b.max_rel_err < a.max_rel_err || b.rel_l2_err < a.rel_l2_err)
            })
        })
        .collect()
}

/// The table as Markdown.
pub fn markdown(rows: &[Row], machine: &Machine) -> String {
    let front = pareto(rows);
    let mut s = format!(
        "Machine: {} threads, f32 FMA peak {:.0} GFLOP/s (measured), memory copy {:.1} GB/s.\n\n\
         | variant | backend | size | lights | ms (median) | spread | total ms | pixel-lights/s | % FMA peak | max rel err | rel L2 err | Pareto |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
        machine.threads, machine.fma_gflops, machine.memory_gbps
    );
    for (r, f) in rows.iter().zip(front) {
        s += &format!(
            "| {} | {:?} | {}x{} | {} | {:.1} | {:.1}–{:.1} | {:.1} | {:.0} M | {:.1} | {:.1e} | {:.1e} | {} |\n",
            r.variant,
            r.backend,
            r.width,
            r.height,
            r.lights,
            r.ms,
            r.ms_min,
            r.ms_max,
            r.total_ms,
            r.pixel_lights_per_s / 1e6,
            100.0 * r.fraction_of_fma_peak,
            r.max_rel_err,
            r.rel_l2_err,
            if f { "yes" } else { "" }
        );
    }
    let scaling = scaling_markdown(rows);
    if scaling.lines().count() > 2 {
        s += "\nScaling (time ∝ work^exponent):\n\n";
        s += &scaling;
    }
    s
}

/// How time grows with pixels (same light count) and with lights (same size): the
/// least-squares exponent of each group of two or more rows.
pub fn scaling_markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| variant | backend | grows with | held fixed | points | fitted exponent |\n|---|---|---|---|---|---|\n",
    );
    let mut seen = Vec::new();
    for r in rows {
        let by_pixels: Vec<(f64, f64)> = rows
            .iter()
            .filter(|o| o.variant == r.variant && o.backend == r.backend && o.lights == r.lights)
            .map(|o| ((o.width * o.height) as f64, o.ms))
            .collect();
        let key = (r.variant.clone(), r.backend, "pixels", r.lights as u64);
        if by_pixels.len() >= 2 && !seen.contains(&key) {
            s += &format!(
                "| {} | {:?} | pixels | {} lights | {} | {:.2} |\n",
                r.variant,
                r.backend,
                r.lights,
                by_pixels.len(),
                fitted_exponent(&by_pixels)
            );
            seen.push(key);
        }
        let by_lights: Vec<(f64, f64)> = rows
            .iter()
            .filter(|o| {
                o.variant == r.variant
                    && o.backend == r.backend
                    && o.width == r.width
                    && o.height == r.height
            })
            .map(|o| (o.lights as f64, o.ms))
            .collect();
        let key = (
            r.variant.clone(),
            r.backend,
            "lights",
            (r.width * r.height) as u64,
        );
        if by_lights.len() >= 2 && !seen.contains(&key) {
            s += &format!(
                "| {} | {:?} | lights | {}x{} | {} | {:.2} |\n",
                r.variant,
                r.backend,
                r.width,
                r.height,
                by_lights.len(),
                fitted_exponent(&by_lights)
            );
            seen.push(key);
        }
    }
    s
}

/// Error against time, log–log, one SVG; Pareto-front points ringed.
pub fn plot_svg(rows: &[Row]) -> String {
    let (w, h, pad) = (720.0, 480.0, 60.0);
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.ms.max(1e-3), r.max_rel_err.max(1e-9)))
        .collect();
    let (x0, x1) = pts.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.0.log10()), b.max(p.0.log10()))
    });
    let (y0, y1) = pts.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.1.log10()), b.max(p.1.log10()))
    });
    let (x0, x1) = (x0.floor(), x1.ceil().max(x0.floor() + 1.0));
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let sx = |v: f64| pad + (v.log10() - x0) / (x1 - x0) * (w - 2.0 * pad);
    let sy = |v: f64| h - pad - (v.log10() - y0) / (y1 - y0) * (h - 2.0 * pad);
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' font-family='sans-serif' font-size='11'>\n\
         <rect width='100%' height='100%' fill='white'/>\n\
         <text x='{pad}' y='20' font-size='13'>max relative error vs compute time (log–log); ringed: Pareto front per size and light count</text>\n"
    );
    for e in (x0 as i32)..=(x1 as i32) {
        let x = sx(10f64.powi(e));
        s += &format!("<line x1='{x}' y1='{pad}' x2='{x}' y2='{}' stroke='#ddd'/><text x='{x}' y='{}' text-anchor='middle'>1e{e} ms</text>\n", h - pad, h - pad + 16.0);
    }
    for e in (y0 as i32)..=(y1 as i32) {
        let y = sy(10f64.powi(e));
        s += &format!("<line x1='{pad}' y1='{y}' x2='{}' y2='{y}' stroke='#ddd'/><text x='{}' y='{y}' text-anchor='end'>1e{e}</text>\n", w - pad, pad - 4.0);
    }
    let palette = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
        "#bcbd22", "#17becf",
    ];
    let front = pareto(rows);
    for ((r, p), f) in rows.iter().zip(&pts).zip(front) {
        let k = Variant::parse(&r.variant).map_or(0, |v| {
            Variant::all().iter().position(|&x| x == v).unwrap_or(0)
        });
        let colour = palette[k % palette.len()];
        let (x, y) = (sx(p.0), sy(p.1));
        s += &format!(
            "<circle cx='{x}' cy='{y}' r='4' fill='{colour}'><title>{} {:?} {}x{} {} lights: {:.1} ms, {:.1e}</title></circle>\n",
            r.variant, r.backend, r.width, r.height, r.lights, r.ms, r.max_rel_err
        );
        if f {
            s += &format!("<circle cx='{x}' cy='{y}' r='7' fill='none' stroke='black'/>\n");
        }
    }
    for (k, v) in Variant::all().iter().enumerate() {
        let y = pad + 14.0 * k as f64;
        s += &format!(
            "<circle cx='{}' cy='{}' r='4' fill='{}'/><text x='{}' y='{}'>{}</text>\n",
            w - pad - 120.0,
            y - 4.0,
            palette[k % palette.len()],
            w - pad - 110.0,
            y,
            v.name()
        );
    }
    s + "</svg>\n"
}
