//! The kernels against each other, against the f64 reference, and against bad input.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

use fovea::remap::reference::{self, compare};
use fovea::remap::{
    Image, ImageMut, ImageRef, InputLayout, Interp, Lut, PixelKind, RemapError, Remapper,
};
use proptest::prelude::*;

const KERNELS: [Interp; 5] = [
    Interp::Nearest,
    Interp::BilinearF32,
    Interp::FIXED5,
    Interp::FIXED,
    Interp::Area,
];

fn pattern(w: usize, h: usize, kind: PixelKind, f: impl Fn(f64, f64, usize) -> f64) -> Image {
    let mut img = Image::new(w, h, kind).unwrap();
    let ch = kind.channels();
    for (k, px) in img.data.chunks_exact_mut(ch).enumerate() {
        let (x, y) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
        for (c, p) in px.iter_mut().enumerate() {
            *p = f(x, y, c).round().clamp(0.0, 255.0) as u8;
        }
    }
    img
}

fn remap(
    src: &Image,
    lut: &Lut,
    map: &dyn Fn(f64, f64) -> Option<[f64; 2]>,
    interp: Interp,
    fill: [u8; 3],
) -> Image {
    let s = src.as_ref();
    let plan = Remapper::new(lut, map, interp, InputLayout::of(&s), fill).unwrap();
    let mut out = Image::new(lut.out_width(), lut.out_height(), src.kind).unwrap();
    plan.run(&s, &mut out.as_mut()).unwrap();
    out
}

/// A smooth, mildly non-linear map that downsamples by up to ~3× towards the right.
fn warp(x: f64, y: f64) -> Option<[f64; 2]> {
    let u = 2.0 + x * (1.0 + x / 40.0);
    let v = 3.0 + y * 1.3 + 0.1 * x;
    (u < 140.0 && v < 100.0).then_some([u, v])
}

#[test]
fn identity_map_reproduces_the_input_exactly() {
    for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
        let src = pattern(23, 17, kind, |x, y, c| {
            (x * 7.0 + y * 13.0 + c as f64 * 50.0) % 256.0
        });
        let map = |x: f64, y: f64| Some([x, y]);
        let lut = Lut::build(23, 17, 23, 17, map).unwrap();
        for interp in KERNELS {
            let out = remap(&src, &lut, &map, interp, [9, 9, 9]);
            assert_eq!(out.data, src.data, "{interp} {kind}");
        }
    }
}

#[test]
fn integer_shift_moves_pixels_and_fills_the_rest() {
    let src = pattern(20, 10, PixelKind::Gray8, |x, y, _| x * 10.0 + y);
    let map = |x: f64, y: f64| Some([x + 3.0, y - 2.0]);
    let lut = Lut::build(20, 10, 20, 10, map).unwrap();
    for interp in [
        Interp::Nearest,
        Interp::BilinearF32,
        Interp::FIXED,
        Interp::FIXED5,
    ] {
        let out = remap(&src, &lut, &map, interp, [7; 3]);
        for j in 0..10usize {
            for i in 0..20usize {
                let got = out.data[j * 20 + i];
                let (si, sj) = (i as i64 + 3, j as i64 - 2);
                let want = if (0..20).contains(&si) && (0..10).contains(&sj) {
                    src.data[sj as usize * 20 + si as usize]
                } else {
                    7
                };
                assert_eq!(got, want, "{interp} at ({i}, {j})");
            }
        }
    }
}

#[test]
fn constant_input_stays_constant_inside_for_every_kernel() {
    let src = pattern(150, 110, PixelKind::Rgb8, |_, _, c| [200.0, 17.0, 96.0][c]);
    let lut = Lut::build(60, 40, 150, 110, warp).unwrap();
    for interp in KERNELS {
        let out = remap(&src, &lut, &warp, interp, [0; 3]);
        for j in 0..40 {
            for i in 0..60 {
                let inside = |i: usize, j: usize| {
                    lut.get(i, j)
                        .is_some_and(|[u, v]| u > 1.0 && v > 1.0 && u < 149.0 && v < 109.0)
                };
                // Pixels whose footprint (neighbours included) lies inside the input.
                if !(i > 0 && j > 0 && inside(i, j) && inside(i - 1, j - 1) && inside(i + 1, j + 1))
                {
                    continue;
                }
                let k = (j * 60 + i) * 3;
                assert_eq!(
                    &out.data[k..k + 3],
                    &[200, 17, 96],
                    "{interp} at ({i}, {j})"
                );
            }
        }
    }
}

/// The bounds the benchmark's targets rest on, on a smooth input: every interpolating
/// kernel within a few grey levels of the f64 reference, 10-bit fixed point within one
/// grey level of f32 bilinear, OpenCV-precision (5-bit) fixed point within 3.
#[test]
fn kernels_agree_with_the_reference_within_stated_bounds() {
    for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
        let src = pattern(150, 110, kind, |x, y, c| {
            128.0 + 90.0 * ((x / 9.0).sin() * (y / 7.0 + c as f64).cos())
        });
        let lut = Lut::build(60, 40, 150, 110, warp).unwrap();
        let (reference, valid) = reference::render(&src.as_ref(), &lut, &warp, [0; 3]).unwrap();
        // Away from the rim of the map, where area and reference both average in the fill
        // value, each with its own sample count.
        let valid: Vec<bool> = (0..valid.len())
            .map(|k| {
                let (i, j) = ((k % 60) as i64, (k / 60) as i64);
                valid[k]
                    && (-1..=1).all(|dj| {
                        (-1..=1).all(|di| {
                            let (a, b) = (i + di, j + dj);
                            a >= 0 && b >= 0 && lut.get(a as usize, b as usize).is_some()
                        })
                    })
            })
            .collect();
        let f32_out = remap(&src, &lut, &warp, Interp::BilinearF32, [0; 3]);
        let bounds = [
            (Interp::BilinearF32, 3, 0),
            (Interp::FIXED, 3, 1),
            (Interp::FIXED5, 4, 3),
            (Interp::Area, 2, 255),
        ];
        for (interp, vs_ref, vs_f32) in bounds {
            let out = remap(&src, &lut, &warp, interp, [0; 3]);
            let e = compare(&out, &reference, Some(&valid)).unwrap();
            assert!(e.max_abs <= vs_ref, "{interp} {kind}: {e:?}");
            let d = compare(&out, &f32_out, None).unwrap();
            assert!(d.max_abs <= vs_f32, "{interp} {kind} vs f32: {d:?}");
        }
    }
}

/// Where the map downsamples, point sampling aliases a detailed input and area averaging
/// does not.
#[test]
fn area_removes_aliasing_where_the_map_downsamples() {
    for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
        let src = pattern(150, 110, kind, |x, y, c| {
            let h = (x as u64 * 7919 + y as u64 * 104729 + c as u64 * 31).wrapping_mul(2654435761);
            ((h >> 7) % 256) as f64
        });
        let lut = Lut::build(60, 40, 150, 110, warp).unwrap();
        let (reference, _) = reference::render(&src.as_ref(), &lut, &warp, [0; 3]).unwrap();
        let f32_out = remap(&src, &lut, &warp, Interp::BilinearF32, [0; 3]);
        let area = remap(&src, &lut, &warp, Interp::Area, [0; 3]);
        let down = reference::downsampled_mask(&lut, 2.0);
        let a = compare(&area, &reference, Some(&down)).unwrap();
        let b = compare(&f32_out, &reference, Some(&down)).unwrap();
        assert!(a.pixels > 100);
        assert!(
            a.psnr_db.unwrap_or(99.0) > b.psnr_db.unwrap_or(99.0) + 6.0,
            "{a:?} {b:?}"
        );
    }
}

#[test]
fn lut_precision_and_opencv_convention() {
    let lut = Lut::build(4, 3, 1280, 960, |x, y| Some([x * 300.0 + 0.123456789, y])).unwrap();
    let (mx, my) = lut.opencv_maps();
    assert!((f64::from(mx[1]) - (1.5 * 300.0 + 0.123456789 - 0.5)).abs() < 1e-4);
    assert_eq!(my[4], 1.0);
    let p = lut.precision(10);
    assert!(p.f32_max_px < 1e-4 && p.f32_max_px > 0.0);
    assert!(p.fixed_max_px <= 0.5 / 1024.0 + 1e-12);
    assert!(lut.precision(5).fixed_max_px <= 0.5 / 32.0 + 1e-12);
}

#[test]
fn empty_tiny_and_huge_sizes_are_typed_errors_not_panics() {
    let id = |x: f64, y: f64| Some([x, y]);
    assert!(matches!(
        Lut::build(0, 5, 5, 5, id),
        Err(RemapError::Empty { .. })
    ));
    assert!(matches!(
        Lut::build(5, 5, 5, 0, id),
        Err(RemapError::Empty { .. })
    ));
    assert!(matches!(
        Lut::build(1 << 17, 1, 5, 5, id),
        Err(RemapError::TooLarge { .. })
    ));
    assert!(matches!(
        Lut::build(60_000, 60_000, 5, 5, id),
        Err(RemapError::TooLarge { .. })
    ));
    assert!(matches!(
        Image::new(usize::MAX, 2, PixelKind::Rgb8),
        Err(RemapError::TooLarge { .. })
    ));
    assert!(matches!(
        ImageRef::packed(&[0u8; 5], 3, 2, PixelKind::Gray8),
        Err(RemapError::BufferSize { .. })
    ));
    let mut small = [0u8; 2];
    assert!(ImageMut::new(&mut small, 2, 2, PixelKind::Gray8).is_err());
    // A 1×1 input: every bilinear neighbourhood is an edge case.
    let src = Image::from_vec(vec![100], 1, 1, PixelKind::Gray8).unwrap();
    let map = |x: f64, y: f64| Some([x * 0.37 - 0.2, y * 0.41 - 0.1]);
    let lut = Lut::build(4, 4, 1, 1, map).unwrap();
    for interp in KERNELS {
        let out = remap(&src, &lut, &map, interp, [0; 3]);
        assert_eq!(out.data.len(), 16, "{interp}");
    }
    // Positions far off the image, NaN and infinities are "outside".
    let wild = |x: f64, _y: f64| match x as i64 {
        0 => Some([f64::NAN, 1.0]),
        1 => Some([f64::INFINITY, 0.0]),
        2 => Some([-1e300, 1e300]),
        _ => None,
    };
    let lut = Lut::build(4, 1, 1, 1, wild).unwrap();
    for interp in KERNELS {
        assert_eq!(
            *remap(&src, &lut, &wild, interp, [5; 3]).data,
            [5u8; 4],
            "{interp}"
        );
    }
    // A frame of another layout is refused, not read out of bounds.
    let plan = Remapper::new(
        &lut,
        &wild,
        Interp::FIXED,
        InputLayout::packed(1, 1, PixelKind::Gray8),
        [0; 3],
    )
    .unwrap();
    let other = Image::new(2, 1, PixelKind::Gray8).unwrap();
    let mut out = Image::new(4, 1, PixelKind::Gray8).unwrap();
    assert!(matches!(
        plan.run(&other.as_ref(), &mut out.as_mut()),
        Err(RemapError::LayoutMismatch { .. })
    ));
    let mut wrong_out = Image::new(4, 1, PixelKind::Rgb8).unwrap();
    assert!(plan.run(&src.as_ref(), &mut wrong_out.as_mut()).is_err());
    assert!(matches!(
        fovea::remap::FixedPlan::new(
            &lut,
            InputLayout::packed(1, 1, PixelKind::Gray8),
            11,
            [0; 3]
        ),
        Err(RemapError::InvalidParameter { .. })
    ));
}

#[test]
fn strided_input_is_sampled_like_packed_input() {
    let packed = pattern(10, 6, PixelKind::Rgb8, |x, y, c| {
        x * 20.0 + y * 3.0 + c as f64
    });
    let stride = 10 * 3 + 5;
    let mut padded = vec![0u8; stride * 6];
    for j in 0..6 {
        padded[j * stride..j * stride + 30].copy_from_slice(&packed.data[j * 30..j * 30 + 30]);
    }
    let map = |x: f64, y: f64| Some([x * 0.9 + 0.3, y * 0.8 + 0.4]);
    let lut = Lut::build(10, 6, 10, 6, map).unwrap();
    let src = ImageRef::new(&padded, 10, 6, stride, PixelKind::Rgb8).unwrap();
    for interp in KERNELS {
        let plan = Remapper::new(&lut, &map, interp, InputLayout::of(&src), [0; 3]).unwrap();
        let mut out = Image::new(10, 6, PixelKind::Rgb8).unwrap();
        plan.run(&src, &mut out.as_mut()).unwrap();
        assert_eq!(out, remap(&packed, &lut, &map, interp, [0; 3]), "{interp}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Random affine maps and random images: 10-bit fixed point is within one grey level
    /// of f32 bilinear everywhere (edges included), and nearest reads the pixel that
    /// contains the position.
    #[test]
    fn fixed_point_tracks_f32_bilinear(
        a in -2.0f64..2.0, b in -2.0f64..2.0, c in -2.0f64..2.0, d in -2.0f64..2.0,
        tx in -5.0f64..25.0, ty in -5.0f64..25.0, seed in 0u64..1000, rgb in any::<bool>(),
    ) {
        let kind = if rgb { PixelKind::Rgb8 } else { PixelKind::Gray8 };
        let src = pattern(21, 19, kind, |x, y, ch| {
            let h = (x as u64 * 31 + y as u64 * 17 + ch as u64 * 7 + seed).wrapping_mul(2654435761);
            (h % 256) as f64
        });
        let map = move |x: f64, y: f64| Some([a * x + b * y + tx, c * x + d * y + ty]);
        let lut = Lut::build(16, 12, 21, 19, map).unwrap();
        let f32_out = remap(&src, &lut, &map, Interp::BilinearF32, [3, 4, 5]);
        let fixed = remap(&src, &lut, &map, Interp::FIXED, [3, 4, 5]);
        prop_assert!(compare(&fixed, &f32_out, None).unwrap().max_abs <= 1);
        let near = remap(&src, &lut, &map, Interp::Nearest, [3, 4, 5]);
        let ch = kind.channels();
        for j in 0..12 {
            for i in 0..16 {
                let [u, v] = map(i as f64 + 0.5, j as f64 + 0.5).unwrap();
                let (x, y) = (u.floor(), v.floor());
                let k = (j * 16 + i) * ch;
                if x >= 0.0 && y >= 0.0 && x < 21.0 && y < 19.0 {
                    let o = (y as usize * 21 + x as usize) * ch;
                    prop_assert_eq!(&near.data[k..k + ch], &src.data[o..o + ch]);
                } else {
                    prop_assert_eq!(&near.data[k..k + ch], &[3u8, 4, 5][..ch]);
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// The area kernel's quantised weights sum exactly: a constant input stays constant
    /// wherever the footprint lies inside the input, for any scale up to 6× down.
    #[test]
    fn area_keeps_constants_exact(
        sx in 0.3f64..6.0, sy in 0.3f64..6.0, shear in -1.0f64..1.0, value in 0u8..=255,
    ) {
        let src = pattern(200, 200, PixelKind::Gray8, |_, _, _| f64::from(value));
        let map = move |x: f64, y: f64| Some([3.0 + x * sx + shear * y, 3.0 + y * sy]);
        let lut = Lut::build(24, 24, 200, 200, map).unwrap();
        let out = remap(&src, &lut, &map, Interp::Area, [0; 3]);
        for j in 1..23 {
            for i in 1..23 {
                let inside = |i: usize, j: usize| {
                    lut.get(i, j).is_some_and(|[u, v]| u > 1.0 && v > 1.0 && u < 199.0 && v < 199.0)
                };
                if inside(i, j) && inside(i + 1, j + 1) && inside(i - 1, j - 1) && inside(i + 1, j - 1) && inside(i - 1, j + 1) {
                    prop_assert_eq!(out.data[j * 24 + i], value);
                }
            }
        }
    }
}

/// Integer downsampling by 4 is the exact 4 × 4 box mean (sub-samples land on pixel
/// centres), including the footprint that reaches the last byte of the frame
/// (regression: a bounds proof sized for Rgb8 once skipped every area row of such a Gray8
/// plan).
#[test]
fn area_is_the_box_mean_for_integer_downsampling() {
    for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
        let ch = kind.channels();
        let src = pattern(12, 12, kind, |x, y, c| {
            ((x as u64 * 37 + y as u64 * 101 + c as u64 * 7) % 251) as f64
        });
        let map = |x: f64, y: f64| Some([x * 4.0, y * 4.0]);
        let lut = Lut::build(3, 3, 12, 12, map).unwrap();
        let area = remap(&src, &lut, &map, Interp::Area, [0; 3]);
        for j in 0..3 {
            for i in 0..3 {
                for c in 0..ch {
                    let mut sum = 0u32;
                    for y in 4 * j..4 * j + 4 {
                        for x in 4 * i..4 * i + 4 {
                            sum += u32::from(src.data[(y * 12 + x) * ch + c]);
                        }
                    }
                    let want = (f64::from(sum) / 16.0).round() as i32;
                    let got = i32::from(area.data[(j * 3 + i) * ch + c]);
                    assert!(
                        (got - want).abs() <= 1,
                        "{kind} ({i}, {j}) c{c}: {got} vs {want}"
                    );
                }
            }
        }
    }
}

/// A map that downsamples everywhere it shows the input gives an area plan without a
/// bilinear base: the pixels it does not show are still the fill value (also over a
/// reused output buffer), the others the box mean, Gray8 and Rgb8 (the Rgb8 rows read
/// 8 bytes per tap pair when the frame leaves room, 6 at its very end).
#[test]
fn area_without_a_base_fills_what_the_map_does_not_show() {
    // 19 × 3 < 60 leaves room past the last pair; 8 × 3 = 24 reaches the frame's end.
    for (w, h, n) in [(60, 60, 19), (24, 24, 8)] {
        for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
            let ch = kind.channels();
            let src = pattern(w, h, kind, |x, y, c| {
                ((x as u64 * 37 + y as u64 * 101 + c as u64 * 7) % 251) as f64
            });
            let (ow, oh) = (n, n);
            let map = |x: f64, y: f64| (x + y > 3.0).then_some([x * 3.0, y * 3.0]);
            let lut = Lut::build(ow, oh, w, h, map).unwrap();
            let s = src.as_ref();
            let fill = [7, 8, 9];
            let plan = Remapper::new(&lut, &map, Interp::Area, InputLayout::of(&s), fill).unwrap();
            let mut out = Image::new(ow, oh, kind).unwrap();
            out.data.fill(200);
            plan.run(&s, &mut out.as_mut()).unwrap();
            for j in 0..oh {
                for i in 0..ow {
                    for (c, &f) in fill.iter().enumerate().take(ch) {
                        let got = i32::from(out.data[(j * ow + i) * ch + c]);
                        if lut.get(i, j).is_none() {
                            assert_eq!(got, i32::from(f), "{kind} ({i}, {j})");
                            continue;
                        }
                        if i + j < 3 {
                            continue; // the footprint reaches into the part not shown
                        }
                        let mut sum = 0u32;
                        for y in 3 * j..3 * j + 3 {
                            for x in 3 * i..3 * i + 3 {
                                sum += u32::from(src.data[(y * w + x) * ch + c]);
                            }
                        }
                        let want = (f64::from(sum) / 9.0).round() as i32;
                        assert!(
                            (got - want).abs() <= 1,
                            "{kind} ({i}, {j}) c{c}: {got} vs {want}"
                        );
                    }
                }
            }
        }
    }
}

/// The fixed-point bilinear value of output pixel `m` of `lut`, computed pixel by pixel
/// from the LUT with nothing precomputed: the exact arithmetic `FixedPlan` promises
/// (one rounding to `bits` fraction bits, two horizontal lerps, a vertical one, one
/// rounding shift; neighbours off the input are the fill value).
/// Every pixel of `out` is what [`fixed_reference`] gives for its LUT position.
fn assert_is_fixed_reference(
    out: &Image,
    lut: &Lut,
    img: &Image,
    bits: u32,
    fill: [u8; 3],
    what: impl Fn(usize) -> String,
) {
    let ch = out.kind.channels();
    let mut want = vec![0u8; ch];
    for (i, (got, p)) in out.data.chunks_exact(ch).zip(lut.positions()).enumerate() {
        fixed_reference(img, *p, bits, fill, &mut want);
        assert_eq!(got, &want[..], "{}", what(i));
    }
}

fn fixed_reference(src: &Image, p: [f64; 2], bits: u32, fill: [u8; 3], out: &mut [u8]) {
    let ch = src.kind.channels();
    let (w, h) = (src.width as i64, src.height as i64);
    if p[0].is_nan() {
        out.copy_from_slice(&fill[..ch]);
        return;
    }
    let scale = f64::from(1u32 << bits);
    let (qx, qy) = (
        ((p[0] - 0.5) * scale).round(),
        ((p[1] - 0.5) * scale).round(),
    );
    if !(qx.abs() < 1e15 && qy.abs() < 1e15) {
        out.copy_from_slice(&fill[..ch]);
        return;
    }
    let (qx, qy) = (qx as i64, qy as i64);
    let (x0, y0) = (qx >> bits, qy >> bits);
    if !(x0 >= -1 && y0 >= -1 && x0 < w && y0 < h) {
        out.copy_from_slice(&fill[..ch]);
        return;
    }
    let mask = (1i64 << bits) - 1;
    let (fx, fy) = ((qx & mask) as i32, (qy & mask) as i32);
    for (c, o) in out.iter_mut().enumerate() {
        let px = |x: i64, y: i64| -> i32 {
            if x >= 0 && y >= 0 && x < w && y < h {
                i32::from(src.data[(y * w + x) as usize * ch + c])
            } else {
                i32::from(fill[c])
            }
        };
        let (p00, p01, p10, p11) = (
            px(x0, y0),
            px(x0 + 1, y0),
            px(x0, y0 + 1),
            px(x0 + 1, y0 + 1),
        );
        let top = (p00 << bits) + (p01 - p00) * fx;
        let bot = (p10 << bits) + (p11 - p10) * fx;
        *o = (((top << bits) + (bot - top) * fy + (1 << (2 * bits - 1))) >> (2 * bits)) as u8;
    }
}

/// Whatever order a plan walks its output in (row by row, or in tiles for views whose
/// rows cross the input, such as the polar view), every pixel of every default view is the
/// fixed-point formula's value, bit for bit, in both pixel kinds and at both precisions.
#[test]
fn fixed_point_plans_are_bit_exact_on_every_default_view() {
    use fovea::calib::Calibration;
    use fovea::view::{View, ViewConfig};
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, std::path::Path::new("example-waf.ron")).unwrap();
    for (w, h) in [(320, 240), (640, 480)] {
        let cam = calib.for_frame(w, h).unwrap().camera();
        let rgb = pattern(w as usize, h as usize, PixelKind::Rgb8, |x, y, c| {
            128.0 + 100.0 * ((x * 0.37 + c as f64).sin() * (y * 0.23).cos())
        });
        let fill = [7, 70, 170];
        for spec in &ViewConfig::default().views {
            let view = View::new(spec, &cam).unwrap();
            let lut = view.lut().unwrap();
            for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
                let img = rgb.to_kind(kind);
                let src = img.as_ref();
                for bits in [5, 10] {
                    let plan = view
                        .remapper(
                            &lut,
                            Interp::Fixed { frac_bits: bits },
                            InputLayout::of(&src),
                            fill,
                        )
                        .unwrap();
                    let mut out = Image::new(view.width(), view.height(), kind).unwrap();
                    plan.run(&src, &mut out.as_mut()).unwrap();
                    assert_is_fixed_reference(&out, &lut, &img, bits, fill, |i| {
                        format!(
                            "{w}x{h} {} {kind} fixed{bits}: pixel {i} ({}, {})",
                            view.name(),
                            i % view.width(),
                            i / view.width()
                        )
                    });
                }
            }
        }
    }
}

/// The polar view (rows are rings, crossing every input row) is walked in tiles at the
/// benchmark's sizes; views whose rows follow the input's rows keep the row-major walk.
#[test]
fn fixed_point_plans_tile_the_views_whose_rows_cross_the_input() {
    use fovea::calib::Calibration;
    use fovea::remap::Walk;
    use fovea::view::{View, ViewConfig};
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, std::path::Path::new("example-waf.ron")).unwrap();
    for (w, h) in [(640, 480), (1280, 960)] {
        let cam = calib.for_frame(w, h).unwrap().camera();
        for spec in &ViewConfig::default().views {
            let view = View::new(spec, &cam).unwrap();
            let lut = view.lut().unwrap();
            for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
                let layout = InputLayout::packed(w as usize, h as usize, kind);
                let Remapper::Fixed(plan) =
                    view.remapper(&lut, Interp::FIXED, layout, [0; 3]).unwrap()
                else {
                    panic!("not a fixed plan");
                };
                eprintln!("{w}x{h} {kind} {}: {:?}", view.name(), plan.walk());
                match view.name() {
                    "polar" => assert_ne!(plan.walk(), Walk::Rows, "{w}x{h} {kind} polar"),
                    "fovea" | "rf" => assert_eq!(plan.walk(), Walk::Rows, "{w}x{h} {kind}"),
                    _ => {}
                }
            }
        }
    }
}

/// Where consecutive output pixels read far-apart inputs (more than a plan's per-pixel
/// step can hold, so runs restart) or have no source at all, every pixel is still the
/// fixed-point formula's value, bit for bit, in every walk.
#[test]
fn fixed_point_is_bit_exact_where_sources_jump() {
    use fovea::remap::{FixedPlan, Walk};
    type Map = fn(f64, f64) -> Option<[f64; 2]>;
    let maps: [(&str, Map); 3] = [
        ("scrambled", |x, y| {
            let (i, j) = (x as u64, y as u64);
            Some([
                ((i * 37 + j * 11) % 150) as f64 + 0.3,
                ((j * 53 + i * 7) % 110) as f64 - 0.4,
            ])
        }),
        ("strided", |x, y| {
            Some([x * 33.0 % 151.0 - 0.7, y * 40.0 % 111.0])
        }),
        ("holes", |x, y| {
            (!(x as u64 + 2 * y as u64).is_multiple_of(3))
                .then_some([140.0 - x * 2.9, y * 2.2 - 0.3])
        }),
    ];
    for (name, map) in maps {
        let lut = Lut::build(64, 48, 150, 110, map).unwrap();
        for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
            let img = pattern(150, 110, kind, |x, y, c| {
                ((x as u64 * 7919 + y as u64 * 104729 + c as u64 * 31) % 256) as f64
            });
            let src = img.as_ref();
            let fill = [7, 70, 170];
            for bits in [5, 10] {
                for walk in Walk::CANDIDATES {
                    let plan = FixedPlan::with_walk(&lut, InputLayout::of(&src), bits, fill, walk)
                        .unwrap();
                    let mut out = Image::new(64, 48, kind).unwrap();
                    plan.run(&src, &mut out.as_mut()).unwrap();
                    assert_is_fixed_reference(&out, &lut, &img, bits, fill, |i| {
                        format!("{name} {kind} fixed{bits} {walk:?} pixel {i}")
                    });
                }
            }
        }
    }
}
