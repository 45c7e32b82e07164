//! The slow `f64` reference the kernels are measured against, and the error metrics.
//!
//! The reference is what an ideal remap of the bilinearly interpolated input gives: along
//! each output axis where the view downsamples (one output pixel spans more than one input
//! pixel) the mean of the input over the output pixel's footprint, supersampled densely
//! ([`REFERENCE_DENSITY`] samples per input pixel, at least 4); along an axis where it
//! does not, the interpolated value itself. Evaluated and averaged in `f64`, rounded once. It is used only to
//! measure error: the benchmark and the tests.

use super::area::samples_per_axis;
use super::image::{Image, ImageRef, PixelKind};
use super::lut::Lut;
use super::{try_vec, RemapError};

/// Reference samples per input pixel along each footprint axis.
pub const REFERENCE_DENSITY: f64 = 3.0;

/// The bilinear value of `src` at input position `(u, v)` (image frame), in `f64`, with
/// `fill` standing in for neighbours off the image; writes one value per channel.
pub fn bilinear_f64(src: &ImageRef<'_>, u: f64, v: f64, fill: [u8; 3], out: &mut [f64]) {
    let ch = src.kind().channels();
    let (x, y) = (u - 0.5, v - 0.5);
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (w, h) = (src.width() as f64, src.height() as f64);
    let data = src.data();
    let px = |xi: f64, yi: f64, c: usize| -> f64 {
        if xi >= 0.0 && yi >= 0.0 && xi < w && yi < h {
            let o = yi as usize * src.stride() + xi as usize * ch + c;
            f64::from(data.get(o).copied().unwrap_or(fill[c]))
        } else {
            f64::from(fill[c])
        }
    };
    for (c, o) in out.iter_mut().enumerate().take(ch) {
        let top = px(xf, yf, c) * (1.0 - fx) + px(xf + 1.0, yf, c) * fx;
        let bot = px(xf, yf + 1.0, c) * (1.0 - fx) + px(xf + 1.0, yf + 1.0, c) * fx;
        *o = top * (1.0 - fy) + bot * fy;
    }
}

/// Accumulates weighted `f64` samples per output pixel; the reference of any footprint
/// shape (LUT views, receptive fields).
#[derive(Debug, Clone)]
pub struct Accumulator {
    width: usize,
    height: usize,
    kind: PixelKind,
    sums: Vec<f64>,
    weights: Vec<f64>,
}

impl Accumulator {
    /// An empty accumulator for a `width × height` output of `kind`.
    pub fn new(width: usize, height: usize, kind: PixelKind) -> Result<Self, RemapError> {
        super::check_size("reference", width, height)?;
        let n = width * height;
        Ok(Accumulator {
            width,
            height,
            kind,
            sums: try_vec("reference", n * kind.channels(), 0.0)?,
            weights: try_vec("reference", n, 0.0)?,
        })
    }

    /// Add `weight × value` (one value per channel) to output pixel `index`.
    pub fn add(&mut self, index: usize, value: &[f64], weight: f64) {
        let ch = self.kind.channels();
        if let (Some(s), Some(w)) = (
            self.sums.get_mut(index * ch..(index + 1) * ch),
            self.weights.get_mut(index),
        ) {
            for (s, v) in s.iter_mut().zip(value) {
                *s += v * weight;
            }
            *w += weight;
        }
    }

    /// The rounded image; pixels that received no weight are `fill`. Also returns which
    /// pixels received weight.
    pub fn finish(&self, fill: [u8; 3]) -> (Image, Vec<bool>) {
        let ch = self.kind.channels();
        let mut data = Vec::with_capacity(self.sums.len());
        let mut valid = Vec::with_capacity(self.weights.len());
        for (s, &w) in self.sums.chunks_exact(ch).zip(&self.weights) {
            valid.push(w > 0.0);
            for (c, &v) in s.iter().enumerate() {
                data.push(if w > 0.0 {
                    (v / w).round().clamp(0.0, 255.0) as u8
                } else {
                    fill[c]
                });
            }
        }
        (
            Image {
                data: data.into(),
                width: self.width,
                height: self.height,
                kind: self.kind,
            },
            valid,
        )
    }
}

/// Render the reference of a LUT view: every output pixel with a valid LUT entry is the
/// mean of the `f64` bilinear input over its footprint (sub-samples outside the map count
/// as `fill`, as in the area kernel). Returns the image and the valid-pixel mask.
pub fn render(
    src: &ImageRef<'_>,
    lut: &Lut,
    input_from_output: &dyn Fn(f64, f64) -> Option<[f64; 2]>,
    fill: [u8; 3],
) -> Result<(Image, Vec<bool>), RemapError> {
    let (w, h) = (lut.out_width(), lut.out_height());
    let mut acc = Accumulator::new(w, h, src.kind())?;
    let fill_v = fill.map(f64::from);
    let mut v = [0.0f64; 3];
    for j in 0..h {
        for i in 0..w {
            if lut.get(i, j).is_none() {
                continue;
            }
            let [sx, sy] = reference_samples(lut.footprint(i, j));
            let idx = j * w + i;
            for a in 0..sy {
                let y = j as f64 + (a as f64 + 0.5) / sy as f64;
                for c in 0..sx {
                    let x = i as f64 + (c as f64 + 0.5) / sx as f64;
                    match input_from_output(x, y) {
                        Some([u, vv]) if u.is_finite() && vv.is_finite() => {
                            bilinear_f64(src, u, vv, fill, &mut v);
                            acc.add(idx, &v, 1.0);
                        }
                        _ => acc.add(idx, &fill_v, 1.0),
                    }
                }
            }
        }
    }
    Ok(acc.finish(fill))
}

/// Reference samples per axis: a point sample along an axis where the output does not
/// downsample (the ideal there is the interpolated input itself), otherwise a dense box
/// over the output pixel (the ideal anti-aliased value).
fn reference_samples(extent: [f64; 2]) -> [usize; 2] {
    let dense = samples_per_axis(extent, REFERENCE_DENSITY);
    [0, 1].map(|k| if extent[k] <= 1.0 { 1 } else { dense[k].max(4) })
}

/// How far one image is from another.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ErrorStats {
    /// Peak signal-to-noise ratio, dB (`None` when the images are identical).
    pub psnr_db: Option<f64>,
    /// Largest absolute difference of any channel, grey levels.
    pub max_abs: u8,
    /// Mean absolute difference, grey levels.
    pub mean_abs: f64,
    /// Pixels compared.
    pub pixels: usize,
}

/// Compare `a` against `b` (same size and kind) over the pixels where `mask` is true (all
/// pixels without a mask). `None` if the images do not match in size.
pub fn compare(a: &Image, b: &Image, mask: Option<&[bool]>) -> Option<ErrorStats> {
    if a.width != b.width || a.height != b.height || a.kind != b.kind {
        return None;
    }
    let ch = a.kind.channels();
    let (mut sq, mut abs, mut max, mut n) = (0.0f64, 0.0f64, 0u8, 0usize);
    for (k, (pa, pb)) in a
        .data
        .chunks_exact(ch)
        .zip(b.data.chunks_exact(ch))
        .enumerate()
    {
        if mask.is_some_and(|m| !m.get(k).copied().unwrap_or(false)) {
            continue;
        }
        n += 1;
        for (&x, &y) in pa.iter().zip(pb) {
            let d = x.abs_diff(y);
            max = max.max(d);
            abs += f64::from(d);
            sq += f64::from(d) * f64::from(d);
        }
    }
    let samples = (n * ch).max(1) as f64;
    let mse = sq / samples;
    Some(ErrorStats {
        psnr_db: (mse > 0.0).then(|| 10.0 * (255.0 * 255.0 / mse).log10()),
        max_abs: max,
        mean_abs: abs / samples,
        pixels: n,
    })
}

/// Pixels of `lut` whose footprint spans at least `min_extent` input pixels along some
/// axis: the downsampled part of a view, where point sampling aliases.
pub fn downsampled_mask(lut: &Lut, min_extent: f64) -> Vec<bool> {
    let (w, h) = (lut.out_width(), lut.out_height());
    let mut m = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let f = lut.footprint(i, j);
            m.push(lut.get(i, j).is_some() && f[0].max(f[1]) >= min_extent);
        }
    }
    m
}
