//! Rendering through a camera, and a procedural test scene seen through any
//! [`Projector`]: a realistic input for the benchmark and the tests when no recorded frame
//! is given.
//!
//! [`render_footprints`] is the crate's one renderer: every output pixel is the mean of a
//! quantity over `k × k` stratified points of its cell (the pixel's footprint, like a
//! camera's optical low-pass), rows split over scoped threads with identical results for
//! any thread count. The procedural scene here, the simulator's scene frames
//! ([`crate::sim::Simulator`]) and its plane and polar images ([`crate::sim::render`]) all
//! go through it. [`Checkerboard`] is the crate's one checkerboard.
//!
//! The scene is a plane perpendicular to the optical axis, in normalised planar
//! coordinates `(X, Y) = tan θ (cos φ, sin φ) / tan θmax`. It mixes what stresses a remap:
//! a checkerboard (sharp edges: aliasing in the downsampled periphery), a Siemens star
//! (every spatial frequency), and multi-octave value noise (a natural-image-like
//! spectrum), each channel with its own tint. Pixels are rendered with 3 × 3 supersampling,
//! like a camera's optical low-pass, and rays outside the lens's field are black.

// Channel loops index several arrays at once (source pixels, weights, output).
#![allow(clippy::needless_range_loop)]

use super::camera::Projector;
use crate::remap::{Image, PixelKind, RemapError};

/// A checkerboard of `square`-sized squares with a corner at the origin of its plane
/// coordinates, in two grey levels: the crate's one checkerboard (the procedural scene's,
/// the simulator's targets and its flow pictures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checkerboard {
    /// Side of one square, in the plane's units.
    pub square: f64,
}

impl Checkerboard {
    /// Intensity (0–1) of the dark squares.
    pub const DARK: f64 = 0.1;
    /// Intensity (0–1) of the light squares; the square `[0, square)²` is light.
    pub const LIGHT: f64 = 0.9;

    /// Intensity at plane position `(x, y)`.
    pub fn value(&self, x: f64, y: f64) -> f64 {
        let i = (x / self.square).floor() as i64 + (y / self.square).floor() as i64;
        if i.rem_euclid(2) == 0 {
            Self::LIGHT
        } else {
            Self::DARK
        }
    }
}

/// The samples of one output pixel's footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint<const C: usize> {
    /// Sum over the samples that hit something.
    pub sum: [f64; C],
    /// How many did.
    pub hits: usize,
    /// How many samples were taken (`k²`).
    pub samples: usize,
}

/// Render an image: for every pixel `(x, y)` of `out` (row-major, `width` pixels a row,
/// `per_pixel` elements a pixel), `sample` is called at the `k × k` stratified positions
/// `(x + (i + ½)/k, y + (j + ½)/k)` (j outer, i inner) of its cell, `None` meaning "no
/// light here", and `store` turns the [`Footprint`] into the pixel's elements. Rows are
/// split over scoped threads; the result does not depend on their number.
pub fn render_footprints<T: Send, const C: usize>(
    out: &mut [T],
    width: usize,
    per_pixel: usize,
    k: usize,
    sample: &(dyn Fn(f64, f64) -> Option<[f64; C]> + Sync),
    store: &(dyn Fn(&Footprint<C>, &mut [T]) + Sync),
) {
    let row = width * per_pixel;
    if row == 0 || out.is_empty() {
        return;
    }
    let k = k.max(1);
    let rows = out.len() / row;
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, rows.max(1));
    let rows_per = rows.div_ceil(threads).max(1);
    let render_rows = |first_row: usize, chunk: &mut [T]| {
        for (r, line) in chunk.chunks_exact_mut(row).enumerate() {
            let y = (first_row + r) as f64;
            for (x, px) in line.chunks_exact_mut(per_pixel).enumerate() {
                let mut fp = Footprint {
                    sum: [0.0; C],
                    hits: 0,
                    samples: k * k,
                };
                for j in 0..k {
                    for i in 0..k {
                        let u = x as f64 + (i as f64 + 0.5) / k as f64;
                        let v = y + (j as f64 + 0.5) / k as f64;
                        if let Some(c) = sample(u, v) {
                            for (s, c) in fp.sum.iter_mut().zip(c) {
                                *s += c;
                            }
                            fp.hits += 1;
                        }
                    }
                }
                store(&fp, px);
            }
        }
    };
    if threads == 1 {
        render_rows(0, out);
        return;
    }
    std::thread::scope(|scope| {
        for (n, chunk) in out.chunks_mut(rows_per * row).enumerate() {
            let render_rows = &render_rows;
            scope.spawn(move || render_rows(n * rows_per, chunk));
        }
    });
}

fn hash(ix: i64, iy: i64, seed: u64) -> f64 {
    let mut h = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (ix, iy) = (xf as i64, yf as i64);
    let a = hash(ix, iy, seed);
    let b = hash(ix + 1, iy, seed);
    let c = hash(ix, iy + 1, seed);
    let d = hash(ix + 1, iy + 1, seed);
    (a * (1.0 - sx) + b * sx) * (1.0 - sy) + (c * (1.0 - sx) + d * sx) * sy
}

/// The scene's colour at planar position `(X, Y)`, channels in `[0, 1]`.
pub fn scene_rgb(x: f64, y: f64) -> [f64; 3] {
    let rho = x.hypot(y);
    let check = Checkerboard { square: 0.05 }.value(x, y);
    let star = 0.5 + 0.5 * (48.0 * y.atan2(x)).sin().signum();
    let mut noise = [0.0; 3];
    for (c, n) in noise.iter_mut().enumerate() {
        let (mut amp, mut freq, mut sum) = (0.5, 6.0, 0.0);
        for o in 0..6 {
            sum += amp * value_noise(x * freq, y * freq, (o * 3 + c) as u64);
            amp *= 0.55;
            freq *= 2.1;
        }
        *n = sum;
    }
    // Centre: the star; middle: checkerboard over noise; everywhere: noise.
    let star_w = (1.0 - rho / 0.25).clamp(0.0, 1.0);
    let tint = [1.0, 0.85, 0.7];
    let mut out = [0.0; 3];
    for c in 0..3 {
        let base = 0.55 * check * tint[c] + 0.45 * noise[c];
        out[c] = (star_w * star + (1.0 - star_w) * base).clamp(0.0, 1.0);
    }
    out
}

/// Half field of view the procedural scene's planar coordinates are normalised to:
/// `(X, Y) = tan θ (cos φ, sin φ) / tan 60°`.
const SCENE_THETA_MAX: f64 = 60.0;

/// Render the scene through `camera` into a `kind` image of the camera's size, 3 × 3
/// samples a pixel; rays outside the lens's field are black.
pub fn render(camera: &dyn Projector, kind: PixelKind) -> Result<Image, RemapError> {
    let (w, h) = camera.size();
    let mut img = Image::new(w, h, kind)?;
    let tan_max = SCENE_THETA_MAX.to_radians().tan();
    let sample = |u: f64, v: f64| {
        let (theta, phi) = camera.ray_at(u, v)?;
        if theta >= std::f64::consts::FRAC_PI_2 {
            return None;
        }
        let t = theta.tan() / tan_max;
        Some(scene_rgb(t * phi.cos(), t * phi.sin()))
    };
    const N: usize = 3;
    let scale = 255.0 / (N * N) as f64;
    let store = |fp: &Footprint<3>, px: &mut [u8]| {
        let acc = fp.sum;
        match kind {
            PixelKind::Gray8 => {
                let g = 0.299 * acc[0] + 0.587 * acc[1] + 0.114 * acc[2];
                px[0] = (g * scale).round().clamp(0.0, 255.0) as u8;
            }
            PixelKind::Rgb8 => {
                for k in 0..3 {
                    px[k] = (acc[k] * scale).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    };
    render_footprints(&mut img.data, w, kind.channels(), N, &sample, &store);
    Ok(img)
}
