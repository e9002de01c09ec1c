//! Error figures of an f32 image against the f64 reference, and where it differs.

use serde::Serialize;

use crate::cpu::reference::Reference;
use crate::gbuffer::Image;
use crate::tolerance;

/// Relative errors are taken against max(|reference|, this × the image's peak), so
/// that near-black pixels do not turn rounding noise into huge relative figures.
pub const RELATIVE_FLOOR: f64 = 1e-3;

/// One pixel channel that exceeds its bound (or is among the worst).
#[derive(Clone, Debug, Serialize)]
pub struct PixelError {
    pub x: u32,
    pub y: u32,
    pub channel: usize,
    pub computed: f32,
    pub reference: f64,
    pub bound: f64,
    pub abs_err: f64,
}

/// Error statistics of one comparison.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub max_abs_err: f64,
    pub max_rel_err: f64,
    pub rel_l2_err: f64,
    /// max over channels of |computed − reference| / bound (≤ 1 means within).
    pub max_bound_ratio: f64,
    /// The largest bound anywhere (for a sense of scale).
    pub max_bound: f64,
    pub channels_over_bound: u64,
    /// NaN or infinity in one image where the other has a finite value.
    pub class_mismatches: u64,
    /// Channels where the bound gave up (it is NaN or infinite: the analysis says
    /// nothing there). Neither within nor over it, so not a failure; counted, and
    /// printed with the verdict, so that a pass over them is not mistaken for one
    /// the bound vouches for. A NaN in the image there is still a class mismatch.
    pub channels_without_bound: u64,
    /// The worst channels, worst first (at most [`WORST_KEPT`]).
    pub worst: Vec<PixelError>,
    /// Per-pixel max over channels of err/bound, row-major (for heatmaps).
    #[serde(skip)]
    pub ratio_map: Vec<f32>,
}

/// How many of the worst channels a comparison keeps.
pub const WORST_KEPT: usize = 10;

impl Comparison {
    /// True when every channel is within its derived bound.
    pub fn within_tolerance(&self) -> bool {
        self.channels_over_bound == 0 && self.class_mismatches == 0
    }
}

/// Compares `image` with `reference` channel by channel.
pub fn compare(image: &Image, reference: &Reference) -> Comparison {
    assert_eq!(
        image.pixels.len(),
        reference.value.len(),
        "image sizes differ"
    );
    let peak = reference
        .value
        .iter()
        .flatten()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let floor = (peak * RELATIVE_FLOOR).max(f64::MIN_POSITIVE);
    let mut c = Comparison {
        max_abs_err: 0.0,
        max_rel_err: 0.0,
        rel_l2_err: 0.0,
        max_bound_ratio: 0.0,
        max_bound: 0.0,
        channels_over_bound: 0,
        class_mismatches: 0,
        channels_without_bound: 0,
        worst: Vec::new(),
        ratio_map: vec![0.0; image.pixels.len()],
    };
    let (mut err2, mut ref2) = (0.0f64, 0.0f64);
    let mut candidates: Vec<(f64, PixelError)> = Vec::new();
    for (i, (px, (rv, rb))) in image
        .pixels
        .iter()
        .zip(reference.value.iter().zip(&reference.bound))
        .enumerate()
    {
        let mut pixel_ratio = 0.0f64;
        for ch in 0..3 {
            let (got, want, bound) = (px[ch], rv[ch], rb[ch]);
            if !bound.is_finite() {
                c.channels_without_bound += 1;
                if (got as f64).is_nan() && !want.is_nan() {
                    c.class_mismatches += 1;
                    pixel_ratio = f64::INFINITY;
                }
                continue;
            }
            c.max_bound = c.max_bound.max(bound);
            let ok = tolerance::within(got, want, bound);
            if !(got as f64).is_finite() || !want.is_finite() {
                if !ok {
                    c.class_mismatches += 1;
                    pixel_ratio = f64::INFINITY;
                }
                continue;
            }
            let abs = (got as f64 - want).abs();
            let ratio = if bound > 0.0 {
                abs / bound
            } else if abs == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            c.max_abs_err = c.max_abs_err.max(abs);
            c.max_rel_err = c.max_rel_err.max(abs / want.abs().max(floor));
            c.max_bound_ratio = c.max_bound_ratio.max(ratio);
            pixel_ratio = pixel_ratio.max(ratio);
            err2 += abs * abs;
            ref2 += want * want;
            if !ok {
                c.channels_over_bound += 1;
            }
            if ratio > 0.0 {
                let (x, y) = (
                    (i % image.width as usize) as u32,
                    (i / image.width as usize) as u32,
                );
                candidates.push((
                    ratio,
                    PixelError {
                        x,
                        y,
                        channel: ch,
                        computed: got,
                        reference: want,
                        bound,
                        abs_err: abs,
                    },
                ));
                if candidates.len() > 4 * WORST_KEPT {
                    keep_worst(&mut candidates);
                }
            }
        }
        c.ratio_map[i] = pixel_ratio as f32;
    }
    keep_worst(&mut candidates);
    c.worst = candidates.into_iter().map(|(_, e)| e).collect();
    c.rel_l2_err = if ref2 > 0.0 {
        (err2 / ref2).sqrt()
    } else {
        err2.sqrt()
    };
    c
}

fn keep_worst(v: &mut Vec<(f64, PixelError)>) {
    v.sort_by(|a, b| b.0.total_cmp(&a.0));
    v.truncate(WORST_KEPT);
}

/// A heatmap of err/bound per pixel, log scale from 1e-4 (black) through 1 (white
/// boundary) to ≥ 10 (red); background and exact pixels are black. Returns RGB8.
pub fn heatmap(c: &Comparison, width: u32, height: u32) -> Vec<u8> {
    let mut out = Vec::with_capacity((width * height * 3) as usize);
    for &r in &c.ratio_map {
        let px = if r <= 0.0 {
            [0, 0, 0]
        } else if r > 1.0 {
            // Over the bound: red, brighter the worse (up to 10x).
            let t = ((r as f64).log10().min(1.0)) as f32;
            [255, (80.0 * (1.0 - t)) as u8, (80.0 * (1.0 - t)) as u8]
        } else {
            // Within: blue (tiny) to yellow (at the bound), log scale over 4 decades.
            let t = (((r as f64).log10() + 4.0) / 4.0).clamp(0.0, 1.0) as f32;
            [
                (255.0 * t) as u8,
                (255.0 * t) as u8,
                (255.0 * (1.0 - t)) as u8,
            ]
        };
        out.extend_from_slice(&px);
    }
    out
}

/// Histogram of log10(err/bound) over every pixel with a non-zero error: bins of
/// half a decade from 10^-8 to 10^2 (the last bin also holds everything above).
pub fn ratio_histogram(c: &Comparison) -> Vec<(f64, u64)> {
    const LO: f64 = -8.0;
    const STEP: f64 = 0.5;
    const BINS: usize = 20;
    let mut counts = vec![0u64; BINS];
    for &r in &c.ratio_map {
        if r > 0.0 {
            let k = (((r as f64).log10() - LO) / STEP).floor();
            counts[(k.max(0.0) as usize).min(BINS - 1)] += 1;
        }
    }
    counts
        .into_iter()
        .enumerate()
        .map(|(k, n)| (LO + k as f64 * STEP, n))
        .collect()
}
