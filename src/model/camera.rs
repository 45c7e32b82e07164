//! The camera model: a radially symmetric lens in front of a sensor, and the rigid pose of
//! a camera or a target. Pure maths, `f64`, no I/O.
//!
//! This is the one camera type of the crate: the views sample through it
//! ([`crate::view`]), the simulator renders and projects with it ([`crate::sim`]), and a
//! calibration describes one ([`crate::calib::Calibration::camera`]).
//!
//! # Conventions
//! - Camera frame: x right, y down, z forward along the optical axis. A point `X = (X, Y,
//!   Z)` has field angle `θ = atan2(ρ, Z)` with `ρ = √(X² + Y²)` and azimuth `φ = atan2(Y,
//!   X)` (from +x towards +y), so the image frame's axes carry over unchanged.
//! - Image frame: x right, y down, origin at the top-left pixel's corner, pixel centres at
//!   `+0.5`; the optical centre `(cx, cy)` is in that frame.
//! - The projection (MODEL.md, "The camera model for calibration"):
//!
//!   ```text
//!   u = cx + r_px(θ) · X/ρ,    v = cy + α · r_px(θ) · Y/ρ,    r_px(θ) = rmax_px · r(θ)
//!   ```
//!
//!   with `r` the lens's normalised image height and `α` the pixel aspect (pixel width over
//!   pixel height: `r_px` counts horizontal pixels, a vertical offset spans α times as many
//!   rows). For the WAF polynomial `r_px(θ) = k1 θ + k2 θ² + k3 θ³`.
//! - `r_px(θ)/ρ` is evaluated as `(r_px(θ)/θ) · (θ/ρ)`, both factors smooth: `θ/ρ` by a
//!   series in `(ρ/Z)²` near the axis, so a point on the optical axis projects (and
//!   differentiates) without a 0/0, and the same form serves every point.
//! - A point beyond θmax (in particular behind the camera for lenses with θmax < 90°) has
//!   no image: a typed [`ProjectError`], never an extrapolation of the lens curve.
//!
//! [`WafIntrinsics`] is the fit's view of a WAF camera: `k1, k2, k3, cx, cy, α` as free
//! numbers. Its evaluation never fails on a polynomial that folds (an optimiser's trial
//! step may produce one) and gives the Jacobians a Gauss–Newton or Levenberg–Marquardt step
//! needs; [`WafIntrinsics::camera`] validates once, as a calibration file is validated.

use super::{invalid, Lens, ModelError, OutsideFov, RadialLens, WafLens, WafMonotonicity};
use glam::{DMat3, DQuat, DVec2, DVec3};

/// Largest image radius [`Camera::centred`] accepts, pixels (a `2²¹`-pixel square).
pub const MAX_CENTRED_RMAX_PX: f64 = (1u64 << 20) as f64;

/// Why a point or a pixel has no image or no ray.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ProjectError {
    /// The point is the camera centre itself or not finite: it has no direction.
    #[error("the point ({x}, {y}, {z}) has no direction from the camera (zero or not finite)")]
    NoDirection {
        /// X, camera frame.
        x: f64,
        /// Y, camera frame.
        y: f64,
        /// Z, camera frame.
        z: f64,
    },
    /// The pixel position is not finite.
    #[error("the pixel position ({u}, {v}) is not finite")]
    NotFinite {
        /// Column position.
        u: f64,
        /// Row position.
        v: f64,
    },
    /// Beyond θmax (behind the camera included) or outside the image circle.
    #[error(transparent)]
    Outside(#[from] OutsideFov),
}

/// Where a point is seen: incident angle, azimuth, image height and pixel position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImagePoint {
    /// Incident angle θ, radians.
    pub theta: f64,
    /// Azimuth φ, radians, in (−π, π].
    pub phi: f64,
    /// Image height `r_px(θ)`, horizontal pixels.
    pub r_px: f64,
    /// Pixel position (image frame).
    pub pixel: DVec2,
}

/// A projection with its derivative with respect to the point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// The pixel position.
    pub pixel: DVec2,
    /// `d pixel / d X`: row 0 is `∂u/∂(X, Y, Z)`, row 1 `∂v/∂(X, Y, Z)`.
    pub d_pixel_d_point: [DVec3; 2],
}

/// A radially symmetric lens in front of a sensor: `r_px = rmax_px · r(θ)` from the
/// optical centre `(cx, cy)`, vertical offsets scaled by the pixel aspect.
///
/// The fields are private so that every camera is valid: a finite centre, `rmax_px > 0`,
/// `pixel_aspect > 0`, a sensor of at least one pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    lens: Lens,
    width: usize,
    height: usize,
    centre: DVec2,
    rmax_px: f64,
    pixel_aspect: f64,
}

impl Camera {
    /// A camera of `lens` on a `width × height` sensor with its optical centre at `centre`
    /// (image frame), image height `rmax_px` at r = 1 (horizontal pixels) and pixel aspect
    /// `pixel_aspect` (pixel width over height).
    pub fn new(
        lens: Lens,
        (width, height): (usize, usize),
        centre: DVec2,
        rmax_px: f64,
        pixel_aspect: f64,
    ) -> Result<Camera, ModelError> {
        if width == 0 || height == 0 {
            return Err(invalid(
                "sensor",
                (width.min(height)) as f64,
                format!("the sensor {width}×{height} needs at least one pixel"),
            ));
        }
        for (name, v) in [("cx", centre.x), ("cy", centre.y)] {
            if !v.is_finite() {
                return Err(invalid(name, v, "the optical centre must be finite"));
            }
        }
        if !(rmax_px.is_finite() && rmax_px > 0.0) {
            return Err(invalid(
                "rmax_px",
                rmax_px,
                "must be a finite positive number of pixels",
            ));
        }
        if !(pixel_aspect.is_finite() && pixel_aspect > 0.0) {
            return Err(invalid(
                "pixel_aspect",
                pixel_aspect,
                "must be a finite positive ratio (pixel width / height)",
            ));
        }
        Ok(Camera {
            lens,
            width,
            height,
            centre,
            rmax_px,
            pixel_aspect,
        })
    }

    /// The "whole view" image of a lens (paper Figs. 3, 5): a square of side
    /// `2 · ceil(rmax_px)` (at least 2) with the optical centre in its middle, square
    /// pixels. `rmax_px` must be in `(0, MAX_CENTRED_RMAX_PX]`.
    pub fn centred(lens: Lens, rmax_px: f64) -> Result<Camera, ModelError> {
        if !(rmax_px.is_finite() && rmax_px > 0.0 && rmax_px <= MAX_CENTRED_RMAX_PX) {
            return Err(invalid(
                "rmax_px",
                rmax_px,
                format!("must be in (0, {MAX_CENTRED_RMAX_PX}] pixels"),
            ));
        }
        let side = 2 * (rmax_px.ceil() as usize).max(1);
        let c = side as f64 / 2.0;
        Camera::new(lens, (side, side), DVec2::splat(c), rmax_px, 1.0)
    }

    /// The lens.
    pub fn lens(&self) -> &Lens {
        &self.lens
    }
    /// Sensor size `(width, height)`, pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    /// Sensor width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Sensor height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Optical centre (image frame), pixels.
    pub fn centre(&self) -> DVec2 {
        self.centre
    }
    /// Image height at r = 1, horizontal pixels.
    pub fn rmax_px(&self) -> f64 {
        self.rmax_px
    }
    /// Pixel width over pixel height.
    pub fn pixel_aspect(&self) -> f64 {
        self.pixel_aspect
    }
    /// Half field of view θmax, radians.
    pub fn theta_max(&self) -> f64 {
        self.lens.theta_max()
    }

    /// The same camera with another optical centre, image radius and pixel aspect
    /// (validated as in [`new`](Self::new)).
    pub fn with_geometry(
        &self,
        centre: DVec2,
        rmax_px: f64,
        pixel_aspect: f64,
    ) -> Result<Camera, ModelError> {
        Camera::new(
            self.lens.clone(),
            (self.width, self.height),
            centre,
            rmax_px,
            pixel_aspect,
        )
    }

    /// `r_px(θ)/θ` and its derivative in θ, pixels.
    fn radial(&self, theta: f64) -> (f64, f64) {
        if let Lens::Waf(w) = &self.lens {
            // Exact for the polynomial: no cancellation in the derivative.
            let [a0, a1, a2] = w.coefficients();
            let k = [a2, a1, a0].map(|a| a * self.rmax_px);
            return waf_radial(k, theta);
        }
        let r = self.lens.r_in_fov(theta);
        let d = self.lens.dr_dtheta_in_fov(theta);
        if theta < 1e-100 {
            // r(θ)/θ → r′(0); the derivative term is multiplied by ρ ≈ θ where it is used,
            // so its value below this angle does not matter.
            return (self.rmax_px * d, 0.0);
        }
        (
            self.rmax_px * r / theta,
            self.rmax_px * (d * theta - r) / (theta * theta),
        )
    }

    /// Project a point in camera coordinates to its pixel position.
    pub fn project(&self, point: DVec3) -> Result<DVec2, ProjectError> {
        Ok(self.project_point(point)?.pixel)
    }

    /// Project a point: incident angle, azimuth, image height and pixel position.
    pub fn project_point(&self, point: DVec3) -> Result<ImagePoint, ProjectError> {
        let t = Terms::of(point, self.theta_max())?;
        let (f, _) = self.radial(t.theta);
        let s = f * t.g;
        Ok(ImagePoint {
            theta: t.theta,
            phi: t.y.atan2(t.x),
            r_px: f * t.theta,
            pixel: DVec2::new(
                self.centre.x + s * t.x,
                self.centre.y + self.pixel_aspect * s * t.y,
            ),
        })
    }

    /// Project a point and differentiate the pixel position with respect to it.
    pub fn project_with_jacobian(&self, point: DVec3) -> Result<Projection, ProjectError> {
        let t = Terms::of(point, self.theta_max())?;
        let (f, df) = self.radial(t.theta);
        Ok(t.projection(f, df, self.centre.x, self.centre.y, self.pixel_aspect))
    }

    /// The pixel position of the ray `(θ, φ)`.
    pub fn project_angles(&self, theta: f64, phi: f64) -> Result<DVec2, OutsideFov> {
        let r = self.lens.r(theta)? * self.rmax_px;
        let (s, c) = phi.sin_cos();
        Ok(DVec2::new(
            self.centre.x + r * c,
            self.centre.y + self.pixel_aspect * r * s,
        ))
    }

    /// The ray `(θ, φ)` seen at a pixel position. The position need not lie on the
    /// sensor; it must lie inside the image circle.
    pub fn unproject_angles(&self, pixel: DVec2) -> Result<(f64, f64), ProjectError> {
        if !pixel.is_finite() {
            return Err(ProjectError::NotFinite {
                u: pixel.x,
                v: pixel.y,
            });
        }
        let dx = pixel.x - self.centre.x;
        let dy = (pixel.y - self.centre.y) / self.pixel_aspect;
        let theta = self.lens.theta(dx.hypot(dy) / self.rmax_px)?;
        Ok((theta, dy.atan2(dx)))
    }

    /// The unit ray (camera frame) seen at a pixel position.
    pub fn unproject(&self, pixel: DVec2) -> Result<DVec3, ProjectError> {
        let (theta, phi) = self.unproject_angles(pixel)?;
        Ok(ray(theta, phi))
    }

    /// The unit ray seen at image height `r_px` (horizontal pixels) and azimuth φ.
    pub fn unproject_polar(&self, r_px: f64, phi: f64) -> Result<DVec3, OutsideFov> {
        let theta = self.lens.theta(r_px / self.rmax_px)?;
        Ok(ray(theta, phi))
    }

    /// The fit's parameters of a WAF camera; `None` for other lenses.
    pub fn waf_intrinsics(&self) -> Option<WafIntrinsics> {
        let Lens::Waf(w) = &self.lens else {
            return None;
        };
        let [a0, a1, a2] = w.coefficients();
        Some(WafIntrinsics {
            k: [a2, a1, a0].map(|a| a * self.rmax_px),
            cx: self.centre.x,
            cy: self.centre.y,
            pixel_aspect: self.pixel_aspect,
            theta_max: w.theta_max(),
        })
    }
}

/// The unit vector of incident angle θ and azimuth φ.
pub fn ray(theta: f64, phi: f64) -> DVec3 {
    let (s, c) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    DVec3::new(s * cp, s * sp, c)
}

/// `(r_px(θ)/θ, d/dθ of it)` for `r_px = k1 θ + k2 θ² + k3 θ³`.
fn waf_radial(k: [f64; 3], theta: f64) -> (f64, f64) {
    (
        k[0] + theta * (k[1] + theta * k[2]),
        k[1] + 2.0 * theta * k[2],
    )
}

/// Below this ρ/Z, `θ/ρ` and its derivative come from their series.
const SERIES_T: f64 = 0.05;

/// The direction terms shared by every projection and its derivatives, at the unit point
/// `p/|p|` (the projection is homogeneous of degree 0: `J(p) = J(p/|p|) / |p|`).
struct Terms {
    /// Unit point.
    x: f64,
    y: f64,
    z: f64,
    /// `|p|`, for the Jacobian's scale.
    norm: f64,
    /// ρ of the unit point.
    rho: f64,
    theta: f64,
    /// `θ/ρ`.
    g: f64,
    /// `(1/ρ) d(θ/ρ)/dρ`.
    h: f64,
}

impl Terms {
    fn of(p: DVec3, theta_max: f64) -> Result<Terms, ProjectError> {
        let no_direction = ProjectError::NoDirection {
            x: p.x,
            y: p.y,
            z: p.z,
        };
        if !p.is_finite() {
            return Err(no_direction);
        }
        let norm = p.x.hypot(p.y).hypot(p.z);
        if !(norm > 0.0 && norm.is_finite()) {
            return Err(no_direction);
        }
        let (x, y, z) = (p.x / norm, p.y / norm, p.z / norm);
        let rho = x.hypot(y);
        let theta = rho.atan2(z);
        if theta > theta_max {
            return Err(OutsideFov::Angle {
                theta_deg: theta.to_degrees(),
                theta_max_deg: theta_max.to_degrees(),
            }
            .into());
        }
        let (g, h) = if z > 0.0 && rho < SERIES_T * z {
            // θ/ρ = (1/Z) Σ (−t²)ⁿ/(2n+1) and (1/ρ) d(θ/ρ)/dρ = (1/Z³) Σ_{n≥1} (−1)ⁿ 2n
            // t^(2n−2)/(2n+1), t = ρ/Z < 0.05: 13 terms leave < 1e-32.
            let t2 = (rho / z) * (rho / z);
            let mut g = 0.0;
            let mut h = 0.0;
            for n in (0..=13).rev() {
                let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                g = g * t2 + sign / f64::from(2 * n + 1);
            }
            for n in (1..=13).rev() {
                let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                h = h * t2 + sign * f64::from(2 * n) / f64::from(2 * n + 1);
            }
            (g / z, h / (z * z * z))
        } else {
            // ρ > 0 here: ρ = 0 with Z ≤ 0 is θ = π, beyond every lens's θmax.
            let q = rho * rho + z * z;
            (theta / rho, (z * rho / q - theta) / (rho * rho * rho))
        };
        Ok(Terms {
            x,
            y,
            z,
            norm,
            rho,
            theta,
            g,
            h,
        })
    }

    /// Pixel and `d pixel / d X` from `F = r_px(θ)/θ` and `F′ = dF/dθ`.
    fn projection(&self, f: f64, df: f64, cx: f64, cy: f64, alpha: f64) -> Projection {
        let (x, y, z) = (self.x, self.y, self.z);
        let q = self.rho * self.rho + z * z;
        let s = f * self.g;
        // X/ρ and Y/ρ: bounded, and multiplied by terms that vanish on the axis.
        let (c, sn) = if self.rho > 0.0 {
            (x / self.rho, y / self.rho)
        } else {
            (0.0, 0.0)
        };
        // dS/dX = A X/ρ + B X, dS/dZ = D, with S = F·θ/ρ.
        let a = df * self.g * z / q;
        let b = f * self.h;
        let d = -(df * self.g * self.rho + f) / q;
        let ds = |w: f64, wn: f64| a * wn + b * w;
        let du = DVec3::new(s + x * ds(x, c), x * ds(y, sn), x * d);
        let dv = DVec3::new(y * ds(x, c), s + y * ds(y, sn), y * d) * alpha;
        Projection {
            pixel: DVec2::new(cx + s * x, cy + alpha * s * y),
            d_pixel_d_point: [du / self.norm, dv / self.norm],
        }
    }
}

/// The parameters a calibration fit varies for a WAF camera: `r_px(θ) = k1 θ + k2 θ² +
/// k3 θ³` in horizontal pixels, the optical centre and the pixel aspect, over a fixed θmax.
///
/// Nothing here is validated: a trial step may fold the polynomial (`r′ ≤ 0` somewhere on
/// `[0, θmax]`) and evaluation still succeeds. [`monotonicity`](Self::monotonicity) tells
/// whether the step is admissible; [`camera`](Self::camera) validates the final result by
/// the same rule a calibration file is held to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WafIntrinsics {
    /// `(k1, k2, k3)`, pixels per radianⁿ.
    pub k: [f64; 3],
    /// Optical centre x, pixels.
    pub cx: f64,
    /// Optical centre y, pixels.
    pub cy: f64,
    /// Pixel width over pixel height α.
    pub pixel_aspect: f64,
    /// Half field of view θmax, radians (not a fit parameter).
    pub theta_max: f64,
}

/// A WAF projection with its derivatives for a fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WafProjection {
    /// Pixel position and `d pixel / d X`.
    pub projection: Projection,
    /// `d pixel / d (k1, k2, k3, cx, cy, α)`: row 0 for u, row 1 for v, columns in the
    /// order of [`WafIntrinsics::PARAMETERS`].
    pub d_pixel_d_intrinsics: [[f64; 6]; 2],
}

impl WafIntrinsics {
    /// Names of the parameters, in the order of [`Self::to_array`].
    pub const PARAMETERS: [&'static str; 6] = ["k1", "k2", "k3", "cx", "cy", "pixel_aspect"];

    /// The parameters as a vector (order of [`Self::PARAMETERS`]).
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.k[0],
            self.k[1],
            self.k[2],
            self.cx,
            self.cy,
            self.pixel_aspect,
        ]
    }

    /// Parameters from a vector (order of [`Self::PARAMETERS`]) over θmax.
    pub fn from_array(v: [f64; 6], theta_max: f64) -> WafIntrinsics {
        WafIntrinsics {
            k: [v[0], v[1], v[2]],
            cx: v[3],
            cy: v[4],
            pixel_aspect: v[5],
            theta_max,
        }
    }

    /// `r_px(θ)`, pixels; any θ, any coefficients.
    pub fn r_px(&self, theta: f64) -> f64 {
        theta * (self.k[0] + theta * (self.k[1] + theta * self.k[2]))
    }

    /// `r_px′(θ) = k1 + 2 k2 θ + 3 k3 θ²`.
    pub fn dr_px(&self, theta: f64) -> f64 {
        self.k[0] + theta * (2.0 * self.k[1] + theta * 3.0 * self.k[2])
    }

    /// `rmax_px = r_px(θmax)`.
    pub fn rmax_px(&self) -> f64 {
        self.r_px(self.theta_max)
    }

    /// The exact monotonicity analysis of `r_px` on `[0, θmax]` (the check
    /// [`WafLens::new`] applies).
    pub fn monotonicity(&self) -> WafMonotonicity {
        WafLens::monotonicity([self.k[2], self.k[1], self.k[0]], self.theta_max)
    }

    /// Project a point with the Jacobians a fit needs. Fails only for a point without a
    /// direction or beyond θmax; never because of the coefficients.
    pub fn project(&self, point: DVec3) -> Result<WafProjection, ProjectError> {
        let t = Terms::of(point, self.theta_max)?;
        let (f, df) = waf_radial(self.k, t.theta);
        let projection = t.projection(f, df, self.cx, self.cy, self.pixel_aspect);
        let (gx, gy) = (t.g * t.x, t.g * t.y);
        let th = t.theta;
        let alpha = self.pixel_aspect;
        Ok(WafProjection {
            projection,
            d_pixel_d_intrinsics: [
                [gx, th * gx, th * th * gx, 1.0, 0.0, 0.0],
                [
                    alpha * gy,
                    alpha * th * gy,
                    alpha * th * th * gy,
                    0.0,
                    1.0,
                    f * gy,
                ],
            ],
        })
    }

    /// The validated lens and its `rmax_px`: the normalised polynomial `a = (k3, k2, k1) /
    /// rmax_px`, so `r(θmax) = 1` by construction.
    pub fn lens(&self) -> Result<(WafLens, f64), ModelError> {
        let rmax_px = self.rmax_px();
        if !(rmax_px.is_finite() && rmax_px > 0.0) {
            return Err(invalid(
                "rmax_px",
                rmax_px,
                "r_px(θmax) = k1 θmax + k2 θmax² + k3 θmax³ must be a finite positive height",
            ));
        }
        let a = [self.k[2], self.k[1], self.k[0]].map(|k| k / rmax_px);
        Ok((WafLens::new(a, self.theta_max)?, rmax_px))
    }

    /// The validated camera of these parameters on a `width × height` sensor.
    pub fn camera(&self, size: (usize, usize)) -> Result<Camera, ModelError> {
        let (lens, rmax_px) = self.lens()?;
        Camera::new(
            Lens::Waf(lens),
            size,
            DVec2::new(self.cx, self.cy),
            rmax_px,
            self.pixel_aspect,
        )
    }
}

/// A rigid transformation `x ↦ R x + t` (rotation as a unit quaternion). Name poses by the
/// frames they map between: `camera_from_target.transform_point(p_target)` is the point in
/// camera coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    rotation: DQuat,
    translation: DVec3,
}

impl Default for Pose {
    fn default() -> Self {
        Pose::IDENTITY
    }
}

impl Pose {
    /// No motion.
    pub const IDENTITY: Pose = Pose {
        rotation: DQuat::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// A pose from a rotation (normalised here; it must be finite and non-zero) and a
    /// finite translation.
    pub fn new(rotation: DQuat, translation: DVec3) -> Result<Pose, ModelError> {
        let n = rotation.length();
        if !(n.is_finite() && n > 0.0) {
            return Err(invalid(
                "rotation",
                n,
                "a rotation quaternion must be finite and non-zero",
            ));
        }
        if !translation.is_finite() {
            return Err(invalid(
                "translation",
                translation.length(),
                "must be finite",
            ));
        }
        Ok(Pose {
            rotation: rotation / n,
            translation,
        })
    }

    /// A pure translation.
    pub fn from_translation(translation: DVec3) -> Result<Pose, ModelError> {
        Pose::new(DQuat::IDENTITY, translation)
    }

    /// The rotation, a unit quaternion.
    pub fn rotation(&self) -> DQuat {
        self.rotation
    }

    /// The rotation as a matrix.
    pub fn rotation_matrix(&self) -> DMat3 {
        DMat3::from_quat(self.rotation)
    }

    /// The translation t.
    pub fn translation(&self) -> DVec3 {
        self.translation
    }

    /// `R p + t`.
    pub fn transform_point(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// `R d` (a direction is not translated).
    pub fn transform_direction(&self, d: DVec3) -> DVec3 {
        self.rotation * d
    }

    /// `self ∘ inner`: first `inner`, then `self` (`c_from_a = c_from_b.compose(&b_from_a)`).
    pub fn compose(&self, inner: &Pose) -> Pose {
        // Renormalised, so that a long chain of compositions stays a rotation.
        let q = self.rotation * inner.rotation;
        Pose {
            rotation: q.normalize(),
            translation: self.rotation * inner.translation + self.translation,
        }
    }

    /// The pose a fraction `f ∈ [0, 1]` of the way from the identity to this one (the
    /// rotation slerped, the translation scaled): the instants inside one exposure.
    /// `f` outside `[0, 1]` is clamped, NaN taken as 0.
    pub fn fraction(&self, f: f64) -> Pose {
        let f = if f.is_nan() { 0.0 } else { f.clamp(0.0, 1.0) };
        Pose {
            rotation: DQuat::IDENTITY.slerp(self.rotation, f).normalize(),
            translation: self.translation * f,
        }
    }

    /// The inverse: `x ↦ Rᵀ (x − t)`.
    pub fn inverse(&self) -> Pose {
        let r = self.rotation.conjugate();
        Pose {
            rotation: r,
            translation: -(r * self.translation),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{AdWaf, FishEye};

    fn waf() -> Camera {
        let lens = WafLens::new([0.2646, -1.2751, 2.0], 60f64.to_radians()).unwrap();
        Camera::new(
            Lens::Waf(lens),
            (1280, 960),
            DVec2::new(640.5, 479.0),
            470.0,
            1.1,
        )
        .unwrap()
    }

    #[test]
    fn on_axis_point_projects_to_the_centre_with_a_finite_jacobian() {
        let cam = waf();
        let p = cam
            .project_with_jacobian(DVec3::new(0.0, 0.0, 2.0))
            .unwrap();
        assert_eq!(p.pixel, cam.centre());
        // At the axis du/dX = r_px′(0)/Z = k1/Z, dv/dY = α k1/Z.
        let k1 = 2.0 * 470.0;
        assert!((p.d_pixel_d_point[0].x - k1 / 2.0).abs() < 1e-9);
        assert!((p.d_pixel_d_point[1].y - 1.1 * k1 / 2.0).abs() < 1e-9);
        assert_eq!(p.d_pixel_d_point[0].z, 0.0);
    }

    #[test]
    fn beyond_theta_max_and_behind_are_errors() {
        let cam = waf();
        assert!(matches!(
            cam.project(DVec3::new(10.0, 0.0, 1.0)),
            Err(ProjectError::Outside(OutsideFov::Angle { .. }))
        ));
        assert!(cam.project(DVec3::new(0.0, 0.0, -1.0)).is_err());
        assert!(matches!(
            cam.project(DVec3::ZERO),
            Err(ProjectError::NoDirection { .. })
        ));
        assert!(cam.project(DVec3::new(f64::NAN, 0.0, 1.0)).is_err());
        assert!(cam.unproject(DVec2::new(-1e4, 0.0)).is_err());
        // A fish-eye beyond 90° sees behind its plane.
        let fe = Camera::centred(Lens::Fe(FishEye::new(2.5).unwrap()), 100.0).unwrap();
        assert!(fe.project(DVec3::new(1.0, 0.0, -0.5)).is_ok());
    }

    #[test]
    fn centred_is_one_rule() {
        let lens = Lens::AdWaf(AdWaf::from_degrees(9.826, 19.107, 34.715, 60.0, [1.0; 4]).unwrap());
        let cam = Camera::centred(lens.clone(), 255.3).unwrap();
        assert_eq!(cam.size(), (512, 512));
        assert_eq!(cam.centre(), DVec2::splat(256.0));
        assert!(Camera::centred(lens.clone(), 0.0).is_err());
        assert!(Camera::centred(lens, 1e300).is_err());
    }

    #[test]
    fn a_folding_trial_step_still_evaluates() {
        let good = waf().waf_intrinsics().unwrap();
        let folded = WafIntrinsics {
            k: [good.k[0], -5.0 * good.k[0], good.k[2]],
            ..good
        };
        assert!(folded.monotonicity().first_fold.is_some());
        let p = folded.project(DVec3::new(0.3, 0.2, 1.0)).unwrap();
        assert!(p.projection.pixel.is_finite());
        assert!(folded.camera((1280, 960)).is_err());
        let back = good.camera((1280, 960)).unwrap();
        let r_max = waf().lens().r_max();
        assert!((back.rmax_px() - 470.0 * r_max).abs() < 1e-9);
    }

    #[test]
    fn pose_inverse_and_compose() {
        let a = Pose::new(
            DQuat::from_rotation_y(0.3) * DQuat::from_rotation_x(-0.2),
            DVec3::new(1.0, -2.0, 0.5),
        )
        .unwrap();
        let b = Pose::new(DQuat::from_rotation_z(1.1), DVec3::new(0.0, 3.0, -1.0)).unwrap();
        let p = DVec3::new(0.7, -0.1, 4.0);
        let ab = a.compose(&b);
        assert!((ab.transform_point(p) - a.transform_point(b.transform_point(p))).length() < 1e-12);
        assert!((a.inverse().transform_point(a.transform_point(p)) - p).length() < 1e-12);
        assert!(Pose::new(DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0), DVec3::ZERO).is_err());
        // Half of a single-axis rotation is the rotation by half the angle.
        let half = b.fraction(0.5);
        let want = Pose::new(DQuat::from_rotation_z(0.55), DVec3::new(0.0, 1.5, -0.5)).unwrap();
        assert!((half.transform_point(p) - want.transform_point(p)).length() < 1e-12);
        assert_eq!(b.fraction(0.0).transform_point(p), p);
        assert!(Pose::from_translation(DVec3::new(f64::NAN, 0.0, 0.0)).is_err());
    }
}
