//! The calibration fit: labelled chessboard corners of many views in, a validated WAF
//! [`Calibration`] with its quality figures out.
//!
//! What it estimates (MODEL.md, "The camera model for calibration"): the optical centre
//! `(cx, cy)`, the polynomial `r_px(θ) = k1 θ + k2 θ² + k3 θ³` in pixels, the pixel aspect
//! α (held at 1 with [`FitOptions::fix_aspect`]) and every view's board pose.
//!
//! # How
//! 1. **Initialisation without a guess** ([`linear`]): OCamCalib's linear estimate with a
//!    centre search; the WAF polynomial by linear least squares on the field angles its
//!    poses give.
//! 2. **Joint refinement** of all intrinsics and every pose by the `levenberg-marquardt`
//!    crate (MINPACK's `lmder`: a trust region, scaled steps, pivoted QR of the Jacobian —
//!    it never forms `JᵀJ`, so a poorly scaled problem keeps its digits). Chosen over
//!    `tiny-solver` (a factor-graph framework pulling faer, rayon and its own autodiff:
//!    far more than a dense 126-parameter problem needs) and `argmin` (no
//!    Levenberg–Marquardt of its own). The Jacobian is analytic ([`problem`], checked
//!    against central differences in a test); Huber's loss (δ = [`FitOptions::huber_px`])
//!    by iterative reweighting.
//! 3. **Monotonicity**: a trial step whose polynomial folds on `[0, θ_seen]` is refused
//!    (the solver shrinks its step), so every iterate is a valid lens; the result is
//!    validated by [`Calibration::from_intrinsics`], the rule a file is held to.
//! 4. **Outlier views**: a view whose RMS exceeds [`FitOptions::outlier_factor`] × the
//!    median view RMS (and [`FitOptions::outlier_floor_px`]) is dropped, reported with
//!    its RMS, and the fit repeated without it.
//! 5. **Uncertainty**: `σ² (JᵀJ)⁻¹` at the optimum with `σ² = Σ|e|² / (2N − P)`, the
//!    intrinsics block of it, its square roots, and the band it gives `r_px(θ)`.
//!
//! # Scale and θmax
//! The fit estimates `k` in pixels directly; θmax is chosen afterwards as the largest
//! field angle at which any used corner was seen ([`ThetaMaxRule::LargestCornerAngle`]):
//! the polynomial is never trusted beyond the data. The file's normalised form follows:
//! `rmax_px = r_px(θmax)`, `a = (k3, k2, k1) / rmax_px`, so `r(θmax) = 1` by construction.
//!
//! # Honest failure
//! No corners anywhere, too few usable views, boards all parallel to each other (the
//! focal scale is then not observable), a board never seen beyond θ1 (the periphery would
//! be an extrapolation), a solver that did not converge, a scale the data do not pin
//! down: each is a [`FitError`] that says what to do, never a silently bad file.
//!
//! Pure maths: no files, devices or threads (the command line feeds it detections).

mod linear;
mod problem;
pub mod synthetic;

use super::{
    CalibError, Calibration, Chessboard, Detection, FitQuality, ParameterStd, ThetaMaxRule,
};
use crate::model::{fmt_number, Pose, WafIntrinsics};
use glam::{DVec2, DVec3};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use linear::WORKING_THETA_MAX;
use problem::{Block, Obs, Problem};
use std::collections::HashSet;

/// Default Huber threshold, pixels: well above a good detector's corner noise (≈ 0.1–0.5
/// px), so clean corners are fitted by plain least squares and only gross errors are
/// down-weighted.
pub const DEFAULT_HUBER_PX: f64 = 1.0;

/// Settings of a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Hold the pixel aspect at 1 (`--fix-aspect`).
    pub fix_aspect: bool,
    /// Huber threshold δ, pixels.
    pub huber_px: f64,
    /// Fewest views a fit accepts.
    pub min_views: usize,
    /// Fewest corners a view must have to be used.
    pub min_corners: usize,
    /// A view whose RMS exceeds this multiple of the median view RMS is an outlier...
    pub outlier_factor: f64,
    /// ...when its RMS also exceeds this many pixels.
    pub outlier_floor_px: f64,
    /// The board must be seen beyond this field angle, degrees (θ1 of the default view
    /// configuration).
    pub min_field_deg: f64,
    /// The board normals of the views must differ by at least this angle, degrees.
    pub min_tilt_spread_deg: f64,
    /// Largest relative standard deviation of k1 accepted (the focal scale).
    pub max_relative_std_k1: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            fix_aspect: false,
            huber_px: DEFAULT_HUBER_PX,
            min_views: 3,
            min_corners: 8,
            outlier_factor: 3.0,
            outlier_floor_px: 1.0,
            min_field_deg: crate::view::AdWafParams::default().theta1_deg,
            min_tilt_spread_deg: 5.0,
            max_relative_std_k1: 0.05,
        }
    }
}

/// One view's detection, named (the image file, the frame number).
#[derive(Debug, Clone, PartialEq)]
pub struct ViewCorners {
    /// Name in reports and errors.
    pub name: String,
    /// What the detector found.
    pub detection: Detection,
}

/// What became of a view.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewStatus {
    /// Used in the fit.
    Used,
    /// No board corner found.
    NoBoard,
    /// Fewer corners than [`FitOptions::min_corners`].
    TooFewCorners,
    /// The detection is inconsistent (a board index twice, outside the board, or a pixel
    /// not finite).
    BadDetection(String),
    /// The linear initialisation could not place the board.
    Unplaced,
    /// Dropped: its RMS was beyond the outlier limit.
    Outlier {
        /// The limit it exceeded, pixels.
        limit_px: f64,
    },
}

impl ViewStatus {
    /// A short description for tables.
    pub fn describe(&self) -> String {
        match self {
            ViewStatus::Used => "used".into(),
            ViewStatus::NoBoard => "no board".into(),
            ViewStatus::TooFewCorners => "too few corners".into(),
            ViewStatus::BadDetection(why) => format!("bad detection: {why}"),
            ViewStatus::Unplaced => "not placed by the initialisation".into(),
            ViewStatus::Outlier { limit_px } => {
                format!("outlier (RMS above {} px)", fmt_number(round3(*limit_px)))
            }
        }
    }
}

/// One view's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewReport {
    /// Its name.
    pub name: String,
    /// Corners detected.
    pub corners: usize,
    /// RMS reprojection error, pixels (for a dropped outlier: when it was dropped).
    pub rms_px: Option<f64>,
    /// What became of it.
    pub status: ViewStatus,
    /// The board pose `camera_from_board` (mm) for a used view.
    pub pose: Option<Pose>,
    /// Every used corner: where it was seen and its error `projected − seen`, pixels.
    pub residuals: Vec<(DVec2, DVec2)>,
}

/// Standard deviations of the intrinsics (0 for a held parameter), pixels except α.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsStd {
    /// `(k1, k2, k3, cx, cy, α)`, order of [`WafIntrinsics::PARAMETERS`].
    pub values: [f64; 6],
}

/// A finished fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    /// The validated calibration, with its quality figures in the file.
    pub calibration: Calibration,
    /// The fitted intrinsics, θmax as chosen.
    pub intrinsics: WafIntrinsics,
    /// RMS reprojection error over every used corner (√(Σ|e|²/N)), pixels.
    pub rms_px: f64,
    /// Every view, in input order.
    pub views: Vec<ViewReport>,
    /// Corners used (N).
    pub corners_used: usize,
    /// Parameters fitted (P): free intrinsics + 6 per used view.
    pub parameters: usize,
    /// Standard deviations of the intrinsics.
    pub std: IntrinsicsStd,
    /// Covariance of the intrinsics (order of [`WafIntrinsics::PARAMETERS`]; zero rows for
    /// held ones).
    pub covariance: [[f64; 6]; 6],
    /// The largest field angle a used corner was seen at, radians (θmax).
    pub largest_angle: f64,
    /// Solver iterations (evaluations of the residuals, all rounds).
    pub evaluations: usize,
}

impl Fitted {
    /// Standard deviation of `r_px(θ)`, pixels: `√(gᵀ C g)` with `g = (θ, θ², θ³)`.
    pub fn r_px_std(&self, theta: f64) -> f64 {
        let g = [theta, theta * theta, theta * theta * theta];
        let mut v = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                v += g[i] * self.covariance[i][j] * g[j];
            }
        }
        v.max(0.0).sqrt()
    }
}

/// Why a calibration could not be fitted.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// No view has any corner.
    #[error(
        "the board was found in none of the {views} views: check the target size \
         (chessboard:COLSxROWS counts inner corners) and that the board is in the pictures"
    )]
    NoBoard {
        /// Views given.
        views: usize,
    },
    /// Too few views left to fit.
    #[error(
        "only {usable} usable view(s), the fit needs at least {needed}: {why}; add views \
         of the board at different positions and tilts"
    )]
    TooFewViews {
        /// Usable views.
        usable: usize,
        /// Fewest accepted.
        needed: usize,
        /// What happened to the others.
        why: String,
    },
    /// The boards are all parallel to each other.
    #[error(
        "the board has nearly the same orientation in every view (the largest angle between \
         two views' board normals is {}°, at least {}° needed): with parallel boards the \
         focal scale and the distance cannot be told apart; tilt the board (±30° or more) \
         in some views",
        fmt_number(round3(*spread_deg)),
        fmt_number(*needed_deg)
    )]
    ParallelBoards {
        /// The largest angle between two views' board normals, degrees.
        spread_deg: f64,
        /// The least accepted.
        needed_deg: f64,
    },
    /// The board was never seen far enough from the centre.
    #[error(
        "the board was never seen beyond {}° from the optical axis (θ1 = {}° at least): the \
         polynomial would be an extrapolation over the periphery; add views with the board \
         near the edges and corners of the image",
        fmt_number(round3(*seen_deg)),
        fmt_number(round3(*needed_deg))
    )]
    NarrowField {
        /// The largest field angle seen, degrees.
        seen_deg: f64,
        /// The least accepted.
        needed_deg: f64,
    },
    /// The linear estimate found no consistent camera.
    #[error(
        "the initialisation found no camera consistent with the corners of the {views} \
         views: check that the detections are of the given board"
    )]
    Initialisation {
        /// Views it was given.
        views: usize,
    },
    /// The solver stopped before converging.
    #[error(
        "the fit did not converge ({reason}; RMS {} px): check the detections, or add views",
        fmt_number(round3(*rms_px))
    )]
    NotConverged {
        /// The solver's reason.
        reason: String,
        /// The RMS where it stopped.
        rms_px: f64,
    },
    /// A parameter the data do not determine.
    #[error(
        "the views do not determine {parameter}: its standard deviation is {}% of its \
         value (at most {}% accepted); add views with the board tilted and at different \
         distances",
        fmt_number(round3(*relative_std * 100.0)),
        fmt_number(*limit * 100.0)
    )]
    IllConditioned {
        /// Which parameter.
        parameter: &'static str,
        /// Its standard deviation over its value.
        relative_std: f64,
        /// The limit.
        limit: f64,
    },
    /// The result is not a valid calibration.
    #[error("the fitted camera is not a valid calibration")]
    Invalid(#[source] CalibError),
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// A view's corners as the fit uses them.
#[derive(Debug, Clone)]
pub(crate) struct ViewData {
    /// Board positions, mm.
    pub board: Vec<DVec3>,
    /// Where they were seen, pixels.
    pub pixels: Vec<DVec2>,
}

/// Check a detection against the board; the corners as the fit uses them.
fn view_data(board: &Chessboard, d: &Detection) -> Result<ViewData, String> {
    let mut seen = HashSet::new();
    let mut out = ViewData {
        board: Vec::with_capacity(d.corners.len()),
        pixels: Vec::with_capacity(d.corners.len()),
    };
    for c in &d.corners {
        if c.index.col >= board.cols || c.index.row >= board.rows {
            return Err(format!(
                "corner ({}, {}) is outside the {}×{} board",
                c.index.col, c.index.row, board.cols, board.rows
            ));
        }
        if !seen.insert(c.index) {
            return Err(format!(
                "corner ({}, {}) reported twice",
                c.index.col, c.index.row
            ));
        }
        if !c.pixel.is_finite() {
            return Err(format!(
                "corner ({}, {}) at a non-finite pixel",
                c.index.col, c.index.row
            ));
        }
        out.board.push(board.corner_position(c.index));
        out.pixels.push(c.pixel);
    }
    Ok(out)
}

/// How the solver runs: tolerances near machine precision (a noise-free set must come out
/// exact to 1e-6), patience far beyond what a good start needs.
fn solver() -> LevenbergMarquardt<f64> {
    LevenbergMarquardt::new()
        .with_ftol(1e-14)
        .with_xtol(1e-14)
        .with_gtol(1e-14)
        .with_patience(200)
}

/// Largest number of reweighting rounds per fit.
const MAX_REWEIGHTS: usize = 8;

/// Minimise with Huber reweighting until the weights settle. Returns the problem, the
/// last solver termination and the evaluations spent.
fn solve(mut p: Problem, huber_px: f64) -> (Problem, TerminationReason, usize) {
    let mut evaluations = 0;
    let mut last = TerminationReason::NoParameters;
    for _ in 0..MAX_REWEIGHTS {
        let (solved, report) = solver().minimize(p);
        p = solved;
        evaluations += report.number_of_evaluations;
        last = report.termination;
        p.rebase();
        if p.reweight(huber_px) < 1e-4 {
            break;
        }
    }
    (p, last, evaluations)
}

fn converged(t: &TerminationReason) -> bool {
    t.was_successful() || matches!(t, TerminationReason::NoImprovementPossible(_))
}

/// RMS of optional errors (`None`: nothing to average).
fn rms(errors: &[Option<DVec2>]) -> Option<f64> {
    let v: Vec<f64> = errors
        .iter()
        .flatten()
        .map(|e| e.length_squared())
        .collect();
    (!v.is_empty()).then(|| (v.iter().sum::<f64>() / v.len() as f64).sqrt())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The largest angle between two views' board normals, degrees.
fn tilt_spread_deg(poses: &[Pose]) -> f64 {
    let normals: Vec<DVec3> = poses
        .iter()
        .map(|p| p.transform_direction(DVec3::Z))
        .collect();
    let mut spread: f64 = 0.0;
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[i + 1..] {
            spread = spread.max(a.dot(*b).clamp(-1.0, 1.0).acos());
        }
    }
    spread.to_degrees()
}

/// Fit a calibration of a `size` sensor to the views' corners of `board`.
///
/// `description` goes into the file. Every input view is reported in
/// [`Fitted::views`], used or not.
pub fn calibrate(
    board: &Chessboard,
    size: (u32, u32),
    views: &[ViewCorners],
    options: &FitOptions,
    description: &str,
) -> Result<Fitted, FitError> {
    let mut reports: Vec<ViewReport> = views
        .iter()
        .map(|v| ViewReport {
            name: v.name.clone(),
            corners: v.detection.corners.len(),
            rms_px: None,
            status: ViewStatus::Used,
            pose: None,
            residuals: Vec::new(),
        })
        .collect();
    if views.iter().all(|v| v.detection.corners.is_empty()) {
        return Err(FitError::NoBoard { views: views.len() });
    }
    // Usable views: index into `views`, data.
    let mut usable: Vec<(usize, ViewData)> = Vec::new();
    for (i, v) in views.iter().enumerate() {
        let status = if v.detection.corners.is_empty() {
            ViewStatus::NoBoard
        } else if v.detection.corners.len() < options.min_corners.max(6) {
            ViewStatus::TooFewCorners
        } else {
            match view_data(board, &v.detection) {
                Ok(d) => {
                    usable.push((i, d));
                    continue;
                }
                Err(why) => ViewStatus::BadDetection(why),
            }
        };
        reports[i].status = status;
    }
    let too_few = |usable: usize, reports: &[ViewReport]| {
        let why: Vec<String> = reports
            .iter()
            .filter(|r| r.status != ViewStatus::Used)
            .map(|r| format!("{}: {}", r.name, r.status.describe()))
            .collect();
        FitError::TooFewViews {
            usable,
            needed: options.min_views,
            why: if why.is_empty() {
                format!("{} view(s) given", reports.len())
            } else {
                why.join("; ")
            },
        }
    };
    let min_views = options.min_views.max(2);
    if usable.len() < min_views {
        return Err(too_few(usable.len(), &reports));
    }
    let data: Vec<ViewData> = usable.iter().map(|(_, d)| d.clone()).collect();
    let init =
        linear::initialise(&data, size).ok_or(FitError::Initialisation { views: data.len() })?;
    let mut blocks = Vec::new();
    let mut poses = Vec::new();
    let mut ids = Vec::new();
    for ((i, d), pose) in usable.iter().zip(&init.poses) {
        let Some(pose) = pose else {
            reports[*i].status = ViewStatus::Unplaced;
            continue;
        };
        // Corners without an image at the start (a poor first estimate) wait outside.
        let obs: Vec<Obs> = d
            .board
            .iter()
            .zip(&d.pixels)
            .filter(|(b, _)| init.intrinsics.project(pose.transform_point(**b)).is_ok())
            .map(|(b, p)| Obs {
                board: *b,
                pixel: *p,
                sqrt_w: 1.0,
            })
            .collect();
        if obs.len() < 6 {
            reports[*i].status = ViewStatus::Unplaced;
            continue;
        }
        blocks.push(Block {
            obs,
            base: pose.rotation(),
        });
        poses.push(*pose);
        ids.push(*i);
    }
    if blocks.len() < min_views {
        return Err(too_few(blocks.len(), &reports));
    }
    let mut start = init.intrinsics;
    let mut free = [true; 6];
    if options.fix_aspect {
        free[5] = false;
        start.pixel_aspect = 1.0;
    }
    let mut problem = Problem::new(blocks, free, &start, &poses);
    let mut evaluations = 0;
    let mut termination;
    // Fit, drop outlier views, refit, until none is dropped.
    loop {
        let (p, t, e) = solve(problem, options.huber_px);
        problem = p;
        termination = t;
        evaluations += e;
        let errors = problem.errors();
        let view_rms: Vec<f64> = errors
            .iter()
            .map(|e| rms(e).unwrap_or(f64::INFINITY))
            .collect();
        let limit =
            (options.outlier_factor * median(&mut view_rms.clone())).max(options.outlier_floor_px);
        let outliers: Vec<usize> = (0..view_rms.len())
            .filter(|&b| view_rms[b] > limit)
            .collect();
        if outliers.is_empty() || problem.blocks.len() - outliers.len() < min_views {
            break;
        }
        for &b in outliers.iter().rev() {
            let i = ids[b];
            reports[i].status = ViewStatus::Outlier { limit_px: limit };
            reports[i].rms_px = Some(view_rms[b]);
            problem = remove_block(problem, b);
            ids.remove(b);
        }
    }
    // Parallel boards first: a fit on them may "converge" to a scale the data do not fix.
    let final_poses: Vec<Pose> = (0..problem.blocks.len()).map(|b| problem.pose(b)).collect();
    let spread = tilt_spread_deg(&final_poses);
    if spread < options.min_tilt_spread_deg {
        return Err(FitError::ParallelBoards {
            spread_deg: spread,
            needed_deg: options.min_tilt_spread_deg,
        });
    }
    let errors = problem.errors();
    let all: Vec<Option<DVec2>> = errors.iter().flatten().copied().collect();
    let rms_px = rms(&all).unwrap_or(f64::INFINITY);
    if !converged(&termination) {
        return Err(FitError::NotConverged {
            reason: format!("{termination:?}"),
            rms_px,
        });
    }
    for (b, &i) in ids.iter().enumerate() {
        reports[i].rms_px = rms(&errors[b]);
        reports[i].pose = Some(problem.pose(b));
        reports[i].residuals = problem.blocks[b]
            .obs
            .iter()
            .zip(&errors[b])
            .filter_map(|(o, e)| e.map(|e| (o.pixel, e)))
            .collect();
    }
    let largest_angle = problem.theta_seen();
    if largest_angle.to_degrees() < options.min_field_deg {
        return Err(FitError::NarrowField {
            seen_deg: largest_angle.to_degrees(),
            needed_deg: options.min_field_deg,
        });
    }
    let n_corners: usize = problem.blocks.iter().map(|b| b.obs.len()).sum();
    let n_params = problem.x.len();
    let covariance = covariance(&problem, free);
    let mut std = [0.0; 6];
    for i in 0..6 {
        std[i] = covariance[i][i].max(0.0).sqrt();
    }
    let mut intrinsics = problem.current_intrinsics();
    intrinsics.theta_max = largest_angle;
    let rel = std[0] / intrinsics.k[0].abs();
    if rel.is_nan() || rel > options.max_relative_std_k1 {
        return Err(FitError::IllConditioned {
            parameter: "the focal scale k1",
            relative_std: rel,
            limit: options.max_relative_std_k1,
        });
    }
    let calibration =
        Calibration::from_intrinsics(&intrinsics, size, description).map_err(FitError::Invalid)?;
    let used = ids.len();
    let mut fitted = Fitted {
        calibration,
        intrinsics,
        rms_px,
        views: reports,
        corners_used: n_corners,
        parameters: n_params,
        std: IntrinsicsStd { values: std },
        covariance,
        largest_angle,
        evaluations,
    };
    let r_std_max = (0..=100)
        .map(|i| fitted.r_px_std(largest_angle * i as f64 / 100.0))
        .fold(0.0, f64::max);
    let quality = FitQuality {
        target: board.to_string(),
        views_used: used,
        views_dropped: views.len() - used,
        corners: n_corners,
        parameters: n_params,
        rms_px,
        theta_max_rule: ThetaMaxRule::LargestCornerAngle,
        k_px: intrinsics.k,
        std: ParameterStd {
            k1: std[0],
            k2: std[1],
            k3: std[2],
            cx: std[3],
            cy: std[4],
            pixel_aspect: std[5],
            r_px_max: r_std_max,
        },
        aspect_fixed: options.fix_aspect,
    };
    fitted.calibration = fitted.calibration.with_fit_quality(quality);
    Ok(fitted)
}

/// The same problem without block `b`.
fn remove_block(p: Problem, b: usize) -> Problem {
    let intrinsics = p.current_intrinsics();
    let poses: Vec<Pose> = (0..p.blocks.len())
        .filter(|&i| i != b)
        .map(|i| p.pose(i))
        .collect();
    let mut blocks = p.blocks;
    blocks.remove(b);
    Problem::new(blocks, p.free, &intrinsics, &poses)
}

/// `σ² (JᵀJ)⁻¹` restricted to the intrinsics, in the order of
/// [`WafIntrinsics::PARAMETERS`] (zero for held ones).
fn covariance(p: &Problem, free: [bool; 6]) -> [[f64; 6]; 6] {
    let mut out = [[0.0; 6]; 6];
    let (Some(j), Some(r)) = (p.jacobian(), p.residuals()) else {
        return out;
    };
    let (m, n) = j.shape();
    let dof = m.saturating_sub(n).max(1) as f64;
    let sigma2 = r.norm_squared() / dof;
    let jtj = j.transpose() * &j;
    let Some(inv) = jtj
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .or_else(|| jtj.try_inverse())
    else {
        for (i, row) in out.iter_mut().enumerate() {
            if free[i] {
                row[i] = f64::INFINITY;
            }
        }
        return out;
    };
    let index: Vec<usize> = (0..6).filter(|&i| free[i]).collect();
    for (a, &i) in index.iter().enumerate() {
        for (b, &k) in index.iter().enumerate() {
            out[i][k] = sigma2 * inv[(a, b)];
        }
    }
    out
}

/// Reproject `views` through a calibration: every view's pose fitted with the intrinsics
/// held (same loss as the fit), its RMS, and the RMS over all. A file written by
/// [`calibrate`] reproduces its RMS this way.
pub fn evaluate(
    calibration: &Calibration,
    board: &Chessboard,
    views: &[ViewCorners],
    options: &FitOptions,
) -> Result<(f64, Vec<Option<f64>>), FitError> {
    let camera = calibration.camera();
    let mut intrinsics = camera
        .waf_intrinsics()
        .ok_or(FitError::Initialisation { views: views.len() })?;
    intrinsics.theta_max = WORKING_THETA_MAX;
    let mut per_view = vec![None; views.len()];
    let mut blocks = Vec::new();
    let mut poses = Vec::new();
    let mut ids = Vec::new();
    for (i, v) in views.iter().enumerate() {
        // The fit's rule for a usable view.
        if v.detection.corners.len() < options.min_corners.max(6) {
            continue;
        }
        let Ok(d) = view_data(board, &v.detection) else {
            continue;
        };
        let rays: Vec<Option<DVec3>> = d.pixels.iter().map(|p| camera.unproject(*p).ok()).collect();
        let Some(pose) = linear::pose_from_rays(&d.board, &rays) else {
            continue;
        };
        blocks.push(Block {
            obs: d
                .board
                .iter()
                .zip(&d.pixels)
                .map(|(b, p)| Obs {
                    board: *b,
                    pixel: *p,
                    sqrt_w: 1.0,
                })
                .collect(),
            base: pose.rotation(),
        });
        poses.push(pose);
        ids.push(i);
    }
    if blocks.is_empty() {
        return Err(FitError::NoBoard { views: views.len() });
    }
    let problem = Problem::new(blocks, [false; 6], &intrinsics, &poses);
    let (problem, _, _) = solve(problem, options.huber_px);
    let errors = problem.errors();
    for (b, &i) in ids.iter().enumerate() {
        per_view[i] = rms(&errors[b]);
    }
    let all: Vec<Option<DVec2>> = errors.iter().flatten().copied().collect();
    Ok((rms(&all).unwrap_or(f64::INFINITY), per_view))
}

#[cfg(test)]
mod tests {
    use super::synthetic::{views, Placement};
    use super::*;
    use crate::model::Camera;

    fn truth() -> Camera {
        super::synthetic::example_camera(1.0).unwrap()
    }

    const BOARD: Chessboard = Chessboard {
        cols: 9,
        rows: 6,
        square_mm: 30.0,
    };

    #[test]
    fn noise_free_views_give_back_the_camera() {
        let cam = truth();
        let set = views(
            &cam,
            &BOARD,
            15,
            Placement::Spread {
                reach: 1.05,
                max_tilt_deg: 40.0,
                board_fraction: 0.35,
            },
            0.0,
            1,
        );
        let fit = calibrate(&BOARD, (1280, 960), &set.views, &FitOptions::default(), "t").unwrap();
        let want = cam.waf_intrinsics().unwrap().to_array();
        let got = fit.intrinsics.to_array();
        eprintln!(
            "rms {} evals {} got {got:?} want {want:?}",
            fit.rms_px, fit.evaluations
        );
        for i in 0..6 {
            assert!(
                (got[i] - want[i]).abs() <= 1e-6 * want[i].abs().max(1.0),
                "{}: {} vs {}",
                WafIntrinsics::PARAMETERS[i],
                got[i],
                want[i]
            );
        }
        assert!(fit.rms_px < 0.01);
    }
}
