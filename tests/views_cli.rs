//! The `views`, `lens-image`, `synth-frame` and `bench accuracy` commands end to end.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

mod common;
use common::*;

use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn views_writes_every_view_and_rejects_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let frame = dir.path().join("frame.png");
    let calib = root().join("calib/example-waf.ron");
    fovea()
        .args(["synth-frame", "--calib"])
        .arg(&calib)
        .arg("--out")
        .arg(&frame)
        .args(["--size", "320x240"])
        .assert()
        .success();
    let cfg = dir.path().join("views.ron");
    std::fs::write(
        &cfg,
        "ViewConfig(views: [(adwaf: (rmax_px: 64.0), kind: Whole()), \
         (adwaf: (rmax_px: 64.0), kind: Fovea()), (adwaf: (rmax_px: 64.0), kind: ParaFovea()), \
         (adwaf: (rmax_px: 64.0), kind: Polar()), (kind: Rf(n0: 24))])",
    )
    .unwrap();
    for interp in ["nearest", "bilinear", "fixed", "area"] {
        let out = dir.path().join(interp);
        fovea()
            .args(["views", "--calib"])
            .arg(&calib)
            .arg("--input")
            .arg(&frame)
            .arg("--out-dir")
            .arg(&out)
            .arg("--config")
            .arg(&cfg)
            .args(["--interp", interp])
            .assert()
            .success();
        for v in ["whole", "fovea", "parafovea", "polar", "rf"] {
            let img = image::open(out.join(format!("{v}.png"))).unwrap();
            assert!(img.width() > 0, "{interp} {v}");
        }
    }
    let whole = image::open(dir.path().join("fixed/whole.png")).unwrap();
    assert_eq!((whole.width(), whole.height()), (128, 128));
    // A view that is not configured, a frame of another aspect ratio, a typo in the file.
    fovea()
        .args(["views", "--calib"])
        .arg(&calib)
        .arg("--input")
        .arg(&frame)
        .arg("--out-dir")
        .arg(dir.path())
        .args(["--views", "whole,nope"])
        .assert()
        .failure()
        .stderr(predicates::str::contains("no view named 'nope'"));
    std::fs::write(&cfg, "ViewConfig(views: [(kind: Whole(), colour: 3)])").unwrap();
    fovea()
        .args(["views", "--calib"])
        .arg(&calib)
        .arg("--input")
        .arg(&frame)
        .arg("--out-dir")
        .arg(dir.path())
        .arg("--config")
        .arg(&cfg)
        .assert()
        .failure()
        .stderr(predicates::str::contains("views.ron").and(predicates::str::contains("colour")));
    let bad_calib = dir.path().join("bad.ron");
    std::fs::write(
        &bad_calib,
        std::fs::read_to_string(&calib)
            .unwrap()
            .replace("cy: 480.0", "cy: -3.0"),
    )
    .unwrap();
    fovea()
        .args(["views", "--calib"])
        .arg(&bad_calib)
        .arg("--input")
        .arg(&frame)
        .arg("--out-dir")
        .arg(dir.path())
        .assert()
        .failure()
        .stderr(predicates::str::contains("bad.ron:").and(predicates::str::contains("`cy`")));
}

use predicates::prelude::PredicateBooleanExt;

/// A write that fails part-way (a full disk; here the file-size limit, with SIGXFSZ
/// ignored, fails the write with EFBIG exactly where ENOSPC would) is an error, and leaves
/// no truncated PNG under the real name, nor a temporary file (issue 16, minor item).
#[test]
fn a_png_write_that_fails_leaves_no_truncated_file() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("target.png");
    image::RgbImage::from_fn(512, 512, |x, y| {
        image::Rgb([(x ^ y) as u8, (x * 7) as u8, (y * 3) as u8])
    })
    .save(&target)
    .unwrap();
    let out = dir.path().join("out.png");
    let status = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f 8; exec '{}' lens-image --target '{}' --lens waf --rmax 400 --out '{}'",
            assert_cmd::cargo::cargo_bin("fovea").display(),
            target.display(),
            out.display()
        ))
        .status()
        .unwrap();
    assert!(!status.success(), "a failed write must fail the command");
    assert!(
        !out.exists(),
        "a truncated PNG was left under the real name"
    );
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "target.png")
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn lens_image_renders_every_lens() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("target.png");
    let mut t = image::RgbImage::new(96, 96);
    for (x, y, p) in t.enumerate_pixels_mut() {
        let v = if (x / 8 + y / 8) % 2 == 0 { 255 } else { 0 };
        *p = image::Rgb([v, (x * 2) as u8, (y * 2) as u8]);
    }
    t.save(&target).unwrap();
    for lens in ["waf", "lp", "fe", "phc", "adwaf", "klens"] {
        let out = dir.path().join(format!("{lens}.png"));
        fovea()
            .arg("lens-image")
            .arg("--target")
            .arg(&target)
            .args(["--lens", lens, "--rmax", "24", "--out"])
            .arg(&out)
            .assert()
            .success();
        let img = image::open(&out).unwrap();
        assert_eq!((img.width(), img.height()), (48, 48), "{lens}");
    }
    fovea()
        .arg("lens-image")
        .arg("--target")
        .arg(&target)
        .args([
            "--lens",
            "fe",
            "--theta-max",
            "100",
            "--rmax",
            "24",
            "--out",
        ])
        .arg(dir.path().join("x.png"))
        .assert()
        .failure();
}

#[test]
fn bench_accuracy_smoke() {
    let dir = tempfile::tempdir().unwrap();
    let plot = dir.path().join("plot.png");
    let v = fovea()
        .args([
            "bench",
            "accuracy",
            "--sizes",
            "64x48",
            "--views",
            "parafovea,rf",
            "--min-time-ms",
            "1",
            "--no-python",
            "--json",
            "--plot",
        ])
        .arg(&plot)
        .ok_json();
    let kernels = v["kernels"].as_array().unwrap();
    // 2 views × 2 pixel kinds × 5 kernels.
    assert_eq!(kernels.len(), 20);
    assert!(kernels
        .iter()
        .all(|k| k["ns_per_px"].as_f64().unwrap() > 0.0));
    assert!(std::fs::metadata(&plot).unwrap().len() > 1000);
}

// Issue 10: "cannot read calibration …: No such file or directory (os error 2): No such
// file or directory (os error 2)" — the cause was printed twice; also for scene files.
#[test]
fn a_missing_file_prints_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let out = fovea()
        .args(["synth-frame", "--calib"])
        .arg(dir.path().join("missing.ron"))
        .arg("--out")
        .arg(dir.path().join("f.png"))
        .assert()
        .failure()
        .get_output()
        .stderr
        .clone();
    let err = String::from_utf8(out).unwrap();
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
    let out = fovea()
        .arg("simulate")
        .arg(dir.path().join("missing-scene.ron"))
        .arg("-o")
        .arg(dir.path().join("x.mcap"))
        .assert()
        .failure()
        .get_output()
        .stderr
        .clone();
    let err = String::from_utf8(out).unwrap();
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}
