//! The point-sampling kernels and their plans: nearest, bilinear on `f32` coordinates and
//! fixed-point bilinear.
//!
//! Every plan is built once for one input layout (size, stride, pixel kind): since the LUT
//! is fixed, the integer source offset of each output pixel, and for the fixed-point
//! kernel its fractions, are computed at build time, not per frame as `cv::remap` does
//! from its maps. Per frame a plan only checks the frame's layout, then gathers.
//!
//! Indexing into the frame goes through `slice::get`, except in the hot loop of the
//! fixed-point gather (and the area taps, in [`area`](super::area)), which reads unchecked
//! after one bounds proof per frame: the largest precomputed offset plus the widest read
//! must lie inside the frame (checked against the frame actually given, not assumed from
//! the plan); when it does not, the checked path runs. Nothing panics on any input. The
//! fixed-point kernel is compiled twice, portable and with AVX2 enabled, and picks one at
//! run time (no `target-cpu` flag needed). Everything runs on the caller's thread.
//!
//! Data flow within `remap`: [`layout`](super::layout) → this module → [`area`](super::area)
//! (whose plans use a [`FixedPlan`] as their bilinear base) → [`kernels`](super::kernels).

// Channel loops index several arrays at once (source pixels, weights, output).
#![allow(clippy::needless_range_loop)]

use super::image::{ImageMut, ImageRef, PixelKind};
use super::layout::{check_output, InputLayout};
use super::lut::Lut;
use super::{try_vec, try_with_capacity, RemapError};

/// Marks an output pixel with no (fast-path) source.
const NONE: u32 = u32::MAX;

/// Nearest-pixel plan: one source offset per output pixel.
#[derive(Debug, Clone)]
pub struct NearestPlan {
    input: InputLayout,
    out_width: usize,
    out_height: usize,
    offsets: Vec<u32>,
    fill: [u8; 3],
}

impl NearestPlan {
    /// Output size `(width, height)`.
    pub fn out_size(&self) -> (usize, usize) {
        (self.out_width, self.out_height)
    }

    /// Precompute the source offsets of `lut` for frames of layout `input`.
    pub fn new(lut: &Lut, input: InputLayout, fill: [u8; 3]) -> Result<Self, RemapError> {
        input.check()?;
        let mut offsets = try_with_capacity("nearest plan", lut.len())?;
        offsets.extend(lut.positions().iter().map(|p| {
            if p[0].is_nan() {
                return NONE;
            }
            input
                .offset(p[0].floor() as i64, p[1].floor() as i64)
                .map_or(NONE, |o| o as u32)
        }));
        Ok(NearestPlan {
            input,
            out_width: lut.out_width(),
            out_height: lut.out_height(),
            offsets,
            fill,
        })
    }

    /// Bytes of the plan one frame reads.
    pub fn frame_bytes(&self) -> usize {
        std::mem::size_of_val(self.offsets.as_slice())
    }

    /// One word of every cache line of the plan (see [`FixedPlan::touch`]).
    pub fn touch(&self) -> u32 {
        touch_words(&self.offsets)
    }

    /// Remap one frame into `dst`.
    pub fn run(&self, src: &ImageRef<'_>, dst: &mut ImageMut<'_>) -> Result<(), RemapError> {
        self.input.matches("input frame", src)?;
        check_output(dst, self.out_width, self.out_height, self.input.kind)?;
        let s = src.data();
        match self.input.kind {
            PixelKind::Gray8 => {
                let fill = self.fill[0];
                for (d, &o) in dst.data().iter_mut().zip(&self.offsets) {
                    *d = s.get(o as usize).copied().unwrap_or(fill);
                }
            }
            PixelKind::Rgb8 => {
                for (d, &o) in dst.data().chunks_exact_mut(3).zip(&self.offsets) {
                    let o = o as usize;
                    match s.get(o..o + 3) {
                        Some(p) => d.copy_from_slice(p),
                        None => d.copy_from_slice(&self.fill),
                    }
                }
            }
        }
        Ok(())
    }
}

/// Bilinear plan on `f32` coordinates (OpenCV convention), weights computed per frame:
/// the accuracy baseline the fixed-point kernel is held to.
#[derive(Debug, Clone)]
pub struct BilinearF32Plan {
    input: InputLayout,
    out_width: usize,
    out_height: usize,
    map: Vec<[f32; 2]>,
    fill: [u8; 3],
}

impl BilinearF32Plan {
    /// Output size `(width, height)`.
    pub fn out_size(&self) -> (usize, usize) {
        (self.out_width, self.out_height)
    }

    /// Convert `lut` to `f32` maps for frames of layout `input`.
    pub fn new(lut: &Lut, input: InputLayout, fill: [u8; 3]) -> Result<Self, RemapError> {
        input.check()?;
        let mut map = try_with_capacity("f32 map", lut.len())?;
        map.extend(lut.positions().iter().map(|p| {
            // Far-off positions (beyond any image) are outside: keeps the integer
            // arithmetic of the kernel in range.
            if p[0].is_nan() || !(p[0].abs() < 1e7 && p[1].abs() < 1e7) {
                [f32::NAN; 2]
            } else {
                [(p[0] - 0.5) as f32, (p[1] - 0.5) as f32]
            }
        }));
        Ok(BilinearF32Plan {
            input,
            out_width: lut.out_width(),
            out_height: lut.out_height(),
            map,
            fill,
        })
    }

    /// Bytes of the plan one frame reads.
    pub fn frame_bytes(&self) -> usize {
        std::mem::size_of_val(self.map.as_slice())
    }

    /// One word of every cache line of the plan (see [`FixedPlan::touch`]).
    pub fn touch(&self) -> u32 {
        self.map
            .iter()
            .step_by(8)
            .fold(0u32, |acc, m| acc.wrapping_add(m[0].to_bits()))
    }

    /// Remap one frame into `dst`.
    pub fn run(&self, src: &ImageRef<'_>, dst: &mut ImageMut<'_>) -> Result<(), RemapError> {
        self.input.matches("input frame", src)?;
        check_output(dst, self.out_width, self.out_height, self.input.kind)?;
        let ch = self.input.kind.channels();
        let s = src.data();
        let (w, h) = (self.input.width as i64, self.input.height as i64);
        let stride = self.input.stride;
        for (d, m) in dst.data().chunks_exact_mut(ch).zip(&self.map) {
            if m[0].is_nan() {
                d.copy_from_slice(&self.fill[..ch]);
                continue;
            }
            let (xf, yf) = (m[0].floor(), m[1].floor());
            let (fx, fy) = (m[0] - xf, m[1] - yf);
            let (x0, y0) = (xf as i64, yf as i64);
            let wts = [
                (1.0 - fx) * (1.0 - fy),
                fx * (1.0 - fy),
                (1.0 - fx) * fy,
                fx * fy,
            ];
            if x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h {
                let o = y0 as usize * stride + x0 as usize * ch;
                let (Some(a), Some(b)) =
                    (s.get(o..o + 2 * ch), s.get(o + stride..o + stride + 2 * ch))
                else {
                    d.copy_from_slice(&self.fill[..ch]);
                    continue;
                };
                for c in 0..ch {
                    let v = f32::from(a[c]) * wts[0]
                        + f32::from(a[c + ch]) * wts[1]
                        + f32::from(b[c]) * wts[2]
                        + f32::from(b[c + ch]) * wts[3];
                    d[c] = (v + 0.5) as u8;
                }
            } else {
                let corners = [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)];
                for c in 0..ch {
                    let mut v = 0.0f32;
                    for (k, &(x, y)) in corners.iter().enumerate() {
                        let p = self
                            .input
                            .offset(x, y)
                            .and_then(|o| s.get(o + c).copied())
                            .unwrap_or(self.fill[c]);
                        v += f32::from(p) * wts[k];
                    }
                    d[c] = (v + 0.5) as u8;
                }
            }
        }
        Ok(())
    }
}

/// An output pixel whose 2×2 neighbourhood leaves the input: sampled with the fill value
/// standing in for the missing neighbours.
#[derive(Debug, Clone, Copy)]
struct EdgeTap {
    dst: u32,
    x0: i32,
    y0: i32,
    fx: u16,
    fy: u16,
}

/// Bilinear plan on fixed-point coordinates: per output pixel the top-left source offset
/// and `frac_bits`-bit fractions, precomputed from the `f64` LUT (one rounding, no `f32`
/// step). Per frame: four loads, two horizontal lerps and a vertical one in `i32`, one
/// rounding shift.
#[derive(Debug, Clone)]
pub struct FixedPlan {
    input: InputLayout,
    out_width: usize,
    out_height: usize,
    frac_bits: u32,
    /// Byte offset of each output pixel's top-left source pixel (`NONE`: fill or edge).
    offs: Vec<u32>,
    /// Its fractions, `fx | fy << 16` (separate from the offsets so that the arithmetic
    /// pass reads them contiguously and vectorises).
    fxy: Vec<u32>,
    /// Runs `(start, len)` of output pixels without a fast-path source: written with the
    /// fill value after the main pass (their offsets point at pixel 0 so that the main
    /// pass has no branch), then edge pixels are patched.
    fill_runs: Vec<(u32, u32)>,
    /// Largest offset in `offs`.
    max_off: usize,
    /// The order the gather walks the output in: empty for row-major (`offs`, `fxy` in
    /// output order); else runs `(first output pixel, length ≤ BLOCK)` of one output row,
    /// in the order they are gathered, with `offs` and `fxy` stored in that order (see
    /// [`Walk`]).
    segments: Vec<(u32, u32)>,
    walk: Walk,
    edges: Vec<EdgeTap>,
    fill: [u8; 3],
}

impl FixedPlan {
    /// Output size `(width, height)`.
    pub fn out_size(&self) -> (usize, usize) {
        (self.out_width, self.out_height)
    }

    /// Quantise `lut` to `frac_bits` (1..=10) fraction bits for frames of layout `input`;
    /// the walk over the output is the one a cache model finds cheapest for this gather.
    pub fn new(
        lut: &Lut,
        input: InputLayout,
        frac_bits: u32,
        fill: [u8; 3],
    ) -> Result<Self, RemapError> {
        Self::build(lut, input, frac_bits, fill, None)
    }

    /// As [`FixedPlan::new`] with the walk given (to measure one against another; the
    /// output is the same bit for bit whatever the walk).
    pub fn with_walk(
        lut: &Lut,
        input: InputLayout,
        frac_bits: u32,
        fill: [u8; 3],
        walk: Walk,
    ) -> Result<Self, RemapError> {
        Self::build(lut, input, frac_bits, fill, Some(walk))
    }

    fn build(
        lut: &Lut,
        input: InputLayout,
        frac_bits: u32,
        fill: [u8; 3],
        walk: Option<Walk>,
    ) -> Result<Self, RemapError> {
        input.check()?;
        if !(1..=10).contains(&frac_bits) {
            return Err(RemapError::InvalidParameter {
                param: "frac_bits",
                value: f64::from(frac_bits),
                constraint: "fixed-point fractions must have 1..=10 bits",
            });
        }
        let scale = f64::from(1u32 << frac_bits);
        let mask = (1i64 << frac_bits) - 1;
        let mut offs = try_vec("fixed-point plan", lut.len(), NONE)?;
        let mut fxy = try_vec("fixed-point plan", lut.len(), 0u32)?;
        let mut edges = Vec::new();
        let (w, h) = (input.width as i64, input.height as i64);
        for (i, ((off, f), p)) in offs
            .iter_mut()
            .zip(fxy.iter_mut())
            .zip(lut.positions())
            .enumerate()
        {
            if p[0].is_nan() {
                continue;
            }
            // Round once to the fixed-point grid; the integer part follows from the rounded
            // value, so a fraction never reaches 1.
            let qx = ((p[0] - 0.5) * scale).round();
            let qy = ((p[1] - 0.5) * scale).round();
            if !(qx.abs() < 1e15 && qy.abs() < 1e15) {
                continue;
            }
            let (qx, qy) = (qx as i64, qy as i64);
            let (x0, y0) = (qx >> frac_bits, qy >> frac_bits);
            let (fx, fy) = ((qx & mask) as u16, (qy & mask) as u16);
            if x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h {
                if let Some(o) = input.offset(x0, y0) {
                    *off = o as u32;
                    *f = u32::from(fx) | u32::from(fy) << 16;
                }
            } else if x0 >= -1 && y0 >= -1 && x0 < w && y0 < h {
                edges.push(EdgeTap {
                    dst: i as u32,
                    x0: x0 as i32,
                    y0: y0 as i32,
                    fx,
                    fy,
                });
            }
        }
        let mut fill_runs: Vec<(u32, u32)> = Vec::new();
        for (i, o) in offs.iter_mut().enumerate() {
            if *o == NONE {
                *o = 0;
                match fill_runs.last_mut() {
                    Some((start, len)) if (*start + *len) as usize == i => *len += 1,
                    _ => fill_runs.push((i as u32, 1)),
                }
            }
        }
        let max_off = offs.iter().copied().max().unwrap_or(0) as usize;
        let (out_width, out_height) = (lut.out_width(), lut.out_height());
        let walk = walk.unwrap_or_else(|| Walk::choose(&offs, input, out_width, out_height));
        let segments = walk.segments(out_width, out_height);
        if !segments.is_empty() {
            offs = permuted(&offs, &segments)?;
            fxy = permuted(&fxy, &segments)?;
        }
        Ok(FixedPlan {
            input,
            out_width,
            out_height,
            frac_bits,
            offs,
            fxy,
            fill_runs,
            max_off,
            segments,
            walk,
            edges,
            fill,
        })
    }

    /// The order the gather walks the output in.
    pub fn walk(&self) -> Walk {
        self.walk
    }

    /// Fraction bits.
    pub fn frac_bits(&self) -> u32 {
        self.frac_bits
    }

    /// Remap one frame into `dst`.
    pub fn run(&self, src: &ImageRef<'_>, dst: &mut ImageMut<'_>) -> Result<(), RemapError> {
        self.input.matches("input frame", src)?;
        check_output(dst, self.out_width, self.out_height, self.input.kind)?;
        let d = dst.data();
        match self.input.kind {
            PixelKind::Gray8 => self.run_gray(src.data(), d),
            PixelKind::Rgb8 => self.run_rgb(src.data(), d),
        }
        let ch = self.input.kind.channels();
        for &(start, len) in &self.fill_runs {
            let (a, b) = (start as usize * ch, (start + len) as usize * ch);
            if let Some(run) = d.get_mut(a..b) {
                for px in run.chunks_exact_mut(ch) {
                    px.copy_from_slice(&self.fill[..ch]);
                }
            }
        }
        self.run_edges(src.data(), d);
        Ok(())
    }

    #[inline(always)]
    fn lerp2(&self, p00: i32, p01: i32, p10: i32, p11: i32, fx: i32, fy: i32) -> u8 {
        let b = self.frac_bits;
        let top = (p00 << b) + (p01 - p00) * fx;
        let bot = (p10 << b) + (p11 - p10) * fx;
        let v = (top << b) + (bot - top) * fy;
        ((v + (1 << (2 * b - 1))) >> (2 * b)) as u8
    }

    /// Whether every gather of the plan, including the 8-byte over-reads of the fast
    /// paths, stays inside `s`.
    fn fast_ok(&self, s: &[u8]) -> bool {
        self.max_off + self.input.stride + 8 <= s.len()
    }

    fn run_gray(&self, s: &[u8], d: &mut [u8]) {
        let (stride, bits) = (self.input.stride, self.frac_bits);
        if self.fast_ok(s) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above), and every read of
                // the fast gather is in bounds (fast_ok).
                unsafe { gray_fast_avx2(s, stride, self.blocks(), d, bits) };
                return;
            }
            // SAFETY: every read of the fast gather is in bounds (fast_ok).
            unsafe { gray_fast(s, stride, self.blocks(), d, bits) };
            return;
        }
        let fill4 = u32::from_le_bytes([self.fill[0]; 4]);
        gray_blocks(
            |o| match (s.get(o..o + 2), s.get(o + stride..o + stride + 2)) {
                (Some(a), Some(b)) => u32::from_le_bytes([a[0], a[1], b[0], b[1]]),
                _ => fill4,
            },
            self.blocks(),
            d,
            bits,
        );
    }

    fn run_rgb(&self, s: &[u8], d: &mut [u8]) {
        let (stride, bits) = (self.input.stride, self.frac_bits);
        if self.fast_ok(s) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: as in run_gray.
                unsafe { rgb_shuffle_avx2(s, stride, self.blocks(), d, bits) };
                return;
            }
            // SAFETY: as in run_gray.
            unsafe { rgb_fast(s, stride, self.blocks(), d, bits) };
            return;
        }
        let fill4 = self.fill.map(|f| u32::from_le_bytes([f; 4]));
        rgb_blocks(
            |o| match (s.get(o..o + 6), s.get(o + stride..o + stride + 6)) {
                (Some(a), Some(b)) => {
                    [0, 1, 2].map(|c| u32::from_le_bytes([a[c], a[c + 3], b[c], b[c + 3]]))
                }
                _ => fill4,
            },
            self.blocks(),
            d,
            bits,
        );
    }

    /// Bytes of the plan every frame reads (offsets, fractions, walk segments; the fill
    /// runs and edge taps).
    pub fn frame_bytes(&self) -> usize {
        std::mem::size_of_val(self.offs.as_slice())
            + std::mem::size_of_val(self.fxy.as_slice())
            + std::mem::size_of_val(self.segments.as_slice())
            + std::mem::size_of_val(self.fill_runs.as_slice())
            + std::mem::size_of_val(self.edges.as_slice())
    }

    /// Read one word of every cache line of what [`run`](Self::run) reads from the plan
    /// (see [`Remapper::touch`](super::Remapper::touch)); returns a value that depends on
    /// every read, so that the reads are not optimised away.
    pub fn touch(&self) -> u32 {
        let mut acc = touch_words(&self.offs).wrapping_add(touch_words(&self.fxy));
        for r in self.segments.iter().chain(&self.fill_runs).step_by(8) {
            acc = acc.wrapping_add(r.0);
        }
        for e in self.edges.iter().step_by(4) {
            acc = acc.wrapping_add(e.dst);
        }
        acc
    }

    /// The gather's blocks, in walk order.
    fn blocks(&self) -> Blocks<'_> {
        Blocks {
            offs: &self.offs,
            fxy: &self.fxy,
            segments: &self.segments,
        }
    }

    fn run_edges(&self, s: &[u8], d: &mut [u8]) {
        let ch = self.input.kind.channels();
        for e in &self.edges {
            let Some(out) = d.get_mut(e.dst as usize * ch..(e.dst as usize + 1) * ch) else {
                continue;
            };
            let (x0, y0) = (i64::from(e.x0), i64::from(e.y0));
            for (c, o) in out.iter_mut().enumerate() {
                let px = |x: i64, y: i64| -> i32 {
                    i32::from(
                        self.input
                            .offset(x, y)
                            .and_then(|off| s.get(off + c).copied())
                            .unwrap_or(self.fill[c]),
                    )
                };
                *o = self.lerp2(
                    px(x0, y0),
                    px(x0 + 1, y0),
                    px(x0, y0 + 1),
                    px(x0 + 1, y0 + 1),
                    i32::from(e.fx),
                    i32::from(e.fy),
                );
            }
        }
    }
}

/// Output pixels per block of the two-pass fixed-point kernels: small enough that the
/// gathered neighbourhoods stay in L1, large enough to amortise the loop.
const BLOCK: usize = 64;

/// The order a [`FixedPlan`]'s gather walks its output in.
///
/// Row by row is right for views whose rows run along the input's rows (whole, fovea,
/// para-fovea): consecutive output pixels read neighbouring input bytes. A view whose rows
/// cross the input's rows reads a different input line (and, in Rgb8, often a different
/// 4 KiB page) for every output pixel: the polar view's rows are rings, so one output row
/// touches every input row the ring crosses, twice, and the next ring, which reads mostly
/// the same lines, comes a whole ring later, after about a thousand other lines. In
/// tiles, a ring's lines are read again within [`Walk::Tiles::height`] arcs of
/// [`Walk::Tiles::width`] pixels, while they are still in L1. The output is the same
/// bit for bit in either order: each pixel's arithmetic does not depend on the order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Walk {
    /// Output rows in order.
    Rows,
    /// Output tiles in row-major order of tiles, each tile row by row.
    Tiles {
        /// Tile width, pixels (≤ 64).
        width: usize,
        /// Tile height, pixels.
        height: usize,
    },
}

/// Plans smaller than this many output pixels are walked row by row (their input
/// footprint fits the caches in any order).
const TILE_MIN_PIXELS: usize = 16 * 1024;

/// A 32 KiB, 8-way set-associative LRU cache of 64-byte lines (a typical L1 data cache):
/// the measure by which a plan picks its walk.
struct CacheModel {
    sets: Vec<[u64; 8]>,
    misses: usize,
}

impl CacheModel {
    fn new() -> CacheModel {
        CacheModel {
            sets: vec![[u64::MAX; 8]; 64],
            misses: 0,
        }
    }

    fn touch(&mut self, addr: usize) {
        let line = (addr >> 6) as u64;
        let Some(ways) = self.sets.get_mut((line & 63) as usize) else {
            return;
        };
        match ways.iter().position(|&t| t == line) {
            Some(k) => ways[..=k].rotate_right(1),
            None => {
                self.misses += 1;
                ways.rotate_right(1);
                ways[0] = line;
            }
        }
    }
}

impl Walk {
    /// The candidates tried, row-major first.
    pub const CANDIDATES: [Walk; 4] = [
        Walk::Rows,
        Walk::Tiles {
            width: 64,
            height: 8,
        },
        Walk::Tiles {
            width: 32,
            height: 16,
        },
        Walk::Tiles {
            width: 64,
            height: 32,
        },
    ];

    /// The walk with the fewest modelled L1 misses for a plan's gather (`offs` in output
    /// order: two input lines per pixel, its row and the next); row by row unless a tiling
    /// saves at least a quarter of the misses.
    fn choose(offs: &[u32], input: InputLayout, width: usize, height: usize) -> Walk {
        if offs.len() < TILE_MIN_PIXELS || offs.len() != width * height {
            return Walk::Rows;
        }
        let stride = input.stride;
        let misses = |walk: Walk| {
            let mut cache = CacheModel::new();
            walk.for_each(width, height, |start, len| {
                for &o in offs.get(start..start + len).unwrap_or(&[]) {
                    cache.touch(o as usize);
                    cache.touch(o as usize + stride);
                }
            });
            cache.misses
        };
        let rows = misses(Walk::Rows);
        Walk::CANDIDATES
            .into_iter()
            .skip(1)
            .map(|w| (misses(w), w))
            .min_by_key(|m| m.0)
            .filter(|&(m, _)| 4 * m <= 3 * rows)
            .map_or(Walk::Rows, |(_, w)| w)
    }

    /// Call `f(first pixel, length)` for each run of one output row, in walk order.
    fn for_each(self, width: usize, height: usize, mut f: impl FnMut(usize, usize)) {
        match self {
            Walk::Rows => f(0, width * height),
            Walk::Tiles {
                width: tw,
                height: th,
            } => {
                let (tw, th) = (tw.clamp(1, BLOCK), th.max(1));
                for ty in (0..height).step_by(th) {
                    for tx in (0..width).step_by(tw) {
                        for y in ty..(ty + th).min(height) {
                            f(y * width + tx, tw.min(width - tx));
                        }
                    }
                }
            }
        }
    }

    /// The segments of this walk (empty for [`Walk::Rows`]).
    fn segments(self, width: usize, height: usize) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        if self != Walk::Rows {
            self.for_each(width, height, |start, len| {
                out.push((start as u32, len as u32))
            });
        }
        out
    }
}

/// `v` reordered along `segments` (which cover every index once).
fn permuted(v: &[u32], segments: &[(u32, u32)]) -> Result<Vec<u32>, RemapError> {
    let mut out = try_with_capacity("fixed-point plan", v.len())?;
    for &(start, len) in segments {
        let (a, b) = (start as usize, (start + len) as usize);
        out.extend_from_slice(v.get(a..b).unwrap_or(&[]));
    }
    Ok(out)
}

/// One word of every cache line of `v`, summed.
pub(crate) fn touch_words<T: Copy + Into<u32>>(v: &[T]) -> u32 {
    let step = (64 / std::mem::size_of::<T>().max(1)).max(1);
    v.iter()
        .step_by(step)
        .fold(0u32, |acc, &x| acc.wrapping_add(x.into()))
}

/// A plan's gather arrays and its walk.
#[derive(Clone, Copy)]
struct Blocks<'a> {
    offs: &'a [u32],
    fxy: &'a [u32],
    segments: &'a [(u32, u32)],
}

impl Blocks<'_> {
    /// Call `f(output pixel, offsets, fractions)` for every block of at most [`BLOCK`]
    /// output pixels that are consecutive in the output, in walk order.
    #[inline(always)]
    fn for_each(self, mut f: impl FnMut(usize, &[u32], &[u32])) {
        if self.segments.is_empty() {
            for (k, (o, x)) in self
                .offs
                .chunks(BLOCK)
                .zip(self.fxy.chunks(BLOCK))
                .enumerate()
            {
                f(k * BLOCK, o, x);
            }
            return;
        }
        let mut at = 0usize;
        for &(start, len) in self.segments {
            let len = len as usize;
            if let (Some(o), Some(x)) = (self.offs.get(at..at + len), self.fxy.get(at..at + len)) {
                f(start as usize, o, x);
            }
            at += len;
        }
    }
}

/// The two-pass fixed-point bilinear kernel for Gray8. Pass 1 gathers each output pixel's
/// 2 × 2 neighbourhood into one `u32` (`gather(offset)`: bytes p00 p01 p10 p11); pass 2 is
/// pure arithmetic over contiguous arrays, which the compiler vectorises.
#[inline(always)]
fn gray_blocks(gather: impl Fn(usize) -> u32, blocks: Blocks<'_>, d: &mut [u8], bits: u32) {
    let round = 1i32 << (2 * bits - 1);
    let mut px = [0u32; BLOCK];
    blocks.for_each(|start, oc, fc| {
        let Some(dc) = d.get_mut(start..start + oc.len()) else {
            return;
        };
        for (p, &o) in px.iter_mut().zip(oc) {
            *p = gather(o as usize);
        }
        for ((d, &p), &f) in dc.iter_mut().zip(&px).zip(fc) {
            *d = lerp_packed(p, f, bits, round);
        }
    });
}

/// Bilinear interpolation of the packed neighbourhood `p` with packed fractions `f`.
#[inline(always)]
fn lerp_packed(p: u32, f: u32, bits: u32, round: i32) -> u8 {
    let (p00, p01) = ((p & 255) as i32, ((p >> 8) & 255) as i32);
    let (p10, p11) = (((p >> 16) & 255) as i32, (p >> 24) as i32);
    let (fx, fy) = ((f & 0xffff) as i32, (f >> 16) as i32);
    let top = (p00 << bits) + (p01 - p00) * fx;
    let bot = (p10 << bits) + (p11 - p10) * fx;
    (((top << bits) + (bot - top) * fy + round) >> (2 * bits)) as u8
}

/// The Rgb8 counterpart of [`gray_blocks`]: one packed neighbourhood per channel.
#[inline(always)]
fn rgb_blocks(gather: impl Fn(usize) -> [u32; 3], blocks: Blocks<'_>, d: &mut [u8], bits: u32) {
    let round = 1i32 << (2 * bits - 1);
    // Interleaved like the output (R G B R G B …), with each pixel's fractions repeated
    // per channel, so that pass 2 is one contiguous loop writing the output directly.
    let mut px = [0u32; 3 * BLOCK];
    let mut f3 = [0u32; 3 * BLOCK];
    blocks.for_each(|start, oc, fc| {
        let Some(dc) = d.get_mut(3 * start..3 * (start + oc.len())) else {
            return;
        };
        for (((p, f), &o), &fv) in px
            .chunks_exact_mut(3)
            .zip(f3.chunks_exact_mut(3))
            .zip(oc)
            .zip(fc)
        {
            p.copy_from_slice(&gather(o as usize));
            f.copy_from_slice(&[fv; 3]);
        }
        for ((o, &p), &f) in dc.iter_mut().zip(&px).zip(&f3) {
            *o = lerp_packed(p, f, bits, round);
        }
    });
}

/// Gray8 with unchecked gathers.
///
/// # Safety
/// `o + stride + 8 <= s.len()` for every offset `o` of `blocks`.
#[inline(always)]
unsafe fn gray_fast(s: &[u8], stride: usize, blocks: Blocks<'_>, d: &mut [u8], bits: u32) {
    let base = s.as_ptr();
    gray_blocks(
        // SAFETY: the caller guarantees both 2-byte reads are in bounds.
        |o| unsafe {
            let a = base.add(o).cast::<u16>().read_unaligned();
            let b = base.add(o + stride).cast::<u16>().read_unaligned();
            u32::from(u16::from_le(a)) | u32::from(u16::from_le(b)) << 16
        },
        blocks,
        d,
        bits,
    )
}

/// Rgb8 with unchecked 8-byte gathers (two pixels of a row and two bytes beyond): the
/// portable path (CPUs without AVX2 run it; [`rgb_shuffle_avx2`] does the same with one
/// byte shuffle per pixel).
///
/// # Safety
/// `o + stride + 8 <= s.len()` for every offset `o` of `blocks`.
#[inline(always)]
unsafe fn rgb_fast(s: &[u8], stride: usize, blocks: Blocks<'_>, d: &mut [u8], bits: u32) {
    let base = s.as_ptr();
    rgb_blocks(
        // SAFETY: the caller guarantees both 8-byte reads are in bounds.
        |o| unsafe {
            let a = u64::from_le(base.add(o).cast::<u64>().read_unaligned());
            let b = u64::from_le(base.add(o + stride).cast::<u64>().read_unaligned());
            [0u32, 8, 16].map(|sh| {
                let lo = ((a >> sh) & 0xff) | ((a >> (sh + 16)) & 0xff00);
                let hi = ((b >> sh) & 0xff) | ((b >> (sh + 16)) & 0xff00);
                (lo | hi << 16) as u32
            })
        },
        blocks,
        d,
        bits,
    )
}

/// [`gray_fast`] compiled for AVX2.
///
/// # Safety
/// As [`gray_fast`], and the CPU supports AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gray_fast_avx2(s: &[u8], stride: usize, blocks: Blocks<'_>, d: &mut [u8], bits: u32) {
    // SAFETY: forwarded from the caller.
    unsafe { gray_fast(s, stride, blocks, d, bits) }
}

/// Rgb8 with AVX2 (and the SSSE3 byte shuffle it implies): the gather pass builds each
/// pixel's three packed neighbourhoods with one shuffle of its two 8-byte row reads,
/// instead of the twelve shifts and masks per channel of [`rgb_fast`]; the arithmetic
/// pass is [`rgb_blocks`]'s, so the output is the same bit for bit.
///
/// # Safety
/// As [`rgb_fast`], and the CPU supports AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rgb_shuffle_avx2(s: &[u8], stride: usize, blocks: Blocks<'_>, d: &mut [u8], bits: u32) {
    use std::arch::x86_64::{
        __m128i, _mm_loadl_epi64, _mm_set1_epi32, _mm_setr_epi8, _mm_shuffle_epi8,
        _mm_storeu_si128, _mm_unpacklo_epi64,
    };
    let base = s.as_ptr();
    let round = 1i32 << (2 * bits - 1);
    // Row bytes a0..a7 | b0..b7 → per channel c: a[c], a[c+3], b[c], b[c+3].
    let order = _mm_setr_epi8(0, 3, 8, 11, 1, 4, 9, 12, 2, 5, 10, 13, -1, -1, -1, -1);
    // Four slack entries: each pixel stores 16 bytes at its 12.
    let mut px = [0u32; 3 * BLOCK + 4];
    let mut f3 = [0u32; 3 * BLOCK + 4];
    blocks.for_each(|start, oc, fc| {
        let n = oc.len().min(fc.len()).min(BLOCK);
        let Some(dc) = d.get_mut(3 * start..3 * (start + n)) else {
            return;
        };
        for (k, (&o, &f)) in oc.iter().zip(fc).take(n).enumerate() {
            // SAFETY: o + stride + 8 <= s.len() (the caller's guarantee); k < BLOCK, so
            // both 16-byte stores end at 3k + 4 <= 3 BLOCK + 1 entries.
            unsafe {
                let a = _mm_loadl_epi64(base.add(o as usize).cast::<__m128i>());
                let b = _mm_loadl_epi64(base.add(o as usize + stride).cast::<__m128i>());
                let p = _mm_shuffle_epi8(_mm_unpacklo_epi64(a, b), order);
                _mm_storeu_si128(px.as_mut_ptr().add(3 * k).cast::<__m128i>(), p);
                _mm_storeu_si128(
                    f3.as_mut_ptr().add(3 * k).cast::<__m128i>(),
                    _mm_set1_epi32(f as i32),
                );
            }
        }
        for ((o, &p), &f) in dc.iter_mut().zip(&px).zip(&f3) {
            *o = lerp_packed(p, f, bits, round);
        }
    });
}
