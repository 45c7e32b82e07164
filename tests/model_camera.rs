//! The camera model: projection and its inverse, the Jacobians a fit needs (against finite
//! differences), the optical axis, points beyond θmax, and the rigid pose.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

use fovea::model::{AdWaf, Camera, Lens, Pose, ProjectError, WafIntrinsics, WafLens};
use glam::{DQuat, DVec2, DVec3};
use proptest::prelude::*;
use std::f64::consts::PI;

const A: [f64; 3] = [0.2646, -1.2751, 2.0];

fn waf_camera(aspect: f64) -> Camera {
    let lens = WafLens::new(A, 60f64.to_radians()).unwrap();
    Camera::new(
        Lens::Waf(lens),
        (1280, 960),
        DVec2::new(641.3, 478.6),
        470.0,
        aspect,
    )
    .unwrap()
}

fn adwaf_camera(aspect: f64) -> Camera {
    let lens = AdWaf::from_degrees(9.826, 19.107, 34.715, 60.0, [1.0; 4]).unwrap();
    Camera::new(
        Lens::AdWaf(lens),
        (640, 480),
        DVec2::new(320.0, 240.0),
        230.0,
        aspect,
    )
    .unwrap()
}

/// A point at incident angle θ, azimuth φ and distance d.
fn point(theta: f64, phi: f64, d: f64) -> DVec3 {
    d * DVec3::new(
        theta.sin() * phi.cos(),
        theta.sin() * phi.sin(),
        theta.cos(),
    )
}

/// Central differences of `f` at `p` with step `h` along each axis: 2 × 3.
fn numeric(f: impl Fn(DVec3) -> DVec2, p: DVec3, h: f64) -> [DVec3; 2] {
    let mut rows = [DVec3::ZERO; 2];
    for k in 0..3 {
        let mut e = DVec3::ZERO;
        e[k] = h;
        let d = (f(p + e) - f(p - e)) / (2.0 * h);
        rows[0][k] = d.x;
        rows[1][k] = d.y;
    }
    rows
}

fn close(a: [DVec3; 2], b: [DVec3; 2], rel: f64) -> bool {
    let scale = a[0].length().max(a[1].length()).max(1e-300);
    (a[0] - b[0]).length() <= rel * scale && (a[1] - b[1]).length() <= rel * scale
}

proptest! {
    /// d pixel / d X against central differences, for a WAF and an AdWAF camera, square and
    /// non-square pixels, from the optical axis (θ = 1e-9) to θmax, at any distance.
    #[test]
    fn point_jacobian_matches_finite_differences(
        theta in prop_oneof![1e-9..1e-4f64, 0.0..1.04f64],
        phi in -PI..PI,
        d in prop_oneof![1e-3..1.0f64, 1.0..1e3f64],
        aspect in 0.5..2.0f64,
        adwaf in any::<bool>(),
    ) {
        let cam = if adwaf { adwaf_camera(aspect) } else { waf_camera(aspect) };
        let p = point(theta, phi, d);
        let j = cam.project_with_jacobian(p).unwrap();
        prop_assert!((j.pixel - cam.project(p).unwrap()).length() < 1e-9);
        // Steps small against the distance, not crossing θmax.
        let h = 1e-6 * d;
        let num = numeric(|q| cam.project(q).unwrap(), p, h);
        prop_assert!(close(j.d_pixel_d_point, num, 1e-5), "{:?} vs {:?}", j.d_pixel_d_point, num);
    }

    /// d pixel / d (k1, k2, k3, cx, cy, α) against central differences in each parameter.
    #[test]
    fn intrinsics_jacobian_matches_finite_differences(
        theta in 0.0..1.04f64,
        phi in -PI..PI,
        d in 0.1..10.0f64,
        aspect in 0.5..2.0f64,
    ) {
        let k = waf_camera(aspect).waf_intrinsics().unwrap();
        let p = point(theta, phi, d);
        let j = k.project(p).unwrap();
        let x = k.to_array();
        for i in 0..6 {
            let h = 1e-6 * x[i].abs().max(1.0);
            let (mut lo, mut hi) = (x, x);
            lo[i] -= h;
            hi[i] += h;
            let f = |v: [f64; 6]| WafIntrinsics::from_array(v, k.theta_max).project(p).unwrap().projection.pixel;
            let num = (f(hi) - f(lo)) / (2.0 * h);
            let ana = DVec2::new(j.d_pixel_d_intrinsics[0][i], j.d_pixel_d_intrinsics[1][i]);
            prop_assert!((num - ana).length() <= 1e-6 * ana.length().max(1.0),
                "{}: {num} vs {ana}", WafIntrinsics::PARAMETERS[i]);
        }
        // The fit's parameters and the camera agree on the projection and d/dX.
        let cam = waf_camera(aspect).project_with_jacobian(p).unwrap();
        prop_assert!((cam.pixel - j.projection.pixel).length() < 1e-9);
        prop_assert!(close(cam.d_pixel_d_point, j.projection.d_pixel_d_point, 1e-12));
    }

    /// unproject ∘ project = id on rays, project ∘ unproject = id on pixels, with non-square
    /// pixels.
    #[test]
    fn project_and_unproject_are_inverse(
        theta in 0.0..1.047f64,
        phi in -PI..PI,
        aspect in 0.5..2.0f64,
    ) {
        for cam in [waf_camera(aspect), adwaf_camera(aspect)] {
            let p = point(theta, phi, 2.0);
            let px = cam.project(p).unwrap();
            let ray = cam.unproject(px).unwrap();
            prop_assert!((ray - p.normalize()).length() < 1e-9, "{p} {ray}");
            prop_assert!((cam.project(ray).unwrap() - px).length() < 1e-7);
            // The (θ, φ) forms are the same map.
            let pa = cam.project_angles(theta, phi).unwrap();
            prop_assert!((pa - px).length() < 1e-9);
        }
    }
}

proptest! {
    /// inverse ∘ pose = id, compose = applying one after the other, and directions are
    /// rotated, not translated.
    #[test]
    fn pose_forward_inverse_pairs(
        axis in (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64),
        angle in -PI..PI,
        t in (-1e3..1e3f64, -1e3..1e3f64, -1e3..1e3f64),
        p in (-1e3..1e3f64, -1e3..1e3f64, -1e3..1e3f64),
    ) {
        let axis = DVec3::new(axis.0, axis.1, axis.2);
        prop_assume!(axis.length() > 1e-3);
        let a = Pose::new(DQuat::from_axis_angle(axis.normalize(), angle), DVec3::new(t.0, t.1, t.2)).unwrap();
        let b = Pose::new(DQuat::from_rotation_y(angle * 0.3), DVec3::new(t.2, -t.0, t.1)).unwrap();
        let p = DVec3::new(p.0, p.1, p.2);
        let tol = 1e-12 * (1.0 + p.length() + a.translation().length() + b.translation().length());
        prop_assert!((a.inverse().transform_point(a.transform_point(p)) - p).length() < tol);
        prop_assert!((a.transform_point(a.inverse().transform_point(p)) - p).length() < tol);
        prop_assert!((a.compose(&b).transform_point(p) - a.transform_point(b.transform_point(p))).length() < tol);
        prop_assert!((a.compose(&a.inverse()).transform_point(p) - p).length() < tol);
        let d = a.transform_direction(p);
        prop_assert!((d.length() - p.length()).abs() < tol);
        prop_assert!((a.transform_point(p) - d - a.translation()).length() < tol);
    }
}

#[test]
fn the_projection_is_the_papers_formula_away_from_the_axis() {
    let cam = waf_camera(1.2);
    let p = DVec3::new(0.3, -0.4, 1.0);
    let rho = p.x.hypot(p.y);
    let theta = rho.atan2(p.z);
    let r_px = 470.0 * (A[2] * theta + A[1] * theta * theta + A[0] * theta.powi(3));
    let want = DVec2::new(641.3 + r_px * p.x / rho, 478.6 + 1.2 * r_px * p.y / rho);
    assert!((cam.project(p).unwrap() - want).length() < 1e-9);
}

#[test]
fn the_jacobian_is_continuous_across_the_optical_axis() {
    let cam = waf_camera(1.1);
    let on = cam
        .project_with_jacobian(DVec3::new(0.0, 0.0, 1.0))
        .unwrap();
    for off in [
        DVec3::new(1e-14, 0.0, 1.0),
        DVec3::new(0.0, -1e-12, 1.0),
        DVec3::new(3e-9, 4e-9, 1.0),
    ] {
        let near = cam.project_with_jacobian(off).unwrap();
        assert!(
            close(on.d_pixel_d_point, near.d_pixel_d_point, 1e-6),
            "{:?} vs {:?}",
            on.d_pixel_d_point,
            near.d_pixel_d_point
        );
        assert!((near.pixel - cam.centre()).length() < 1e-5);
    }
    // Scale invariance: the same direction at any distance, Jacobian ∝ 1/distance.
    let p = DVec3::new(0.2, 0.1, 1.0);
    for s in [1e-200, 1e-3, 1e3, 1e200] {
        let a = cam.project_with_jacobian(p).unwrap();
        let b = cam.project_with_jacobian(p * s).unwrap();
        assert!((a.pixel - b.pixel).length() < 1e-9, "{s}");
        let scaled = [b.d_pixel_d_point[0] * s, b.d_pixel_d_point[1] * s];
        assert!(close(a.d_pixel_d_point, scaled, 1e-12), "{s}");
    }
}

#[test]
fn no_image_beyond_theta_max_or_behind_never_an_extrapolation() {
    let cam = waf_camera(1.0);
    let beyond = point(61f64.to_radians(), 0.3, 1.0);
    assert!(matches!(cam.project(beyond), Err(ProjectError::Outside(_))));
    assert!(cam.project_with_jacobian(beyond).is_err());
    assert!(cam.waf_intrinsics().unwrap().project(beyond).is_err());
    assert!(cam.project(DVec3::new(0.1, 0.0, -1.0)).is_err());
    assert!(cam.project(DVec3::new(0.0, 0.0, -1.0)).is_err());
    assert!(matches!(
        cam.project(DVec3::new(f64::INFINITY, 0.0, 1.0)),
        Err(ProjectError::NoDirection { .. })
    ));
    // A pixel outside the image circle has no ray.
    assert!(cam.unproject(DVec2::new(641.3 + 471.0, 478.6)).is_err());
    assert!(cam.unproject(DVec2::new(f64::NAN, 1.0)).is_err());
    // θmax itself is seen, at rmax.
    let edge = cam.project(point(60f64.to_radians(), 0.0, 1.0)).unwrap();
    let lens_rmax = WafLens::new(A, 60f64.to_radians()).unwrap();
    let r = fovea::model::RadialLens::r_max(&lens_rmax) * 470.0;
    assert!((edge.x - 641.3 - r).abs() < 1e-9);
}

#[test]
fn invalid_cameras_are_rejected() {
    let lens = Lens::Waf(WafLens::new(A, 1.0).unwrap());
    let c = DVec2::new(1.0, 1.0);
    assert!(Camera::new(lens.clone(), (0, 10), c, 10.0, 1.0).is_err());
    assert!(Camera::new(lens.clone(), (10, 10), DVec2::new(f64::NAN, 1.0), 10.0, 1.0).is_err());
    assert!(Camera::new(lens.clone(), (10, 10), c, 0.0, 1.0).is_err());
    assert!(Camera::new(lens.clone(), (10, 10), c, 10.0, -1.0).is_err());
    assert!(Camera::new(lens, (10, 10), c, 10.0, f64::INFINITY).is_err());
}

#[test]
fn poses_compose_invert_and_keep_a_long_chain_rigid() {
    let step = Pose::new(
        DQuat::from_rotation_z(0.01) * DQuat::from_rotation_x(0.02),
        DVec3::new(0.1, 0.0, -0.2),
    )
    .unwrap();
    let mut pose = Pose::IDENTITY;
    for _ in 0..100_000 {
        pose = step.compose(&pose);
    }
    assert!((pose.rotation().length() - 1.0).abs() < 1e-12);
    let m = pose.rotation_matrix();
    assert!((m * m.transpose() - glam::DMat3::IDENTITY).abs_diff_eq(glam::DMat3::ZERO, 1e-12));
    let p = DVec3::new(1.0, 2.0, 3.0);
    let back = pose.inverse().transform_point(pose.transform_point(p));
    assert!((back - p).length() < 1e-6 * pose.translation().length().max(1.0));
    assert_eq!(pose.transform_direction(DVec3::ZERO), DVec3::ZERO);
}
