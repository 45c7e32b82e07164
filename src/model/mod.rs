//! Lens models: pure maths, `f64`, no I/O, no threads.
//!
//! Every radially symmetric lens of the paper implements [`RadialLens`]: the image height
//! `r(θ)` (normalised so that `r(θmax) = 1` when every scale factor is 1), its inverse
//! `θ(r)`, the slope `dr/dθ`, and from them the radial and tangential magnifications
//! `dr/dh` and `r/h` with respect to the normalised object height `h = tan θ / tan θmax`.
//! Later code (remap, views, calibration, simulation) uses any lens through that trait or
//! through the [`Lens`] enum, which dispatches to the concrete models, and a lens on a
//! sensor through [`camera::Camera`], the crate's one camera model (projection of 3D
//! points, unprojection, Jacobians for a fit, the unchecked [`WafIntrinsics`] an optimiser
//! varies, and the rigid [`Pose`]).
//!
//! # Conventions
//! - Angles are radians in code and degrees only at the user interface (`*_deg` fields of
//!   [`LensSpec`], the CLI).
//! - `r` is normalised; `r_px = rmax · r` is the caller's business.
//! - The forward map is defined on the closed field of view `[0, θmax]`; the inverse on
//!   `[0, r(θmax)]`. Anything else (including NaN) is an [`OutsideFov`] error, never a NaN
//!   or an extrapolation.
//! - Where a region is flat (a scale factor `cᵢ = 0`), the inverse returns the *smallest*
//!   angle with that image height, i.e. the start of the flat region.
//!
//! The equations, their derivations and the cases that break naive code are in
//! `MODEL.md` (shared spec); each model's docs restate the formulas they evaluate.

mod adwaf;
pub mod camera;
mod klens;
mod lp;
pub mod paper;
mod rf;
mod simple;
mod spec;
mod waf;

pub use adwaf::{AdWaf, AdWafRegion};
pub use camera::{
    Camera, ImagePoint, Pose, ProjectError, Projection, WafIntrinsics, WafProjection,
};
pub use klens::KLens;
pub use lp::LpLens;
pub use rf::{RfGrid, RfLayout, RfRing};
pub use simple::{FishEye, Pinhole};
pub use spec::{Lens, LensKind, LensSpec};
pub use waf::{WafLens, WafMonotonicity};

use std::f64::consts::FRAC_PI_2;

/// A value outside the domain of a lens map.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OutsideFov {
    /// An incident angle outside `[0, θmax]` (or NaN).
    #[error(
        "incident angle θ = {}° is outside the field of view [0°, {}°]",
        fmt_number(*theta_deg),
        fmt_number(*theta_max_deg)
    )]
    Angle {
        /// The angle asked for, degrees.
        theta_deg: f64,
        /// The lens's half field of view, degrees.
        theta_max_deg: f64,
    },
    /// An image height outside `[0, r(θmax)]` (or NaN).
    #[error(
        "image height r = {} is outside the image [0, {}] (normalised)",
        fmt_number(*r),
        fmt_number(*r_max)
    )]
    Height {
        /// The image height asked for (normalised).
        r: f64,
        /// The image height at θmax (normalised).
        r_max: f64,
    },
}

/// Why a lens could not be built or a quantity not evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A parameter violates a constraint of the model (numbers printed by
    /// [`fmt_number`]: `1e300`, not 301 digits).
    #[error("invalid lens parameter {param} = {}: {constraint}", fmt_number(*value))]
    InvalidParameter {
        /// Parameter name as the user writes it (`theta0`, `c2`, `a1`, …).
        param: &'static str,
        /// The value given (radians for angles are converted to degrees in `param`'s
        /// `_deg` spelling where that is what the user wrote).
        value: f64,
        /// The constraint it violates, in words.
        constraint: String,
    },
    /// A WAF polynomial that is not strictly increasing on `[0, θmax]`.
    #[error(
        "the WAF polynomial is not strictly increasing on [0°, {theta_max_deg}°]: \
         r′(θ) = 3·a0·θ² + 2·a1·θ + a2 reaches 0 at θ = {}° (r′ = {} there, zero to rounding; \
         the lens folds over from there on); check the calibration's a0, a1, a2 and θmax",
        fmt_number(*theta_deg), fmt_number(*slope)
    )]
    NotMonotonic {
        /// First angle in the field of view where `r′ ≤ 0`, degrees.
        theta_deg: f64,
        /// `r′` there.
        slope: f64,
        /// The lens's half field of view, degrees.
        theta_max_deg: f64,
    },
    /// A lens map evaluated outside its domain.
    #[error(transparent)]
    Outside(#[from] OutsideFov),
    /// The object height `h = tan θ / tan θmax` does not exist (θ or θmax ≥ 90°).
    #[error(
        "object height h = tan θ / tan θmax is undefined for θ = {theta_deg}° with θmax = {theta_max_deg}° \
         (needs both below 90°)"
    )]
    NoObjectHeight {
        /// The angle asked for, degrees.
        theta_deg: f64,
        /// The lens's half field of view, degrees.
        theta_max_deg: f64,
    },
}

/// A radially symmetric lens: image height as a function of the incident angle.
///
/// Implementors provide the maps on their domain (`*_in_fov`, called only with arguments
/// already checked to lie in the field of view); the checked methods are provided.
pub trait RadialLens: std::fmt::Debug + Send + Sync {
    /// Short name (`adwaf`, `lp`, `fe`, `phc`, `waf`, `klens`).
    fn name(&self) -> &'static str;

    /// Half field of view θmax, radians.
    fn theta_max(&self) -> f64;

    /// `r(θ)` for `0 ≤ θ ≤ θmax`.
    fn r_in_fov(&self, theta: f64) -> f64;

    /// `dr/dθ` for `0 ≤ θ ≤ θmax` (one-sided at region boundaries: the value of the region
    /// that contains θ under the model's `θ ≤ boundary` convention).
    fn dr_dtheta_in_fov(&self, theta: f64) -> f64;

    /// `θ(r)` for `0 ≤ r ≤ r_max()`; the smallest angle with that height.
    fn theta_in_fov(&self, r: f64) -> f64;

    /// Image height at θmax (normalised; 1 for most lenses with unit scale factors).
    fn r_max(&self) -> f64 {
        self.r_in_fov(self.theta_max())
    }

    /// Image height `r(θ)`, normalised.
    fn r(&self, theta: f64) -> Result<f64, OutsideFov> {
        self.check_angle(theta)?;
        Ok(self.r_in_fov(theta))
    }

    /// Incident angle `θ(r)`, radians: the inverse of [`r`](Self::r).
    ///
    /// Heights up to four ulps above `r(θmax)` are accepted as θmax: where a lens is nearly
    /// flat, the rounding of `r(θ)` for θ just below θmax can exceed the rounded `r(θmax)`,
    /// and such a height is inside the field of view, not an extrapolation.
    fn theta(&self, r: f64) -> Result<f64, OutsideFov> {
        let r_max = self.r_max();
        let slack = 4.0 * f64::EPSILON * r_max.abs();
        if r >= 0.0 && r <= r_max + slack {
            Ok(self.theta_in_fov(r).clamp(0.0, self.theta_max()))
        } else {
            Err(OutsideFov::Height { r, r_max })
        }
    }

    /// `dr/dθ` at θ.
    fn dr_dtheta(&self, theta: f64) -> Result<f64, OutsideFov> {
        self.check_angle(theta)?;
        Ok(self.dr_dtheta_in_fov(theta))
    }

    /// Normalised object height `h = tan θ / tan θmax`.
    fn h(&self, theta: f64) -> Result<f64, ModelError> {
        self.check_angle(theta)?;
        let tan_max = self.tan_theta_max()?;
        if theta >= FRAC_PI_2 {
            return Err(self.no_object_height(theta));
        }
        Ok(theta.tan() / tan_max)
    }

    /// Radial magnification `dr/dh = dr/dθ · cos²θ · tan θmax`.
    fn dr_dh(&self, theta: f64) -> Result<f64, ModelError> {
        self.check_angle(theta)?;
        let tan_max = self.tan_theta_max()?;
        if theta >= FRAC_PI_2 {
            return Err(self.no_object_height(theta));
        }
        let c = theta.cos();
        Ok(self.dr_dtheta_in_fov(theta) * c * c * tan_max)
    }

    /// Tangential magnification `r/h`, with its θ → 0 limit `dr/dh(0)` (no 0/0).
    fn r_over_h(&self, theta: f64) -> Result<f64, ModelError> {
        self.check_angle(theta)?;
        let tan_max = self.tan_theta_max()?;
        if theta >= FRAC_PI_2 {
            return Err(self.no_object_height(theta));
        }
        // Below this, tan θ and r(θ) lose relative precision to subnormals; the limit is
        // exact to far better than f64 resolution there.
        if theta < 1e-150 {
            return self.dr_dh(0.0);
        }
        Ok(self.r_in_fov(theta) * tan_max / theta.tan())
    }

    /// `Ok` when θ lies in `[0, θmax]`.
    fn check_angle(&self, theta: f64) -> Result<(), OutsideFov> {
        let theta_max = self.theta_max();
        if theta >= 0.0 && theta <= theta_max {
            Ok(())
        } else {
            Err(OutsideFov::Angle {
                theta_deg: theta.to_degrees(),
                theta_max_deg: theta_max.to_degrees(),
            })
        }
    }

    /// `tan θmax`, or an error when θmax ≥ 90° (object heights undefined).
    fn tan_theta_max(&self) -> Result<f64, ModelError> {
        let theta_max = self.theta_max();
        if theta_max >= FRAC_PI_2 {
            Err(self.no_object_height(theta_max))
        } else {
            Ok(theta_max.tan())
        }
    }

    /// The error for an undefined object height at θ.
    fn no_object_height(&self, theta: f64) -> ModelError {
        ModelError::NoObjectHeight {
            theta_deg: theta.to_degrees(),
            theta_max_deg: self.theta_max().to_degrees(),
        }
    }
}

/// A number for a message: the shortest decimal that reads back as `v` where that is
/// short, exponent form otherwise (`1e300`, not a 301-digit integer; `1e-300`, not 300
/// zeros).
pub fn fmt_number(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-4..1e9).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// A derived number for a message, to `sig` significant digits (at least 1): `0.0001478`,
/// `147.8`, `1.478e8`, not every digit of an `f64` that nobody typed.
pub fn fmt_sig(v: f64, sig: usize) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let sig = sig.max(1);
    if (1e-4..1e9).contains(&a) {
        // Digits after the point for `sig` significant ones; trailing zeros dropped.
        let exp = a.log10().floor() as i64;
        let decimals = (sig as i64 - 1 - exp).max(0) as usize;
        let text = format!("{v:.decimals$}");
        if text.contains('.') {
            text.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            text
        }
    } else {
        format!("{v:.prec$e}", prec = sig - 1)
    }
}

/// Check that `value` is finite.
pub(crate) fn finite(param: &'static str, value: f64) -> Result<f64, ModelError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(invalid(param, value, "must be a finite number"))
    }
}

/// Build an [`ModelError::InvalidParameter`].
pub(crate) fn invalid(
    param: &'static str,
    value: f64,
    constraint: impl Into<String>,
) -> ModelError {
    ModelError::InvalidParameter {
        param,
        value,
        constraint: constraint.into(),
    }
}

/// Validate a half field of view in radians: `0 < θmax < limit`.
pub(crate) fn check_theta_max(theta_max: f64, limit: f64) -> Result<f64, ModelError> {
    finite("theta_max", theta_max)?;
    if theta_max > 0.0 && theta_max < limit {
        Ok(theta_max)
    } else {
        Err(invalid(
            "theta_max",
            theta_max.to_degrees(),
            format!("θmax must satisfy 0° < θmax < {}°", limit.to_degrees()),
        ))
    }
}

/// Validate boundary ordering `lower ≤ value ≤ upper` (angles in radians, reported in
/// degrees).
pub(crate) fn check_between(
    param: &'static str,
    value: f64,
    lower: (&str, f64),
    upper: (&str, f64),
) -> Result<f64, ModelError> {
    finite(param, value)?;
    if value >= lower.1 && value <= upper.1 {
        Ok(value)
    } else {
        Err(invalid(
            param,
            value.to_degrees(),
            format!(
                "must satisfy {} ({}°) ≤ {param} ≤ {} ({}°)",
                lower.0,
                lower.1.to_degrees(),
                upper.0,
                upper.1.to_degrees()
            ),
        ))
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn derived_numbers_are_printed_to_a_few_significant_digits() {
        assert_eq!(super::fmt_sig(0.00014780166891254423, 4), "0.0001478");
        assert_eq!(super::fmt_sig(147.80166891254424, 4), "147.8");
        assert_eq!(super::fmt_sig(147801668.91254425, 4), "147801669");
        assert_eq!(super::fmt_sig(1.5e12, 3), "1.50e12");
        assert_eq!(super::fmt_sig(-2.0, 4), "-2");
        assert_eq!(super::fmt_sig(0.0, 4), "0");
        assert_eq!(super::fmt_sig(f64::NAN, 4), "NaN");
    }

    use super::fmt_number;

    #[test]
    fn numbers_switch_to_exponent_form_when_huge_or_tiny() {
        assert_eq!(fmt_number(1e300), "1e300");
        assert_eq!(fmt_number(-1e-300), "-1e-300");
        assert_eq!(fmt_number(470.0), "470");
        assert_eq!(fmt_number(0.25), "0.25");
        assert_eq!(fmt_number(0.0), "0");
        assert_eq!(fmt_number(f64::NAN), "NaN");
        assert_eq!(fmt_number(123456789.0), "123456789");
        assert_eq!(fmt_number(1.5e9), "1.5e9");
    }
}
