//! The calibration fit against its targets (`fovea bench calibrate`, issue 11).
//!
//! **Simulated full set** ([`poses`]): a chessboard rendered by the simulator through a
//! known WAF camera ([`truth`]: the bundled lens's polynomial at 1280×960, the optical
//! centre off the sensor's centre) at 20 poses over the whole 120° field, the outer ring
//! partly outside the image circle. Three fits of the same poses:
//! - *detected*: fovea's own detector on the rendered frames, then the fit (what a user
//!   gets); its figures are measured against the truth, no target is set for them; and
//!   the same without the partial boards (what those add at the field's edge);
//! - *true corners, noise-free*: the simulator's exact corners; target every parameter to
//!   1e-6 relative and RMS < 0.01 px;
//! - *true corners, σ = 0.3 px*: Gaussian noise per axis; targets RMS within 10 % of
//!   σ·√(2 − P/N), the centre within 0.3 px, r(θ) within 0.2 px over [0, θmax].
//!
//! **OpenCV's photographs** (Debian `opencv-doc`, `left*.jpg`, `right*.jpg`, 9×6): fovea's
//! RMS from its own detection, beside (feature `opencv`, same run) OpenCV's
//! `cv::fisheye::calibrate` RMS on OpenCV's own corners (`findChessboardCorners` +
//! `cornerSubPix`) and fovea's fit on those same corners (the least-squares optimum of
//! eq. 19 there).
//!
//! **Time**: the detection and the fit of the 20 simulated 1280×960 views, measured apart
//! (wall clock on the caller's thread; orientation only on a shared machine).
//!
//! What it may touch: it reads the photographs it is pointed at; nothing else.

use super::detect::{self as dbench, DetectBenchError, Pose};
use crate::calib::detect;
use crate::calib::fit::{self, FitError, FitOptions, Fitted, ViewCorners, ViewStatus};
use crate::calib::{Calibration, Chessboard, CornerIndex, DetectedCorner, Detection};
use crate::model::WafIntrinsics;
use glam::DVec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// Where the benchmark fails.
#[derive(Debug, Error)]
pub enum CalibrateBenchError {
    /// Rendering a view or reading a photograph failed.
    #[error(transparent)]
    Input(#[from] DetectBenchError),
    /// The truth is not a valid calibration.
    #[error("the simulated camera: {0}")]
    Truth(String),
    /// OpenCV failed (feature `opencv`).
    #[error("OpenCV on the {set} set: {reason}")]
    OpenCv {
        /// The photo set.
        set: String,
        /// What failed.
        reason: String,
    },
}

/// The simulated camera: the bundled example lens's polynomial (`calib/example-waf.ron`,
/// rmax 470 px, θmax 60°) at 1280×960, the optical centre at (641.3, 478.6).
pub fn truth() -> WafIntrinsics {
    let a = [0.2646, -1.2751, 2.0];
    let rmax = 470.0;
    WafIntrinsics {
        k: [a[2] * rmax, a[1] * rmax, a[0] * rmax],
        cx: 641.3,
        cy: 478.6,
        pixel_aspect: 1.0,
        theta_max: 60f64.to_radians(),
    }
}

/// Side of a simulated square, scene units (the fit's millimetres).
pub const SQUARE: f64 = 5.0;

/// The simulated board: 12×9 inner corners (`cols + rows` odd: one labelling).
pub const BOARD: Chessboard = Chessboard {
    cols: 12,
    rows: 9,
    square_mm: SQUARE,
};

/// The 20 poses: the axis, then rings at 20°, 35°, 50° and 62° (the last one's boards
/// cut by the image circle), tilted up to 40° and at 60–100 units (the board spans about
/// 35–55° of field).
pub fn poses() -> Vec<Pose> {
    let tilts = [
        [30.0, 0.0],
        [0.0, -35.0],
        [-25.0, 25.0],
        [20.0, 30.0],
        [-35.0, -10.0],
        [10.0, -40.0],
    ];
    let mut out = vec![Pose {
        theta_deg: 0.0,
        phi_deg: 0.0,
        distance: 80.0,
        tilt_deg: [15.0, -10.0],
    }];
    let rings: [(f64, usize); 4] = [(20.0, 4), (35.0, 5), (50.0, 5), (62.0, 5)];
    let mut k = 0;
    for (i, (theta, n)) in rings.iter().enumerate() {
        for j in 0..*n {
            out.push(Pose {
                theta_deg: *theta,
                phi_deg: j as f64 * 360.0 / *n as f64 + i as f64 * 17.0,
                distance: 60.0 + 10.0 * (k % 5) as f64,
                tilt_deg: tilts[k % tilts.len()],
            });
            k += 1;
        }
    }
    out
}

/// A figure against its target.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    /// What is measured.
    pub name: String,
    /// The measured figure.
    pub measured: f64,
    /// The target, as text (`< 0.01 px`).
    pub target: String,
    /// Whether it is met.
    pub pass: bool,
}

fn target(name: &str, measured: f64, limit: f64, unit: &str, strict: bool) -> Target {
    let pass = if strict {
        measured < limit
    } else {
        measured <= limit
    };
    Target {
        name: name.into(),
        measured,
        target: format!(
            "{} {} {unit}",
            if strict { "<" } else { "≤" },
            if limit < 1e-3 {
                format!("{limit:e}")
            } else {
                limit.to_string()
            }
        )
        .trim_end()
        .into(),
        pass,
    }
}

/// One fit's figures against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct FitFigures {
    /// Which corners (`detected`, `true corners, noise-free`, ...).
    pub name: String,
    /// Views used / given.
    pub views_used: usize,
    /// Views given.
    pub views: usize,
    /// Views with part of the board (used or not).
    pub views_partial: usize,
    /// Corners used (N).
    pub corners: usize,
    /// Parameters fitted (P).
    pub parameters: usize,
    /// RMS reprojection error, pixels.
    pub rms_px: f64,
    /// θmax chosen (largest field angle of a used corner), degrees.
    pub theta_max_deg: f64,
    /// Largest relative error of `(k1, k2, k3, cx, cy, α)`.
    pub max_relative_error: f64,
    /// Distance of the fitted optical centre from the true one, pixels.
    pub centre_error_px: f64,
    /// Largest |r_fit(θ) − r_true(θ)| over [0, θmax], pixels.
    pub r_error_px: f64,
    /// Corners used beyond 50° field angle (the periphery).
    pub corners_beyond_50deg: usize,
    /// Partial views used and the corners they gave.
    pub partial_used: (usize, usize),
    /// The targets for this fit (empty for the detected set).
    pub targets: Vec<Target>,
    /// Why the fit failed, if it did.
    pub error: Option<String>,
}

impl FitFigures {
    fn failed(name: &str, views: &[ViewCorners], e: &FitError) -> FitFigures {
        FitFigures {
            name: name.into(),
            views_used: 0,
            views: views.len(),
            views_partial: views.iter().filter(|v| v.detection.partial).count(),
            corners: 0,
            parameters: 0,
            rms_px: f64::NAN,
            theta_max_deg: f64::NAN,
            max_relative_error: f64::NAN,
            centre_error_px: f64::NAN,
            r_error_px: f64::NAN,
            corners_beyond_50deg: 0,
            partial_used: (0, 0),
            targets: Vec::new(),
            error: Some(crate::error::Chain(e).to_string()),
        }
    }

    fn of(name: &str, views: &[ViewCorners], fit: &Fitted, truth: &WafIntrinsics) -> FitFigures {
        let got = fit.intrinsics.to_array();
        let want = truth.to_array();
        let max_relative_error = got
            .iter()
            .zip(&want)
            .map(|(g, w)| (g - w).abs() / w.abs())
            .fold(0.0, f64::max);
        let centre_error_px = (DVec2::new(got[3], got[4]) - DVec2::new(want[3], want[4])).length();
        let r_error_px = (0..=400)
            .map(|i| {
                let t = fit.largest_angle * f64::from(i) / 400.0;
                (fit.intrinsics.r_px(t) - truth.r_px(t)).abs()
            })
            .fold(0.0, f64::max);
        let mut beyond = 0;
        let mut partial_used = (0, 0);
        for (v, r) in views.iter().zip(&fit.views) {
            if r.status != ViewStatus::Used {
                continue;
            }
            if v.detection.partial {
                partial_used.0 += 1;
                partial_used.1 += r.residuals.len();
            }
            // Field angle of each used corner through the true camera.
            beyond += r
                .residuals
                .iter()
                .filter(|(px, _)| truth_angle(truth, *px).is_some_and(|t| t > 50f64.to_radians()))
                .count();
        }
        FitFigures {
            name: name.into(),
            views_used: fit
                .views
                .iter()
                .filter(|v| v.status == ViewStatus::Used)
                .count(),
            views: views.len(),
            views_partial: views.iter().filter(|v| v.detection.partial).count(),
            corners: fit.corners_used,
            parameters: fit.parameters,
            rms_px: fit.rms_px,
            theta_max_deg: fit.largest_angle.to_degrees(),
            max_relative_error,
            centre_error_px,
            r_error_px,
            corners_beyond_50deg: beyond,
            partial_used,
            targets: Vec::new(),
            error: None,
        }
    }
}

/// The field angle a pixel is seen at through the truth, radians.
fn truth_angle(truth: &WafIntrinsics, px: DVec2) -> Option<f64> {
    let d = DVec2::new(px.x - truth.cx, (px.y - truth.cy) / truth.pixel_aspect);
    let r = d.length();
    // Bisection on the strictly increasing polynomial over [0, θmax].
    let (mut lo, mut hi) = (0.0, truth.theta_max);
    if r > truth.r_px(hi) {
        return None;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if truth.r_px(mid) < r {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

/// The simulated set's result.
#[derive(Debug, Clone, Serialize)]
pub struct Simulated {
    /// Sensor size.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// The board.
    pub board: String,
    /// Views rendered.
    pub views: usize,
    /// Noise of the noisy set, pixels per axis.
    pub noise_px: f64,
    /// The fits: detected, detected without the partial boards, noise-free truth, noisy
    /// truth.
    pub fits: Vec<FitFigures>,
    /// Seconds spent detecting the board in all views.
    pub detect_s: f64,
    /// Seconds spent in the fit of the detected set.
    pub fit_s: f64,
}

/// One photo set.
#[derive(Debug, Clone, Serialize)]
pub struct PhotoFit {
    /// `left` or `right`.
    pub set: String,
    /// Images in the set.
    pub images: usize,
    /// Images where fovea's detector found a board.
    pub fovea_found: usize,
    /// fovea: its detection and its fit; RMS, pixels.
    pub fovea_rms_px: Option<f64>,
    /// Views fovea's fit used.
    pub fovea_views_used: usize,
    /// fovea's fit error, if it failed.
    pub fovea_error: Option<String>,
    /// Images where OpenCV found the board (feature `opencv`).
    pub opencv_found: Option<usize>,
    /// `cv::fisheye::calibrate` on OpenCV's corners: RMS, pixels.
    pub opencv_fisheye_rms_px: Option<f64>,
    /// fovea's fit (eq. 19) on OpenCV's corners: RMS, pixels.
    pub eq19_on_opencv_rms_px: Option<f64>,
    /// Seconds: fovea's detection of the set, and its fit.
    pub fovea_detect_s: f64,
    /// Seconds of fovea's fit.
    pub fovea_fit_s: f64,
}

/// The benchmark's result.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The simulated set.
    pub simulated: Simulated,
    /// The photographs (empty when none were found).
    pub photos: Vec<PhotoFit>,
    /// Where the photographs were looked for.
    pub photo_dir: PathBuf,
    /// Whether OpenCV ran (feature `opencv`).
    pub opencv: bool,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// The simulated camera.
    pub truth: WafIntrinsics,
    /// Its sensor size.
    pub size: (u32, u32),
    /// The simulated board.
    pub board: Chessboard,
    /// Its poses.
    pub poses: Vec<Pose>,
    /// Samples per pixel side when rendering.
    pub supersample: usize,
    /// Noise of the noisy truth set, pixels per axis.
    pub noise_px: f64,
    /// Its seed.
    pub seed: u64,
    /// Directory of OpenCV's sample photographs.
    pub photo_dir: PathBuf,
    /// The fit's settings.
    pub fit: FitOptions,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            truth: truth(),
            size: (1280, 960),
            board: BOARD,
            poses: poses(),
            supersample: 3,
            noise_px: 0.3,
            seed: 11,
            photo_dir: PathBuf::from(dbench::OPENCV_SAMPLES),
            fit: FitOptions::default(),
        }
    }
}

/// A view of the corners the simulator says are seen (on the sensor, within the field).
fn truth_view(name: &str, board: &Chessboard, truth: &[Option<DVec2>]) -> ViewCorners {
    let corners: Vec<DetectedCorner> = truth
        .iter()
        .enumerate()
        .filter_map(|(k, c)| {
            let c = (*c)?;
            let k = k as u32;
            Some(DetectedCorner {
                index: CornerIndex {
                    col: k % board.cols,
                    row: k / board.cols,
                },
                pixel: c,
            })
        })
        .collect();
    let partial = corners.len() < board.corner_count();
    ViewCorners {
        name: name.into(),
        detection: Detection { corners, partial },
    }
}

/// The simulated set: render, detect, fit three ways.
pub fn simulated(options: &Options) -> Result<Simulated, CalibrateBenchError> {
    let t = &options.truth;
    let calib = Calibration::from_intrinsics(t, options.size, "bench calibrate truth")
        .map_err(|e| CalibrateBenchError::Truth(crate::error::Chain(&e).to_string()))?;
    let board = &options.board;
    let mut detected = Vec::new();
    let mut exact = Vec::new();
    let mut detect_s = 0.0;
    for pose in &options.poses {
        let view = dbench::render_view(&calib, board, pose, options.supersample)?;
        let start = Instant::now();
        let found = detect::detect_chessboard(&view.gray, view.width, view.height, board);
        detect_s += start.elapsed().as_secs_f64();
        detected.push(ViewCorners {
            name: view.name.clone(),
            detection: found.unwrap_or_default(),
        });
        exact.push(truth_view(&view.name, board, &view.truth));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let noise = Normal::new(0.0, options.noise_px.max(0.0))
        .map_err(|e| CalibrateBenchError::Truth(e.to_string()))?;
    let noisy: Vec<ViewCorners> = exact
        .iter()
        .map(|v| {
            let mut v = v.clone();
            for c in &mut v.detection.corners {
                c.pixel += DVec2::new(noise.sample(&mut rng), noise.sample(&mut rng));
            }
            v
        })
        .collect();
    let run = |name: &str, views: &[ViewCorners]| -> (FitFigures, f64) {
        let start = Instant::now();
        let fit = fit::calibrate(board, options.size, views, &options.fit, name);
        let secs = start.elapsed().as_secs_f64();
        let figures = match &fit {
            Ok(f) => FitFigures::of(name, views, f, t),
            Err(e) => FitFigures::failed(name, views, e),
        };
        (figures, secs)
    };
    let (det, fit_s) = run("detected by fovea", &detected);
    // What the partial boards at the field's edge add: the same detections without them.
    let whole: Vec<ViewCorners> = detected
        .iter()
        .filter(|v| !v.detection.partial)
        .cloned()
        .collect();
    let (det_whole, _) = run("detected, whole boards only", &whole);
    let (mut ex, _) = run("true corners, noise-free", &exact);
    ex.targets = vec![
        target(
            "every parameter, relative error",
            ex.max_relative_error,
            1e-6,
            "",
            false,
        ),
        target("RMS", ex.rms_px, 0.01, "px", true),
    ];
    let (mut no, _) = run(
        &format!("true corners, σ = {} px", options.noise_px),
        &noisy,
    );
    let expected = options.noise_px * (2.0 - no.parameters as f64 / no.corners as f64).sqrt();
    no.targets = vec![
        target(
            &format!("RMS / σ√(2 − P/N) − 1 (σ√(2 − P/N) = {expected:.4} px), |·|"),
            (no.rms_px / expected - 1.0).abs(),
            0.10,
            "",
            true,
        ),
        target("centre error", no.centre_error_px, 0.3, "px", false),
        target("r(θ) error over [0, θmax]", no.r_error_px, 0.2, "px", false),
    ];
    for f in [&mut ex, &mut no] {
        if f.error.is_some() {
            for t in &mut f.targets {
                t.pass = false;
            }
        }
    }
    Ok(Simulated {
        width: options.size.0,
        height: options.size.1,
        board: board.to_string(),
        views: options.poses.len(),
        noise_px: options.noise_px,
        fits: vec![det, det_whole, ex, no],
        detect_s,
        fit_s,
    })
}

/// OpenCV's photographs' board: 9×6 inner corners, 25 mm (the size does not change the
/// RMS).
pub const PHOTO_BOARD: Chessboard = Chessboard {
    cols: 9,
    rows: 6,
    square_mm: 25.0,
};

/// Calibrate one photo set: fovea's detection and fit, and (feature `opencv`) OpenCV's
/// corners through `cv::fisheye::calibrate` and through fovea's fit.
pub fn photo_set(
    name: &str,
    files: &[PathBuf],
    options: &FitOptions,
) -> Result<PhotoFit, CalibrateBenchError> {
    let board = &PHOTO_BOARD;
    let mut ours = Vec::new();
    let mut theirs: Vec<Option<Vec<DVec2>>> = Vec::new();
    let mut size = (0u32, 0u32);
    let mut detect_s = 0.0;
    for path in files {
        let (gray, w, h) = dbench::load_gray(path)?;
        size = (w as u32, h as u32);
        let start = Instant::now();
        let d = detect::detect_chessboard(&gray, w, h, board).unwrap_or_default();
        detect_s += start.elapsed().as_secs_f64();
        let view_name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        ours.push(ViewCorners {
            name: view_name,
            detection: d,
        });
        if cfg!(feature = "opencv") {
            theirs.push(opencv_corners(&gray, w, h, board).map_err(|reason| {
                CalibrateBenchError::OpenCv {
                    set: name.into(),
                    reason,
                }
            })?);
        }
    }
    let start = Instant::now();
    let fit = fit::calibrate(board, size, &ours, options, name);
    let fit_s = start.elapsed().as_secs_f64();
    let mut out = PhotoFit {
        set: name.into(),
        images: files.len(),
        fovea_found: ours
            .iter()
            .filter(|v| !v.detection.corners.is_empty())
            .count(),
        fovea_rms_px: fit.as_ref().ok().map(|f| f.rms_px),
        fovea_views_used: fit.as_ref().map_or(0, |f| {
            f.views
                .iter()
                .filter(|v| v.status == ViewStatus::Used)
                .count()
        }),
        fovea_error: fit
            .as_ref()
            .err()
            .map(|e| crate::error::Chain(e).to_string()),
        opencv_found: None,
        opencv_fisheye_rms_px: None,
        eq19_on_opencv_rms_px: None,
        fovea_detect_s: detect_s,
        fovea_fit_s: fit_s,
    };
    if cfg!(feature = "opencv") {
        let found: Vec<&Vec<DVec2>> = theirs.iter().flatten().collect();
        out.opencv_found = Some(found.len());
        out.opencv_fisheye_rms_px =
            Some(opencv_fisheye_rms(&found, board, size).map_err(|reason| {
                CalibrateBenchError::OpenCv {
                    set: name.into(),
                    reason,
                }
            })?);
        // OpenCV's corners in OpenCV's order (row by row; a board seen turned by 180° is
        // the same board at another pose, so the order needs no fixing for the fit).
        let views: Vec<ViewCorners> = found
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let truth: Vec<Option<DVec2>> = c.iter().map(|p| Some(*p)).collect();
                truth_view(&format!("opencv {i}"), board, &truth)
            })
            .collect();
        out.eq19_on_opencv_rms_px = fit::calibrate(board, size, &views, options, name)
            .ok()
            .map(|f| f.rms_px);
    }
    Ok(out)
}

/// Run the whole benchmark.
pub fn run(options: &Options) -> Result<Report, CalibrateBenchError> {
    let simulated = simulated(options)?;
    let mut photos = Vec::new();
    for (name, files) in dbench::photo_sets(&options.photo_dir) {
        photos.push(photo_set(&name, &files, &options.fit)?);
    }
    Ok(Report {
        simulated,
        photos,
        photo_dir: options.photo_dir.clone(),
        opencv: cfg!(feature = "opencv"),
    })
}

/// Whether a path holds OpenCV's photographs (both sets).
pub fn has_photos(dir: &Path) -> bool {
    dbench::photo_sets(dir).len() == 2
}

#[cfg(feature = "opencv")]
fn opencv_corners(
    gray: &[u8],
    width: usize,
    height: usize,
    board: &Chessboard,
) -> Result<Option<Vec<DVec2>>, String> {
    cv::find_chessboard(gray, width, height, (board.cols, board.rows))
}

#[cfg(not(feature = "opencv"))]
fn opencv_corners(
    _gray: &[u8],
    _width: usize,
    _height: usize,
    _board: &Chessboard,
) -> Result<Option<Vec<DVec2>>, String> {
    Ok(None)
}

#[cfg(feature = "opencv")]
fn opencv_fisheye_rms(
    views: &[&Vec<DVec2>],
    board: &Chessboard,
    size: (u32, u32),
) -> Result<f64, String> {
    cv::fisheye_rms(views, board, size)
}

#[cfg(not(feature = "opencv"))]
fn opencv_fisheye_rms(
    _views: &[&Vec<DVec2>],
    _board: &Chessboard,
    _size: (u32, u32),
) -> Result<f64, String> {
    Err("built without the opencv feature".into())
}

/// OpenCV's classic pipeline, as its calibration sample runs it.
#[cfg(feature = "opencv")]
mod cv {
    use crate::calib::{Chessboard, CornerIndex};
    use glam::DVec2;
    use opencv::calib3d;
    use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector};

    fn err(e: opencv::Error) -> String {
        e.to_string()
    }

    fn int(n: usize) -> Result<i32, String> {
        i32::try_from(n).map_err(|_| format!("size {n} does not fit OpenCV's int"))
    }

    /// `findChessboardCorners` (ADAPTIVE_THRESH | NORMALIZE_IMAGE) and `cornerSubPix`
    /// (11×11 window, 30 iterations or 0.001 px), OpenCV's order, OpenCV's pixel frame
    /// (a constant shift of the crate's: it moves the centre, not the RMS).
    pub(super) fn find_chessboard(
        gray: &[u8],
        width: usize,
        height: usize,
        (cols, rows): (u32, u32),
    ) -> Result<Option<Vec<DVec2>>, String> {
        if width.checked_mul(height) != Some(gray.len()) {
            return Err(format!(
                "a {width}×{height} image needs {width}×{height} bytes, got {}",
                gray.len()
            ));
        }
        let input =
            super::super::opencv::mat_u8(height, width, crate::remap::PixelKind::Gray8, Some(gray))
                .map_err(|e| e.to_string())?;
        let size = Size::new(cols as i32, rows as i32);
        let mut corners: Vector<Point2f> = Vector::new();
        let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
        let found =
            calib3d::find_chessboard_corners(&input, size, &mut corners, flags).map_err(err)?;
        if !found || corners.len() != (cols * rows) as usize {
            return Ok(None);
        }
        super::super::opencv::corner_sub_pix(&input, &mut corners)?;
        Ok(Some(
            corners
                .iter()
                .map(|p| DVec2::new(f64::from(p.x), f64::from(p.y)))
                .collect(),
        ))
    }

    /// `cv::fisheye::calibrate` (RECOMPUTE_EXTRINSIC | FIX_SKEW, 100 iterations or
    /// DBL_EPSILON) on whole boards; its RMS √(Σ|e|²/N).
    pub(super) fn fisheye_rms(
        views: &[&Vec<DVec2>],
        board: &Chessboard,
        (w, h): (u32, u32),
    ) -> Result<f64, String> {
        let mut object: Vector<Vector<Point3f>> = Vector::new();
        let mut image: Vector<Vector<Point2f>> = Vector::new();
        for v in views {
            let mut o = Vector::new();
            let mut i = Vector::new();
            for (k, p) in v.iter().enumerate() {
                let k = k as u32;
                let b = board.corner_position(CornerIndex {
                    col: k % board.cols,
                    row: k / board.cols,
                });
                o.push(Point3f::new(b.x as f32, b.y as f32, 0.0));
                i.push(Point2f::new(p.x as f32, p.y as f32));
            }
            object.push(o);
            image.push(i);
        }
        let mut k = Mat::default();
        let mut d = Mat::default();
        let mut rvecs: Vector<Mat> = Vector::new();
        let mut tvecs: Vector<Mat> = Vector::new();
        let flags = calib3d::Fisheye_CALIB_RECOMPUTE_EXTRINSIC | calib3d::Fisheye_CALIB_FIX_SKEW;
        let criteria = TermCriteria::new(
            core::TermCriteria_COUNT + core::TermCriteria_EPS,
            100,
            f64::EPSILON,
        )
        .map_err(err)?;
        calib3d::calibrate(
            &object,
            &image,
            Size::new(int(w as usize)?, int(h as usize)?),
            &mut k,
            &mut d,
            &mut rvecs,
            &mut tvecs,
            flags,
            criteria,
        )
        .map_err(err)
    }
}
