//! The chessboard detectors on simulated WAF views with known corners, and on OpenCV's
//! sample photographs (`fovea bench detect`).
//!
//! **Simulated views** ([`poses`], [`render_view`]): a 9×6-corner board (a 10×7-square
//! checkerboard on a light margin) seen through a calibration (default the bundled
//! synthetic WAF lens) at poses whose centres run from the axis to θ = 65°, beyond
//! θmax = 60°, at six azimuths, tilted, so that the outermost boards are cut by the image
//! circle. The simulator integrates every pixel's footprint and gives the true corners.
//! Each candidate ([`crate::calib::detect::Options`], and OpenCV's
//! `findChessboardCornersSB` with and without `cornerSubPix` under the `opencv` feature) is
//! scored per visible true corner, binned by its field angle θ: found (a reported corner
//! within [`MATCH_PX`] of it), and the error of the found ones (median, p95). fovea's
//! corners are matched by their label (a corner labelled as another is *wrong*, however
//! close to some true corner); OpenCV's by the nearest true corner, as its order is its own.
//!
//! **Photographs** ([`photo_sets`]): OpenCV's 9×6 samples (Debian `opencv-doc`,
//! `left01.jpg`…, `right01.jpg`…). fovea's default detector must find every board; under the
//! `opencv` feature the mean distance between its corners and OpenCV's (SB + cornerSubPix)
//! is reported.
//!
//! What it may touch: it reads the photographs it is pointed at and nothing else; timing
//! figures are per view on the caller's thread, for orientation only.

use crate::calib::detect::{self, DetectError, Options as DetectOptions};
use crate::calib::{Calibration, Chessboard, CornerIndex, Detection};
use crate::sim::{Scene, Simulator};
use glam::DVec2;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// A reported corner further than this from its true position is not a find, pixels.
pub const MATCH_PX: f64 = 2.0;

/// Field-angle bins of the report, degrees.
pub const THETA_BINS_DEG: [(f64, f64); 5] = [
    (0.0, 20.0),
    (20.0, 40.0),
    (40.0, 50.0),
    (50.0, 55.0),
    (55.0, 60.0),
];

/// Where the benchmark fails.
#[derive(Debug, Error)]
pub enum DetectBenchError {
    /// A simulated view could not be built (the pose or the calibration is unusable).
    #[error("simulated view {view}: {reason}")]
    View {
        /// The view's name.
        view: String,
        /// What went wrong.
        reason: String,
    },
    /// A photograph could not be read or decoded.
    #[error("photograph {path}: {reason}")]
    Photo {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// OpenCV failed (feature `opencv`).
    #[error("OpenCV: {0}")]
    OpenCv(String),
}

/// One simulated board pose: the board's centre at field angle `theta_deg`, azimuth
/// `phi_deg`, `distance` scene units away, facing the camera and then tilted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Field angle of the board's centre, degrees.
    pub theta_deg: f64,
    /// Azimuth of the board's centre (from +x towards +y), degrees.
    pub phi_deg: f64,
    /// Distance of the board's centre, scene units (a square is 5 units).
    pub distance: f64,
    /// Tilt of the board about the camera's x and y axes before it is turned, degrees.
    pub tilt_deg: [f64; 2],
}

/// Side of a simulated square, scene units.
pub const SQUARE: f64 = 5.0;

/// The benchmark's poses: the axis, then rings at 15°…65° of six azimuths each, tilts
/// cycling through four, distances from 90 to 130 units (the board spans about 20–30°).
pub fn poses() -> Vec<Pose> {
    let tilts = [[0.0, 0.0], [25.0, 0.0], [0.0, -30.0], [-20.0, 20.0]];
    let mut out = vec![Pose {
        theta_deg: 0.0,
        phi_deg: 0.0,
        distance: 100.0,
        tilt_deg: [0.0, 0.0],
    }];
    let rings = [15.0, 30.0, 40.0, 45.0, 50.0, 55.0, 60.0, 65.0];
    for (i, theta) in rings.iter().enumerate() {
        for j in 0..6 {
            let k = i * 6 + j;
            out.push(Pose {
                theta_deg: *theta,
                phi_deg: j as f64 * 60.0 + i as f64 * 13.0,
                distance: 90.0 + 10.0 * (k % 5) as f64,
                tilt_deg: tilts[k % 4],
            });
        }
    }
    out
}

/// A rendered view and its truth.
#[derive(Debug, Clone)]
pub struct View {
    /// Name (pose).
    pub name: String,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Gray8 pixels.
    pub gray: Vec<u8>,
    /// True position of every inner corner, row by row (`row · cols + col`); `None` where
    /// not seen (outside the field or the sensor).
    pub truth: Vec<Option<DVec2>>,
    /// Field angle of each seen corner, degrees.
    pub theta_deg: Vec<Option<f64>>,
}

/// Render `board` at `pose` through `calib` (at its own sensor size), `supersample²`
/// samples a pixel.
pub fn render_view(
    calib: &Calibration,
    board: &Chessboard,
    pose: &Pose,
    supersample: usize,
) -> Result<View, DetectBenchError> {
    let name = format!(
        "θ{:.0}° φ{:.0}° d{:.0} tilt({:.0},{:.0})",
        pose.theta_deg, pose.phi_deg, pose.distance, pose.tilt_deg[0], pose.tilt_deg[1]
    );
    let f = calib.file();
    // The camera turns so that the board, ahead on the first frame's axis, is seen at
    // (θ, φ): a point p moves to R⁻¹p with R = Ry(b)·Rx(a), and R⁻¹(0, 0, 1) is the ray
    // (sin θ cos φ, sin θ sin φ, cos θ) for these a, b.
    let (t, p) = (pose.theta_deg.to_radians(), pose.phi_deg.to_radians());
    let b = -(t.sin() * p.cos()).asin();
    let a = (t.sin() * p.sin()).atan2(t.cos());
    let text = format!(
        "Scene(
            target: Checkerboard(rows: {rows}, cols: {cols}, square: {SQUARE:?}),
            geometry: TiltedPlane(distance: {d:?}, tilt_deg: ({tx:?}, {ty:?})),
            motion: Constant((rotation_deg: ({ax:?}, {by:?}, 0.0))),
            lens: Model(
                lens: Waf(theta_max_deg: {tmax:?}, a: ({a0:?}, {a1:?}, {a2:?})),
                rmax_px: {rmax:?}, center: Some(({cx:?}, {cy:?})), pixel_aspect: {aspect:?},
            ),
            sensor: (width: {w}, height: {h}),
            supersample: {supersample},
            background: 0.85,
        )",
        rows = board.rows + 1,
        cols = board.cols + 1,
        d = pose.distance,
        tx = pose.tilt_deg[0],
        ty = pose.tilt_deg[1],
        ax = a.to_degrees(),
        by = b.to_degrees(),
        tmax = f.theta_max_deg,
        a0 = f.a[0],
        a1 = f.a[1],
        a2 = f.a[2],
        rmax = f.rmax_px,
        cx = f.cx,
        cy = f.cy,
        aspect = f.pixel_aspect,
        w = f.width,
        h = f.height,
    );
    let view_err = |reason: String| DetectBenchError::View {
        view: name.clone(),
        reason,
    };
    let scene = Scene::parse(&text, Path::new("<bench detect>"))
        .map_err(|e| view_err(crate::error::Chain(&e).to_string()))?;
    let camera = scene.camera().clone();
    let sim = Simulator::new(scene);
    let frame = sim.render(1);
    let (w, h) = (frame.width as usize, frame.height as usize);
    let inside = |q: &DVec2| q.x >= 0.0 && q.y >= 0.0 && q.x < w as f64 && q.y < h as f64;
    let truth: Vec<Option<DVec2>> = frame
        .corners
        .iter()
        .map(|c| c.filter(|q| q.is_finite() && inside(q)))
        .collect();
    let theta_deg = truth
        .iter()
        .map(|c| {
            c.and_then(|q| camera.unproject_angles(q).ok())
                .map(|(t, _)| t.to_degrees())
        })
        .collect();
    Ok(View {
        name,
        width: w,
        height: h,
        gray: frame.gray,
        truth,
        theta_deg,
    })
}

/// A detector's corners in one view: labelled (fovea) or not (OpenCV).
#[derive(Debug, Clone, PartialEq)]
pub struct Found {
    /// The board index it was labelled with, if the detector labels against the board.
    pub index: Option<CornerIndex>,
    /// Where it was found, image frame.
    pub pixel: DVec2,
}

impl Found {
    /// A fovea detection's corners.
    pub fn of(detection: &Detection) -> Vec<Found> {
        detection
            .corners
            .iter()
            .map(|c| Found {
                index: Some(c.index),
                pixel: c.pixel,
            })
            .collect()
    }
}

/// Per-corner scoring of one view: for every true corner, the error of the corner found
/// for it (`None`: not found), and the number of reported corners that are wrong.
pub fn score(view: &View, board: &Chessboard, found: &[Found]) -> (Vec<Option<f64>>, usize) {
    let mut err: Vec<Option<f64>> = vec![None; view.truth.len()];
    let mut wrong = 0;
    for f in found {
        let matched = match f.index {
            Some(i) if i.col < board.cols && i.row < board.rows => {
                let k = (i.row * board.cols + i.col) as usize;
                view.truth
                    .get(k)
                    .copied()
                    .flatten()
                    .map(|t| (k, (t - f.pixel).length()))
            }
            Some(_) => None,
            None => view
                .truth
                .iter()
                .enumerate()
                .filter_map(|(k, t)| t.map(|t| (k, (t - f.pixel).length())))
                .min_by(|x, y| x.1.total_cmp(&y.1)),
        };
        match matched {
            Some((k, e)) if e <= MATCH_PX && err[k].is_none() => err[k] = Some(e),
            _ => wrong += 1,
        }
    }
    (err, wrong)
}

/// One θ bin of a candidate's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Bin {
    /// Lower edge, degrees.
    pub lo_deg: f64,
    /// Upper edge, degrees.
    pub hi_deg: f64,
    /// True corners seen by the camera in this bin, over all views.
    pub visible: usize,
    /// Of those, found.
    pub found: usize,
    /// Median error of the found ones, pixels.
    pub median_px: Option<f64>,
    /// 95th percentile error, pixels.
    pub p95_px: Option<f64>,
}

/// One candidate's figures over all simulated views.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Name, e.g. `ChESS + subpix`, `OpenCV SB + cornerSubPix`.
    pub name: String,
    /// Views with the whole board reported.
    pub views_whole: usize,
    /// Views with part of the board reported (labelled unambiguously).
    pub views_partial: usize,
    /// Views seen but dropped as ambiguous.
    pub views_ambiguous: usize,
    /// Views with no board found.
    pub views_none: usize,
    /// Reported corners that are wrong (mislabelled or further than [`MATCH_PX`]).
    pub wrong: usize,
    /// Per θ bin.
    pub bins: Vec<Bin>,
    /// All bins together.
    pub all: Bin,
    /// Mean detection time per view, milliseconds (orientation only).
    pub ms_per_view: f64,
}

/// fovea's detector against OpenCV's on one set of photographs.
#[derive(Debug, Clone, Serialize)]
pub struct PhotoSet {
    /// Name (`left`, `right`).
    pub name: String,
    /// Images read.
    pub images: usize,
    /// Images where fovea found the whole board.
    pub fovea_whole: usize,
    /// Images where OpenCV found the board (`None` without the `opencv` feature).
    pub opencv_found: Option<usize>,
    /// Mean distance from each fovea corner to OpenCV's nearest, over the images both
    /// found, pixels.
    pub mean_distance_px: Option<f64>,
    /// Largest such distance, pixels.
    pub max_distance_px: Option<f64>,
}

/// The benchmark's result.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Sensor size of the simulated views.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// The board.
    pub board: String,
    /// Number of simulated views.
    pub views: usize,
    /// The candidates, fovea's first.
    pub candidates: Vec<Candidate>,
    /// The photograph sets (empty when none were found).
    pub photos: Vec<PhotoSet>,
    /// The directory the photographs were looked for in.
    pub photo_dir: PathBuf,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// The board (default 9×6).
    pub board: Chessboard,
    /// Poses (default [`poses`]).
    pub poses: Vec<Pose>,
    /// Supersampling of the renderer.
    pub supersample: usize,
    /// fovea's candidates.
    pub candidates: Vec<DetectOptions>,
    /// Directory of OpenCV's sample photographs.
    pub photo_dir: PathBuf,
}

/// Where Debian's `opencv-doc` puts OpenCV's sample data.
pub const OPENCV_SAMPLES: &str = "/usr/share/doc/opencv-doc/examples/data";

impl Default for Options {
    fn default() -> Self {
        let mut candidates = Vec::new();
        for method in detect::Method::ALL {
            for refine in [false, true] {
                candidates.push(DetectOptions { method, refine });
            }
        }
        Options {
            board: Chessboard {
                cols: 9,
                rows: 6,
                square_mm: SQUARE,
            },
            poses: poses(),
            supersample: 3,
            candidates,
            photo_dir: PathBuf::from(OPENCV_SAMPLES),
        }
    }
}

fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted.get(i).copied()
}

struct Tally {
    name: String,
    views: [usize; 4],
    wrong: usize,
    errors: Vec<Vec<f64>>,
    visible: Vec<usize>,
    seconds: f64,
}

impl Tally {
    fn new(name: String) -> Tally {
        Tally {
            name,
            views: [0; 4],
            wrong: 0,
            errors: vec![Vec::new(); THETA_BINS_DEG.len()],
            visible: vec![0; THETA_BINS_DEG.len()],
            seconds: 0.0,
        }
    }

    fn add(&mut self, view: &View, board: &Chessboard, found: &[Found]) {
        let (err, wrong) = score(view, board, found);
        self.wrong += wrong;
        for (k, theta) in view.theta_deg.iter().enumerate() {
            let Some(theta) = theta else { continue };
            let Some(bin) = THETA_BINS_DEG
                .iter()
                .position(|(lo, hi)| *theta >= *lo && *theta < *hi)
            else {
                continue;
            };
            self.visible[bin] += 1;
            if let Some(e) = err[k] {
                self.errors[bin].push(e);
            }
        }
    }

    fn finish(mut self, views: usize) -> Candidate {
        let bin = |lo, hi, visible, errors: &mut Vec<f64>| {
            errors.sort_by(f64::total_cmp);
            Bin {
                lo_deg: lo,
                hi_deg: hi,
                visible,
                found: errors.len(),
                median_px: percentile(errors, 0.5),
                p95_px: percentile(errors, 0.95),
            }
        };
        let mut all: Vec<f64> = self.errors.iter().flatten().copied().collect();
        let visible: usize = self.visible.iter().sum();
        let bins = THETA_BINS_DEG
            .iter()
            .zip(self.visible.iter().zip(self.errors.iter_mut()))
            .map(|(&(lo, hi), (&v, e))| bin(lo, hi, v, e))
            .collect();
        Candidate {
            name: self.name,
            views_whole: self.views[0],
            views_partial: self.views[1],
            views_ambiguous: self.views[2],
            views_none: self.views[3],
            wrong: self.wrong,
            bins,
            all: bin(0.0, 60.0, visible, &mut all),
            ms_per_view: self.seconds * 1e3 / views.max(1) as f64,
        }
    }
}

/// Run the benchmark through `calib` (its sensor size).
pub fn run(calib: &Calibration, options: &Options) -> Result<Report, DetectBenchError> {
    let board = &options.board;
    let mut tallies: Vec<Tally> = options
        .candidates
        .iter()
        .map(|c| Tally::new(c.name()))
        .collect();
    let opencv_names = ["OpenCV SB", "OpenCV SB + cornerSubPix"];
    let mut cv_tallies: Vec<Tally> = if cfg!(feature = "opencv") {
        opencv_names
            .iter()
            .map(|n| Tally::new(n.to_string()))
            .collect()
    } else {
        Vec::new()
    };
    let (mut width, mut height) = (0, 0);
    for pose in &options.poses {
        let view = render_view(calib, board, pose, options.supersample)?;
        (width, height) = (view.width, view.height);
        for (c, tally) in options.candidates.iter().zip(tallies.iter_mut()) {
            let start = Instant::now();
            let result = detect::detect_with(&view.gray, view.width, view.height, board, c);
            tally.seconds += start.elapsed().as_secs_f64();
            let found = match &result {
                Ok(d) => {
                    tally.views[usize::from(d.partial)] += 1;
                    Found::of(d)
                }
                Err(DetectError::Ambiguous { .. }) => {
                    tally.views[2] += 1;
                    Vec::new()
                }
                Err(_) => {
                    tally.views[3] += 1;
                    Vec::new()
                }
            };
            tally.add(&view, board, &found);
        }
        for (subpix, tally) in cv_tallies.iter_mut().enumerate() {
            let start = Instant::now();
            let corners = opencv_corners(&view.gray, view.width, view.height, board, subpix == 1)?;
            tally.seconds += start.elapsed().as_secs_f64();
            let found: Vec<Found> = match corners {
                Some(c) => {
                    tally.views[0] += 1;
                    c.into_iter()
                        .map(|pixel| Found { index: None, pixel })
                        .collect()
                }
                None => {
                    tally.views[3] += 1;
                    Vec::new()
                }
            };
            tally.add(&view, board, &found);
        }
    }
    let views = options.poses.len();
    let candidates = tallies
        .into_iter()
        .chain(cv_tallies)
        .map(|t| t.finish(views))
        .collect();
    Ok(Report {
        width,
        height,
        board: board.to_string(),
        views,
        candidates,
        photos: photos(&options.photo_dir)?,
        photo_dir: options.photo_dir.clone(),
    })
}

/// OpenCV's sample chessboard photographs in `dir`: `(set name, files)` for the sets
/// present (`left01.jpg`…, `right01.jpg`…), files sorted.
pub fn photo_sets(dir: &Path) -> Vec<(String, Vec<PathBuf>)> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    let names: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    for set in ["left", "right"] {
        let mut files: Vec<PathBuf> = names
            .iter()
            .filter(|p| {
                p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                    n.strip_prefix(set)
                        .and_then(|r| r.strip_suffix(".jpg"))
                        .is_some_and(|num| {
                            !num.is_empty() && num.bytes().all(|b| b.is_ascii_digit())
                        })
                })
            })
            .cloned()
            .collect();
        files.sort();
        if !files.is_empty() {
            out.push((set.to_string(), files));
        }
    }
    out
}

/// A photograph as Gray8: `(pixels, width, height)`.
pub fn load_gray(path: &Path) -> Result<(Vec<u8>, usize, usize), DetectBenchError> {
    let err = |reason: String| DetectBenchError::Photo {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let img = image::load_from_memory(&bytes)
        .map_err(|e| err(e.to_string()))?
        .to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((img.into_raw(), w, h))
}

fn photos(dir: &Path) -> Result<Vec<PhotoSet>, DetectBenchError> {
    let board = Chessboard {
        cols: 9,
        rows: 6,
        square_mm: 25.0,
    };
    let mut out = Vec::new();
    for (name, files) in photo_sets(dir) {
        let mut set = PhotoSet {
            name,
            images: files.len(),
            fovea_whole: 0,
            opencv_found: None,
            mean_distance_px: None,
            max_distance_px: None,
        };
        let (mut sum, mut n, mut max) = (0.0, 0usize, 0.0f64);
        for path in &files {
            let (gray, w, h) = load_gray(path)?;
            let ours = detect::detect_chessboard(&gray, w, h, &board).ok();
            if ours.as_ref().is_some_and(|d| !d.partial) {
                set.fovea_whole += 1;
            }
            if cfg!(feature = "opencv") {
                let theirs = opencv_corners(&gray, w, h, &board, true)?;
                if theirs.is_some() {
                    *set.opencv_found.get_or_insert(0) += 1;
                } else {
                    set.opencv_found.get_or_insert(0);
                }
                if let (Some(ours), Some(theirs)) = (ours, theirs) {
                    for c in &ours.corners {
                        let d = theirs
                            .iter()
                            .map(|t| (*t - c.pixel).length())
                            .fold(f64::INFINITY, f64::min);
                        sum += d;
                        n += 1;
                        max = max.max(d);
                    }
                }
            }
        }
        if n > 0 {
            set.mean_distance_px = Some(sum / n as f64);
            set.max_distance_px = Some(max);
        }
        out.push(set);
    }
    Ok(out)
}

#[cfg(feature = "opencv")]
fn opencv_corners(
    gray: &[u8],
    width: usize,
    height: usize,
    board: &Chessboard,
    subpix: bool,
) -> Result<Option<Vec<DVec2>>, DetectBenchError> {
    super::opencv::find_chessboard(gray, width, height, (board.cols, board.rows), subpix)
        .map_err(DetectBenchError::OpenCv)
}

#[cfg(not(feature = "opencv"))]
fn opencv_corners(
    _gray: &[u8],
    _width: usize,
    _height: usize,
    _board: &Chessboard,
    _subpix: bool,
) -> Result<Option<Vec<DVec2>>, DetectBenchError> {
    Ok(None)
}
