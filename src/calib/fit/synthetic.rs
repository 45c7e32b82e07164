//! Synthetic calibration sets: a chessboard in many poses seen through a known camera,
//! its corners projected exactly (and optionally with Gaussian noise), for the fit's tests
//! and benchmark. The truth is known, so every figure of a fit can be checked against it.
//!
//! Pure maths on [`Camera`] and [`Pose`] (no rendering: for detection on rendered images
//! see [`crate::sim`]). A corner is kept only if it lies inside the field of view and on
//! the sensor, so boards near the edge of the field are partial, as real ones are.

use super::ViewCorners;
use crate::calib::{Chessboard, CornerIndex, DetectedCorner, Detection};
use crate::model::{camera::ray, Camera, Lens, ModelError, Pose, WafLens};
use glam::{DQuat, DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The camera the fit's tests and benchmark calibrate: the bundled example lens's
/// polynomial (`calib/example-waf.ron`: a = (0.2646, −1.2751, 2.0), θmax 60°, rmax 470 px) at
/// 1280×960, the optical centre off the image centre at (641.3, 478.6), with this pixel
/// aspect.
pub fn example_camera(pixel_aspect: f64) -> Result<Camera, ModelError> {
    let lens = WafLens::new([0.2646, -1.2751, 2.0], 60f64.to_radians())?;
    Camera::new(
        Lens::Waf(lens),
        (1280, 960),
        DVec2::new(641.3, 478.6),
        470.0,
        pixel_aspect,
    )
}

/// How the boards are placed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Placement {
    /// Board centres spread over the whole field (out to `reach` × θmax), tilted up to
    /// `max_tilt_deg` about the board's own axes, at distances where the board's diagonal
    /// spans about `board_fraction` × θmax (varied by ±25 %).
    Spread {
        /// Fraction of θmax the board centres reach (above 1: partly outside the field).
        reach: f64,
        /// Largest tilt, degrees.
        max_tilt_deg: f64,
        /// The board's angular size over θmax.
        board_fraction: f64,
    },
    /// Every board parallel to the sensor at `distance_mm`, shifted sideways (a
    /// degenerate set).
    FrontoParallel {
        /// Distance along the axis, mm.
        distance_mm: f64,
    },
}

/// A synthetic set: the views, and the true pose of every view.
#[derive(Debug, Clone)]
pub struct SyntheticSet {
    /// The views, named `view00`, `view01`, ...
    pub views: Vec<ViewCorners>,
    /// `camera_from_board` of each view.
    pub poses: Vec<Pose>,
}

/// `count` views of `board` through `camera`, placed by `placement`, each corner with
/// Gaussian noise of `noise_px` per axis; repeatable for a seed.
pub fn views(
    camera: &Camera,
    board: &Chessboard,
    count: usize,
    placement: Placement,
    noise_px: f64,
    seed: u64,
) -> SyntheticSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_px.max(0.0)).ok();
    let (w, h) = camera.size();
    let half = DVec3::new(
        (board.cols - 1) as f64 * board.square_mm / 2.0,
        (board.rows - 1) as f64 * board.square_mm / 2.0,
        0.0,
    );
    let diagonal = half.length() * 2.0;
    let theta_max = camera.theta_max();
    let mut out = SyntheticSet {
        views: Vec::with_capacity(count),
        poses: Vec::with_capacity(count),
    };
    for v in 0..count {
        let pose = match placement {
            Placement::Spread {
                reach,
                max_tilt_deg,
                board_fraction,
            } => {
                // Field angles spread evenly in θ², azimuths by the golden angle: the
                // whole disc covered, centre and edge alike.
                let f = (v as f64 + 0.5) / count as f64;
                let theta = reach * theta_max * f.sqrt();
                let phi = v as f64 * 2.399_963_229_728_653;
                let distance = diagonal / (2.0 * (theta_max * board_fraction / 2.0).tan())
                    * rng.random_range(0.8..1.25);
                let centre = ray(theta.min(1.5), phi) * distance;
                // Facing the camera (board z along the viewing ray), then tilted.
                let facing = DQuat::from_rotation_arc(DVec3::Z, ray(theta.min(1.5), phi));
                let tilt_max = max_tilt_deg.to_radians();
                let tilt = DQuat::from_rotation_x(rng.random_range(-tilt_max..=tilt_max))
                    * DQuat::from_rotation_y(rng.random_range(-tilt_max..=tilt_max))
                    * DQuat::from_rotation_z(rng.random_range(-0.5..0.5));
                let rotation = facing * tilt;
                Pose::new(rotation, centre - rotation * half).unwrap_or_default()
            }
            Placement::FrontoParallel { distance_mm } => {
                let spread = distance_mm * (theta_max / 2.0).tan();
                let phi = v as f64 * 2.399_963_229_728_653;
                let f = (v as f64 + 0.5) / count as f64;
                let offset = DVec3::new(phi.cos(), phi.sin(), 0.0) * spread * f.sqrt();
                Pose::from_translation(offset - half + DVec3::Z * distance_mm).unwrap_or_default()
            }
        };
        let mut corners = Vec::new();
        for row in 0..board.rows {
            for col in 0..board.cols {
                let index = CornerIndex { col, row };
                let Ok(px) = camera.project(pose.transform_point(board.corner_position(index)))
                else {
                    continue;
                };
                let px = match &noise {
                    Some(n) if noise_px > 0.0 => {
                        px + DVec2::new(n.sample(&mut rng), n.sample(&mut rng))
                    }
                    _ => px,
                };
                if px.x >= 0.0 && px.y >= 0.0 && px.x < w as f64 && px.y < h as f64 {
                    corners.push(DetectedCorner { index, pixel: px });
                }
            }
        }
        let partial = corners.len() < board.corner_count();
        out.views.push(ViewCorners {
            name: format!("view{v:02}"),
            detection: Detection { corners, partial },
        });
        out.poses.push(pose);
    }
    out
}
