//! `fovea calibrate` end to end: `--check`, and the inputs that must fail with a clear
//! error (a missing or empty folder, a corrupt image, a board in no image).

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;
use predicates::str::contains;
use std::path::Path;

#[test]
fn check_validates_a_file_and_prints_its_figures() {
    let calib = repo("calib/example-waf.ron");
    fovea()
        .args(["calibrate", "--check"])
        .arg(&calib)
        .assert()
        .success()
        .stdout(contains("valid"))
        .stdout(contains("θmax 60°"))
        .stdout(contains("no fit figures"));
    let v = fovea()
        .args(["calibrate", "--json", "--check"])
        .arg(&calib)
        .ok_json();
    assert_eq!(v["valid"], true);
    assert_eq!(v["calibration"]["width"], 1280);
    assert!(v["calibration"]["rmax_px"].as_f64().unwrap() > 400.0);
}

#[test]
fn check_names_the_file_and_field_at_fault() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.ron");
    let text = std::fs::read_to_string(repo("calib/example-waf.ron")).unwrap();
    std::fs::write(&bad, text.replace("cx: 640.0", "cx: 2000.0")).unwrap();
    fovea()
        .args(["calibrate", "--check"])
        .arg(&bad)
        .assert()
        .failure()
        .stderr(contains("bad.ron"))
        .stderr(contains("`cx`"));
    fovea()
        .args(["calibrate", "--check", "/nonexistent/x.ron"])
        .assert()
        .failure()
        .stderr(contains("/nonexistent/x.ron"));
}

fn calibrate_images(dir: &Path, out: &Path) -> assert_cmd::assert::Assert {
    fovea()
        .args(["calibrate", "--images"])
        .arg(dir)
        .args(["--target", "chessboard:9x6:25", "-o"])
        .arg(out)
        .assert()
}

#[test]
fn a_missing_or_empty_folder_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cal.ron");
    calibrate_images(&dir.path().join("nope"), &out)
        .failure()
        .stderr(contains("nope"));
    calibrate_images(dir.path(), &out)
        .failure()
        .stderr(contains("holds no .png, .jpg or .jpeg"));
    assert!(!out.exists());
}

#[test]
fn a_corrupt_image_is_named() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("a.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let out = dir.path().join("cal.ron");
    calibrate_images(dir.path(), &out)
        .failure()
        .stderr(contains("a.png"));
    assert!(!out.exists());
}

#[test]
fn no_board_in_any_image_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    for i in 0..3 {
        let img = image::GrayImage::from_pixel(64, 48, image::Luma([120 + i as u8]));
        img.save(dir.path().join(format!("blank{i}.png"))).unwrap();
    }
    let out = dir.path().join("cal.ron");
    calibrate_images(dir.path(), &out)
        .failure()
        .stderr(contains("found in none of the 3 views"));
    assert!(!out.exists());
}

#[test]
fn the_target_and_output_are_required() {
    fovea()
        .args(["calibrate", "--images", "."])
        .assert()
        .failure()
        .stderr(contains("--target"));
    fovea()
        .args([
            "calibrate",
            "--images",
            ".",
            "--target",
            "chessboard:1x6:25",
            "-o",
            "x.ron",
        ])
        .assert()
        .failure()
        .stderr(contains("at least 2×2"));
}
