//! The look-up table: every output pixel's input position, in `f64`, built once.

use super::{check_size, try_vec, RemapError};

/// For every output pixel, the input position it shows (image frame: pixel centres at
/// `+0.5`), or "outside" (stored as NaN). Built once from any output→input map.
#[derive(Debug, Clone, PartialEq)]
pub struct Lut {
    out_width: usize,
    out_height: usize,
    in_width: usize,
    in_height: usize,
    map: Vec<[f64; 2]>,
}

/// How much precision the stored coordinate formats lose against the `f64` map, pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LutPrecision {
    /// Largest coordinate error of `f32` maps (OpenCV convention), pixels.
    pub f32_max_px: f64,
    /// Fraction bits of the fixed-point format measured.
    pub frac_bits: u32,
    /// Largest coordinate error of fixed-point coordinates with `frac_bits`, pixels.
    pub fixed_max_px: f64,
    /// Root-mean-square coordinate error of the fixed-point coordinates, pixels.
    pub fixed_rms_px: f64,
}

const OUTSIDE: [f64; 2] = [f64::NAN, f64::NAN];

impl Lut {
    /// Evaluate `input_from_output(x, y)` at every output pixel centre `(i + 0.5, j + 0.5)`.
    /// `None` or a non-finite position means "outside": the kernels write the fill value.
    pub fn build(
        out_width: usize,
        out_height: usize,
        in_width: usize,
        in_height: usize,
        input_from_output: impl Fn(f64, f64) -> Option<[f64; 2]>,
    ) -> Result<Lut, RemapError> {
        check_size("output", out_width, out_height)?;
        check_size("input", in_width, in_height)?;
        let mut map = try_vec("LUT", out_width * out_height, OUTSIDE)?;
        for (j, row) in map.chunks_exact_mut(out_width).enumerate() {
            let y = j as f64 + 0.5;
            for (i, m) in row.iter_mut().enumerate() {
                if let Some(p) = input_from_output(i as f64 + 0.5, y) {
                    if p[0].is_finite() && p[1].is_finite() {
                        *m = p;
                    }
                }
            }
        }
        Ok(Lut {
            out_width,
            out_height,
            in_width,
            in_height,
            map,
        })
    }

    /// Output width, pixels.
    pub fn out_width(&self) -> usize {
        self.out_width
    }
    /// Output height, pixels.
    pub fn out_height(&self) -> usize {
        self.out_height
    }
    /// Input width the LUT was built for, pixels.
    pub fn in_width(&self) -> usize {
        self.in_width
    }
    /// Input height the LUT was built for, pixels.
    pub fn in_height(&self) -> usize {
        self.in_height
    }
    /// Output pixel count.
    pub fn len(&self) -> usize {
        self.map.len()
    }
    /// Never true (a LUT has at least one pixel); for clippy's `len` convention.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// The input position of output pixel `(i, j)`, or `None` outside (or off the table).
    pub fn get(&self, i: usize, j: usize) -> Option<[f64; 2]> {
        if i >= self.out_width {
            return None;
        }
        let p = *self.map.get(j * self.out_width + i)?;
        (!p[0].is_nan()).then_some(p)
    }

    /// Rows `first .. first + count` of the table as a table of their own (same input
    /// size): what the plan of one band of the output is built from. A point kernel's
    /// plan of the band renders exactly those rows of the whole plan's output (each
    /// output pixel depends on its own entry only). `None` if the band is empty or not
    /// inside the table.
    pub fn rows(&self, first: usize, count: usize) -> Option<Result<Lut, RemapError>> {
        let end = first.checked_add(count)?;
        if count == 0 || end > self.out_height {
            return None;
        }
        let part = self.map.get(first * self.out_width..end * self.out_width)?;
        let mut map = match super::try_with_capacity("LUT band", part.len()) {
            Ok(v) => v,
            Err(e) => return Some(Err(e)),
        };
        map.extend_from_slice(part);
        Some(Ok(Lut {
            out_width: self.out_width,
            out_height: count,
            in_width: self.in_width,
            in_height: self.in_height,
            map,
        }))
    }

    /// The positions in row-major order (NaN = outside).
    pub fn positions(&self) -> &[[f64; 2]] {
        &self.map
    }

    /// Number of output pixels that show the input.
    pub fn inside_count(&self) -> usize {
        self.map.iter().filter(|p| !p[0].is_nan()).count()
    }

    /// The local Jacobian column lengths at output pixel `(i, j)`: how many input pixels
    /// one output pixel spans along output x and along output y (central differences,
    /// one-sided at the edge of the valid region, 1 where neither neighbour is valid).
    pub fn footprint(&self, i: usize, j: usize) -> [f64; 2] {
        let Some(c) = self.get(i, j) else {
            return [1.0, 1.0];
        };
        let along = |prev: Option<[f64; 2]>, next: Option<[f64; 2]>| -> f64 {
            let d = match (prev, next) {
                (Some(p), Some(n)) => [(n[0] - p[0]) * 0.5, (n[1] - p[1]) * 0.5],
                (Some(p), None) => [c[0] - p[0], c[1] - p[1]],
                (None, Some(n)) => [n[0] - c[0], n[1] - c[1]],
                (None, None) => return 1.0,
            };
            d[0].hypot(d[1])
        };
        let left = i.checked_sub(1).and_then(|i| self.get(i, j));
        let up = j.checked_sub(1).and_then(|j| self.get(i, j));
        [
            along(left, self.get(i + 1, j)),
            along(up, self.get(i, j + 1)),
        ]
    }

    /// `f32` maps in OpenCV's convention (pixel centres at integers, `map = u − 0.5`), as
    /// `cv::remap` takes them; outside pixels map far off the image (−1000) so that
    /// `BORDER_CONSTANT` fills them.
    pub fn opencv_maps(&self) -> (Vec<f32>, Vec<f32>) {
        self.map
            .iter()
            .map(|p| {
                if p[0].is_nan() {
                    (-1000.0, -1000.0)
                } else {
                    ((p[0] - 0.5) as f32, (p[1] - 0.5) as f32)
                }
            })
            .unzip()
    }

    /// The coordinate error the stored formats add: `f32` maps and fixed-point coordinates
    /// with `frac_bits` fraction bits, against this `f64` table.
    pub fn precision(&self, frac_bits: u32) -> LutPrecision {
        let scale = f64::from(1u32 << frac_bits.min(30));
        let (mut f32_max, mut fix_max, mut fix_sq, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for p in self.map.iter().filter(|p| !p[0].is_nan()) {
            for c in [p[0] - 0.5, p[1] - 0.5] {
                f32_max = f32_max.max((f64::from(c as f32) - c).abs());
                let e = ((c * scale).round() / scale - c).abs();
                fix_max = fix_max.max(e);
                fix_sq += e * e;
                n += 1;
            }
        }
        LutPrecision {
            f32_max_px: f32_max,
            frac_bits,
            fixed_max_px: fix_max,
            fixed_rms_px: if n > 0 {
                (fix_sq / n as f64).sqrt()
            } else {
                0.0
            },
        }
    }
}
