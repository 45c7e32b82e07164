//! The views land where the model says: rings on predicted rows, scale and rotation
//! invariance of the para-fovea, RF averaging, default sizes, configuration errors.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

use fovea::calib::Calibration;
use fovea::model::RadialLens;
use fovea::remap::{Image, InputLayout, Interp, PixelKind};
use fovea::view::{parse_config, Camera, View, ViewConfig, ViewError, ViewKind, ViewSpec};
use std::f64::consts::TAU;
use std::path::Path;

fn camera(w: u32, h: u32) -> Camera {
    let text = include_str!("../calib/example-waf.ron");
    let c = Calibration::from_ron(text, Path::new("example-waf.ron")).unwrap();
    c.for_frame(w, h).unwrap().camera()
}

/// Render `g(X, Y)` on the plane (X, Y = tan θ (cos φ, sin φ)) through `cam`.
fn planar(cam: &Camera, g: impl Fn(f64, f64) -> f64) -> Image {
    let (w, h) = cam.size();
    let mut img = Image::new(w, h, PixelKind::Gray8).unwrap();
    for (k, p) in img.data.iter_mut().enumerate() {
        let (u, v) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
        if let Ok((theta, phi)) = cam.unproject_angles(glam::DVec2::new(u, v)) {
            let t = theta.tan();
            *p = g(t * phi.cos(), t * phi.sin()).round().clamp(0.0, 255.0) as u8;
        }
    }
    img
}

fn run_view(view: &View<'_>, src: &Image, interp: Interp) -> Image {
    let lut = view.lut().unwrap();
    let s = src.as_ref();
    let plan = view
        .remapper(&lut, interp, InputLayout::of(&s), [0; 3])
        .unwrap();
    let mut out = Image::new(view.width(), view.height(), src.kind).unwrap();
    plan.run(&s, &mut out.as_mut()).unwrap();
    out
}

fn spec(kind: ViewKind) -> ViewSpec {
    ViewSpec::new(kind)
}

#[test]
fn default_sizes_follow_the_adwaf_density() {
    let cam = camera(640, 480);
    let model = fovea::view::AdWafParams::default().model().unwrap();
    let [r0, r1, _, _] = model.boundary_heights();
    let sizes: Vec<(String, usize, usize)> = ViewConfig::default()
        .views
        .iter()
        .map(|s| {
            let v = View::new(s, &cam).unwrap();
            (v.name().to_string(), v.width(), v.height())
        })
        .collect();
    assert_eq!(sizes[0], ("whole".into(), 512, 512));
    let f = 2 * (256.0 * r0).round() as usize;
    assert_eq!(sizes[1], ("fovea".into(), f, f));
    assert_eq!(sizes[2].2, (256.0 * (r1 - r0)).round() as usize);
    assert_eq!(sizes[2].1, (TAU * 256.0 * model.k()).round() as usize);
    assert_eq!(sizes[3].2, 256);
    assert_eq!(sizes[4].1, 64);
}

/// A thin bright ring at incident angle θ lands on the row the model predicts, in the
/// polar, para-fovea and whole views.
#[test]
fn a_ring_at_theta_lands_on_the_predicted_row() {
    let cam = camera(640, 480);
    let polar = spec(ViewKind::Polar {
        rings: None,
        sectors: Some(90),
    });
    let para = spec(ViewKind::ParaFovea {
        rings: None,
        sectors: Some(90),
    });
    for (vs, thetas) in [
        (&polar, vec![5.0, 15.0, 30.0, 50.0]),
        (&para, vec![12.0, 16.0]),
    ] {
        let view = View::new(vs, &cam).unwrap();
        for theta_deg in thetas {
            let theta: f64 = f64::to_radians(theta_deg);
            let ring = planar(&cam, |x, y| {
                let d = (x.hypot(y).atan() - theta).abs().to_degrees();
                if d < 0.25 {
                    255.0
                } else {
                    0.0
                }
            });
            let out = run_view(&view, &ring, Interp::Area);
            let w = out.width;
            let row_sum: Vec<u64> = out
                .data
                .chunks_exact(w)
                .map(|r| r.iter().map(|&p| u64::from(p)).sum())
                .collect();
            let best = (0..row_sum.len()).max_by_key(|&j| row_sum[j]).unwrap();
            let predicted = view.position(theta, 0.3).unwrap()[1];
            assert!(
                (best as f64 + 0.5 - predicted).abs() <= 1.0,
                "{} θ = {theta_deg}°: brightest row {best}, model says {predicted:.2}",
                view.name()
            );
        }
    }
    // In the whole view the ring's radius is R · r_adwaf(θ).
    let whole = View::new(&spec(ViewKind::Whole { lens: None }), &cam).unwrap();
    let model = fovea::view::AdWafParams::default().model().unwrap();
    let theta = 20f64.to_radians();
    let p = whole.position(theta, 0.0).unwrap();
    assert!((p[0] - 256.0 - 256.0 * model.r(theta).unwrap()).abs() < 1e-9);
    assert!((p[1] - 256.0).abs() < 1e-9);
    let (t, phi) = whole.ray(p[0], p[1]).unwrap();
    assert!((t - theta).abs() < 1e-12 && phi.abs() < 1e-12);
}

/// Scaling the scene by α = exp(kΔ) moves the para-fovea down by exactly k rows, and a
/// rotation by 2π m / sectors moves it right by m columns (paper Figs. 10–11). Checked on
/// the map (exact) and on images (within interpolation error).
#[test]
fn para_fovea_is_scale_and_rotation_invariant() {
    let cam = camera(640, 480);
    let view = View::new(
        &spec(ViewKind::ParaFovea {
            rings: None,
            sectors: None,
        }),
        &cam,
    )
    .unwrap();
    let model = fovea::view::AdWafParams::default().model().unwrap();
    let [t0, t1, ..] = model.boundaries();
    let rings = view.height() as f64;
    let sectors = view.width() as f64;
    let delta = (t1.tan() / t0.tan()).ln() / rings;
    let k = 7usize;
    let alpha = (k as f64 * delta).exp();
    // The map: tan θ at row y + k is α · tan θ at row y.
    for y in [0.5, 3.5, 20.25, 40.0] {
        let (a, _) = view.ray(10.5, y).unwrap();
        let (b, _) = view.ray(10.5, y + k as f64).unwrap();
        assert!((b.tan() / a.tan() - alpha).abs() < 1e-9, "row {y}");
    }
    let g = |x: f64, y: f64| {
        128.0 + 60.0 * (23.0 * x).sin() * (19.0 * y + 0.4).cos() + 40.0 * (31.0 * x.hypot(y)).sin()
    };
    let a = run_view(&view, &planar(&cam, g), Interp::BilinearF32);
    let scaled = run_view(
        &view,
        &planar(&cam, |x, y| g(x / alpha, y / alpha)),
        Interp::BilinearF32,
    );
    let w = view.width();
    let h = view.height();
    let mean_diff = |p: &Image, q: &Image, dy: usize, dx: usize| -> f64 {
        let mut s = 0.0;
        let mut n = 0.0;
        for j in 0..h - dy {
            for i in 0..w {
                let pa = p.data[j * w + i];
                let qb = q.data[(j + dy) * w + (i + dx) % w];
                s += f64::from(pa.abs_diff(qb));
                n += 1.0;
            }
        }
        s / n
    };
    let shifted = mean_diff(&a, &scaled, k, 0);
    let unshifted = mean_diff(&a, &scaled, 0, 0);
    assert!(
        shifted < 2.5 && unshifted > 4.0 * shifted,
        "shifted {shifted}, unshifted {unshifted}"
    );
    // Rotation by m sectors.
    let m = 11usize;
    let beta = TAU * m as f64 / sectors;
    let (cb, sb) = (beta.cos(), beta.sin());
    let rotated = run_view(
        &view,
        &planar(&cam, |x, y| g(cb * x + sb * y, -sb * x + cb * y)),
        Interp::BilinearF32,
    );
    let shifted = mean_diff(&a, &rotated, 0, m);
    let unshifted = mean_diff(&a, &rotated, 0, 0);
    assert!(
        shifted < 2.5 && unshifted > 4.0 * shifted,
        "shifted {shifted}, unshifted {unshifted}"
    );
}

#[test]
fn rf_view_averages_each_footprint() {
    let cam = camera(320, 240);
    let view = View::new(
        &spec(ViewKind::Rf {
            layout: fovea::model::RfLayout::Bolduc,
            n0: 32,
        }),
        &cam,
    )
    .unwrap();
    let grid = view.rf_grid().unwrap().clone();
    assert_eq!(view.height(), grid.rings.len());
    // A constant scene gives a constant chip in every RF.
    let flat = planar(&cam, |_, _| 77.0);
    let out = run_view(&view, &flat, Interp::Area);
    for (j, ring) in grid.rings.iter().enumerate() {
        for i in 0..32 {
            let v = out.data[j * 32 + i];
            if i < ring.count {
                assert_eq!(v, 77, "RF ({j}, {i})");
            } else {
                assert_eq!(v, 0, "unused column ({j}, {i})");
            }
        }
    }
    // Each RF's centre ray maps back to that RF.
    for (j, ring) in grid.rings.iter().enumerate() {
        for i in 0..ring.count {
            let (theta, phi) = view.ray(i as f64 + 0.5, j as f64 + 0.5).unwrap();
            assert!((theta - ring.theta).abs() < 1e-9);
            let p = view.position(theta, phi).unwrap();
            assert_eq!((p[0] as usize, p[1] as usize), (i, j));
        }
    }
}

#[test]
fn any_lens_can_be_the_output_of_the_whole_view() {
    let cam = camera(320, 240);
    for text in [
        "(kind: Whole(lens: Some(Fe(theta_max_deg: 60.0))))",
        "(kind: Whole(lens: Some(Phc(theta_max_deg: 60.0))))",
        "(kind: Whole(lens: Some(Lp(theta0_deg: 9.826, theta_max_deg: 60.0))))",
        "(kind: Whole(lens: Some(K(theta0_deg: 2.584, theta1_deg: 20.0, theta_max_deg: 60.0))))",
        "(kind: Whole(lens: Some(Waf(theta_max_deg: 60.0, a: (0.2646, -1.2751, 2.0)))))",
    ] {
        let cfg = parse_config(&format!("ViewConfig(views: [{text}])")).unwrap();
        let view = View::new(&cfg.views[0], &cam).unwrap();
        assert_eq!(view.width(), 512, "{text}");
        // The ray at the view's rim is θmax.
        let (t, _) = view.ray(511.5, 256.0).unwrap();
        assert!(
            (t.to_degrees() - 60.0).abs() < 1.0,
            "{text}: {}",
            t.to_degrees()
        );
    }
}

#[test]
fn configuration_parses_and_errors_have_positions() {
    let cfg = parse_config(
        "ViewConfig(views: [\n  (kind: Whole()),\n  (kind: Fovea(size: Some(200))),\n  \
         (name: Some(\"pf\"), adwaf: (c: (0.93, 0.93, 0.93, 0.93)), kind: ParaFovea()),\n  \
         (kind: Rf(layout: bolduc, n0: 48)),\n])",
    )
    .unwrap();
    assert_eq!(cfg.views.len(), 4);
    assert_eq!(cfg.views[2].name(), "pf");
    let err = parse_config("ViewConfig(views: [\n  (kind: Fovea(sise: Some(3))),\n])").unwrap_err();
    match err {
        ViewError::Parse { line, message, .. } => {
            assert_eq!(line, 2);
            assert!(message.contains("sise"), "{message}");
        }
        other => panic!("{other}"),
    }
    let cam = camera(64, 48);
    let zero = spec(ViewKind::Fovea { size: Some(0) });
    assert!(matches!(
        View::new(&zero, &cam),
        Err(ViewError::InvalidSize { .. })
    ));
    let mut bad = spec(ViewKind::Whole { lens: None });
    bad.adwaf.theta1_deg = 5.0;
    assert!(matches!(
        View::new(&bad, &cam),
        Err(ViewError::Model { .. })
    ));
    bad.adwaf.theta1_deg = 19.107;
    bad.adwaf.rmax_px = 1e9;
    assert!(matches!(
        View::new(&bad, &cam),
        Err(ViewError::InvalidSize { .. })
    ));
}

#[test]
fn tiny_and_huge_views_never_panic() {
    let cam = camera(64, 48);
    let src = planar(&cam, |x, y| 100.0 + 50.0 * x - 30.0 * y);
    let tiny = [
        ViewKind::Whole { lens: None },
        ViewKind::Fovea { size: Some(1) },
        ViewKind::ParaFovea {
            rings: Some(1),
            sectors: Some(1),
        },
        ViewKind::Polar {
            rings: Some(1),
            sectors: Some(2),
        },
        ViewKind::Rf {
            layout: fovea::model::RfLayout::Bolduc,
            n0: 4,
        },
    ];
    for kind in tiny {
        let mut s = spec(kind);
        s.adwaf.rmax_px = 0.5;
        let view = View::new(&s, &cam).unwrap();
        for interp in [
            Interp::Nearest,
            Interp::BilinearF32,
            Interp::FIXED,
            Interp::Area,
        ] {
            let out = run_view(&view, &src, interp);
            assert_eq!(out.width * out.height, view.width() * view.height());
        }
    }
    // Huge: a typed error from the spec, before anything is allocated (issue 16 item 7:
    // the LUT's own limit came only after the view was accepted).
    let huge = View::new(&spec(ViewKind::Fovea { size: Some(65_536) }), &cam);
    match huge {
        Err(e @ ViewError::TooLarge { .. }) => {
            assert!(
                e.to_string()
                    .contains(&fovea::view::MAX_VIEW_PIXELS.to_string()),
                "{e}"
            )
        }
        other => panic!("{other:?}"),
    }
    let too_big = spec(ViewKind::Polar {
        rings: Some(70_000),
        sectors: None,
    });
    assert!(matches!(
        View::new(&too_big, &cam),
        Err(ViewError::InvalidSize { .. })
    ));
}

// Issue 16: duplicate view names overwrote each other's output; names became file names
// unchecked; a view set's total size was not capped (eight 16000² fovea views were
// accepted, ~50 GB). Each is now a typed error from the specs, before any allocation.
#[test]
fn view_sets_are_checked_before_anything_is_built() {
    let dup =
        "ViewConfig(views: [(kind: Fovea()), (kind: Whole()), (kind: Fovea(size: Some(50)))])";
    match parse_config(dup) {
        Err(
            e @ ViewError::DuplicateName {
                first: 1,
                second: 3,
                ..
            },
        ) => {
            assert!(e.to_string().contains("'fovea'"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    for name in ["../../../tmp/x", "/tmp/x", "", ".hidden", "a b"] {
        let text = format!("ViewConfig(views: [(name: Some({name:?}), kind: Fovea())])");
        assert!(
            matches!(parse_config(&text), Err(ViewError::BadName { .. })),
            "{name}"
        );
    }
    let eight = (0..8)
        .map(|i| format!("(name: Some(\"f{i}\"), kind: Fovea(size: Some(4000)))"))
        .collect::<Vec<_>>()
        .join(", ");
    match parse_config(&format!("ViewConfig(views: [{eight}])")) {
        Err(e @ ViewError::SetTooLarge { views: 8, .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&fovea::view::MAX_VIEW_SET_PIXELS.to_string()),
                "{msg}"
            );
        }
        other => panic!("{other:?}"),
    }
    let one = "ViewConfig(views: [(kind: Fovea(size: Some(16000)))])";
    assert!(matches!(parse_config(one), Err(ViewError::TooLarge { .. })));
    // The default set passes, and a spec's size is known without building it.
    ViewConfig::default().validate().unwrap();
    let (w, h) = spec(ViewKind::Fovea { size: Some(300) })
        .output_size()
        .unwrap();
    assert_eq!((w, h), (300, 300));
}
