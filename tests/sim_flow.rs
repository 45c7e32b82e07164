//! The simulated camera, eq. 29 and the optical-flow study.

mod common;
use common::*;

use fovea::model::{AdWaf, Camera, Lens, WafLens};
use fovea::sim::flow::{self, FlowConfig, FlowError, FlowMotion};
use fovea::sim::render::{render_plane, Checkerboard};
use fovea::sim::Motion;
use glam::{DVec2, DVec3};

fn adwaf_camera() -> Camera {
    Camera::centred(
        Lens::AdWaf(AdWaf::from_degrees(9.826, 19.107, 34.715, 60.0, [1.0; 4]).unwrap()),
        256.0,
    )
    .unwrap()
}

#[test]
fn projection_and_ray_are_inverse() {
    let waf = Camera::centred(
        Lens::Waf(WafLens::new([0.2646, -1.2751, 2.0], 60f64.to_radians()).unwrap()),
        300.0,
    )
    .unwrap();
    for cam in [adwaf_camera(), waf] {
        for &(x, y, z) in &[
            (0.0, 0.0, 1.0),
            (0.3, -0.2, 1.0),
            (-1.0, 1.2, 1.0),
            (1.5, 0.1, 1.0),
        ] {
            let p = DVec3::new(x, y, z);
            let seen = cam.project_point(p).unwrap();
            let ray = cam.unproject(seen.pixel).unwrap();
            assert!(ray.angle_between(p) < 1e-12, "{p:?}: {ray:?}");
        }
        // Outside the field of view and behind the camera: not seen.
        assert!(cam.project(DVec3::new(10.0, 0.0, 1.0)).is_err());
        assert!(cam.project(DVec3::new(0.0, 0.0, -1.0)).is_err());
        assert!(cam.unproject(DVec2::new(-10.0, -10.0)).is_err());
    }
}

#[test]
fn motion_follows_equation_29() {
    // p_i = R⁻¹ p_{i−1} − T: a camera turning +90° about its axis sees a point on +x move
    // to −y.
    let m = Motion::roll(90.0);
    let p = m.apply(DVec3::new(1.0, 0.0, 5.0));
    assert!((p - DVec3::new(0.0, -1.0, 5.0)).length() < 1e-12, "{p:?}");
    // Forward by L/10: points come 10 % closer.
    let f = Motion::forward(10.0);
    assert_eq!(
        f.apply(DVec3::new(1.0, 2.0, 10.0)),
        DVec3::new(1.0, 2.0, 9.0)
    );
    let l = Motion::lateral(20.0);
    assert_eq!(
        l.apply(DVec3::new(1.0, 2.0, 10.0)),
        DVec3::new(0.0, 2.0, 10.0)
    );
    // Rotation then translation compose as the equation says.
    let m = Motion {
        rotation_deg: [10.0, -20.0, 30.0],
        translation: [1.0, 2.0, 3.0],
    };
    let p = DVec3::new(0.5, -0.7, 4.0);
    let expected = m.rotation().inverse() * p - DVec3::new(1.0, 2.0, 3.0);
    assert!((m.apply(p) - expected).length() < 1e-12);
}

#[test]
fn every_claim_of_the_flow_study_holds() {
    let config = FlowConfig::default();
    for motion in [
        FlowMotion::Lateral,
        FlowMotion::Forward,
        FlowMotion::Rotation,
    ] {
        let report = flow::run(motion, &config, Some(100.0)).unwrap();
        assert!(report.adwaf.len() > 1000, "{motion:?}");
        assert_eq!(report.adwaf.len(), report.phc.len());
        assert!(report.claims.len() >= 3 + 4);
        for c in &report.claims {
            assert!(
                c.holds,
                "{motion:?}: {} — {} = {}",
                c.claim, c.measure, c.value
            );
        }
    }
}

#[test]
fn lateral_fovea_flow_is_the_fovea_magnification_times_the_pinhole_flow() {
    let report = flow::run(FlowMotion::Lateral, &FlowConfig::default(), None).unwrap();
    let model = AdWaf::from_degrees(9.826, 19.107, 34.715, 60.0, [1.0; 4]).unwrap();
    let ratio = report.claims[1].value;
    assert!(
        (ratio - model.f1() * 60f64.to_radians().tan()).abs() < 1e-9,
        "{ratio}"
    );
    // The fovea flow itself: c0 f1 rmax · Tx / L in pixels, towards −x.
    let expected = model.f1() * 256.0 / 20.0;
    let t0 = 9.826f64.to_radians();
    let fovea: Vec<_> = report
        .adwaf
        .iter()
        .filter(|v| v.before.theta <= t0 && v.after.theta <= t0)
        .collect();
    assert!(fovea.len() > 100);
    for v in fovea {
        assert!(
            (v.dxy_px[0] + expected).abs() < 1e-9 && v.dxy_px[1].abs() < 1e-9,
            "{v:?}"
        );
    }
}

#[test]
fn rendering_is_deterministic_and_geometric() {
    let cam = adwaf_camera();
    let board = Checkerboard { square: 10.0 };
    let a = render_plane(&cam, &board, 100.0, (64, 64), 2, 0);
    let b = render_plane(&cam, &board, 100.0, (64, 64), 2, 0);
    assert_eq!(a, b);
    // A small image of the same camera scaled down: corners outside the image circle keep
    // the fill value; the squares around the axis alternate.
    let small = cam.with_geometry(DVec2::splat(32.0), 32.0, 1.0).unwrap();
    let img = render_plane(&small, &board, 100.0, (64, 64), 2, 7);
    assert_eq!(img[0], 7);
    let (tl, br) = (img[31 * 64 + 31], img[32 * 64 + 32]);
    let (tr, bl) = (img[31 * 64 + 32], img[32 * 64 + 31]);
    assert_eq!(tl, br);
    assert_eq!(tr, bl);
    assert_ne!(tl, tr);
}

#[test]
fn cli_flow_json_and_pictures() {
    let dir = std::env::temp_dir().join(format!("fovea-flow-{}", std::process::id()));
    let v = fovea()
        .args([
            "experiment",
            "flow",
            "--motion",
            "forward",
            "--vcs",
            "100",
            "--json",
            "--out-dir",
        ])
        .arg(&dir)
        .ok_json();
    assert_eq!(v["motion"], "forward");
    assert!(v["claims"]
        .as_array()
        .unwrap()
        .iter()
        .all(|c| c["holds"] == true));
    assert_eq!(v["vcs"].as_array().unwrap().len(), 4);
    for f in [
        "flow_images.png",
        "flow_polar.png",
        "flow_profile.png",
        "flow_vcs.png",
    ] {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{f}");
    }
    std::fs::remove_dir_all(&dir).ok();
    let err = fovea()
        .args(["experiment", "flow", "--motion", "forward", "--vcs", "-1"])
        .assert()
        .failure()
        .get_output()
        .stderr
        .clone();
    assert!(String::from_utf8(err).unwrap().contains("positive"));
}

// Issue 16 item 14: a degenerate cylinder radius printed NaN figures (1e-200 squares to
// zero and no point was seen); it is now an error that names the setting and its range.
#[test]
fn degenerate_vcs_radius_is_an_error_not_nan() {
    for r in [1e-200, 1e300, f64::NAN, 0.0, -1.0] {
        match flow::run(FlowMotion::Forward, &FlowConfig::default(), Some(r)) {
            Err(
                e @ FlowError::Setting {
                    setting: "vcs_radius",
                    ..
                },
            ) => {
                let msg = e.to_string();
                assert!(
                    msg.contains("positive") && !msg.contains("NaN figure"),
                    "{msg}"
                );
            }
            other => panic!("--vcs {r}: {other:?}"),
        }
    }
    let err = fovea()
        .args([
            "experiment",
            "flow",
            "--motion",
            "forward",
            "--vcs",
            "1e-200",
        ])
        .assert()
        .failure()
        .get_output()
        .clone();
    let text = String::from_utf8(err.stderr).unwrap() + &String::from_utf8(err.stdout).unwrap();
    assert!(text.contains("--vcs") && !text.contains("NaN"), "{text}");
}
