//! From a detector's local `(u, v)` grid to the board's `(col, row)` indices.
//!
//! A grid of `nu × nv` corners is the board seen through one of the four in-plane
//! rotations of the board's index frame, shifted by an offset; a reflection is impossible
//! (a board seen from its printed side is never mirrored), so a grid whose axes are
//! left-handed in the image is first transposed. Of the labellings that fit inside the
//! board, only those survive that agree with
//!
//! - the **colours** of the squares: by the crate's convention the square diagonally
//!   outside inner corner `(0, 0)` is light, so the square between corners `(c, r)` and
//!   `(c + 1, r + 1)` is light exactly when `c + r` is even;
//! - the board's **visible extent** along an axis the grid does not span fully: beyond the
//!   grid's last line of corners on one side, either the strip of the board's outer squares
//!   is followed by a uniform lit margin (the board ends there: [`Extent::Edge`]), or by
//!   another strip of alternating squares (it goes on: [`Extent::Continues`]), or neither
//!   can be seen (outside the image, in the dark outside the image circle, or squares too
//!   compressed to resolve: [`Extent::Unknown`]).
//!
//! Exactly one survivor is a labelling; several are reported as ambiguous unless the grid
//! spans the whole board, where they are symmetries of the board (then the first rotation
//! of identity, 90°, 180°, 270° wins, so columns run along the labeller's `u`).

use super::{DetectError, GridCorner};
use crate::calib::target::{Chessboard, CornerIndex, DetectedCorner};
use glam::DVec2;
use std::collections::HashMap;

/// Whether the board is seen to end beyond one side of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Extent {
    /// The outer squares, then a uniform lit margin: the grid's last line is the board's.
    Edge,
    /// More squares: the board has corners beyond the grid.
    Continues,
    /// Cannot be seen.
    Unknown,
}

/// Bilinear grey level at `p` (image frame, pixel centres at +0.5); `None` outside.
pub fn bilinear(gray: &[u8], width: usize, height: usize, p: DVec2) -> Option<f64> {
    let (x, y) = (p.x - 0.5, p.y - 0.5);
    if !(x.is_finite() && y.is_finite()) || x < 0.0 || y < 0.0 {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    if x0 + 1 >= width || y0 + 1 >= height {
        return None;
    }
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize| gray.get(yy * width + xx).map(|&v| f64::from(v));
    let (a, b) = (at(x0, y0)?, at(x0 + 1, y0)?);
    let (c, d) = (at(x0, y0 + 1)?, at(x0 + 1, y0 + 1)?);
    Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
}

/// Mean grey level inside the quadrilateral `q` (its centre and four points 35 % of the
/// way to its corners, so that blur at the square's edges does not reach the samples).
pub fn cell_level(gray: &[u8], width: usize, height: usize, q: [DVec2; 4]) -> Option<f64> {
    let centre = (q[0] + q[1] + q[2] + q[3]) / 4.0;
    let mut sum = bilinear(gray, width, height, centre)?;
    for c in q {
        sum += bilinear(gray, width, height, centre + 0.35 * (c - centre))?;
    }
    Some(sum / 5.0)
}

/// Smallest side of a cell for its colour to be read, pixels.
const MIN_CELL_PX: f64 = 3.0;

struct Grid {
    at: HashMap<(i32, i32), DVec2>,
    nu: i32,
    nv: i32,
}

impl Grid {
    fn get(&self, u: i32, v: i32) -> Option<DVec2> {
        self.at.get(&(u, v)).copied()
    }

    fn cell(&self, u: i32, v: i32) -> Option<[DVec2; 4]> {
        Some([
            self.get(u, v)?,
            self.get(u + 1, v)?,
            self.get(u + 1, v + 1)?,
            self.get(u, v + 1)?,
        ])
    }
}

/// The board's squares as the image shows them: which parity of `u + v` (of a cell's
/// first corner) is light, and the grey levels of dark and light.
#[derive(Debug, Clone, Copy)]
struct Colours {
    light_parity: i32,
    dark: f64,
    contrast: f64,
}

/// A side of the grid: along `u` or `v`, at its low or high end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    ULow,
    UHigh,
    VLow,
    VHigh,
}

/// Label the grid against `board`.
pub fn label_grid(
    grid: &[GridCorner],
    gray: &[u8],
    width: usize,
    height: usize,
    board: &Chessboard,
) -> Result<Vec<DetectedCorner>, DetectError> {
    let found = grid.len();
    let no_board = || DetectError::NoBoard {
        board: *board,
        found,
    };
    if found < 4 {
        return Err(no_board());
    }
    let g = rebased(grid, false);
    let g = match handedness(&g) {
        None => return Err(no_board()),
        Some(h) if h < 0.0 => rebased(grid, true),
        Some(_) => g,
    };
    let (cols, rows) = (board.cols as i32, board.rows as i32);
    let fits = |ea: i32, eb: i32| ea <= cols && eb <= rows;
    if !fits(g.nu, g.nv) && !fits(g.nv, g.nu) {
        return Err(DetectError::WrongBoard {
            board: *board,
            seen_cols: g.nu as u32,
            seen_rows: g.nv as u32,
        });
    }
    let ambiguous = |reason: String| DetectError::Ambiguous {
        board: *board,
        found,
        reason,
    };
    let colours = colours(&g, gray, width, height).ok_or_else(|| {
        ambiguous("the squares' colours cannot be told apart (too few whole squares seen)".into())
    })?;
    let extent = |side| side_extent(&g, side, &colours, gray, width, height);
    let ext = [
        extent(Side::ULow),
        extent(Side::UHigh),
        extent(Side::VLow),
        extent(Side::VHigh),
    ];
    let [ul, uh, vl, vh] = ext;
    let mut survivors = Vec::new();
    for k in 0..4 {
        let (ea, eb) = if k % 2 == 0 {
            (g.nu, g.nv)
        } else {
            (g.nv, g.nu)
        };
        if !fits(ea, eb) {
            continue;
        }
        // The sides of the rotated grid: (a low, a high, b low, b high).
        let (al, ah, bl, bh) = match k {
            0 => (ul, uh, vl, vh),
            1 => (vh, vl, ul, uh),
            2 => (uh, ul, vh, vl),
            _ => (vl, vh, uh, ul),
        };
        for c0 in offsets(cols, ea, al, ah) {
            for r0 in offsets(rows, eb, bl, bh) {
                // Cell (0, 0) of the grid: its board corner of least (col, row).
                let cell: Vec<(i32, i32)> = [(0, 0), (1, 0), (0, 1), (1, 1)]
                    .iter()
                    .map(|&(u, v)| rotate(k, u, v, g.nu, g.nv))
                    .collect();
                let cmin = cell.iter().map(|p| p.0).min().unwrap_or(0) + c0;
                let rmin = cell.iter().map(|p| p.1).min().unwrap_or(0) + r0;
                let predicted_light = (cmin + rmin).rem_euclid(2) == 0;
                let observed_light = colours.light_parity == 0;
                if predicted_light == observed_light {
                    survivors.push((k, c0, r0, ea, eb));
                }
            }
        }
    }
    let whole = survivors
        .iter()
        .all(|&(_, _, _, ea, eb)| ea == cols && eb == rows);
    let chosen = match survivors.as_slice() {
        [] => {
            return Err(ambiguous(
                "no placement on the board fits the squares' colours and the visible edges".into(),
            ))
        }
        [one] => *one,
        [first, ..] if whole => *first,
        many => {
            let spans: Vec<String> = many
                .iter()
                .map(|&(_, c0, r0, ea, eb)| {
                    format!("cols {}–{} rows {}–{}", c0, c0 + ea - 1, r0, r0 + eb - 1)
                })
                .collect();
            return Err(ambiguous(format!(
                "a {}×{} part of the board could be {} (no edge of the board is seen to fix it)",
                g.nu,
                g.nv,
                spans.join(", or ")
            )));
        }
    };
    let (k, c0, r0, _, _) = chosen;
    let mut out: Vec<DetectedCorner> =
        g.at.iter()
            .map(|(&(u, v), &pixel)| {
                let (a, b) = rotate(k, u, v, g.nu, g.nv);
                DetectedCorner {
                    index: CornerIndex {
                        col: (a + c0) as u32,
                        row: (b + r0) as u32,
                    },
                    pixel,
                }
            })
            .collect();
    out.sort_by_key(|c| (c.index.row, c.index.col));
    Ok(out)
}

/// The grid rebased to start at `(0, 0)`, optionally transposed.
fn rebased(grid: &[GridCorner], transpose: bool) -> Grid {
    let pick = |c: &GridCorner| if transpose { (c.v, c.u) } else { (c.u, c.v) };
    let umin = grid.iter().map(|c| pick(c).0).min().unwrap_or(0);
    let vmin = grid.iter().map(|c| pick(c).1).min().unwrap_or(0);
    let mut at = HashMap::new();
    for c in grid {
        let (u, v) = pick(c);
        at.insert((u - umin, v - vmin), c.pixel);
    }
    let nu = at.keys().map(|k| k.0).max().unwrap_or(-1) + 1;
    let nv = at.keys().map(|k| k.1).max().unwrap_or(-1) + 1;
    Grid { at, nu, nv }
}

/// Sum of `du × dv` over the grid's L-shaped triples: positive when `u` then `v` turn as
/// the image's x then y (a board seen unmirrored with u along its columns' index);
/// `None` without a triple.
fn handedness(g: &Grid) -> Option<f64> {
    let mut sum = 0.0;
    let mut any = false;
    for (&(u, v), &p) in &g.at {
        if let (Some(pu), Some(pv)) = (g.get(u + 1, v), g.get(u, v + 1)) {
            let (du, dv) = (pu - p, pv - p);
            sum += du.x * dv.y - du.y * dv.x;
            any = true;
        }
    }
    any.then_some(sum)
}

/// The rotation `k` (quarter turns) of grid index `(u, v)` in an `nu × nv` grid, rebased
/// to start at 0; every one is a proper rotation (determinant +1).
fn rotate(k: i32, u: i32, v: i32, nu: i32, nv: i32) -> (i32, i32) {
    match k {
        0 => (u, v),
        1 => (nv - 1 - v, u),
        2 => (nu - 1 - u, nv - 1 - v),
        _ => (v, nu - 1 - u),
    }
}

/// Offsets of an extent `e` within `n` board corners that agree with what is seen beyond
/// its low and high ends.
fn offsets(n: i32, e: i32, low: Extent, high: Extent) -> Vec<i32> {
    if e >= n {
        return vec![0];
    }
    (0..=n - e)
        .filter(|&o| match low {
            Extent::Edge => o == 0,
            Extent::Continues => o > 0,
            Extent::Unknown => true,
        })
        .filter(|&o| match high {
            Extent::Edge => o + e == n,
            Extent::Continues => o + e < n,
            Extent::Unknown => true,
        })
        .collect()
}

fn colours(g: &Grid, gray: &[u8], width: usize, height: usize) -> Option<Colours> {
    let (mut sum, mut count) = ([0.0f64; 2], [0usize; 2]);
    for &(u, v) in g.at.keys() {
        if let Some(q) = g.cell(u, v) {
            if let Some(level) = cell_level(gray, width, height, q) {
                let parity = (u + v).rem_euclid(2) as usize;
                sum[parity] += level;
                count[parity] += 1;
            }
        }
    }
    if count[0] == 0 || count[1] == 0 {
        return None;
    }
    let (m0, m1) = (sum[0] / count[0] as f64, sum[1] / count[1] as f64);
    let contrast = (m0 - m1).abs();
    // Ten grey levels: a board any camera shows is far above, and noise stays below.
    if contrast < 10.0 {
        return None;
    }
    Some(Colours {
        light_parity: if m0 > m1 { 0 } else { 1 },
        dark: m0.min(m1),
        contrast,
    })
}

/// What is seen beyond `side` of the grid (module docs).
fn side_extent(
    g: &Grid,
    side: Side,
    colours: &Colours,
    gray: &[u8],
    width: usize,
    height: usize,
) -> Extent {
    // Corner at depth d (0 = the side's own line, inwards) and position s along the side.
    let at = |d: i32, s: i32| match side {
        Side::ULow => g.get(d, s),
        Side::UHigh => g.get(g.nu - 1 - d, s),
        Side::VLow => g.get(s, d),
        Side::VHigh => g.get(s, g.nv - 1 - d),
    };
    let len = match side {
        Side::ULow | Side::UHigh => g.nv,
        Side::VLow | Side::VHigh => g.nu,
    };
    // Extrapolated lines beyond the side: q1 (the board's next line, if any) and q2.
    let beyond = |s: i32| -> Option<(DVec2, DVec2, DVec2)> {
        let (p0, p1) = (at(0, s)?, at(1, s)?);
        let q1 = match at(2, s) {
            Some(p2) => 3.0 * p0 - 3.0 * p1 + p2,
            None => 2.0 * p0 - p1,
        };
        Some((p0, q1, 2.0 * q1 - p0))
    };
    let mut strip_a = Vec::new();
    let mut strip_b = Vec::new();
    for s in 0..len - 1 {
        let (Some((p0, q1, q2)), Some((p0n, q1n, q2n))) = (beyond(s), beyond(s + 1)) else {
            continue;
        };
        let small = [q1 - q2, q1n - q2n, q1n - q1, q2n - q2]
            .iter()
            .any(|d| d.length() < MIN_CELL_PX);
        if small {
            continue;
        }
        let a = cell_level(gray, width, height, [p0, p0n, q1n, q1]);
        let b = cell_level(gray, width, height, [q1, q1n, q2n, q2]);
        if let (Some(a), Some(b)) = (a, b) {
            strip_a.push((s, a));
            strip_b.push((s, b));
        }
    }
    let alternation = |strip: &[(i32, f64)]| -> Option<f64> {
        let diffs: Vec<f64> = strip
            .windows(2)
            .filter(|w| w[1].0 == w[0].0 + 1)
            .map(|w| (w[1].1 - w[0].1).abs())
            .collect();
        (!diffs.is_empty()).then(|| diffs.iter().sum::<f64>() / diffs.len() as f64)
    };
    let (Some(alt_a), Some(alt_b)) = (alternation(&strip_a), alternation(&strip_b)) else {
        return Extent::Unknown;
    };
    let c = colours.contrast;
    if alt_a < 0.5 * c {
        return Extent::Unknown;
    }
    if alt_b >= 0.5 * c {
        return Extent::Continues;
    }
    let levels: Vec<f64> = strip_b.iter().map(|b| b.1).collect();
    let mean_b = levels.iter().sum::<f64>() / levels.len() as f64;
    let spread = levels.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - levels.iter().copied().fold(f64::INFINITY, f64::min);
    if alt_b < 0.2 * c && spread < 0.3 * c && mean_b >= colours.dark + 0.25 * c {
        Extent::Edge
    } else {
        Extent::Unknown
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_rotation_is_proper_and_stays_in_the_grid() {
        let (nu, nv) = (4, 3);
        for k in 0..4 {
            let o = rotate(k, 0, 0, nu, nv);
            let a = rotate(k, 1, 0, nu, nv);
            let b = rotate(k, 0, 1, nu, nv);
            let (du, dv) = ((a.0 - o.0, a.1 - o.1), (b.0 - o.0, b.1 - o.1));
            assert_eq!(du.0 * dv.1 - du.1 * dv.0, 1, "rotation {k}");
            let (ea, eb) = if k % 2 == 0 { (nu, nv) } else { (nv, nu) };
            for u in 0..nu {
                for v in 0..nv {
                    let (x, y) = rotate(k, u, v, nu, nv);
                    assert!((0..ea).contains(&x) && (0..eb).contains(&y));
                }
            }
        }
    }

    #[test]
    fn offsets_follow_the_visible_ends() {
        use Extent::*;
        assert_eq!(offsets(6, 6, Unknown, Unknown), vec![0]);
        assert_eq!(offsets(6, 4, Unknown, Unknown), vec![0, 1, 2]);
        assert_eq!(offsets(6, 4, Edge, Unknown), vec![0]);
        assert_eq!(offsets(6, 4, Unknown, Edge), vec![2]);
        assert_eq!(offsets(6, 4, Continues, Unknown), vec![1, 2]);
        assert_eq!(offsets(6, 4, Edge, Edge), Vec::<i32>::new());
    }

    #[test]
    fn bilinear_reads_pixel_centres_at_half() {
        let img = [0u8, 100, 200, 50];
        assert_eq!(bilinear(&img, 2, 2, DVec2::new(0.5, 0.5)), Some(0.0));
        assert_eq!(bilinear(&img, 2, 2, DVec2::new(1.0, 0.5)), Some(50.0));
        assert_eq!(bilinear(&img, 2, 2, DVec2::new(1.6, 0.5)), None);
        assert_eq!(bilinear(&img, 2, 2, DVec2::new(f64::NAN, 0.5)), None);
    }
}
