//! The calibration fit on synthetic corner sets (issue 11's targets, small sizes): a known
//! WAF camera, boards over the whole 120° field (some partly outside it), exact or noisy
//! corners; and the degenerate sets that must fail with a clear error.

use fovea::calib::fit::synthetic::{views, Placement};
use fovea::calib::fit::{calibrate, evaluate, FitError, FitOptions, ViewStatus};
use fovea::calib::{Calibration, Chessboard};
use fovea::model::{Camera, WafIntrinsics};
use glam::DVec2;
use std::path::Path;

fn truth(aspect: f64) -> Camera {
    fovea::calib::fit::synthetic::example_camera(aspect).unwrap()
}

const BOARD: Chessboard = Chessboard {
    cols: 17,
    rows: 12,
    square_mm: 20.0,
};

// Large boards close to the lens, tilted up to 60°: the foreshortening that pins the
// focal scale (r(θ) to 0.2 px needs it; boards a sixth of the field across leave r(θ)
// uncertain by ~1 px at σ = 0.3 px).
const SPREAD: Placement = Placement::Spread {
    reach: 1.05,
    max_tilt_deg: 60.0,
    board_fraction: 1.2,
};

/// The error of a fit that must fail (without printing a whole fit if it succeeds).
fn fit_error(views: &[fovea::calib::fit::ViewCorners]) -> FitError {
    match calibrate(&BOARD, (1280, 960), views, &FitOptions::default(), "t") {
        Ok(fit) => panic!("the fit succeeded: RMS {} px", fit.rms_px),
        Err(e) => e,
    }
}

#[test]
fn noise_free_views_recover_every_parameter() {
    let cam = truth(1.03);
    let set = views(&cam, &BOARD, 15, SPREAD, 0.0, 3);
    assert!(
        set.views.iter().any(|v| v.detection.partial),
        "no partial board"
    );
    let fit = calibrate(&BOARD, (1280, 960), &set.views, &FitOptions::default(), "t").unwrap();
    let want = cam.waf_intrinsics().unwrap().to_array();
    let got = fit.intrinsics.to_array();
    for i in 0..6 {
        assert!(
            (got[i] - want[i]).abs() <= 1e-6 * want[i].abs(),
            "{}: {} vs {}",
            WafIntrinsics::PARAMETERS[i],
            got[i],
            want[i]
        );
    }
    assert!(fit.rms_px < 0.01, "{}", fit.rms_px);
    // θmax: the largest angle seen, near the edge of the 60° field.
    assert!(fit.largest_angle.to_degrees() > 55.0);
    assert!(fit.largest_angle.to_degrees() <= 60.0 + 1e-9);
}

#[test]
fn noisy_views_meet_the_issue_targets() {
    let cam = truth(1.0);
    let sigma = 0.3;
    let set = views(&cam, &BOARD, 16, SPREAD, sigma, 11);
    let fit = calibrate(&BOARD, (1280, 960), &set.views, &FitOptions::default(), "t").unwrap();
    let (n, p) = (fit.corners_used as f64, fit.parameters as f64);
    let expected = sigma * (2.0 - p / n).sqrt();
    println!(
        "RMS {:.4} px, expected {expected:.4} (N = {n}, P = {p}); centre error {:.3} px",
        fit.rms_px,
        (DVec2::new(fit.intrinsics.cx, fit.intrinsics.cy) - cam.centre()).length()
    );
    assert!(
        (fit.rms_px / expected - 1.0).abs() < 0.10,
        "RMS {} vs {expected}",
        fit.rms_px
    );
    let c = DVec2::new(fit.intrinsics.cx, fit.intrinsics.cy);
    assert!((c - cam.centre()).length() <= 0.3);
    let k = cam.waf_intrinsics().unwrap();
    let worst = (0..=200)
        .map(|i| {
            let t = fit.largest_angle * i as f64 / 200.0;
            (fit.intrinsics.r_px(t) - k.r_px(t)).abs()
        })
        .fold(0.0, f64::max);
    for i in 0..=10 {
        let t = fit.largest_angle * i as f64 / 10.0;
        println!(
            "θ {:.1}° error {:.3} σ {:.3}",
            t.to_degrees(),
            fit.intrinsics.r_px(t) - k.r_px(t),
            fit.r_px_std(t)
        );
    }
    println!("{:?}", fit.std);
    assert!(worst <= 0.2, "r(θ) off by {worst} px");
    // The reported standard deviations are of the size of the errors.
    let s = fit.std.values;
    assert!(s[3] > 0.0 && s[3] < 0.3 && s[0] > 0.0, "{s:?}");
    assert!(fit.views.iter().all(|v| v.status == ViewStatus::Used));
}

#[test]
fn held_aspect_stays_one_and_counts_one_parameter_less() {
    let cam = truth(1.0);
    let set = views(&cam, &BOARD, 12, SPREAD, 0.1, 5);
    let free = calibrate(&BOARD, (1280, 960), &set.views, &FitOptions::default(), "t").unwrap();
    let opts = FitOptions {
        fix_aspect: true,
        ..FitOptions::default()
    };
    let held = calibrate(&BOARD, (1280, 960), &set.views, &opts, "t").unwrap();
    assert_eq!(held.intrinsics.pixel_aspect, 1.0);
    assert_eq!(held.std.values[5], 0.0);
    assert_eq!(held.parameters + 1, free.parameters);
    assert!(held.calibration.file().fit.as_ref().unwrap().aspect_fixed);
}

#[test]
fn the_written_file_reloads_and_reproduces_the_rms() {
    let cam = truth(1.0);
    let set = views(&cam, &BOARD, 12, SPREAD, 0.3, 8);
    let fit = calibrate(&BOARD, (1280, 960), &set.views, &FitOptions::default(), "t").unwrap();
    let text = fit.calibration.to_ron();
    let back = Calibration::from_ron(&text, Path::new("fit.ron")).unwrap();
    assert_eq!(back.file(), fit.calibration.file());
    let (rms, per_view) = evaluate(&back, &BOARD, &set.views, &FitOptions::default()).unwrap();
    println!("reloaded {rms} fitted {}", fit.rms_px);
    assert!(
        (rms - fit.rms_px).abs() < 1e-6,
        "reloaded {rms} vs fitted {}",
        fit.rms_px
    );
    println!("corners used {}", fit.corners_used);
    for (v, r) in fit.views.iter().zip(&per_view) {
        println!("{} {:?} {:?} {:?}", v.name, v.status, v.rms_px, r);
    }
    for (v, r) in fit.views.iter().zip(&per_view) {
        assert!(
            (v.rms_px.unwrap_or(0.0) - r.unwrap_or(0.0)).abs() < 1e-5,
            "{}",
            v.name
        );
    }
    let q = back.file().fit.as_ref().unwrap();
    assert_eq!(q.rms_px, fit.rms_px);
    assert_eq!(q.target, "chessboard:17x12:20");
}

#[test]
fn an_outlier_view_is_dropped_and_reported() {
    let cam = truth(1.0);
    let mut set = views(&cam, &BOARD, 10, SPREAD, 0.2, 21);
    // View 4's corners are displaced by up to 3 px (a smeared or misfocused frame).
    // (A mirrored labelling would not do: it is the board seen from behind, a valid pose.)
    for (i, c) in set.views[4].detection.corners.iter_mut().enumerate() {
        let i = i as f64;
        c.pixel += DVec2::new(3.0 * i.sin(), 3.0 * (1.7 * i).cos());
    }
    let fit = calibrate(&BOARD, (1280, 960), &set.views, &FitOptions::default(), "t").unwrap();
    assert!(
        matches!(fit.views[4].status, ViewStatus::Outlier { .. }),
        "{:?}",
        fit.views[4].status
    );
    assert!(fit.views[4].rms_px.unwrap() > 1.0);
    assert!(fit.rms_px < 0.3);
    assert_eq!(
        fit.calibration.file().fit.as_ref().unwrap().views_dropped,
        1
    );
}

#[test]
fn one_view_is_too_few() {
    let cam = truth(1.0);
    let set = views(&cam, &BOARD, 1, SPREAD, 0.0, 1);
    let e = fit_error(&set.views);
    assert!(matches!(e, FitError::TooFewViews { usable: 1, .. }), "{e}");
    assert!(e.to_string().contains("at least 3"), "{e}");
}

#[test]
fn fronto_parallel_boards_at_one_distance_are_degenerate() {
    let cam = truth(1.0);
    let set = views(
        &cam,
        &BOARD,
        5,
        Placement::FrontoParallel { distance_mm: 400.0 },
        0.1,
        1,
    );
    let e = fit_error(&set.views);
    assert!(matches!(e, FitError::ParallelBoards { .. }), "{e}");
    assert!(e.to_string().contains("tilt the board"), "{e}");
}

#[test]
fn no_board_anywhere_is_its_own_error() {
    let cam = truth(1.0);
    let mut set = views(&cam, &BOARD, 5, SPREAD, 0.0, 1);
    for v in &mut set.views {
        v.detection.corners.clear();
    }
    let e = fit_error(&set.views);
    assert!(matches!(e, FitError::NoBoard { views: 5 }), "{e}");
}

#[test]
fn boards_only_near_the_centre_do_not_calibrate_the_periphery() {
    let cam = truth(1.0);
    let set = views(
        &cam,
        &Chessboard {
            cols: 5,
            rows: 4,
            square_mm: 10.0,
        },
        8,
        Placement::Spread {
            reach: 0.15,
            max_tilt_deg: 40.0,
            board_fraction: 0.1,
        },
        0.05,
        2,
    );
    let e = calibrate(
        &Chessboard {
            cols: 5,
            rows: 4,
            square_mm: 10.0,
        },
        (1280, 960),
        &set.views,
        &FitOptions::default(),
        "t",
    )
    .unwrap_err();
    assert!(matches!(e, FitError::NarrowField { .. }), "{e}");
}
