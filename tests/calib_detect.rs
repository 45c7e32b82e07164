//! Chessboard detection (`fovea::calib::detect`): simulated WAF views with known corners,
//! partial boards labelled consistently with the whole board, clear errors on images with
//! no board, and no panic on any image. The full evaluation is `fovea bench detect`.
#![cfg(feature = "detect")]

use fovea::bench::detect::{load_gray, photo_sets, render_view, score, Found, Pose, View};
use fovea::calib::detect::{detect_chessboard, DetectError, MAX_SIDE};
use fovea::calib::{Calibration, Chessboard};
use proptest::prelude::*;
use std::path::Path;

const EXAMPLE: &str = include_str!("../calib/example-waf.ron");

fn calib(w: u32, h: u32) -> Calibration {
    Calibration::from_ron(EXAMPLE, Path::new("calib/example-waf.ron"))
        .unwrap()
        .for_frame(w, h)
        .unwrap()
}

fn board() -> Chessboard {
    "chessboard:9x6:5".parse().unwrap()
}

fn view(w: u32, h: u32, pose: Pose) -> View {
    render_view(&calib(w, h), &board(), &pose, 3).unwrap()
}

fn pose(theta_deg: f64, phi_deg: f64, distance: f64, tilt_deg: [f64; 2]) -> Pose {
    Pose {
        theta_deg,
        phi_deg,
        distance,
        tilt_deg,
    }
}

#[test]
fn a_board_ahead_is_found_whole_to_a_third_of_a_pixel() {
    let v = view(480, 360, pose(0.0, 0.0, 100.0, [20.0, 10.0]));
    let d = detect_chessboard(&v.gray, v.width, v.height, &board()).expect("board found");
    assert!(!d.partial);
    assert_eq!(d.corners.len(), 54);
    let (err, wrong) = score(&v, &board(), &Found::of(&d));
    assert_eq!(wrong, 0, "every label is the true corner's");
    let mut e: Vec<f64> = err.iter().map(|e| e.expect("every corner found")).collect();
    e.sort_by(f64::total_cmp);
    let (median, max) = (e[e.len() / 2], e[e.len() - 1]);
    eprintln!("board ahead: median {median:.4} px, max {max:.4} px");
    // Measured at 480×360: median 0.060 px, max 0.192 px.
    assert!(median < 0.1 && max < 0.3, "median {median} max {max}");
}

#[test]
fn boards_off_axis_are_found_with_their_true_labels() {
    // θ = 45° at 640×480 finds only 22 of 54 (the periphery is the detector's open
    // problem, README): labels are checked there, the count only at 30°.
    for p in [
        pose(30.0, 45.0, 100.0, [0.0, -20.0]),
        pose(45.0, 200.0, 90.0, [15.0, 0.0]),
    ] {
        let v = view(640, 480, p);
        let d = detect_chessboard(&v.gray, v.width, v.height, &board())
            .unwrap_or_else(|e| panic!("{}: {e}", v.name));
        let (err, wrong) = score(&v, &board(), &Found::of(&d));
        assert_eq!(wrong, 0, "{}", v.name);
        let found = err.iter().flatten().count();
        if p.theta_deg < 40.0 {
            assert!(found >= 50, "{}: {found} of 54", v.name);
        }
    }
}

#[test]
fn partial_boards_at_the_edge_are_labelled_as_the_whole_board_or_dropped() {
    // Boards cut by the image circle (θmax = 60°): every corner reported carries the
    // label of its true corner, and at least one of them is reported as partial. At
    // 1280×960: at 640×480, θ = 58°, the squares are compressed to ~3 px and the corner
    // front-end finds none.
    let mut partial = 0;
    for phi in [0.0, 90.0, 180.0, 270.0] {
        let v = view(1280, 960, pose(58.0, phi, 100.0, [0.0, 0.0]));
        let seen = v.truth.iter().flatten().count();
        match detect_chessboard(&v.gray, v.width, v.height, &board()) {
            Ok(d) => {
                let (_, wrong) = score(&v, &board(), &Found::of(&d));
                assert_eq!(wrong, 0, "{}: mislabelled corners", v.name);
                if d.partial {
                    partial += 1;
                }
                eprintln!("{}: {} of {seen} seen corners", v.name, d.corners.len());
            }
            Err(e @ (DetectError::Ambiguous { .. } | DetectError::NoBoard { .. })) => {
                eprintln!("{}: dropped ({e})", v.name)
            }
            Err(e) => panic!("{}: {e}", v.name),
        }
    }
    assert!(partial >= 1, "no partial board was labelled");
}

#[test]
fn no_board_or_a_bad_buffer_is_a_clear_error() {
    let b = board();
    let blank = vec![200u8; 320 * 240];
    let e = detect_chessboard(&blank, 320, 240, &b).unwrap_err();
    assert!(matches!(e, DetectError::NoBoard { found: 0, .. }), "{e}");
    assert!(e.to_string().contains("no chessboard:9x6:5 found"), "{e}");

    let mut state = 12345u32;
    let noise: Vec<u8> = (0..320 * 240)
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        })
        .collect();
    assert!(matches!(
        detect_chessboard(&noise, 320, 240, &b),
        Err(DetectError::NoBoard { .. } | DetectError::Ambiguous { .. })
    ));

    for (w, h, len) in [
        (0, 0, 0),
        (4, 4, 16),
        (320, 240, 100),
        (MAX_SIDE + 1, 16, (MAX_SIDE + 1) * 16),
        (usize::MAX, usize::MAX, 16),
    ] {
        let e = detect_chessboard(&vec![0u8; len], w, h, &b).unwrap_err();
        assert!(matches!(e, DetectError::ImageSize { .. }), "{w}x{h}: {e}");
        assert!(e.to_string().contains(&format!("{w}×{h}")), "{e}");
    }
}

#[test]
fn a_grid_larger_than_the_board_names_the_target() {
    let v = view(480, 360, pose(0.0, 0.0, 100.0, [0.0, 0.0]));
    let small: Chessboard = "chessboard:5x4:5".parse().unwrap();
    let e = detect_chessboard(&v.gray, v.width, v.height, &small).unwrap_err();
    assert!(matches!(e, DetectError::WrongBoard { .. }), "{e}");
    assert!(e.to_string().contains("--target"), "{e}");
}

#[test]
fn opencv_sample_photographs_are_found_whole() {
    let dir = Path::new(fovea::bench::detect::OPENCV_SAMPLES);
    let sets = photo_sets(dir);
    if sets.is_empty() {
        eprintln!(
            "\n*** SKIPPED: OpenCV's sample chessboards are not in {} \
             (Debian: apt-get install opencv-doc; scripts/setup-system.sh installs it) ***\n",
            dir.display()
        );
        return;
    }
    // left12.jpg: the grid labeller returns a 7×10 grid (corners off the board joined to
    // it), larger than the board, so the view is refused as WrongBoard. A known defect, kept
    // visible: the test fails once it is fixed, so that this list is emptied.
    const KNOWN_MISSES: [&str; 1] = ["left12.jpg"];
    let b: Chessboard = "chessboard:9x6:25".parse().unwrap();
    for (name, files) in sets {
        for f in &files {
            let known = f
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| KNOWN_MISSES.contains(&n));
            if known {
                let (gray, w, h) = load_gray(f).unwrap();
                assert!(
                    detect_chessboard(&gray, w, h, &b).is_err(),
                    "{} is found now: remove it from KNOWN_MISSES",
                    f.display()
                );
                continue;
            }
            let (gray, w, h) = load_gray(f).unwrap();
            let d = detect_chessboard(&gray, w, h, &b)
                .unwrap_or_else(|e| panic!("{name}: {}: {e}", f.display()));
            assert!(!d.partial, "{}: {} corners", f.display(), d.corners.len());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn garbage_images_never_panic(
        w in 0usize..80,
        h in 0usize..80,
        seed in any::<u64>(),
        stripes in 0u8..4,
        extra in 0usize..3,
    ) {
        let mut state = seed;
        let mut img: Vec<u8> = (0..w * h + extra)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 56) as u8
            })
            .collect();
        // Some structure too: blocks that look a little like squares.
        if stripes > 0 && w > 0 {
            for (i, p) in img.iter_mut().enumerate() {
                let (x, y) = (i % w, i / w);
                if ((x / (3 + stripes as usize)) + (y / 5)).is_multiple_of(2) {
                    *p = p.saturating_add(120);
                }
            }
        }
        let b: Chessboard = "chessboard:3x3:10".parse().unwrap();
        let _ = detect_chessboard(&img, w, h, &b);
    }
}
