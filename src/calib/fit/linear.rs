//! The initialisation that needs no guess: OCamCalib's linear estimate (Scaramuzza et al.,
//! "A Toolbox for Easily Calibrating Omnidirectional Cameras", IROS 2006) with its centre
//! search, turned into the WAF polynomial.
//!
//! For a radially symmetric lens with square pixels and a known centre, a corner's image
//! offset `(u, v)` from the centre points the same way as its camera-frame position `(Xc,
//! Yc)` (Tsai's radial alignment constraint): `u·Yc − v·Xc = 0`, whatever the lens curve.
//! With `Xc = r11 X + r12 Y + t1`, `Yc = r21 X + r22 Y + t2` for a board corner `(X, Y, 0)`
//! this is linear and homogeneous in `(r11, r12, t1, r21, r22, t2)`: one null vector per
//! view (step 1). Orthonormality of the rotation's first two columns gives `r31, r32` up to
//! a sign and the scale. The remaining unknowns, `t3` of every view and the lens, come from
//! the other two components of `(u, v, g(ρ)) × (Xc, Yc, Zc) = 0` with OCamCalib's
//! polynomial `g(ρ) = a0 + a2 ρ² + a3 ρ³ + a4 ρ⁴` — linear again, over all views at once
//! (step 2), and the tilt sign of each view is the one whose own step-2 fit is better.
//!
//! With the poses known, every corner's field angle θ is known, and `r_px = k1 θ + k2 θ² +
//! k3 θ³` is a linear least-squares fit to the observed radii: the WAF model. The optical
//! centre is searched on a shrinking grid around the image centre, scored by the
//! reprojection error of the resulting model. The pixel aspect starts at 1.
//!
//! Pure maths: everything arrives as arguments.

use super::ViewData;
use crate::model::{Pose, WafIntrinsics};
use glam::{DMat3, DQuat, DVec2, DVec3};
use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen};

/// The field angle the fit works to while θmax is not yet chosen: only a point behind the
/// camera (or beside it) has no image while fitting.
pub(super) const WORKING_THETA_MAX: f64 = 89.9 * std::f64::consts::PI / 180.0;

/// A view's pose and how well its step-2 fit went.
#[derive(Debug, Clone)]
struct ViewPose {
    /// Rotation columns and the in-plane translation, scaled to a unit first column.
    r: DMat3,
    t12: DVec2,
}

/// The linear estimate: a WAF camera and every view's pose (`None` for a view it could not
/// place), with its reprojection RMS.
#[derive(Debug, Clone)]
pub(super) struct Initial {
    pub intrinsics: WafIntrinsics,
    pub poses: Vec<Option<Pose>>,
    pub rms_px: f64,
}

/// Smallest eigenvector of `AᵀA` (the least-squares null vector of `A`).
fn null_vector(ata: DMatrix<f64>) -> DVector<f64> {
    let n = ata.nrows();
    let eig = SymmetricEigen::new(ata);
    let mut best = 0;
    for i in 1..n {
        if eig.eigenvalues[i] < eig.eigenvalues[best] {
            best = i;
        }
    }
    eig.eigenvectors.column(best).into_owned()
}

/// Step 1 for one view: the two candidate rotations (tilt signs) and the in-plane
/// translation, or `None` when the constraint does not determine them.
fn step1(view: &ViewData, centre: DVec2) -> Option<[ViewPose; 2]> {
    let mut ata = DMatrix::<f64>::zeros(6, 6);
    for (p, q) in view.board.iter().zip(&view.pixels) {
        let (u, v) = (q.x - centre.x, q.y - centre.y);
        let row = [v * p.x, v * p.y, v, -u * p.x, -u * p.y, -u];
        for i in 0..6 {
            for j in 0..6 {
                ata[(i, j)] += row[i] * row[j];
            }
        }
    }
    let s = null_vector(ata);
    let (mut r11, mut r12, mut t1, mut r21, mut r22, mut t2) = (s[0], s[1], s[2], s[3], s[4], s[5]);
    // The sign that puts (Xc, Yc) on the side of (u, v).
    let agree: f64 = view
        .board
        .iter()
        .zip(&view.pixels)
        .map(|(p, q)| {
            let xc = r11 * p.x + r12 * p.y + t1;
            let yc = r21 * p.x + r22 * p.y + t2;
            (q.x - centre.x) * xc + (q.y - centre.y) * yc
        })
        .sum();
    if agree < 0.0 {
        (r11, r12, t1, r21, r22, t2) = (-r11, -r12, -t1, -r21, -r22, -t2);
    }
    let a = r11 * r11 + r21 * r21;
    let b = r12 * r12 + r22 * r22;
    let c = r11 * r12 + r21 * r22;
    let d = b - a;
    let z = 0.5 * (d + (d * d + 4.0 * c * c).sqrt());
    let (r31, r32) = if z > 1e-12 * (a + b) {
        let r31 = z.sqrt();
        (r31, -c / r31)
    } else {
        (0.0, (a - b).max(0.0).sqrt())
    };
    let norm = (a + r31 * r31).sqrt();
    if !(norm.is_finite() && norm > 0.0) {
        return None;
    }
    let make = |sign: f64| {
        let c1 = DVec3::new(r11, r21, sign * r31) / norm;
        let c2 = DVec3::new(r12, r22, sign * r32) / norm;
        ViewPose {
            r: DMat3::from_cols(c1, c2, c1.cross(c2)),
            t12: DVec2::new(t1, t2) / norm,
        }
    };
    Some([make(1.0), make(-1.0)])
}

/// Step 2: OCamCalib's polynomial `g` and `t3` of every view, by linear least squares in
/// image coordinates scaled by `scale`; returns `(t3 per view, residual norm)`.
fn step2(
    views: &[&ViewData],
    poses: &[&ViewPose],
    centre: DVec2,
    scale: f64,
) -> Option<(Vec<f64>, f64)> {
    let n_views = views.len();
    let cols = 4 + n_views;
    // Normal equations, accumulated row by row: the unknowns are few (4 + views), the
    // rows many, and every column is O(1) in scaled coordinates.
    let mut ata = DMatrix::<f64>::zeros(cols, cols);
    let mut atb = DVector::<f64>::zeros(cols);
    let mut btb = 0.0;
    let mut add = |entries: &[(usize, f64)], rhs: f64| {
        for &(i, a) in entries {
            for &(j, b) in entries {
                ata[(i, j)] += a * b;
            }
            atb[i] += a * rhs;
        }
        btb += rhs * rhs;
    };
    for (j, (view, pose)) in views.iter().zip(poses).enumerate() {
        for (p, q) in view.board.iter().zip(&view.pixels) {
            let (u, v) = ((q.x - centre.x) / scale, (q.y - centre.y) / scale);
            let rho = u.hypot(v);
            let pc = pose.r.x_axis * p.x + pose.r.y_axis * p.y;
            let a = pc.x + pose.t12.x;
            let b = pc.y + pose.t12.y;
            let c = pc.z;
            let powers = [1.0, rho * rho, rho * rho * rho, rho * rho * rho * rho];
            // v (C + t3) − g(ρ) B = 0
            add(
                &[
                    (0, -b * powers[0]),
                    (1, -b * powers[1]),
                    (2, -b * powers[2]),
                    (3, -b * powers[3]),
                    (4 + j, v),
                ],
                -v * c,
            );
            // g(ρ) A − u (C + t3) = 0
            add(
                &[
                    (0, a * powers[0]),
                    (1, a * powers[1]),
                    (2, a * powers[2]),
                    (3, a * powers[3]),
                    (4 + j, -u),
                ],
                u * c,
            );
        }
    }
    let x = ata.clone().svd(true, true).solve(&atb, 1e-14).ok()?;
    // |A x − b|² = xᵀAᵀAx − 2 xᵀAᵀb + bᵀb
    let residual = ((&x.transpose() * &ata * &x)[(0, 0)] - 2.0 * x.dot(&atb) + btb)
        .max(0.0)
        .sqrt();
    if !residual.is_finite() || x[0] <= 0.0 {
        return None;
    }
    Some(((0..n_views).map(|j| x[4 + j]).collect(), residual))
}

/// The nearest rotation to `m` (polar decomposition by SVD).
fn nearest_rotation(m: DMat3) -> Option<DQuat> {
    let a = Matrix3::from_column_slice(&m.to_cols_array());
    let svd = a.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        r = u2 * vt;
    }
    let cols: Vec<f64> = r.as_slice().to_vec();
    let q = DQuat::from_mat3(&DMat3::from_cols_slice(&cols));
    q.is_finite().then(|| q.normalize())
}

/// The linear estimate at one optical centre.
fn estimate_at(views: &[ViewData], centre: DVec2, scale: f64) -> Option<Initial> {
    let mut chosen: Vec<Option<ViewPose>> = Vec::with_capacity(views.len());
    for view in views {
        let Some(candidates) = step1(view, centre) else {
            chosen.push(None);
            continue;
        };
        // The tilt sign whose own step-2 fit is better (and puts the board in front).
        let best = candidates
            .iter()
            .filter_map(|c| {
                let (t3, res) = step2(&[view], &[c], centre, scale)?;
                let in_front = view.board.iter().all(|p| {
                    let z = c.r.x_axis.z * p.x + c.r.y_axis.z * p.y + t3[0];
                    z > 0.0
                });
                in_front.then_some((c, res))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(c, _)| c.clone());
        // A board nearly parallel to the sensor: one view alone cannot tell its distance
        // from the lens's scale, but both tilt signs are then the same pose; the joint
        // step 2 places it.
        let flat = {
            let c = &candidates[0].r;
            c.x_axis.z.abs() + c.y_axis.z.abs() < 0.05
        };
        chosen.push(best.or_else(|| flat.then(|| candidates[0].clone())));
    }
    let placed: Vec<usize> = (0..views.len()).filter(|&i| chosen[i].is_some()).collect();
    if placed.is_empty() {
        return None;
    }
    let vs: Vec<&ViewData> = placed.iter().map(|&i| &views[i]).collect();
    let ps: Vec<&ViewPose> = placed.iter().filter_map(|&i| chosen[i].as_ref()).collect();
    let (t3, _) = step2(&vs, &ps, centre, scale)?;
    let mut poses: Vec<Option<Pose>> = vec![None; views.len()];
    for ((&i, pose), t3) in placed.iter().zip(&ps).zip(&t3) {
        let q = nearest_rotation(pose.r)?;
        let t = DVec3::new(pose.t12.x, pose.t12.y, *t3);
        poses[i] = Pose::new(q, t).ok();
    }
    // The WAF polynomial from the field angles the poses give: r_px = k1 θ + k2 θ² + k3 θ³.
    let mut ata = [[0.0f64; 3]; 3];
    let mut atb = [0.0f64; 3];
    let mut theta_seen: f64 = 0.0;
    let mut samples = 0usize;
    for (view, pose) in views.iter().zip(&poses) {
        let Some(pose) = pose else { continue };
        for (p, q) in view.board.iter().zip(&view.pixels) {
            let x = pose.transform_point(*p);
            let theta = x.x.hypot(x.y).atan2(x.z);
            if theta.is_nan() || theta >= WORKING_THETA_MAX {
                continue;
            }
            theta_seen = theta_seen.max(theta);
            let rho = (*q - centre).length();
            let basis = [theta, theta * theta, theta * theta * theta];
            for i in 0..3 {
                for j in 0..3 {
                    ata[i][j] += basis[i] * basis[j];
                }
                atb[i] += basis[i] * rho;
            }
            samples += 1;
        }
    }
    if samples < 3 {
        return None;
    }
    let ata_m = Matrix3::from_fn(|i, j| ata[i][j]);
    let k = ata_m
        .cholesky()
        .map(|c| c.solve(&nalgebra::Vector3::new(atb[0], atb[1], atb[2])));
    let mut intrinsics = WafIntrinsics {
        k: [0.0; 3],
        cx: centre.x,
        cy: centre.y,
        pixel_aspect: 1.0,
        theta_max: theta_seen,
    };
    match k {
        Some(k) if k.iter().all(|v| v.is_finite()) => {
            intrinsics.k = [k[0], k[1], k[2]];
        }
        _ => {}
    }
    if intrinsics.k[0] <= 0.0 || intrinsics.monotonicity().first_fold.is_some() {
        // A noisy cubic that folds: start from the equidistant lens of the same data.
        let num: f64 = atb[0];
        let den: f64 = ata[0][0];
        intrinsics.k = [num / den, 0.0, 0.0];
        if !(intrinsics.k[0].is_finite() && intrinsics.k[0] > 0.0) {
            return None;
        }
    }
    intrinsics.theta_max = WORKING_THETA_MAX;
    let rms_px = reprojection_rms(views, &intrinsics, &poses)?;
    Some(Initial {
        intrinsics,
        poses,
        rms_px,
    })
}

/// RMS reprojection error of the placed views (`None` when nothing projects).
pub(super) fn reprojection_rms(
    views: &[ViewData],
    intrinsics: &WafIntrinsics,
    poses: &[Option<Pose>],
) -> Option<f64> {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (view, pose) in views.iter().zip(poses) {
        let Some(pose) = pose else { continue };
        for (p, q) in view.board.iter().zip(&view.pixels) {
            // A corner without an image counts as a large error (a poor centre).
            let e2 = match intrinsics.project(pose.transform_point(*p)) {
                Ok(pr) => (pr.projection.pixel - *q).length_squared(),
                Err(_) => 1e6,
            };
            sum += e2.min(1e6);
            n += 1;
        }
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

/// The linear estimate with the optical centre searched on a shrinking grid around the
/// image centre (of `size`), scored by the reprojection RMS. `None` when no centre gives
/// an estimate.
pub(super) fn initialise(views: &[ViewData], size: (u32, u32)) -> Option<Initial> {
    let (w, h) = (f64::from(size.0), f64::from(size.1));
    let scale = w.hypot(h) / 2.0;
    let mut centre = DVec2::new(w / 2.0, h / 2.0);
    let mut best = estimate_at(views, centre, scale);
    let mut span = w.min(h) / 8.0;
    // 5 × 5 candidates, halving the span each round: ±span down to well under a pixel.
    for _ in 0..9 {
        let around = centre;
        for i in -2..=2 {
            for j in -2..=2 {
                if i == 0 && j == 0 {
                    continue;
                }
                let c = around + DVec2::new(f64::from(i), f64::from(j)) * (span / 2.0);
                if let Some(e) = estimate_at(views, c, scale) {
                    if best.as_ref().is_none_or(|b| e.rms_px < b.rms_px) {
                        centre = c;
                        best = Some(e);
                    }
                }
            }
        }
        span /= 2.0;
    }
    best
}

/// Largest field angle of a ray [`pose_from_rays`] uses: the homography is on `tan θ`
/// coordinates, which blow up towards 90°.
const HOMOGRAPHY_MAX_THETA: f64 = 75.0 * std::f64::consts::PI / 180.0;

/// A board's pose (`camera_from_board`) from the rays its corners are seen along (a known
/// camera): the plane-to-plane homography of board `(X, Y)` to `(x/z, y/z)` by the
/// normalised DLT, decomposed into a rotation and a translation. Rays beyond 75° and
/// `None` are left out; `None` when fewer than four remain.
pub(super) fn pose_from_rays(board: &[DVec3], rays: &[Option<DVec3>]) -> Option<Pose> {
    let pairs: Vec<(DVec2, DVec2)> = board
        .iter()
        .zip(rays)
        .filter_map(|(b, r)| {
            let r = (*r)?;
            (r.z > HOMOGRAPHY_MAX_THETA.cos())
                .then(|| (DVec2::new(b.x, b.y), DVec2::new(r.x / r.z, r.y / r.z)))
        })
        .collect();
    if pairs.len() < 4 {
        return None;
    }
    // Hartley normalisation of both point sets.
    let norm = |pts: &mut dyn Iterator<Item = DVec2>| {
        let v: Vec<DVec2> = pts.collect();
        let mean = v.iter().copied().sum::<DVec2>() / v.len() as f64;
        let spread = v.iter().map(|p| (*p - mean).length()).sum::<f64>() / v.len() as f64;
        let s = if spread > 0.0 {
            std::f64::consts::SQRT_2 / spread
        } else {
            1.0
        };
        (mean, s)
    };
    let (mb, sb) = norm(&mut pairs.iter().map(|p| p.0));
    let (mi, si) = norm(&mut pairs.iter().map(|p| p.1));
    let mut ata = DMatrix::<f64>::zeros(9, 9);
    for (b, i) in &pairs {
        let (x, y) = ((b.x - mb.x) * sb, (b.y - mb.y) * sb);
        let (u, v) = ((i.x - mi.x) * si, (i.y - mi.y) * si);
        let rows = [
            [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u],
            [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v],
        ];
        for row in rows {
            for a in 0..9 {
                for c in 0..9 {
                    ata[(a, c)] += row[a] * row[c];
                }
            }
        }
    }
    let h = null_vector(ata);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    // Undo the normalisations: H = Ti⁻¹ Hn Tb.
    let tb = Matrix3::new(sb, 0.0, -sb * mb.x, 0.0, sb, -sb * mb.y, 0.0, 0.0, 1.0);
    let ti_inv = Matrix3::new(1.0 / si, 0.0, mi.x, 0.0, 1.0 / si, mi.y, 0.0, 0.0, 1.0);
    let hm = ti_inv * hn * tb;
    let c1 = DVec3::new(hm[(0, 0)], hm[(1, 0)], hm[(2, 0)]);
    let c2 = DVec3::new(hm[(0, 1)], hm[(1, 1)], hm[(2, 1)]);
    let c3 = DVec3::new(hm[(0, 2)], hm[(1, 2)], hm[(2, 2)]);
    let mut lambda = 2.0 / (c1.length() + c2.length());
    if !lambda.is_finite() {
        return None;
    }
    // The board in front of the camera.
    if c3.z * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = c1 * lambda;
    let r2 = c2 * lambda;
    let q = nearest_rotation(DMat3::from_cols(r1, r2, r1.cross(r2)))?;
    Pose::new(q, c3 * lambda).ok()
}
