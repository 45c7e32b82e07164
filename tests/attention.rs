//! The attention stage: detection of a patch moving in the periphery, no events without
//! one, the camera's rotation and forward motion removed, and no panic on any view.

use fovea::attention::eval::{run_case, CameraMotion, EvalConfig};
use fovea::attention::{Attention, AttentionConfig, AttentionError, PolarGrid};
use fovea::remap::{Image, ImageRef, PixelKind};
use proptest::prelude::*;

/// Small scenes: 320×240, one sample per pixel, 12 frames.
fn small() -> EvalConfig {
    EvalConfig {
        size: (320, 240),
        frames: 12,
        supersample: 1,
        ..EvalConfig::default()
    }
}

#[test]
fn a_patch_moving_sideways_is_found_within_a_few_frames_by_a_still_camera() {
    let [adwaf, pinhole] = run_case(&small(), CameraMotion::Still, true).unwrap();
    for r in [&adwaf, &pinhole] {
        assert!(r.eligible >= 10, "{r:?}");
        let first = r.first_detection.expect("detected");
        assert!(first <= 3, "{r:?}");
        assert!(r.detection_rate.unwrap() >= 0.8, "{r:?}");
        assert!(r.median_error_deg.unwrap() < 4.0, "{r:?}");
        // The event's own flow: the patch's motion, in the right direction (at this size
        // it is about half a polar-view pixel per frame: closer than "no motion", not
        // exact).
        let (err, truth) = (
            r.median_flow_error_deg.unwrap(),
            r.median_true_flow_deg.unwrap(),
        );
        assert!(truth > 0.3, "the patch moves: {r:?}");
        assert!(err < 0.8 * truth, "{r:?}");
        assert!(r.flow_phi_sign_agreement.unwrap() >= 0.8, "{r:?}");
    }
}

#[test]
fn a_still_camera_without_an_object_raises_no_event() {
    let [adwaf, pinhole] = run_case(&small(), CameraMotion::Still, false).unwrap();
    assert_eq!(adwaf.false_alarms, 0, "{adwaf:?}");
    assert_eq!(pinhole.false_alarms, 0, "{pinhole:?}");
}

#[test]
fn the_cameras_rotation_is_measured_and_removed() {
    let [adwaf, pinhole] = run_case(&small(), CameraMotion::Rotating, false).unwrap();
    // 2° per frame about the axis, measured to a tenth of a degree.
    assert!(adwaf.rotation_error_deg < 0.1, "{adwaf:?}");
    assert!(pinhole.rotation_error_deg < 0.1, "{pinhole:?}");
    assert_eq!(adwaf.false_alarms, 0, "{adwaf:?}");
}

#[test]
fn forward_motion_is_measured_as_a_uniform_scale() {
    // (Its false alarms are what `fovea experiment attention` measures, not a property.)
    for r in run_case(&small(), CameraMotion::Forward, false).unwrap() {
        let (est, truth) = r.scale;
        assert!(truth > 0.005, "{r:?}");
        assert!((est - truth).abs() < 0.2 * truth, "{r:?}");
    }
}

/// A textured polar image, rotated by `shift` columns.
fn texture(w: usize, h: usize, shift: usize) -> Vec<u8> {
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w + w - shift % w) % w, i / w);
            let v = ((x as f64 * 0.37).sin() * (y as f64 * 0.23).cos() * 90.0
                + ((x * 7 + y * 13) % 17) as f64 * 3.0)
                + 128.0;
            v.clamp(0.0, 255.0) as u8
        })
        .collect()
}

#[test]
fn a_rotated_grid_gives_the_rotation_and_no_event() {
    let grid = PolarGrid::pinhole(256, 128, 60f64.to_radians()).unwrap();
    let dphi = grid.dphi();
    let mut stage = Attention::new(grid, &AttentionConfig::default()).unwrap();
    let a = texture(256, 128, 0);
    let b = texture(256, 128, 3);
    stage
        .process(&ImageRef::packed(&a, 256, 128, PixelKind::Gray8).unwrap())
        .unwrap();
    let out = stage
        .process(&ImageRef::packed(&b, 256, 128, PixelKind::Gray8).unwrap())
        .unwrap();
    assert!(
        (out.ego.dphi - 3.0 * dphi).abs() < 0.1 * dphi,
        "{:?}",
        out.ego
    );
    assert!(out.events.is_empty(), "{:?}", out.events);
}

#[test]
fn a_frame_of_another_size_is_a_typed_error() {
    let grid = PolarGrid::pinhole(64, 32, 1.0).unwrap();
    let mut stage = Attention::new(grid, &AttentionConfig::default()).unwrap();
    let img = Image::new(65, 32, PixelKind::Gray8).unwrap();
    let e = stage.process(&img.as_ref()).unwrap_err();
    assert!(matches!(e, AttentionError::Frame { width: 65, .. }), "{e}");
    assert!(e.to_string().contains("64×32"), "{e}");
}

#[test]
fn a_cartesian_view_is_refused_with_its_name() {
    use fovea::view::{View, ViewKind, ViewSpec};
    let calib = fovea::calib::Calibration::load("calib/example-waf.ron".as_ref()).unwrap();
    let camera = calib.camera();
    let view = View::new(&ViewSpec::new(ViewKind::Fovea { size: None }), &camera).unwrap();
    let e = PolarGrid::of_view(&view).unwrap_err().to_string();
    assert!(e.contains("'fovea'") && e.contains("Polar"), "{e}");
    // The RF chip view is a polar grid (its peripheral rings).
    let rf = View::new(
        &ViewSpec::new(ViewKind::Rf {
            layout: fovea::model::RfLayout::Sandini,
            n0: 64,
        }),
        &camera,
    )
    .unwrap();
    let grid = PolarGrid::of_view(&rf).unwrap();
    let config = AttentionConfig {
        cell: [2, 4],
        ..AttentionConfig::default()
    };
    Attention::new(grid, &config).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn the_stage_never_panics_on_random_views(
        sectors in 8usize..96,
        rings in 2usize..64,
        theta_max_deg in 5.0f64..88.0,
        cell in (1usize..12, 1usize..12),
        reduce in 1usize..=2,
        seed in any::<u64>(),
        frames in 1usize..4,
        rgb in any::<bool>(),
    ) {
        let Ok(grid) = PolarGrid::pinhole(sectors, rings, theta_max_deg.to_radians()) else {
            return Ok(());
        };
        let config = AttentionConfig { cell: [cell.0, cell.1], reduce, ..AttentionConfig::default() };
        // Grids too small for a para-fovea and a periphery are refused, never a panic.
        let Ok(mut stage) = Attention::new(grid, &config) else { return Ok(()); };
        let kind = if rgb { PixelKind::Rgb8 } else { PixelKind::Gray8 };
        let mut state = seed | 1;
        for _ in 0..frames {
            let data: Vec<u8> = (0..sectors * rings * kind.channels())
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    (state >> 24) as u8
                })
                .collect();
            let img = ImageRef::packed(&data, sectors, rings, kind).unwrap();
            let out = stage.process(&img).unwrap();
            for e in out.events {
                prop_assert!(e.theta.is_finite() && e.phi.is_finite());
                prop_assert!((0.0..=1.0).contains(&e.confidence));
            }
            prop_assert!(out.ego.dphi.is_finite() && out.ego.scale.is_finite());
            for e in out.events {
                prop_assert!(e.flow_theta.is_finite() && e.flow_phi.is_finite());
                prop_assert!(e.extent_theta >= 0.0 && e.extent_phi >= 0.0);
            }
        }
    }
}

#[test]
fn most_random_grids_build_so_the_property_test_is_not_vacuous() {
    let built = (8..64)
        .filter(|&rings| {
            let grid = PolarGrid::pinhole(64, rings, 60f64.to_radians()).unwrap();
            Attention::new(grid, &AttentionConfig::default()).is_ok()
        })
        .count();
    assert!(built > 40, "{built} of 56 grids built");
}
