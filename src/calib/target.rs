//! Calibration targets and what a detector reports about them: the contract between target
//! detection (module `calib::detect`) and the fit (module `calib::fit`).
//!
//! A chessboard is named on the command line as `chessboard:COLSxROWS:SQUARE_MM`, where
//! COLS × ROWS counts the *inner* corners (OpenCV's `patternSize`), and the square side is
//! in millimetres. Its inner corner `(col, row)` lies at board coordinates
//! `(col · square, row · square, 0)` mm: the origin is the first inner corner, x along a
//! row, y down the columns, z into the board (a right-handed frame whose z points away
//! from a camera that sees the board's printed side).
//!
//! A detection labels every corner it reports with its board index. A partial board (some
//! corners outside the field or lost) is reported with the corners it labelled
//! unambiguously; the labelling must then be consistent with the full board (the same
//! `(col, row)` means the same physical corner in every view), or the view is not reported.

use glam::{DVec2, DVec3};
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// A planar chessboard: inner corners `cols × rows`, squares of `square_mm`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chessboard {
    /// Inner corners along a row (OpenCV's pattern width).
    pub cols: u32,
    /// Inner corners along a column (OpenCV's pattern height).
    pub rows: u32,
    /// Side of a square, millimetres.
    pub square_mm: f64,
}

/// A target specification that does not parse.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TargetError {
    /// Not of the form `chessboard:COLSxROWS:SQUARE_MM`.
    #[error(
        "target '{spec}': expected chessboard:COLSxROWS:SQUARE_MM (inner corners, e.g. \
         chessboard:9x6:25)"
    )]
    Syntax {
        /// The specification as given.
        spec: String,
    },
    /// Too few or too many inner corners.
    #[error(
        "target '{spec}': a chessboard needs at least 2×2 inner corners and at most \
         {max}×{max}, got {cols}×{rows}"
    )]
    Corners {
        /// The specification as given.
        spec: String,
        /// Inner corners along a row, as given.
        cols: u32,
        /// Inner corners along a column, as given.
        rows: u32,
        /// [`Chessboard::MAX_CORNERS_PER_SIDE`].
        max: u32,
    },
    /// The square side is not a positive finite number.
    #[error("target '{spec}': the square side must be a positive, finite number of mm")]
    Square {
        /// The specification as given.
        spec: String,
    },
}

impl Chessboard {
    /// Largest number of inner corners along one side accepted.
    pub const MAX_CORNERS_PER_SIDE: u32 = 200;

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        self.cols as usize * self.rows as usize
    }

    /// Board-frame position (mm, z = 0) of inner corner `(col, row)`.
    pub fn corner_position(&self, index: CornerIndex) -> DVec3 {
        DVec3::new(
            index.col as f64 * self.square_mm,
            index.row as f64 * self.square_mm,
            0.0,
        )
    }

    /// Every inner corner index, row by row.
    pub fn indices(&self) -> impl Iterator<Item = CornerIndex> + '_ {
        (0..self.rows).flat_map(move |row| (0..self.cols).map(move |col| CornerIndex { col, row }))
    }
}

impl FromStr for Chessboard {
    type Err = TargetError;

    fn from_str(spec: &str) -> Result<Chessboard, TargetError> {
        let syntax = || TargetError::Syntax {
            spec: spec.to_string(),
        };
        let rest = spec.strip_prefix("chessboard:").ok_or_else(syntax)?;
        let (size, square) = rest.split_once(':').ok_or_else(syntax)?;
        let (cols, rows) = size.split_once(['x', 'X', '×']).ok_or_else(syntax)?;
        let cols: u32 = cols.trim().parse().map_err(|_| syntax())?;
        let rows: u32 = rows.trim().parse().map_err(|_| syntax())?;
        let square_mm: f64 = square.trim().parse().map_err(|_| syntax())?;
        let max = Chessboard::MAX_CORNERS_PER_SIDE;
        if cols < 2 || rows < 2 || cols > max || rows > max {
            return Err(TargetError::Corners {
                spec: spec.to_string(),
                cols,
                rows,
                max,
            });
        }
        if !(square_mm.is_finite() && square_mm > 0.0) {
            return Err(TargetError::Square {
                spec: spec.to_string(),
            });
        }
        Ok(Chessboard {
            cols,
            rows,
            square_mm,
        })
    }
}

impl fmt::Display for Chessboard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "chessboard:{}x{}:{}",
            self.cols, self.rows, self.square_mm
        )
    }
}

/// Which inner corner of the board: column `0..cols`, row `0..rows`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CornerIndex {
    /// Column, along a row of the board: `0..cols`.
    pub col: u32,
    /// Row: `0..rows`.
    pub row: u32,
}

/// One labelled corner seen in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectedCorner {
    /// Which board corner it is.
    pub index: CornerIndex,
    /// Where it is seen, sub-pixel, in the crate's image frame (x right, y down, origin at
    /// the top-left pixel's corner, pixel centres at +0.5; OpenCV's corners are 0.5 less).
    pub pixel: DVec2,
}

/// What a detector found in one image.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Detection {
    /// The labelled corners, each board index at most once.
    pub corners: Vec<DetectedCorner>,
    /// True when fewer than all of the board's corners are reported.
    pub partial: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chessboard_spec_parses_and_prints_back() {
        let b: Chessboard = "chessboard:9x6:25".parse().expect("valid");
        assert_eq!((b.cols, b.rows, b.square_mm), (9, 6, 25.0));
        assert_eq!(b.to_string(), "chessboard:9x6:25");
        assert_eq!(b.corner_count(), 54);
        assert_eq!(
            b.corner_position(CornerIndex { col: 2, row: 1 }),
            DVec3::new(50.0, 25.0, 0.0)
        );
        assert_eq!(b.indices().count(), 54);
    }

    #[test]
    fn bad_chessboard_specs_say_what_is_wrong() {
        for spec in [
            "chess:9x6:25",
            "chessboard:9x6",
            "chessboard:9:25",
            "chessboard:ax6:1",
        ] {
            assert!(
                matches!(spec.parse::<Chessboard>(), Err(TargetError::Syntax { .. })),
                "{spec}"
            );
        }
        assert!(matches!(
            "chessboard:1x6:25".parse::<Chessboard>(),
            Err(TargetError::Corners { .. })
        ));
        for spec in [
            "chessboard:9x6:0",
            "chessboard:9x6:-1",
            "chessboard:9x6:NaN",
        ] {
            assert!(
                matches!(spec.parse::<Chessboard>(), Err(TargetError::Square { .. })),
                "{spec}"
            );
        }
    }
}
