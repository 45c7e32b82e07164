//! `fovea calibrate` on a real camera: OpenCV's sample chessboard photographs (Debian
//! `opencv-doc`, 9×6 inner corners, 640×480), the left set. Issue 11's target: fovea's RMS
//! from its own detection at most 1.02× the least-squares optimum of eq. 19 on those photos.
//! The issue quotes 0.417 px for that optimum; `fovea bench calibrate --features opencv`
//! measures it on OpenCV's own corners (findChessboardCorners + cornerSubPix 11×11) at
//! 0.204 px, which is the figure held here (fovea reached 0.199). Then the written file reloads and reproduces
//! the RMS through the CLI, and `fovea views` works with it on one of the photos.
//!
//! Without `opencv-doc` these tests FAIL (not skip): `scripts/setup-system.sh` installs it.
//! Suite time: one calibration of 13 photos, about 4 s in the test profile at load 3 on
//! this 2-core machine (27 s under load 14), most of it the detector.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;
use predicates::str::contains;
use std::path::{Path, PathBuf};

const SAMPLES: &str = "/usr/share/doc/opencv-doc/examples/data";

/// The least-squares optimum of eq. 19 on the left set's OpenCV corners, pixels, as
/// `fovea bench calibrate` (feature `opencv`) measured it (README "Calibrating a lens"); the
/// issue's 0.417 px was computed on coarser corners.
const LEFT_OPTIMUM_PX: f64 = 0.204;

/// The left set's photos (`left01.jpg` …), or a failure that says how to get them.
fn left_set() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(SAMPLES)
        .unwrap_or_else(|e| {
            panic!(
                "OpenCV's sample photographs are missing ({SAMPLES}: {e}): install Debian's \
                 opencv-doc (scripts/setup-system.sh does)"
            )
        })
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_prefix("left"))
                .and_then(|n| n.strip_suffix(".jpg"))
                .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
        })
        .collect();
    files.sort();
    assert!(
        files.len() >= 10,
        "only {} left*.jpg in {SAMPLES}: reinstall opencv-doc (scripts/setup-system.sh)",
        files.len()
    );
    files
}

fn copy_into(files: &[PathBuf], dir: &Path) {
    for f in files {
        std::fs::copy(f, dir.join(f.file_name().unwrap())).unwrap();
    }
}

#[test]
fn the_left_photos_calibrate_to_the_optimum_and_the_file_works() {
    let files = left_set();
    let dir = tempfile::tempdir().unwrap();
    let photos = dir.path().join("left");
    std::fs::create_dir(&photos).unwrap();
    copy_into(&files, &photos);
    let out = dir.path().join("left.ron");
    let v = fovea()
        .args(["calibrate", "--json", "--images"])
        .arg(&photos)
        .args(["--target", "chessboard:9x6:25", "-o"])
        .arg(&out)
        .arg("--report")
        .arg(dir.path().join("report"))
        .ok_json();
    // The report: its four pictures, whole PNGs.
    for name in ["residuals", "coverage", "r_theta", "rms_per_view"] {
        let png = dir.path().join("report").join(format!("{name}.png"));
        let bytes = std::fs::read(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{}",
            png.display()
        );
    }
    let rms = v["rms_px"].as_f64().unwrap();
    let used = v["views"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["used"] == true)
        .count();
    println!("left set: RMS {rms:.4} px over {used} views");
    assert!(
        rms <= 1.02 * LEFT_OPTIMUM_PX,
        "RMS {rms} px above 1.02 × {LEFT_OPTIMUM_PX}"
    );
    assert!(used >= 12, "{used} views used");
    // A normal lens: the centre near the image's, θmax the largest angle seen (≈ 30°).
    let c = &v["calibration"];
    assert!((c["cx"].as_f64().unwrap() - 320.0).abs() < 40.0, "{c}");
    let theta_max = c["theta_max_deg"].as_f64().unwrap();
    assert!(theta_max > 20.0 && theta_max < 45.0, "θmax {theta_max}");

    // The file reloads and reproduces the RMS: every pose refitted, the camera held.
    let back = fovea()
        .args(["calibrate", "--json", "--check"])
        .arg(&out)
        .args(["--images"])
        .arg(&photos)
        .args(["--target", "chessboard:9x6:25"])
        .ok_json();
    let again = back["rms_px"].as_f64().unwrap();
    println!("reprojected through the file: RMS {again:.6} px (fit {rms:.6})");
    assert!((again - rms).abs() < 1e-6, "reproduced {again} vs {rms}");
    assert_eq!(back["file_rms_px"].as_f64().unwrap(), rms);

    // `fovea views` on a photo of the calibrated camera.
    let views = dir.path().join("views");
    fovea()
        .args(["views", "--calib"])
        .arg(&out)
        .arg("--input")
        .arg(&files[0])
        .arg("--out-dir")
        .arg(&views)
        .assert()
        .success();
    for name in ["whole", "fovea", "parafovea", "polar", "rf"] {
        let png = views.join(format!("{name}.png"));
        let img = image::open(&png)
            .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
            .to_luma8();
        // Not blank: the photo is in the view.
        let (lo, hi) = img
            .pixels()
            .fold((255u8, 0u8), |(lo, hi), p| (lo.min(p[0]), hi.max(p[0])));
        assert!(hi > lo + 100, "{name}.png is blank ({lo}..{hi})");
    }
}

#[test]
fn one_photo_is_a_degenerate_set() {
    let files = left_set();
    let dir = tempfile::tempdir().unwrap();
    copy_into(&files[..1], dir.path());
    let out = dir.path().join("one.ron");
    fovea()
        .args(["calibrate", "--images"])
        .arg(dir.path())
        .args(["--target", "chessboard:9x6:25", "-o"])
        .arg(&out)
        .assert()
        .failure()
        .stderr(contains("only 1 usable view(s), the fit needs at least 3"))
        .stderr(contains("add views"));
    assert!(!out.exists());
}
