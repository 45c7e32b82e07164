//! Plane and polar images of a planar target through a camera, for the optical-flow
//! pictures: each output sample cell is traced through the lens inverse to rays (the
//! crate's one renderer, [`crate::view::scene::render_footprints`]), intersected with the
//! target plane, and the target averaged over the cell's footprint, so a fine checkerboard
//! does not alias in the compressed periphery.

use crate::model::Camera;
use crate::view::scene::{render_footprints, Footprint};
use glam::{DVec2, DVec3};
use std::f64::consts::PI;

pub use crate::view::scene::Checkerboard;

/// A pattern on the plane z = L, as intensity in [0, 1] at plane coordinates (x, y).
pub trait PlaneTarget: Sync {
    /// Intensity at a point of the plane.
    fn value(&self, x: f64, y: f64) -> f64;
}

/// The checkerboard with a corner at the optical axis.
impl PlaneTarget for Checkerboard {
    fn value(&self, x: f64, y: f64) -> f64 {
        Checkerboard::value(self, x, y)
    }
}

/// The target's intensity where a ray from the camera centre meets the plane z =
/// `distance`; `None` when the ray does not reach it.
fn on_plane(target: &dyn PlaneTarget, distance: f64, ray: DVec3) -> Option<[f64; 1]> {
    (ray.z > 0.0).then(|| {
        let t = distance / ray.z;
        [target.value(ray.x * t, ray.y * t)]
    })
}

/// Render `width × height` Gray8 pixels, each the mean over the samples of its footprint
/// that reach the target, `fill` where none does.
fn render(
    (width, height): (usize, usize),
    supersample: usize,
    fill: u8,
    sample: &(dyn Fn(f64, f64) -> Option<[f64; 1]> + Sync),
) -> Vec<u8> {
    let mut out = vec![fill; width * height];
    let store = |fp: &Footprint<1>, px: &mut [u8]| {
        if fp.hits > 0 {
            px[0] = (fp.sum[0] / fp.hits as f64 * 255.0)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    };
    render_footprints(&mut out, width, 1, supersample, sample, &store);
    out
}

/// The camera's image (Gray8, `width × height`, row-major) of a target plane at
/// `distance`; pixels outside the field of view are `fill`.
pub fn render_plane(
    camera: &Camera,
    target: &dyn PlaneTarget,
    distance: f64,
    size: (usize, usize),
    supersample: usize,
    fill: u8,
) -> Vec<u8> {
    let sample = |u: f64, v: f64| {
        let ray = camera.unproject(DVec2::new(u, v)).ok()?;
        on_plane(target, distance, ray)
    };
    render(size, supersample, fill, &sample)
}

/// The polar image (Fig. 11, 15c): row = image height `r_px` from 0 to rmax, column = φ
/// from −π to π; Gray8 `cols × rows`.
pub fn render_plane_polar(
    camera: &Camera,
    target: &dyn PlaneTarget,
    distance: f64,
    (cols, rows): (usize, usize),
    supersample: usize,
    fill: u8,
) -> Vec<u8> {
    let (dr, dphi) = (
        camera.rmax_px() / rows.max(1) as f64,
        2.0 * PI / cols.max(1) as f64,
    );
    let sample = |x: f64, y: f64| {
        let ray = camera.unproject_polar(y * dr, -PI + x * dphi).ok()?;
        on_plane(target, distance, ray)
    };
    render((cols, rows), supersample, fill, &sample)
}

/// Position of an image point in the polar image of [`render_plane_polar`].
pub fn polar_position(camera: &Camera, r_px: f64, phi: f64, (cols, rows): (usize, usize)) -> DVec2 {
    DVec2::new(
        (phi + PI) / (2.0 * PI) * cols as f64,
        r_px / camera.rmax_px() * rows as f64,
    )
}
