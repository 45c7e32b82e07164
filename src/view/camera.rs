//! Where a ray lands in an image: the model's [`Camera`] (a radial lens behind an optical
//! centre), or a planar target.

pub use crate::model::Camera;
use glam::DVec2;
use std::f64::consts::FRAC_PI_2;

/// Maps a ray (incident angle θ, azimuth φ) to a position in an image and back, in the
/// image frame (x right, y down, pixel centres at `+0.5`; φ from +x towards +y): what a
/// view samples from. The method names differ from [`Camera`]'s `project` (a 3D point) and
/// `unproject` (a unit ray) on purpose: these take and give angles.
pub trait Projector: std::fmt::Debug + Send + Sync {
    /// Image size `(width, height)`, pixels.
    fn size(&self) -> (usize, usize);
    /// The image position of the ray `(θ, φ)`, or `None` outside the field of view.
    fn position_of_ray(&self, theta: f64, phi: f64) -> Option<[f64; 2]>;
    /// The ray `(θ, φ)` seen at image position `(u, v)`, or `None` outside the field.
    fn ray_at(&self, u: f64, v: f64) -> Option<(f64, f64)>;
}

/// The model's camera is the views' input: a lens behind an optical centre.
impl Projector for Camera {
    fn size(&self) -> (usize, usize) {
        Camera::size(self)
    }

    fn position_of_ray(&self, theta: f64, phi: f64) -> Option<[f64; 2]> {
        self.project_angles(theta, phi).ok().map(|p| p.to_array())
    }

    fn ray_at(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        self.unproject_angles(DVec2::new(u, v)).ok()
    }
}

/// A Cartesian target image taken as the planar (pinhole) image of the field of view:
/// the centre of the target is the optical axis and half its shorter side is `tan θmax`
/// (Fig. 5(a)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarTarget {
    /// Target width, pixels.
    pub width: usize,
    /// Target height, pixels.
    pub height: usize,
    /// Half field of view the target's half shorter side subtends, radians (< 90°).
    pub theta_max: f64,
}

impl PlanarTarget {
    fn scale(&self) -> f64 {
        0.5 * self.width.min(self.height) as f64 / self.theta_max.tan()
    }
}

impl Projector for PlanarTarget {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn position_of_ray(&self, theta: f64, phi: f64) -> Option<[f64; 2]> {
        if !(0.0..FRAC_PI_2).contains(&theta) {
            return None;
        }
        let rho = theta.tan() * self.scale();
        let (s, c) = phi.sin_cos();
        Some([
            self.width as f64 / 2.0 + rho * c,
            self.height as f64 / 2.0 + rho * s,
        ])
    }

    fn ray_at(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let dx = u - self.width as f64 / 2.0;
        let dy = v - self.height as f64 / 2.0;
        let rho = dx.hypot(dy) / self.scale();
        Some((rho.atan(), dy.atan2(dx)))
    }
}
