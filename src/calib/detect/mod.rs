//! Chessboard detection: the labelled inner corners of a [`Chessboard`] in a grey image.
//!
//! What it is for: the first half of calibration (`fovea calibrate`). [`detect_chessboard`]
//! takes a Gray8 frame and the board's size and returns a [`Detection`]: every corner it
//! can label, with its board index and its sub-pixel position in the crate's image frame
//! (pixel centres at +0.5). It touches no file, device or thread and never panics on any
//! input: a frame with no board, a board it cannot label, or a buffer that does not match
//! its size is a [`DetectError`].
//!
//! # How
//!
//! 1. **Corners and grid**: the ChESS X-junction detector (crate `chess-corners`) and the
//!    invariant-first grid labeller of `calib-targets-chessboard`, which emits a locally
//!    labelled `(u, v)` grid and drops any corner it cannot prove sits on the grid. They
//!    were chosen over the other front-ends by `fovea bench detect` (README, "Calibration
//!    target detection"); [`Method`] names the candidates the benchmark compares.
//! 2. **Sub-pixel positions**: `chess-corners`' quadratic saddle-point fit. fovea's own
//!    `cornerSubPix`-style refinement ([`refine`], a window sized from the distance to the
//!    corner's grid neighbours) is a benchmarked option, not the default: on the
//!    simulated views it was less accurate than the saddle fit (README).
//! 3. **Labels against the whole board** ([`label`]): the local grid is mapped onto the
//!    board's `(col, row)` indices by one of its four in-plane rotations and an offset.
//!    The rotation is fixed by the squares' colours: by convention the square diagonally
//!    outside inner corner `(0, 0)` (towards −col, −row) is **light**, as in the
//!    simulator's boards; a board with `cols + rows` odd (OpenCV's 9×6 samples) has one
//!    such corner, so its labels never flip by 180°. An offset along an axis the view does
//!    not span completely is fixed by the board's **visible extent**: the pattern seen to
//!    end (a strip of the board's outer squares, then a uniform lit margin) on one side,
//!    and not on the other. A partial board is reported (with [`Detection::partial`])
//!    only when exactly one labelling fits; otherwise the view is [`DetectError::Ambiguous`]
//!    and should be dropped. A complete board whose colours cannot fix its rotation
//!    (`cols + rows` even) is labelled by a fixed rule, which is one of the board's own
//!    symmetries: every labelling is then the same rigid board, but the same index need
//!    not be the same printed corner across views — use a board with one odd and one even
//!    side.
//!
//! What it may not touch: it knows nothing of lenses, calibration files or the fit
//! (module `calib::fit` consumes its [`Detection`]); it reads the pixels it is given and
//! nothing else.

pub mod label;
pub mod refine;

use super::target::{Chessboard, Detection};
use calib_targets_chessboard::{
    default_chess_config, ChessboardDetector, ChessboardParams, DetectorConfig, GrayImageView,
};
use glam::DVec2;
use thiserror::Error;

/// Largest image side accepted, pixels (a larger "frame" is a wrong size, and the corner
/// detector's buffers grow with it).
pub const MAX_SIDE: usize = 16384;

/// Smallest image side accepted, pixels: a 2×2-corner board needs at least 3 squares of a
/// few pixels each.
pub const MIN_SIDE: usize = 16;

/// Why no board could be reported.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DetectError {
    /// The buffer does not match its size, or the size is out of range.
    #[error(
        "image of {width}×{height} pixels in a buffer of {len} bytes: {problem} (pass one \
         8-bit grey plane of width × height bytes, each side {MIN_SIDE}..={MAX_SIDE})"
    )]
    ImageSize {
        /// Width, as given.
        width: usize,
        /// Height, as given.
        height: usize,
        /// Buffer length, bytes.
        len: usize,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// No board: too few corners on a grid.
    #[error(
        "no {board} found ({found} corners on a grid, at least 4 needed): show the board \
         flat, well lit and in focus"
    )]
    NoBoard {
        /// The board looked for.
        board: Chessboard,
        /// Corners the labeller put on a grid.
        found: usize,
    },
    /// A grid larger than the board was found: the target is not the one named.
    #[error(
        "a grid of {seen_cols}×{seen_rows} inner corners was found, larger than {board}: \
         check the --target (inner corners, not squares)"
    )]
    WrongBoard {
        /// The board looked for.
        board: Chessboard,
        /// Corners along the grid's first axis.
        seen_cols: u32,
        /// Corners along its second axis.
        seen_rows: u32,
    },
    /// Part of the board was found but its corners cannot be labelled unambiguously.
    #[error(
        "{found} corners of {board} were found but cannot be labelled unambiguously: \
         {reason} (the view is dropped; show more of the board, or its edge)"
    )]
    Ambiguous {
        /// The board looked for.
        board: Chessboard,
        /// Corners on the grid.
        found: usize,
        /// Why no single labelling fits.
        reason: String,
    },
}

/// A candidate corner front-end, all labelled by `calib-targets-chessboard` and then by
/// [`label`]; `fovea bench detect` compares them, [`Method::default`] is the one chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// ChESS corners with their own centre-of-mass positions.
    Chess,
    /// ChESS corners refined by `chess-corners`' quadratic saddle-point fit.
    ChessSaddle,
    /// [`Method::ChessSaddle`] on the image upscaled 2× (bilinear) first, for squares
    /// compressed to a few pixels.
    ChessSaddleX2,
    /// The Radon-transform corner detector of Duda and Frese (`chess-corners`), its own
    /// peak-fit positions.
    Radon,
}

impl Method {
    /// Every candidate, in the benchmark's order.
    pub const ALL: [Method; 4] = [
        Method::Chess,
        Method::ChessSaddle,
        Method::ChessSaddleX2,
        Method::Radon,
    ];

    /// Short name, as printed by the benchmark.
    pub fn name(self) -> &'static str {
        match self {
            Method::Chess => "ChESS",
            Method::ChessSaddle => "ChESS+saddle",
            Method::ChessSaddleX2 => "ChESS+saddle x2",
            Method::Radon => "Radon",
        }
    }

    fn config(self) -> DetectorConfig {
        match self {
            Method::Chess => default_chess_config(),
            Method::ChessSaddle => {
                default_chess_config().with_refiner(chess_corners_refiner_saddle())
            }
            Method::ChessSaddleX2 => default_chess_config()
                .with_refiner(chess_corners_refiner_saddle())
                .with_upscale(chess_corners::UpscaleConfig::fixed(2)),
            Method::Radon => DetectorConfig::radon(),
        }
    }
}

fn chess_corners_refiner_saddle() -> chess_corners::ImageRefiner {
    chess_corners::ImageRefiner::saddle_point()
}

/// How [`Detector`] runs: which front-end, and whether fovea's own sub-pixel refinement
/// follows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Options {
    /// The corner front-end.
    pub method: Method,
    /// Refine every labelled corner with [`refine::refine_corner`].
    pub refine: bool,
}

impl Default for Options {
    /// The configuration `fovea bench detect` chose (README, "Calibration target
    /// detection").
    fn default() -> Self {
        Options {
            method: Method::ChessSaddle,
            refine: false,
        }
    }
}

impl Options {
    /// Name for reports, e.g. `ChESS + subpix`.
    pub fn name(&self) -> String {
        if self.refine {
            format!("{} + subpix", self.method.name())
        } else {
            self.method.name().to_string()
        }
    }
}

/// Find and label `board` in a Gray8 image of `width × height` (row-major, no padding),
/// with the default [`Options`].
///
/// ```
/// use fovea::calib::detect::{detect_chessboard, DetectError};
/// let board = "chessboard:9x6:25".parse().unwrap();
/// let blank = vec![128u8; 64 * 48];
/// assert!(matches!(
///     detect_chessboard(&blank, 64, 48, &board),
///     Err(DetectError::NoBoard { .. })
/// ));
/// ```
pub fn detect_chessboard(
    gray: &[u8],
    width: usize,
    height: usize,
    board: &Chessboard,
) -> Result<Detection, DetectError> {
    detect_with(gray, width, height, board, &Options::default())
}

/// [`detect_chessboard`] with the given [`Options`] (the benchmark's candidates).
pub fn detect_with(
    gray: &[u8],
    width: usize,
    height: usize,
    board: &Chessboard,
    options: &Options,
) -> Result<Detection, DetectError> {
    check_size(gray, width, height)?;
    let grid = grid_corners(gray, width, height, options.method);
    let found = grid.len();
    let mut corners = label::label_grid(&grid, gray, width, height, board)?;
    if options.refine {
        let positions = refine::refine_labelled(gray, width, height, &corners);
        for (c, p) in corners.iter_mut().zip(positions) {
            c.pixel = p;
        }
    }
    let partial = corners.len() < board.corner_count();
    debug_assert!(found >= corners.len());
    Ok(Detection { corners, partial })
}

fn check_size(gray: &[u8], width: usize, height: usize) -> Result<(), DetectError> {
    let err = |problem| DetectError::ImageSize {
        width,
        height,
        len: gray.len(),
        problem,
    };
    if width < MIN_SIDE || height < MIN_SIDE {
        return Err(err("too small to hold a board"));
    }
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(err("larger than any camera frame"));
    }
    match width.checked_mul(height) {
        Some(n) if n == gray.len() => Ok(()),
        _ => Err(err("the buffer is not width × height bytes")),
    }
}

/// One corner of the labeller's local grid: `(u, v)` (u along the grid's first axis,
/// v along its second), and its position in the crate's image frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCorner {
    /// First grid index (rebased to start at 0).
    pub u: i32,
    /// Second grid index.
    pub v: i32,
    /// Sub-pixel position, image frame (pixel centres at +0.5).
    pub pixel: DVec2,
}

/// The largest labelled grid the front-end and `calib-targets-chessboard` find; empty
/// when none. Positions are moved to the crate's frame: `chess-corners` puts pixel
/// centres at integer coordinates, as OpenCV does.
pub fn grid_corners(gray: &[u8], width: usize, height: usize, method: Method) -> Vec<GridCorner> {
    let image = GrayImageView {
        width,
        height,
        data: gray,
    };
    let cloud = calib_targets_chessboard::detect_corners(&image, &method.config());
    let Ok(detector) = ChessboardDetector::new(ChessboardParams::default()) else {
        return Vec::new();
    };
    let Some(found) = detector.detect(&cloud) else {
        return Vec::new();
    };
    found
        .corners
        .iter()
        .filter(|c| c.position.x.is_finite() && c.position.y.is_finite())
        .map(|c| GridCorner {
            u: c.grid.u,
            v: c.grid.v,
            pixel: DVec2::new(f64::from(c.position.x) + 0.5, f64::from(c.position.y) + 0.5),
        })
        .collect()
}
