//! Camera motion between frames (eq. 29). The simulated camera itself is the crate's one
//! camera model, [`crate::model::Camera`]; poses are [`crate::model::Pose`].
//!
//! # Conventions
//! Camera frame: x right, y down, z along the optical axis (forward), so that the image
//! frame's x right / y down and the azimuth φ from +x towards +y carry over unchanged. The
//! paper puts its optical axis on y: its forward translation Ty is our `tz`, its rotation
//! about the optical axis ψy is our rotation about z.

use crate::model::{ModelError, Pose};
use glam::{DQuat, DVec3};

/// A rigid camera motion between two frames (eq. 29): a point's camera coordinates move
/// as `p_i = R⁻¹ p_{i−1} − T`, with R the rotation by ψx, ψy, ψz (applied about x, then
/// y, then z) and T the translation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Motion {
    /// Rotation angles (ψx, ψy, ψz) about the camera axes, degrees.
    #[serde(default)]
    pub rotation_deg: [f64; 3],
    /// Translation (tx, ty, tz) in scene units; tz is along the optical axis.
    #[serde(default)]
    pub translation: [f64; 3],
}

impl Motion {
    /// No motion.
    pub const NONE: Motion = Motion {
        rotation_deg: [0.0; 3],
        translation: [0.0; 3],
    };

    /// The rotation R, a unit quaternion (for finite angles).
    pub fn rotation(&self) -> DQuat {
        let [x, y, z] = self.rotation_deg.map(f64::to_radians);
        DQuat::from_rotation_z(z) * DQuat::from_rotation_y(y) * DQuat::from_rotation_x(x)
    }

    /// The motion as the rigid map from the previous frame's camera coordinates to the
    /// next's (`next_from_previous`: `p ↦ R⁻¹ p − T`); an error names a non-finite field.
    pub fn pose(&self) -> Result<Pose, ModelError> {
        for (field, v) in [
            ("rotation_deg", self.rotation_deg),
            ("translation", self.translation),
        ] {
            if let Some(bad) = v.iter().copied().find(|x| !x.is_finite()) {
                return Err(crate::model::invalid(
                    field,
                    bad,
                    "every component of a motion must be a finite number",
                ));
            }
        }
        Pose::new(
            self.rotation().conjugate(),
            -DVec3::from_array(self.translation),
        )
    }

    /// Move a point's camera coordinates by this motion.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation().conjugate() * p - DVec3::from_array(self.translation)
    }

    /// The paper's lateral motion: `Tx = L/20`.
    pub fn lateral(distance: f64) -> Self {
        Motion {
            rotation_deg: [0.0; 3],
            translation: [distance / 20.0, 0.0, 0.0],
        }
    }

    /// The paper's forward motion along the optical axis: `Ty = L/10` (our tz).
    pub fn forward(distance: f64) -> Self {
        Motion {
            rotation_deg: [0.0; 3],
            translation: [0.0, 0.0, distance / 10.0],
        }
    }

    /// The paper's rotation about the optical axis (ψy = 10° in its axes; our z).
    pub fn roll(deg: f64) -> Self {
        Motion {
            rotation_deg: [0.0, 0.0, deg],
            translation: [0.0; 3],
        }
    }
}
