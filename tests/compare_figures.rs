//! The figures every check and report reads from `compare::compare`, on images built
//! by hand so that each expected figure is worked out here from its definition: the
//! maximum errors, the relative floor, the relative L2 error, the worst channels and
//! where they are, and the NaN, infinity and zero-bound classes.

use illum::compare::{self, RELATIVE_FLOOR, WORST_KEPT};
use illum::cpu::reference::Reference;
use illum::Image;

fn images(
    width: u32,
    got: Vec<[f32; 3]>,
    value: Vec<[f64; 3]>,
    bound: Vec<[f64; 3]>,
) -> (Image, Reference) {
    let height = got.len() as u32 / width;
    (
        Image {
            width,
            height,
            pixels: got,
        },
        Reference {
            width,
            height,
            value,
            bound,
        },
    )
}

#[test]
fn every_figure_of_a_finite_comparison() {
    // Every value is a small binary fraction, so each error below is exact.
    let (image, reference) = images(
        2,
        vec![
            [1.25, 2.0, 3.0],
            [0.0, 0.0078125, 0.0],
            [8.0, 1.0, 1.5],
            [-2.125, 0.5, 0.5],
        ],
        vec![
            [1.0, 2.0, 4.0],
            [0.0, 0.0, 0.0],
            [8.0, 1.0, 1.0],
            [-2.0, 0.5, 0.5],
        ],
        vec![
            [0.5, 0.5, 0.5],
            [0.0, 0.015625, 0.015625],
            [1.0, 1.0, 1.0],
            [0.25, 4.0, 4.0],
        ],
    );
    let c = compare::compare(&image, &reference);
    // Pixel (0, 0) channel 2 is 1 off with a bound of 0.5: the one channel over.
    assert_eq!(c.max_abs_err, 1.0);
    assert_eq!(c.max_bound_ratio, 2.0);
    assert_eq!(c.max_bound, 4.0);
    assert_eq!(c.channels_over_bound, 1);
    assert_eq!(c.class_mismatches, 0);
    assert!(!c.within_tolerance());
    // The largest relative error is at a reference of 0, taken against the floor:
    // 2^-7 / (1e-3 × the peak |reference| 8).
    let floor = RELATIVE_FLOOR * 8.0;
    assert_eq!(c.max_rel_err, 0.0078125 / floor);
    // Σ error² / Σ reference² over every channel.
    let err2 = 0.25f64.powi(2) + 1.0 + 0.0078125f64.powi(2) + 0.25 + 0.125f64.powi(2);
    let ref2 = (1.0 + 4.0 + 16.0) + (64.0 + 1.0 + 1.0) + (4.0 + 0.25 + 0.25);
    assert!(
        (c.rel_l2_err - (err2 / ref2).sqrt()).abs() < 1e-15,
        "{}",
        c.rel_l2_err
    );
    // A channel with a zero bound and no error has ratio 0; the others are 0.5.
    assert_eq!(c.ratio_map, vec![2.0, 0.5, 0.5, 0.5]);
    // The worst channels: every one with an error, the worst first, where it is.
    assert_eq!(c.worst.len(), 5);
    let w = &c.worst[0];
    assert_eq!((w.x, w.y, w.channel), (0, 0, 2));
    assert_eq!(
        (w.computed, w.reference, w.bound, w.abs_err),
        (3.0, 4.0, 0.5, 1.0)
    );
    let at: Vec<(u32, u32, usize)> = c.worst.iter().map(|w| (w.x, w.y, w.channel)).collect();
    for place in [(0, 0, 0), (1, 0, 1), (0, 1, 2), (1, 1, 0)] {
        assert!(at.contains(&place), "{place:?} missing from {at:?}");
    }
}

#[test]
fn an_exact_image_has_no_error_and_no_worst_channel() {
    let v = vec![[0.5, 1.0, 3.0], [0.0, 0.0, 0.0]];
    let (image, reference) = images(
        2,
        vec![[0.5, 1.0, 3.0], [0.0, 0.0, 0.0]],
        v,
        vec![[1e-7; 3], [0.0; 3]],
    );
    let c = compare::compare(&image, &reference);
    assert!(c.within_tolerance());
    assert_eq!(
        (
            c.max_abs_err,
            c.max_rel_err,
            c.rel_l2_err,
            c.max_bound_ratio
        ),
        (0.0, 0.0, 0.0, 0.0)
    );
    assert_eq!(c.max_bound, 1e-7);
    assert!(c.worst.is_empty());
    assert_eq!(c.ratio_map, vec![0.0, 0.0]);
}

#[test]
fn nan_infinity_and_zero_bounds_are_told_apart() {
    let (image, reference) = images(
        3,
        vec![
            [f32::NAN, 1.0, 1.0],
            [1.5, 1.0, 1.0],
            [f32::INFINITY, 1.0, 1.0],
        ],
        vec![[1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [f64::INFINITY, 1.0, 1.0]],
        vec![[1e-3; 3], [0.0; 3], [0.0; 3]],
    );
    let c = compare::compare(&image, &reference);
    // NaN against a finite value is a class mismatch; an error under a zero bound is
    // over it with an infinite ratio; +Inf against +Inf matches.
    assert_eq!(c.class_mismatches, 1);
    assert_eq!(c.channels_over_bound, 1);
    assert!(!c.within_tolerance());
    assert_eq!(c.max_bound_ratio, f64::INFINITY);
    assert_eq!(c.ratio_map, vec![f32::INFINITY, f32::INFINITY, 0.0]);
    // The infinite reference is left out of the peak, so the floor is 1e-3 × 1.
    assert_eq!(c.max_rel_err, 0.5);
    assert_eq!(c.max_abs_err, 0.5);
    // The error's share: 0.25 over the finite channels' Σ reference² (the NaN's and
    // both infinities' channels are left out).
    assert!((c.rel_l2_err - (0.25f64 / 7.0).sqrt()).abs() < 1e-15);
    let (image, reference) = images(
        1,
        vec![[0.0, 0.0, 0.0]],
        vec![[0.0, 0.0, 0.0]],
        vec![[0.0; 3]],
    );
    let c = compare::compare(&image, &reference);
    assert!(c.within_tolerance() && c.max_bound_ratio == 0.0);
    let (image, reference) = images(
        1,
        vec![[1.0, 0.0, 0.0]],
        vec![[1.0, 0.0, 0.0]],
        vec![[0.0; 3]],
    );
    assert!(compare::compare(&image, &reference).within_tolerance());
    // The L2 error is relative to the reference's, or absolute where that is 0.
    let l2 = |got: f32, want: f64| {
        let (image, reference) = images(
            1,
            vec![[got, 0.0, 0.0]],
            vec![[want, 0.0, 0.0]],
            vec![[2.0; 3]],
        );
        compare::compare(&image, &reference).rel_l2_err
    };
    assert_eq!(l2(0.25, 0.0), 0.25);
    assert_eq!(l2(0.5, 2.0), 0.75);
}

#[test]
fn the_worst_channels_are_the_largest_ratios_worst_first() {
    // Five times as many channels with an error as are kept, in no order: pixel i's
    // channel 1 has ratio ((i · 7) mod n + 1) / n.
    let n = 5 * WORST_KEPT;
    let ratio = |i: usize| ((i * 7) % n + 1) as f64 / n as f64;
    let got = (0..n)
        .map(|i| [1.0, 1.0 + ratio(i) as f32 * 0.5, 1.0])
        .collect();
    let value = vec![[1.0; 3]; n];
    let bound = vec![[0.5; 3]; n];
    let (image, reference) = images(n as u32, got, value, bound);
    let c = compare::compare(&image, &reference);
    assert_eq!(c.worst.len(), WORST_KEPT);
    let kept: Vec<f64> = c.worst.iter().map(|w| w.abs_err / w.bound).collect();
    let mut want: Vec<f64> = (0..n).map(ratio).collect();
    want.sort_by(|a, b| b.total_cmp(a));
    want.truncate(WORST_KEPT);
    for (k, w) in kept.iter().zip(&want) {
        assert!((k - w).abs() < 1e-6, "kept {kept:?}, want {want:?}");
    }
    assert_eq!(
        c.worst[0].x as usize,
        (0..n).find(|&i| ratio(i) == 1.0).unwrap()
    );
    assert_eq!(c.max_bound_ratio, kept[0]);
}
