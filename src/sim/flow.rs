//! The paper's optical-flow study (Section III-C, Figs. 15–18), from the true geometry.
//!
//! Object points on a target plane perpendicular to the optical axis at
//! `L = rmax / tan θmax` (eq. 30) are imaged by the AdWAF model and by the pinhole (PHC)
//! before and after a camera motion (eq. 29); their optical flow is the change of image
//! position, in Cartesian pixels and as (Δr, Δφ). The paper's claims are then checked as
//! numbers:
//! - lateral motion (Tx = L/20): the flow is uniform in the AdWAF fovea;
//! - forward motion (Ty = L/10): Δr is uniform in the AdWAF para-fovea, Δφ = 0;
//! - rotation about the axis (10°): Δr = 0 and the sum of Δφ over the field is the same
//!   for any lens;
//! - forward motion seen on a virtual cylindrical screen (VCS) of radius R: Δr versus θ
//!   for both lenses (Fig. 17).

use super::camera::Motion;
use crate::model::{AdWaf, Camera, ImagePoint, Lens, ModelError, Pinhole};
use glam::DVec3;
use serde::Serialize;
use std::f64::consts::PI;

/// The three motions of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FlowMotion {
    /// Translation across the optical axis, Tx = L/20 (Fig. 15).
    Lateral,
    /// Translation along the optical axis, Ty = L/10 (Fig. 16).
    Forward,
    /// Rotation about the optical axis by 10° (Fig. 18).
    Rotation,
}

impl FlowMotion {
    /// The camera motion for a target at distance `distance`.
    pub fn motion(self, distance: f64) -> Motion {
        match self {
            FlowMotion::Lateral => Motion::lateral(distance),
            FlowMotion::Forward => Motion::forward(distance),
            FlowMotion::Rotation => Motion::roll(10.0),
        }
    }
}

/// The study's configuration; the default is the paper's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlowConfig {
    /// Image height at θmax, pixels (paper: 256).
    pub rmax_px: f64,
    /// AdWAF boundaries θ0, θ1, θ2, θmax, degrees.
    pub boundaries_deg: [f64; 4],
    /// Incident angles sampled on the target plane (evenly in θ, 0 excluded).
    pub n_theta: usize,
    /// Azimuths sampled per incident angle.
    pub n_phi: usize,
}

impl Default for FlowConfig {
    fn default() -> Self {
        FlowConfig {
            rmax_px: 256.0,
            boundaries_deg: crate::model::paper::FIG4_DEG,
            n_theta: 120,
            n_phi: 36,
        }
    }
}

/// One object point's flow.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FlowVector {
    /// The object point before the motion (camera coordinates).
    #[serde(skip)]
    pub object: DVec3,
    /// Where it was seen.
    #[serde(skip)]
    pub before: ImagePoint,
    /// Where it is seen after the motion.
    #[serde(skip)]
    pub after: ImagePoint,
    /// Incident angle before the motion, degrees.
    pub theta_deg: f64,
    /// Azimuth before the motion, degrees.
    pub phi_deg: f64,
    /// Radial flow Δr, pixels.
    pub dr_px: f64,
    /// Tangential flow Δφ, degrees, wrapped to (−180°, 180°].
    pub dphi_deg: f64,
    /// Cartesian flow, pixels.
    pub dxy_px: [f64; 2],
}

/// A claim of the paper checked as a number.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlowClaim {
    /// The claim.
    pub claim: String,
    /// The figure that decides it.
    pub value: f64,
    /// What the figure is.
    pub measure: String,
    /// Whether the figure supports the claim (against the stated threshold).
    pub holds: bool,
}

/// Δr versus θ on the virtual cylindrical screen for one lens and one Ty/R.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VcsCurve {
    /// Lens name.
    pub lens: String,
    /// Forward step over cylinder radius, Ty/R.
    pub ty_over_r: f64,
    /// (θ before the motion in degrees, Δr / rmax).
    pub points: Vec<(f64, f64)>,
    /// max Δr / min Δr over the curve: how uneven the flow is.
    pub variation: f64,
}

/// The study's result for one motion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlowReport {
    /// The motion.
    pub motion: FlowMotion,
    /// The configuration.
    pub config: FlowConfig,
    /// Target distance L = rmax / tan θmax (eq. 30).
    pub distance: f64,
    /// The camera motion applied.
    pub camera_motion: Motion,
    /// Flow of every sampled point seen before and after, AdWAF model.
    pub adwaf: Vec<FlowVector>,
    /// The same points through the pinhole.
    pub phc: Vec<FlowVector>,
    /// The paper's claims for this motion, checked.
    pub claims: Vec<FlowClaim>,
    /// VCS curves, when a cylinder radius was given.
    pub vcs: Vec<VcsCurve>,
}

/// Why the study cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowError {
    /// The lenses of the configuration are invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A setting out of its range.
    #[error("{setting} = {}: {constraint}", crate::model::fmt_number(*value))]
    Setting {
        /// The setting (`vcs_radius`, `n_theta`, …).
        setting: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        constraint: String,
    },
}

/// Range of the VCS radius as a multiple of the target distance L. The curves depend on
/// Ty/R only, so any radius gives the same figures mathematically; outside this range the
/// cylinder's points under- or overflow in f64 (a radius of 1e-200 squares to zero).
pub const VCS_RADIUS_RANGE: (f64, f64) = (1e-6, 1e6);

/// Most object points the study samples (`n_theta · n_phi`).
pub const MAX_FLOW_POINTS: usize = 1_000_000;

impl FlowConfig {
    fn check(&self) -> Result<(), FlowError> {
        let setting = |setting, value: f64, constraint: String| FlowError::Setting {
            setting,
            value,
            constraint,
        };
        if !(self.rmax_px.is_finite() && self.rmax_px >= 1.0 && self.rmax_px <= 65536.0) {
            return Err(setting(
                "rmax_px",
                self.rmax_px,
                "must be between 1 and 65536 pixels".into(),
            ));
        }
        let n = self.n_theta.saturating_mul(self.n_phi);
        if self.n_theta == 0 || self.n_phi == 0 || n > MAX_FLOW_POINTS {
            return Err(setting(
                "n_theta",
                self.n_theta as f64,
                format!(
                    "n_theta × n_phi = {} × {} must be between 1 and {MAX_FLOW_POINTS} points",
                    self.n_theta, self.n_phi
                ),
            ));
        }
        Ok(())
    }
}

/// The two cameras of the study.
pub fn cameras(config: &FlowConfig) -> Result<(Camera, Camera), ModelError> {
    let [t0, t1, t2, tm] = config.boundaries_deg;
    let adwaf = AdWaf::from_degrees(t0, t1, t2, tm, [1.0; 4])?;
    let phc = Pinhole::new(tm.to_radians())?;
    Ok((
        Camera::centred(Lens::AdWaf(adwaf), config.rmax_px)?,
        Camera::centred(Lens::Phc(phc), config.rmax_px)?,
    ))
}

fn wrap_deg(d: f64) -> f64 {
    let mut d = d % 360.0;
    if d > 180.0 {
        d -= 360.0;
    } else if d <= -180.0 {
        d += 360.0;
    }
    d
}

fn flow_of(camera: &Camera, motion: &Motion, object: DVec3) -> Option<FlowVector> {
    let before = camera.project_point(object).ok()?;
    let after = camera.project_point(motion.apply(object)).ok()?;
    Some(FlowVector {
        object,
        before,
        after,
        theta_deg: before.theta.to_degrees(),
        phi_deg: before.phi.to_degrees(),
        dr_px: after.r_px - before.r_px,
        dphi_deg: wrap_deg((after.phi - before.phi).to_degrees()),
        dxy_px: (after.pixel - before.pixel).to_array(),
    })
}

/// Object points on the target plane z = L on a polar grid of incident angles.
pub fn target_points(config: &FlowConfig, distance: f64) -> Vec<DVec3> {
    let tm = config.boundaries_deg[3].to_radians();
    let mut points = Vec::with_capacity(config.n_theta * config.n_phi);
    for i in 1..=config.n_theta {
        let theta = tm * i as f64 / config.n_theta as f64;
        let rho = distance * theta.tan();
        for j in 0..config.n_phi {
            let phi = 2.0 * PI * (j as f64 + 0.5) / config.n_phi as f64;
            points.push(DVec3::new(rho * phi.cos(), rho * phi.sin(), distance));
        }
    }
    points
}

/// Largest |v − mean| / |mean| over a set of 2-vectors.
fn spread(vectors: &[[f64; 2]]) -> (f64, [f64; 2]) {
    if vectors.is_empty() {
        return (f64::NAN, [0.0; 2]);
    }
    let n = vectors.len() as f64;
    let mean = [
        vectors.iter().map(|v| v[0]).sum::<f64>() / n,
        vectors.iter().map(|v| v[1]).sum::<f64>() / n,
    ];
    let norm = mean[0].hypot(mean[1]);
    let worst = vectors
        .iter()
        .map(|v| (v[0] - mean[0]).hypot(v[1] - mean[1]) / norm)
        .fold(0.0, f64::max);
    (worst, mean)
}

fn relative_spread(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let worst = values
        .iter()
        .map(|v| ((v - mean) / mean).abs())
        .fold(0.0, f64::max);
    (worst, mean)
}

const UNIFORM: f64 = 1e-9;

/// Run the study for one motion; `vcs_radius` adds the VCS curves (Ty/R = 0.1 and 0.2)
/// and must lie in [`VCS_RADIUS_RANGE`] times the target distance L.
pub fn run(
    motion: FlowMotion,
    config: &FlowConfig,
    vcs_radius: Option<f64>,
) -> Result<FlowReport, FlowError> {
    config.check()?;
    let (adwaf_cam, phc_cam) = cameras(config)?;
    let tm = config.boundaries_deg[3].to_radians();
    let distance = config.rmax_px / tm.tan();
    if let Some(r) = vcs_radius {
        let (lo, hi) = (VCS_RADIUS_RANGE.0 * distance, VCS_RADIUS_RANGE.1 * distance);
        if !(r.is_finite() && r >= lo && r <= hi) {
            return Err(FlowError::Setting {
                setting: "vcs_radius",
                value: r,
                constraint: format!(
                    "the cylinder radius must be positive, between {} and {} (1e-6 … 1e6 × the \
                     target distance L = {}); the curves depend on Ty/R only",
                    crate::model::fmt_sig(lo, 4),
                    crate::model::fmt_sig(hi, 4),
                    crate::model::fmt_sig(distance, 4)
                ),
            });
        }
    }
    let camera_motion = motion.motion(distance);
    let points = target_points(config, distance);
    // Only points both lenses see before and after: the same object points for both.
    let mut adwaf = Vec::new();
    let mut phc = Vec::new();
    for &p in &points {
        if let (Some(a), Some(b)) = (
            flow_of(&adwaf_cam, &camera_motion, p),
            flow_of(&phc_cam, &camera_motion, p),
        ) {
            adwaf.push(a);
            phc.push(b);
        }
    }
    let [b0, b1, b2, bm] = config.boundaries_deg;
    let model = AdWaf::from_degrees(b0, b1, b2, bm, [1.0; 4])?;
    let [t0, t1, _, _] = model.boundaries();
    let inside = |v: &FlowVector, lo: f64, hi: f64| {
        v.before.theta > lo && v.before.theta <= hi && v.after.theta > lo && v.after.theta <= hi
    };
    let mut claims = Vec::new();
    match motion {
        FlowMotion::Lateral => {
            let fovea: Vec<[f64; 2]> = adwaf
                .iter()
                .filter(|v| inside(v, -1.0, t0))
                .map(|v| v.dxy_px)
                .collect();
            let phc_fovea: Vec<[f64; 2]> = adwaf
                .iter()
                .zip(&phc)
                .filter(|(a, _)| inside(a, -1.0, t0))
                .map(|(_, p)| p.dxy_px)
                .collect();
            let (worst, mean) = spread(&fovea);
            let (_, phc_mean) = spread(&phc_fovea);
            let all_adwaf: Vec<[f64; 2]> = adwaf.iter().map(|v| v.dxy_px).collect();
            let (worst_all, _) = spread(&all_adwaf);
            claims.push(FlowClaim {
                claim: "lateral motion gives uniform flow in the AdWAF fovea".into(),
                value: worst,
                measure: format!(
                    "largest |v − mean| / |mean| over the {} points seen in the fovea before and after (mean flow {:.3} px)",
                    fovea.len(),
                    mean[0].hypot(mean[1])
                ),
                holds: worst < UNIFORM,
            });
            claims.push(FlowClaim {
                claim: "the AdWAF fovea magnifies the lateral flow against the pinhole".into(),
                value: mean[0].hypot(mean[1]) / phc_mean[0].hypot(phc_mean[1]),
                measure: "fovea flow, AdWAF over PHC (= c0 f1 tan θmax)".into(),
                holds: mean[0].hypot(mean[1]) > phc_mean[0].hypot(phc_mean[1]),
            });
            claims.push(FlowClaim {
                claim: "outside the fovea the AdWAF flow is not uniform".into(),
                value: worst_all,
                measure: "largest |v − mean| / |mean| over the whole field".into(),
                holds: worst_all > 1e-3,
            });
        }
        FlowMotion::Forward => {
            let para: Vec<f64> = adwaf
                .iter()
                .filter(|v| inside(v, t0, t1))
                .map(|v| v.dr_px)
                .collect();
            let phc_para: Vec<f64> = adwaf
                .iter()
                .zip(&phc)
                .filter(|(a, _)| inside(a, t0, t1))
                .map(|(_, p)| p.dr_px)
                .collect();
            let (worst, mean) = relative_spread(&para);
            let (phc_worst, _) = relative_spread(&phc_para);
            let expected = config.rmax_px
                * model.c()[1]
                * model.k()
                * (distance / (distance - camera_motion.translation[2])).ln();
            let dphi = adwaf
                .iter()
                .chain(&phc)
                .map(|v| v.dphi_deg.abs())
                .fold(0.0, f64::max);
            claims.push(FlowClaim {
                claim: "forward motion gives uniform Δr in the AdWAF para-fovea".into(),
                value: worst,
                measure: format!(
                    "largest |Δr − mean| / mean over the {} points in the para-fovea before and after (mean {:.6} px, \
                     closed form rmax c1 K ln(L/(L − Ty)) = {expected:.6} px)",
                    para.len(),
                    mean
                ),
                holds: worst < UNIFORM && (mean - expected).abs() < 1e-9 * expected,
            });
            claims.push(FlowClaim {
                claim: "the pinhole's Δr over the same points is not uniform".into(),
                value: phc_worst,
                measure: "largest |Δr − mean| / mean, PHC, same points".into(),
                holds: phc_worst > 1e-3,
            });
            claims.push(FlowClaim {
                claim: "forward motion has no tangential flow".into(),
                value: dphi,
                measure: "largest |Δφ| in degrees, both lenses".into(),
                holds: dphi < 1e-9,
            });
        }
        FlowMotion::Rotation => {
            let dr = adwaf
                .iter()
                .chain(&phc)
                .map(|v| v.dr_px.abs())
                .fold(0.0, f64::max);
            let sum_a: f64 = adwaf.iter().map(|v| v.dphi_deg).sum();
            let sum_p: f64 = phc.iter().map(|v| v.dphi_deg).sum();
            let roll = camera_motion.rotation_deg[2];
            let off = adwaf
                .iter()
                .map(|v| (v.dphi_deg + roll).abs())
                .fold(0.0, f64::max);
            claims.push(FlowClaim {
                claim: "rotation about the optical axis has no radial flow".into(),
                value: dr,
                measure: "largest |Δr| in pixels, both lenses".into(),
                holds: dr < 1e-9,
            });
            claims.push(FlowClaim {
                claim: "Δφ is uniform: every point turns by the rotation".into(),
                value: off,
                measure: format!("largest |Δφ + {roll}°| in degrees"),
                holds: off < 1e-9,
            });
            claims.push(FlowClaim {
                claim: "the sum of Δφ over the field does not depend on the lens".into(),
                value: (sum_a - sum_p).abs() / sum_a.abs(),
                measure: format!(
                    "|ΣΔφ(AdWAF) − ΣΔφ(PHC)| / |ΣΔφ| over {} points (ΣΔφ = {sum_a:.6}°)",
                    adwaf.len()
                ),
                holds: (sum_a - sum_p).abs() < 1e-9 * sum_a.abs(),
            });
        }
    }
    let vcs = match vcs_radius {
        Some(radius) => vcs_curves(
            config,
            &[(&adwaf_cam, "adwaf"), (&phc_cam, "phc")],
            radius,
            &mut claims,
        ),
        None => Vec::new(),
    };
    Ok(FlowReport {
        motion,
        config: config.clone(),
        distance,
        camera_motion,
        adwaf,
        phc,
        claims,
        vcs,
    })
}

/// Δr/rmax versus θ for points on a cylinder of radius R around the optical axis under
/// forward steps Ty = 0.1 R and 0.2 R (Fig. 17).
fn vcs_curves(
    config: &FlowConfig,
    cams: &[(&Camera, &str)],
    radius: f64,
    claims: &mut Vec<FlowClaim>,
) -> Vec<VcsCurve> {
    let tm = config.boundaries_deg[3].to_radians();
    let mut curves = Vec::new();
    for ratio in [0.1, 0.2] {
        let ty = ratio * radius;
        let motion = Motion {
            rotation_deg: [0.0; 3],
            translation: [0.0, 0.0, ty],
        };
        for (cam, name) in cams {
            let mut points = Vec::new();
            for i in 1..=config.n_theta {
                let theta = tm * i as f64 / config.n_theta as f64;
                // The point at incident angle θ on the cylinder, azimuth 0.
                let p = DVec3::new(radius, 0.0, radius / theta.tan());
                if let Some(v) = flow_of(cam, &motion, p) {
                    points.push((v.theta_deg, v.dr_px / config.rmax_px));
                }
            }
            let max = points.iter().map(|p| p.1).fold(0.0, f64::max);
            let min = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            curves.push(VcsCurve {
                lens: name.to_string(),
                ty_over_r: ratio,
                points,
                variation: max / min,
            });
        }
        let [.., a, p] = curves.as_slice() else {
            continue;
        };
        claims.push(FlowClaim {
            claim: format!("on the VCS (Ty/R = {ratio}) AdWAF evens out Δr against the pinhole"),
            value: a.variation / p.variation,
            measure: "(max Δr / min Δr) of AdWAF over that of PHC, over the visible angles".into(),
            holds: a.variation < p.variation,
        });
        // Where AdWAF's flow is the larger: the paper says from the fovea to the middle of
        // the near-periphery.
        let larger: Vec<f64> = a
            .points
            .iter()
            .zip(&p.points)
            .filter(|(x, y)| x.1 > y.1)
            .map(|(x, _)| x.0)
            .collect();
        let up_to = larger.iter().copied().fold(0.0, f64::max);
        let [_, t1, t2, _] = config.boundaries_deg;
        claims.push(FlowClaim {
            claim: format!("on the VCS (Ty/R = {ratio}) AdWAF's Δr is larger from the fovea to mid near-periphery"),
            value: up_to,
            measure: format!(
                "largest θ (deg) where AdWAF's Δr exceeds PHC's (near-periphery is {t1}° … {t2}°)"
            ),
            holds: larger.first().is_some_and(|&first| first <= config.boundaries_deg[3] / config.n_theta as f64 + 1e-9)
                && up_to > t1
                && up_to < t2,
        });
    }
    curves
}
