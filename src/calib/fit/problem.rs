//! The least-squares problem of the joint refinement: every corner's reprojection error as
//! a function of the free intrinsics and of every view's pose, with its analytic Jacobian,
//! in the form the `levenberg-marquardt` crate minimises.
//!
//! # Parameters
//! `[free intrinsics in WafIntrinsics::PARAMETERS order] ++ [δ (3), t (3)] per view`: the
//! board-to-camera rotation of view `v` is `exp(δ_v) · R0_v` about a base rotation `R0_v`
//! that [`Problem::rebase`] moves to the current estimate between solver runs, so δ stays
//! small and the parameterisation is smooth (no gimbal lock, no quaternion norm).
//! `d/dδ (exp(δ) q) = −[exp(δ) q]× J_l(δ)`, with `J_l` the left Jacobian of SO(3).
//!
//! # Admissible steps
//! A trial step whose polynomial is not strictly increasing on `[0, θ_seen]` (θ_seen: the
//! largest field angle of any corner at that step), or that moves a corner behind the
//! camera, is refused: its residuals are returned as [`REFUSED_RESIDUAL`], far above any
//! accepted point's, so the trust-region solver shrinks its step and tries again. Every
//! accepted iterate therefore satisfies the monotonicity the calibration file demands.
//!
//! # Robust loss
//! Huber's, by iteratively reweighted least squares: each corner's two residuals carry
//! `√w` with `w = min(1, δ/|e|)` from the previous solution ([`Problem::reweight`]).

use super::linear::WORKING_THETA_MAX;
use crate::model::{Pose, WafIntrinsics};
use glam::{DMat3, DQuat, DVec2, DVec3};
use levenberg_marquardt::LeastSquaresProblem;
use nalgebra::{DMatrix, DVector, Dyn, Owned};

/// The residual of every component for a refused trial step, pixels.
pub(super) const REFUSED_RESIDUAL: f64 = 1e9;

/// One corner: its board position (mm), where it was seen, and its Huber weight's root.
#[derive(Debug, Clone, Copy)]
pub(super) struct Obs {
    pub board: DVec3,
    pub pixel: DVec2,
    pub sqrt_w: f64,
}

/// One view's corners and its base rotation.
#[derive(Debug, Clone)]
pub(super) struct Block {
    pub obs: Vec<Obs>,
    pub base: DQuat,
}

/// The problem: views, which intrinsics are free, and the current parameters.
#[derive(Debug, Clone)]
pub(super) struct Problem {
    pub blocks: Vec<Block>,
    /// Which of `(k1, k2, k3, cx, cy, α)` are free.
    pub free: [bool; 6],
    /// Every intrinsic's value; the free ones are overwritten from `x`.
    pub intrinsics: [f64; 6],
    pub x: DVector<f64>,
}

/// `[v]×`.
fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

/// The left Jacobian of SO(3) at δ: `I + (1 − cos θ)/θ² [δ]× + (θ − sin θ)/θ³ [δ]×²`.
fn left_jacobian(d: DVec3) -> DMat3 {
    let t2 = d.length_squared();
    let (a, b) = if t2 < 1e-8 {
        // Series: (1 − cos θ)/θ² = 1/2 − θ²/24, (θ − sin θ)/θ³ = 1/6 − θ²/120.
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let k = skew(d);
    DMat3::IDENTITY + k * a + k * k * b
}

impl Problem {
    /// A problem over `blocks` starting at `intrinsics` and `poses` (one per block).
    pub fn new(
        blocks: Vec<Block>,
        free: [bool; 6],
        intrinsics: &WafIntrinsics,
        poses: &[Pose],
    ) -> Problem {
        let all = intrinsics.to_array();
        let n_free = free.iter().filter(|f| **f).count();
        let mut x = DVector::zeros(n_free + 6 * blocks.len());
        let mut i = 0;
        for (j, f) in free.iter().enumerate() {
            if *f {
                x[i] = all[j];
                i += 1;
            }
        }
        let mut blocks = blocks;
        for (b, (block, pose)) in blocks.iter_mut().zip(poses).enumerate() {
            block.base = pose.rotation();
            let t = pose.translation();
            let o = n_free + 6 * b;
            x[o + 3] = t.x;
            x[o + 4] = t.y;
            x[o + 5] = t.z;
        }
        Problem {
            blocks,
            free,
            intrinsics: all,
            x,
        }
    }

    fn n_free(&self) -> usize {
        self.free.iter().filter(|f| **f).count()
    }

    /// Number of residuals (two per corner).
    pub fn residual_count(&self) -> usize {
        self.blocks.iter().map(|b| 2 * b.obs.len()).sum()
    }

    /// The intrinsics at the current parameters (θmax: the working limit).
    pub fn current_intrinsics(&self) -> WafIntrinsics {
        let mut all = self.intrinsics;
        let mut i = 0;
        for (j, f) in self.free.iter().enumerate() {
            if *f {
                all[j] = self.x[i];
                i += 1;
            }
        }
        WafIntrinsics::from_array(all, WORKING_THETA_MAX)
    }

    fn delta(&self, b: usize) -> (DVec3, DVec3) {
        let o = self.n_free() + 6 * b;
        (
            DVec3::new(self.x[o], self.x[o + 1], self.x[o + 2]),
            DVec3::new(self.x[o + 3], self.x[o + 4], self.x[o + 5]),
        )
    }

    /// View `b`'s pose (`camera_from_board`) at the current parameters.
    pub fn pose(&self, b: usize) -> Pose {
        let (d, t) = self.delta(b);
        let q = (DQuat::from_scaled_axis(d) * self.blocks[b].base).normalize();
        Pose::new(q, t).unwrap_or(Pose::IDENTITY)
    }

    /// Fold δ into the base rotations (δ = 0 afterwards): the same poses, a fresh
    /// linearisation point for the next solver run.
    pub fn rebase(&mut self) {
        let n = self.n_free();
        for b in 0..self.blocks.len() {
            let pose = self.pose(b);
            self.blocks[b].base = pose.rotation();
            let o = n + 6 * b;
            for k in 0..3 {
                self.x[o + k] = 0.0;
            }
        }
    }

    /// Unweighted reprojection errors `projected − seen` of every corner, by view (`None`
    /// for a corner without an image at the current parameters).
    pub fn errors(&self) -> Vec<Vec<Option<DVec2>>> {
        let k = self.current_intrinsics();
        (0..self.blocks.len())
            .map(|b| {
                let pose = self.pose(b);
                self.blocks[b]
                    .obs
                    .iter()
                    .map(|o| {
                        k.project(pose.transform_point(o.board))
                            .ok()
                            .map(|p| p.projection.pixel - o.pixel)
                    })
                    .collect()
            })
            .collect()
    }

    /// The largest field angle of any corner at the current parameters, radians.
    pub fn theta_seen(&self) -> f64 {
        let mut seen: f64 = 0.0;
        for b in 0..self.blocks.len() {
            let pose = self.pose(b);
            for o in &self.blocks[b].obs {
                let p = pose.transform_point(o.board);
                seen = seen.max(p.x.hypot(p.y).atan2(p.z));
            }
        }
        seen
    }

    /// Huber weights `min(1, δ/|e|)` from the current errors; returns the largest change
    /// of a weight.
    pub fn reweight(&mut self, huber_px: f64) -> f64 {
        let errors = self.errors();
        let mut change: f64 = 0.0;
        for (block, errs) in self.blocks.iter_mut().zip(errors) {
            for (o, e) in block.obs.iter_mut().zip(errs) {
                let w = match e {
                    Some(e) if e.length() > huber_px => huber_px / e.length(),
                    _ => 1.0,
                };
                let s = w.sqrt();
                change = change.max((s * s - o.sqrt_w * o.sqrt_w).abs());
                o.sqrt_w = s;
            }
        }
        change
    }

    /// Whether the current parameters are an admissible point (monotonic on the seen
    /// field, every corner in front).
    fn admissible(&self, k: &WafIntrinsics) -> bool {
        let seen = self.theta_seen();
        if seen.is_nan() || seen >= WORKING_THETA_MAX {
            return false;
        }
        let on_seen = WafIntrinsics {
            theta_max: seen.max(1e-6),
            ..*k
        };
        k.k.iter().all(|v| v.is_finite()) && on_seen.monotonicity().first_fold.is_none()
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let m = self.residual_count();
        let refused = || Some(DVector::from_element(m, REFUSED_RESIDUAL));
        let k = self.current_intrinsics();
        if !self.admissible(&k) {
            return refused();
        }
        let mut r = DVector::zeros(m);
        let mut row = 0;
        for (b, block) in self.blocks.iter().enumerate() {
            let pose = self.pose(b);
            for o in &block.obs {
                let Ok(p) = k.project(pose.transform_point(o.board)) else {
                    return refused();
                };
                let e = (p.projection.pixel - o.pixel) * o.sqrt_w;
                r[row] = e.x;
                r[row + 1] = e.y;
                row += 2;
            }
        }
        Some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let m = self.residual_count();
        let n = self.x.len();
        let n_free = self.n_free();
        let k = self.current_intrinsics();
        let mut jac = DMatrix::zeros(m, n);
        let mut row = 0;
        for (b, block) in self.blocks.iter().enumerate() {
            let (d, t) = self.delta(b);
            let rot = DQuat::from_scaled_axis(d);
            let jl = left_jacobian(d);
            let col = n_free + 6 * b;
            for o in &block.obs {
                let q = rot * (block.base * o.board);
                let Ok(p) = k.project(q + t) else {
                    // Not an accepted point: the solver asks for Jacobians only there.
                    row += 2;
                    continue;
                };
                // dX/dδ = −[R q]× J_l(δ)
                let dx_dd = -(skew(q) * jl);
                for axis in 0..2 {
                    let g = p.projection.d_pixel_d_point[axis] * o.sqrt_w;
                    let mut c = 0;
                    for (j, f) in self.free.iter().enumerate() {
                        if *f {
                            jac[(row + axis, c)] = p.d_pixel_d_intrinsics[axis][j] * o.sqrt_w;
                            c += 1;
                        }
                    }
                    // gᵀ (dX/dδ): the row vector times the matrix.
                    let gd = dx_dd.transpose() * g;
                    jac[(row + axis, col)] = gd.x;
                    jac[(row + axis, col + 1)] = gd.y;
                    jac[(row + axis, col + 2)] = gd.z;
                    jac[(row + axis, col + 3)] = g.x;
                    jac[(row + axis, col + 4)] = g.y;
                    jac[(row + axis, col + 5)] = g.z;
                }
                row += 2;
            }
        }
        Some(jac)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::WafIntrinsics;

    fn problem() -> Problem {
        let k = WafIntrinsics {
            k: [940.0, -599.3, 124.4],
            cx: 641.3,
            cy: 478.6,
            pixel_aspect: 1.03,
            theta_max: WORKING_THETA_MAX,
        };
        let board: Vec<DVec3> = (0..4)
            .flat_map(|r| (0..5).map(move |c| DVec3::new(c as f64 * 30.0, r as f64 * 30.0, 0.0)))
            .collect();
        let poses = [
            Pose::new(
                DQuat::from_rotation_y(0.4) * DQuat::from_rotation_x(-0.3),
                DVec3::new(-50.0, 20.0, 250.0),
            )
            .unwrap(),
            Pose::new(DQuat::from_rotation_z(1.0), DVec3::new(150.0, -80.0, 200.0)).unwrap(),
        ];
        let blocks = poses
            .iter()
            .map(|pose| Block {
                obs: board
                    .iter()
                    .map(|p| Obs {
                        board: *p,
                        pixel: k
                            .project(pose.transform_point(*p))
                            .unwrap()
                            .projection
                            .pixel
                            + DVec2::new(0.3, -0.2),
                        sqrt_w: 0.9,
                    })
                    .collect(),
                base: DQuat::IDENTITY,
            })
            .collect();
        let mut p = Problem::new(blocks, [true; 6], &k, &poses);
        // Off the base rotation, where J_l(δ) ≠ I matters.
        let n = p.x.len();
        for (i, v) in [0.05, -0.12, 0.2].iter().enumerate() {
            p.x[6 + i] = *v;
            p.x[12 + i] = -*v;
        }
        assert_eq!(n, 6 + 12);
        p
    }

    #[test]
    fn analytic_jacobian_matches_central_differences() {
        let mut p = problem();
        let jac = p.jacobian().unwrap();
        let x0 = p.x.clone();
        for c in 0..x0.len() {
            // A step relative to the parameter's size (k1 ~ 1e3, δ ~ 0.1).
            let h = 1e-6 * x0[c].abs().max(1.0);
            let mut xp = x0.clone();
            xp[c] += h;
            p.set_params(&xp);
            let rp = p.residuals().unwrap();
            let mut xm = x0.clone();
            xm[c] -= h;
            p.set_params(&xm);
            let rm = p.residuals().unwrap();
            p.set_params(&x0);
            for r in 0..rp.len() {
                let fd = (rp[r] - rm[r]) / (2.0 * h);
                let an = jac[(r, c)];
                assert!(
                    (fd - an).abs() <= 1e-6 * (1.0 + an.abs()),
                    "d r{r} / d x{c}: analytic {an}, finite difference {fd}"
                );
            }
        }
    }

    #[test]
    fn a_folding_step_is_refused() {
        let mut p = problem();
        assert!(p
            .residuals()
            .unwrap()
            .iter()
            .all(|r| *r != REFUSED_RESIDUAL));
        // k2 so negative that r′ < 0 inside the seen field.
        p.x[1] = -3000.0;
        assert!(p
            .residuals()
            .unwrap()
            .iter()
            .all(|r| *r == REFUSED_RESIDUAL));
    }

    #[test]
    fn rebasing_keeps_the_poses() {
        let mut p = problem();
        let before: Vec<Pose> = (0..2).map(|b| p.pose(b)).collect();
        let r0 = p.residuals().unwrap();
        p.rebase();
        for (b, pose) in before.iter().enumerate() {
            let q = DVec3::new(10.0, 20.0, 0.0);
            assert!((p.pose(b).transform_point(q) - pose.transform_point(q)).length() < 1e-9);
        }
        assert!((p.residuals().unwrap() - r0).norm() < 1e-8);
    }
}
