//! Sub-pixel corner refinement by the gradient-orthogonality condition (OpenCV's
//! `cornerSubPix`): at the true corner `p`, every image gradient `g_q` in a window is
//! orthogonal to `q − p` (on a square's face the gradient is zero; on an edge through `p`
//! it is normal to the edge, and `q − p` runs along it). So `p` solves
//! `Σ w g gᵀ p = Σ w g gᵀ q`, with Gaussian weights `w` centred on `p`; iterate until `p`
//! moves by less than 0.005 px.
//!
//! The window matters on a WAF lens: near θmax the squares are compressed radially to a
//! few pixels, and a fixed window (OpenCV's usual 11×11) would reach the neighbouring
//! corners, whose edges break the condition. [`refine_labelled`] sizes each corner's window
//! from the distance to its nearest labelled neighbour.

use crate::calib::target::DetectedCorner;
use glam::{DMat2, DVec2};
use std::collections::HashMap;

/// Largest window half-size, pixels.
pub const MAX_HALF_PX: f64 = 6.0;

/// Smallest window half-size worth refining with, pixels.
pub const MIN_HALF_PX: f64 = 1.5;

/// Window half-size as a fraction of the distance to the nearest neighbouring corner.
pub const HALF_PER_NEIGHBOUR: f64 = 0.4;

/// The corner near `guess` (image frame, pixel centres at +0.5) with a window of
/// half-size `half` pixels; `None` when the window leaves the image, holds no corner, or
/// the result wanders further than `half` from the guess.
pub fn refine_corner(
    gray: &[u8],
    width: usize,
    height: usize,
    guess: DVec2,
    half: f64,
) -> Option<DVec2> {
    if gray.len() != width.checked_mul(height)? || !(guess.is_finite() && half.is_finite()) {
        return None;
    }
    let at = |x: i64, y: i64| f64::from(gray[y as usize * width + x as usize]);
    let sigma = half / 1.5;
    let mut p = guess;
    for _ in 0..30 {
        let (x0, x1) = ((p.x - half).floor() as i64, (p.x + half).ceil() as i64);
        let (y0, y1) = ((p.y - half).floor() as i64, (p.y + half).ceil() as i64);
        // Central differences need one pixel of margin.
        if x0 < 1 || y0 < 1 || x1 + 1 >= width as i64 || y1 + 1 >= height as i64 {
            return None;
        }
        let mut a = DMat2::ZERO;
        let mut b = DVec2::ZERO;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let q = DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
                let d = q - p;
                if d.x.abs() > half || d.y.abs() > half {
                    continue;
                }
                let g = DVec2::new(
                    (at(x + 1, y) - at(x - 1, y)) / 2.0,
                    (at(x, y + 1) - at(x, y - 1)) / 2.0,
                );
                let w = (-d.length_squared() / (2.0 * sigma * sigma)).exp();
                let ggt = DMat2::from_cols(g * g.x, g * g.y) * w;
                a += ggt;
                b += ggt * q;
            }
        }
        let det = a.determinant();
        let trace = a.x_axis.x + a.y_axis.y;
        // Both edge directions present: a corner, not a single edge or a flat patch.
        if det.is_nan() || det <= 1e-6 * trace * trace || trace <= 0.0 {
            return None;
        }
        let next = a.inverse() * b;
        if !next.is_finite() || (next - guess).length() > half {
            return None;
        }
        let moved = (next - p).length();
        p = next;
        if moved < 0.005 {
            return Some(p);
        }
    }
    Some(p)
}

/// Refined positions of labelled corners, in their order: each with a window of
/// [`HALF_PER_NEIGHBOUR`] × the distance to its nearest labelled grid neighbour (at most
/// [`MAX_HALF_PX`]); a corner that cannot be refined keeps its position.
pub fn refine_labelled(
    gray: &[u8],
    width: usize,
    height: usize,
    corners: &[DetectedCorner],
) -> Vec<DVec2> {
    let by_index: HashMap<(u32, u32), DVec2> = corners
        .iter()
        .map(|c| ((c.index.col, c.index.row), c.pixel))
        .collect();
    corners
        .iter()
        .map(|c| {
            let (col, row) = (c.index.col, c.index.row);
            let neighbours = [
                (col.wrapping_sub(1), row),
                (col + 1, row),
                (col, row.wrapping_sub(1)),
                (col, row + 1),
            ];
            let nearest = neighbours
                .iter()
                .filter_map(|k| by_index.get(k))
                .map(|p| (*p - c.pixel).length())
                .fold(f64::INFINITY, f64::min);
            let half = (HALF_PER_NEIGHBOUR * nearest).min(MAX_HALF_PX);
            if half.is_nan() || half < MIN_HALF_PX {
                return c.pixel;
            }
            refine_corner(gray, width, height, c.pixel, half).unwrap_or(c.pixel)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sharp X-junction at `c` (area-sampled, 8×8 per pixel).
    fn junction(w: usize, h: usize, c: DVec2) -> Vec<u8> {
        let mut img = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0.0f64;
                for j in 0..8 {
                    for i in 0..8 {
                        let px = x as f64 + (i as f64 + 0.5) / 8.0 - c.x;
                        let py = y as f64 + (j as f64 + 0.5) / 8.0 - c.y;
                        sum += if (px >= 0.0) == (py >= 0.0) {
                            220.0
                        } else {
                            30.0
                        };
                    }
                }
                img[y * w + x] = (sum / 64.0).round() as u8;
            }
        }
        img
    }

    #[test]
    fn a_junction_is_found_to_a_hundredth_of_a_pixel() {
        let truth = DVec2::new(20.37, 18.81);
        let img = junction(40, 40, truth);
        let p = refine_corner(&img, 40, 40, truth + DVec2::new(1.2, -0.9), 5.0).expect("found");
        assert!((p - truth).length() < 0.02, "{p} vs {truth}");
    }

    #[test]
    fn a_flat_patch_or_a_window_off_the_image_is_not_a_corner() {
        let flat = vec![128u8; 40 * 40];
        assert_eq!(refine_corner(&flat, 40, 40, DVec2::splat(20.0), 5.0), None);
        let img = junction(40, 40, DVec2::splat(20.0));
        assert_eq!(
            refine_corner(&img, 40, 40, DVec2::new(2.0, 20.0), 5.0),
            None
        );
        assert_eq!(refine_corner(&img, 40, 39, DVec2::splat(20.0), 5.0), None);
    }
}
