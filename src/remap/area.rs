//! Area / receptive-field averaging: per output pixel a sparse list of source pixels with
//! precomputed weights.
//!
//! Where the output is a downsampled view of the input (the AdWAF periphery) a point
//! sample aliases: one output pixel stands for many input pixels but reads four. Here
//! each output pixel averages its whole footprint. For a LUT view the footprint is
//! supersampled: `sx × sy` bilinear samples spread over the output pixel, with `sx`, `sy`
//! the number of input pixels the output pixel spans along each output axis (the
//! Jacobian of the map, from the LUT), so the sample spacing is at most one input pixel;
//! where the output is not downsampled this is plain bilinear. The samples' bilinear
//! weights are merged per source pixel and quantised to 15 bits with an exact sum, so a
//! constant input stays constant. For a receptive-field grid the caller lists each RF's
//! pixels directly through [`AreaBuilder`].

// Channel loops index several arrays at once (source pixels, weights, output).
#![allow(clippy::needless_range_loop)]

use super::image::{ImageMut, ImageRef, PixelKind};
use super::layout::{check_output, InputLayout};
use super::lut::Lut;
use super::point::{touch_words, FixedPlan};
use super::{try_vec, try_with_capacity, RemapError};

/// Most samples per axis for one output pixel.
pub const MAX_SUPERSAMPLE: usize = 16;
/// Weights of one output pixel sum to `1 << WEIGHT_BITS`.
pub const WEIGHT_BITS: u32 = 15;
const FILL_TAP: u32 = u32::MAX;

/// An area-averaging plan: optionally a fixed-point bilinear base for the pixels that do
/// not downsample (where the supersampled footprint is a single bilinear sample), then
/// compressed sparse rows of taps for the others. A plan in which every pixel the map
/// shows is a sparse row (every LUT view of a frame large enough that the whole view
/// downsamples, and every RF grid) has no base: it writes the fill value into the pixels
/// no row covers and leaves the rest to the rows.
#[derive(Debug, Clone)]
pub struct AreaPlan {
    input: InputLayout,
    out_width: usize,
    out_height: usize,
    base: Option<FixedPlan>,
    /// Without a base: runs `(start, len)` of output pixels no row writes, the fill value.
    fill_runs: Vec<(u32, u32)>,
    /// Output pixel of each sparse row.
    targets: Vec<u32>,
    /// Weight of the fill value in each row (0 almost everywhere).
    fill_weights: Vec<u16>,
    starts: Vec<u32>,
    offsets: Vec<u32>,
    weights: Vec<u16>,
    max_off: usize,
    fill: [u8; 3],
    /// The rows regrouped by tap count (padded to the bucket's `k` with zero-weight taps
    /// at offset 0), so that each group runs a loop of a compile-time length; rows longer
    /// than the largest bucket stay in the sparse rows above.
    buckets: Vec<Bucket>,
    /// One past the last byte any bucket pair (or quad) reads.
    max_pair_end: usize,
    /// Gray8 buckets hold quads (see [`quads`]) rather than pairs.
    quads: bool,
}

/// Rows with (at most) `k` tap *pairs* each, stored row after row. A pair is two
/// horizontally adjacent source pixels read with one load: `offsets[i]` is the left
/// pixel, `weights[i] = w_left | w_right << 16` (a lone tap has a zero partner), so the
/// footprint's rows of taps cost about half as many loads.
/// Gray8 plans store *quads* instead (see [`quads`]): four adjacent pixels per load,
/// their weights in `weights` and `weights_hi`.
#[derive(Debug, Clone, Default)]
struct Bucket {
    k: usize,
    targets: Vec<u32>,
    fill_weights: Vec<u16>,
    offsets: Vec<u32>,
    weights: Vec<u32>,
    /// Gray8 quads only: the weights of a quad's third and fourth pixel (see [`quads`]).
    weights_hi: Vec<u32>,
}

/// Rows per lane group: the arithmetic runs across the rows of a group, 8 × `u32` (one
/// AVX2 register).
const LANES: usize = 8;

impl Bucket {
    /// Regroup row-major rows into groups of [`LANES`] rows stored pair-major
    /// (`index = (group · k + pair) · LANES + lane`), padding the last group with rows
    /// whose target is `u32::MAX` (never written).
    fn regroup_in_lanes(&mut self) {
        let (k, n) = (self.k, self.targets.len());
        let groups = n.div_ceil(LANES);
        let mut offsets = vec![0u32; groups * k * LANES];
        let mut weights = vec![0u32; groups * k * LANES];
        let hi = !self.weights_hi.is_empty();
        let mut weights_hi = vec![0u32; if hi { groups * k * LANES } else { 0 }];
        let mut targets = vec![u32::MAX; groups * LANES];
        let mut fill_weights = vec![0u16; groups * LANES];
        for row in 0..n {
            let (g, lane) = (row / LANES, row % LANES);
            targets[row] = self.targets[row];
            fill_weights[row] = self.fill_weights[row];
            for t in 0..k {
                offsets[(g * k + t) * LANES + lane] = self.offsets[row * k + t];
                weights[(g * k + t) * LANES + lane] = self.weights[row * k + t];
                if hi {
                    weights_hi[(g * k + t) * LANES + lane] = self.weights_hi[row * k + t];
                }
            }
        }
        self.weights_hi = weights_hi;
        self.offsets = offsets;
        self.weights = weights;
        self.targets = targets;
        self.fill_weights = fill_weights;
    }
}

/// Bucket sizes (tap pairs, or Gray8 quads, per row).
const BUCKET_K: [usize; 13] = [1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 16, 24, 32];

/// Group a Gray8 row's taps (sorted by offset) into quads: four adjacent pixels read with
/// one 4-byte load, `(offset, w0 | w1 << 16, w2 | w3 << 16)`; a quad that would reach past
/// the end of a frame of `len >= 4` bytes starts at `len - 4` instead.
fn quads(os: &[u32], ws: &[u16], len: usize) -> Vec<(u32, u32, u32)> {
    let mut out = Vec::with_capacity(os.len());
    let mut i = 0;
    while i < os.len() {
        let start = (os[i] as usize).min(len.saturating_sub(4));
        let mut w = [0u32; 4];
        while i < os.len() && (os[i] as usize) < start + 4 {
            // Sorted: os[i] >= os[first] >= start.
            if let Some(slot) = w.get_mut((os[i] as usize).wrapping_sub(start)) {
                *slot = u32::from(ws[i]);
            }
            i += 1;
        }
        out.push((start as u32, w[0] | w[1] << 16, w[2] | w[3] << 16));
    }
    out
}

/// Pair up a row's taps (sorted by offset): adjacent pixels share a load. A lone tap at
/// the very end of the frame borrows its left neighbour as the zero-weight partner, so
/// every pair's two pixels lie inside a frame of `len` bytes.
fn pairs(os: &[u32], ws: &[u16], ch: u32, len: usize) -> Vec<(u32, u32)> {
    let mut out = Vec::with_capacity(os.len());
    let mut i = 0;
    while i < os.len() {
        let (o, w) = (os[i], u32::from(ws[i]));
        if i + 1 < os.len() && os[i + 1] == o + ch {
            out.push((o, w | u32::from(ws[i + 1]) << 16));
            i += 2;
        } else {
            if (o + 2 * ch) as usize > len && o >= ch {
                out.push((o - ch, w << 16));
            } else {
                out.push((o, w));
            }
            i += 1;
        }
    }
    out
}

/// Collects the taps of an [`AreaPlan`]: add a pixel's taps, close them with
/// [`finish_pixel`](Self::finish_pixel) naming the output pixel, repeat; pixels never
/// closed are the fill value.
#[derive(Debug)]
pub struct AreaBuilder {
    plan: AreaPlan,
    scratch: Vec<(u32, f64)>,
}

impl AreaBuilder {
    /// Start a plan of `out_width × out_height` pixels for frames of layout `input`.
    pub fn new(
        input: InputLayout,
        out_width: usize,
        out_height: usize,
        fill: [u8; 3],
    ) -> Result<Self, RemapError> {
        input.check()?;
        super::check_size("output", out_width, out_height)?;
        let n = out_width * out_height;
        let mut starts = try_with_capacity("area plan", n + 1)?;
        starts.push(0);
        Ok(AreaBuilder {
            plan: AreaPlan {
                input,
                out_width,
                out_height,
                base: None,
                fill_runs: Vec::new(),
                targets: Vec::new(),
                fill_weights: Vec::new(),
                max_off: 0,
                buckets: Vec::new(),
                max_pair_end: 0,
                quads: false,
                starts,
                offsets: try_with_capacity("area plan", n.saturating_mul(4))?,
                weights: try_with_capacity("area plan", n.saturating_mul(4))?,
                fill,
            },
            scratch: Vec::new(),
        })
    }

    /// The input layout.
    pub fn input(&self) -> InputLayout {
        self.plan.input
    }

    /// Add one weighted input pixel `(x, y)` to the current output pixel; a pixel off the
    /// input contributes the fill value.
    pub fn add_pixel(&mut self, x: i64, y: i64, weight: f64) {
        if weight > 0.0 && weight.is_finite() {
            let off = self.plan.input.offset(x, y).map_or(FILL_TAP, |o| o as u32);
            self.scratch.push((off, weight));
        }
    }

    /// Add the fill value with `weight` to the current output pixel.
    pub fn add_fill(&mut self, weight: f64) {
        if weight > 0.0 && weight.is_finite() {
            self.scratch.push((FILL_TAP, weight));
        }
    }

    /// Add a bilinear sample at input position `(u, v)` (image frame) with `weight`.
    pub fn add_bilinear(&mut self, u: f64, v: f64, weight: f64) {
        let (x, y) = (u - 0.5, v - 0.5);
        let (xf, yf) = (x.floor(), y.floor());
        let (fx, fy) = (x - xf, y - yf);
        if !(xf.abs() < 1e9 && yf.abs() < 1e9) {
            self.add_fill(weight);
            return;
        }
        let (x0, y0) = (xf as i64, yf as i64);
        self.add_pixel(x0, y0, weight * (1.0 - fx) * (1.0 - fy));
        self.add_pixel(x0 + 1, y0, weight * fx * (1.0 - fy));
        self.add_pixel(x0, y0 + 1, weight * (1.0 - fx) * fy);
        self.add_pixel(x0 + 1, y0 + 1, weight * fx * fy);
    }

    /// Close the current taps as output pixel `index`: merge them per source pixel,
    /// normalise, and quantise the weights to sum to exactly `1 << WEIGHT_BITS`. With no
    /// taps the pixel is the fill value. Pixels never closed keep the base plan's value
    /// (the fill value without a base).
    pub fn finish_pixel(&mut self, index: usize) -> Result<(), RemapError> {
        let s = &mut self.scratch;
        if s.is_empty() {
            s.push((FILL_TAP, 1.0));
        }
        s.sort_unstable_by_key(|t| t.0);
        let mut merged = 0usize;
        for k in 0..s.len() {
            if merged > 0 && s[merged - 1].0 == s[k].0 {
                s[merged - 1].1 += s[k].1;
            } else {
                s[merged] = s[k];
                merged += 1;
            }
        }
        s.truncate(merged);
        let total: f64 = s.iter().map(|t| t.1).sum();
        let scale = f64::from(1u32 << WEIGHT_BITS) / total;
        let (mut cum, mut prev) = (0.0f64, 0i64);
        let mut fill_w = 0u16;
        for &(off, w) in s.iter() {
            cum += w;
            let q = ((cum * scale).round() as i64).min(1 << WEIGHT_BITS);
            let wq = (q - prev).min(i64::from(u16::MAX)) as u16;
            prev = q;
            if wq == 0 {
                continue;
            }
            if off == FILL_TAP {
                fill_w = wq;
            } else {
                self.plan.offsets.push(off);
                self.plan.weights.push(wq);
                self.plan.max_off = self.plan.max_off.max(off as usize);
            }
        }
        s.clear();
        self.plan.targets.push(index as u32);
        self.plan.fill_weights.push(fill_w);
        let len = self.plan.offsets.len();
        let start = u32::try_from(len).map_err(|_| RemapError::Alloc {
            what: "area plan (more than 2³² taps)",
            bytes: len.saturating_mul(6),
        })?;
        self.plan.starts.push(start);
        Ok(())
    }

    /// The plan: rows regrouped into buckets of tap pairs by length (see [`AreaPlan`]).
    pub fn build(self) -> Result<AreaPlan, RemapError> {
        let mut p = self.plan;
        let ch = p.input.kind.channels();
        let frame_len = p.input.stride * (p.input.height - 1) + p.input.width * ch;
        let mut buckets: Vec<Bucket> = BUCKET_K
            .iter()
            .map(|&k| Bucket {
                k,
                ..Bucket::default()
            })
            .collect();
        let (mut starts, mut offsets, mut weights) = (vec![0u32], Vec::new(), Vec::new());
        let (mut targets, mut fill_weights) = (Vec::new(), Vec::new());
        let mut max_pair_end = 0usize;
        // Gray8 rows read four adjacent pixels per load, Rgb8 rows two.
        let quad = ch == 1 && frame_len >= 4;
        let group_len = if quad { 4 } else { 2 * ch };
        for (r, (&t, &fw)) in p.targets.iter().zip(&p.fill_weights).enumerate() {
            let (a, b) = (p.starts[r] as usize, p.starts[r + 1] as usize);
            let (os, ws) = (&p.offsets[a..b], &p.weights[a..b]);
            let pr = if quad {
                quads(os, ws, frame_len)
            } else {
                pairs(os, ws, ch as u32, frame_len)
                    .into_iter()
                    .map(|(o, w)| (o, w, 0))
                    .collect()
            };
            match buckets.iter_mut().find(|bk| bk.k >= pr.len()) {
                Some(bk) => {
                    bk.targets.push(t);
                    bk.fill_weights.push(fw);
                    for &(o, w, w_hi) in &pr {
                        bk.offsets.push(o);
                        bk.weights.push(w);
                        if quad {
                            bk.weights_hi.push(w_hi);
                        }
                        max_pair_end = max_pair_end.max(o as usize + group_len);
                    }
                    let pad = bk.k - pr.len();
                    bk.offsets.extend(std::iter::repeat_n(0, pad));
                    bk.weights.extend(std::iter::repeat_n(0, pad));
                    if quad {
                        bk.weights_hi.extend(std::iter::repeat_n(0, pad));
                    }
                }
                None => {
                    targets.push(t);
                    fill_weights.push(fw);
                    offsets.extend_from_slice(os);
                    weights.extend_from_slice(ws);
                    starts.push(offsets.len() as u32);
                }
            }
        }
        if p.base.is_none() {
            let n = p.out_width * p.out_height;
            let mut covered = try_vec("area plan", n, false)?;
            for &t in &p.targets {
                if let Some(c) = covered.get_mut(t as usize) {
                    *c = true;
                }
            }
            let mut runs: Vec<(u32, u32)> = Vec::new();
            for (i, _) in covered.iter().enumerate().filter(|(_, c)| !**c) {
                match runs.last_mut() {
                    Some((start, len)) if (*start + *len) as usize == i => *len += 1,
                    _ => runs.push((i as u32, 1)),
                }
            }
            p.fill_runs = runs;
        }
        buckets.retain(|b| !b.targets.is_empty());
        for b in &mut buckets {
            b.regroup_in_lanes();
        }
        if !buckets.is_empty() {
            max_pair_end = max_pair_end.max(group_len);
        }
        p.quads = quad;
        p.max_pair_end = max_pair_end;
        p.buckets = buckets;
        p.targets = targets;
        p.fill_weights = fill_weights;
        p.starts = starts;
        p.offsets = offsets;
        p.weights = weights;
        Ok(p)
    }
}

impl AreaPlan {
    /// Supersample every output pixel's footprint through `input_from_output` (the map
    /// `lut` was built from), with the sample count taken from the LUT's local Jacobian.
    /// Output pixels outside the LUT are the fill value.
    pub fn supersampled(
        lut: &Lut,
        input_from_output: &dyn Fn(f64, f64) -> Option<[f64; 2]>,
        input: InputLayout,
        fill: [u8; 3],
    ) -> Result<Self, RemapError> {
        let (w, h) = (lut.out_width(), lut.out_height());
        let mut b = AreaBuilder::new(input, w, h, fill)?;
        let mut base_pixels = 0usize;
        for j in 0..h {
            for i in 0..w {
                if lut.get(i, j).is_some() {
                    let [sx, sy] = samples_per_axis(lut.footprint(i, j), 1.0);
                    if sx * sy == 1 {
                        // One sample at the centre: the base's bilinear value.
                        base_pixels += 1;
                        continue;
                    }
                    let wt = 1.0 / (sx * sy) as f64;
                    for a in 0..sy {
                        let y = j as f64 + (a as f64 + 0.5) / sy as f64;
                        for c in 0..sx {
                            let x = i as f64 + (c as f64 + 0.5) / sx as f64;
                            match input_from_output(x, y) {
                                Some([u, v]) if u.is_finite() && v.is_finite() => {
                                    b.add_bilinear(u, v, wt)
                                }
                                _ => b.add_fill(wt),
                            }
                        }
                    }
                    b.finish_pixel(j * w + i)?;
                }
            }
        }
        if base_pixels > 0 {
            b.plan.base = Some(FixedPlan::new(lut, input, 10, fill)?);
        }
        b.build()
    }

    /// Output size `(width, height)`.
    pub fn out_size(&self) -> (usize, usize) {
        (self.out_width, self.out_height)
    }

    /// Source reads per frame: the sparse rows' taps plus four per pixel of the base.
    pub fn tap_count(&self) -> usize {
        let rows = self.sparse_rows();
        let base = self
            .base
            .as_ref()
            .map_or(0, |_| 4 * (self.out_width * self.out_height - rows));
        let bucketed: usize = self.buckets.iter().map(|b| b.offsets.len()).sum();
        self.offsets.len() + bucketed + base
    }

    /// Bytes of the plan one frame reads (the base's, the buckets' and the long rows').
    pub fn frame_bytes(&self) -> usize {
        use std::mem::size_of_val;
        let buckets: usize = self
            .buckets
            .iter()
            .map(|b| {
                size_of_val(b.targets.as_slice())
                    + size_of_val(b.fill_weights.as_slice())
                    + size_of_val(b.offsets.as_slice())
                    + size_of_val(b.weights.as_slice())
                    + size_of_val(b.weights_hi.as_slice())
            })
            .sum();
        self.base.as_ref().map_or(0, FixedPlan::frame_bytes)
            + size_of_val(self.fill_runs.as_slice())
            + size_of_val(self.targets.as_slice())
            + size_of_val(self.fill_weights.as_slice())
            + size_of_val(self.starts.as_slice())
            + size_of_val(self.offsets.as_slice())
            + size_of_val(self.weights.as_slice())
            + buckets
    }

    /// One word of every cache line of what [`run`](Self::run) reads from the plan (see
    /// [`Remapper::touch`](super::Remapper::touch)).
    pub fn touch(&self) -> u32 {
        let mut acc = self.base.as_ref().map_or(0, FixedPlan::touch);
        for b in &self.buckets {
            for v in [&b.targets, &b.offsets, &b.weights, &b.weights_hi] {
                acc = acc.wrapping_add(touch_words(v));
            }
            acc = acc.wrapping_add(touch_words(&b.fill_weights));
        }
        for v in [&self.targets, &self.starts, &self.offsets] {
            acc = acc.wrapping_add(touch_words(v));
        }
        for r in self.fill_runs.iter().step_by(8) {
            acc = acc.wrapping_add(r.0);
        }
        acc.wrapping_add(touch_words(&self.fill_weights))
            .wrapping_add(touch_words(&self.weights))
    }

    /// Output pixels averaged by sparse rows (the rest come from the bilinear base).
    pub fn sparse_rows(&self) -> usize {
        self.targets.len() + self.buckets.iter().map(|b| b.targets.len()).sum::<usize>()
    }

    /// Remap one frame into `dst`.
    pub fn run(&self, src: &ImageRef<'_>, dst: &mut ImageMut<'_>) -> Result<(), RemapError> {
        self.input.matches("input frame", src)?;
        check_output(dst, self.out_width, self.out_height, self.input.kind)?;
        let s = src.data();
        let ch = self.input.kind.channels();
        let in_bounds = self.max_off + ch <= s.len() && self.max_pair_end <= s.len();
        match &self.base {
            Some(base) => base.run(src, dst)?,
            None if in_bounds => {
                let d = dst.data();
                for &(start, len) in &self.fill_runs {
                    let (a, b) = (start as usize * ch, (start + len) as usize * ch);
                    if let Some(run) = d.get_mut(a..b) {
                        for px in run.chunks_exact_mut(ch) {
                            px.copy_from_slice(&self.fill[..ch]);
                        }
                    }
                }
            }
            None => {
                for px in dst.data().chunks_exact_mut(ch) {
                    px.copy_from_slice(&self.fill[..ch]);
                }
            }
        }
        if !in_bounds {
            // Impossible for a frame of the planned layout (checked above: every offset
            // was made for it); never read out of bounds.
            return Ok(());
        }
        let fill = self.fill.map(u32::from);
        let d = dst.data();
        // SAFETY: every sparse-row offset is ≤ max_off with max_off + ch ≤ s.len(), and
        // every bucket pair (padding included, at offset 0) reads below max_pair_end ≤
        // s.len() (checked above).
        unsafe {
            match self.input.kind {
                PixelKind::Gray8 => {
                    if !self.buckets_fast(s, d, fill, false) {
                        for b in &self.buckets {
                            if self.quads {
                                bucket_dispatch!(b.k, bucket_gray_quad, s, b, d, fill[0]);
                            } else {
                                bucket_dispatch!(b.k, bucket_gray, s, b, d, fill[0]);
                            }
                        }
                    }
                    self.rows_gray(s, d)
                }
                PixelKind::Rgb8 => {
                    if !self.buckets_fast(s, d, fill, true) {
                        for b in &self.buckets {
                            bucket_dispatch!(b.k, bucket_rgb, s, b, d, fill);
                        }
                    }
                    self.rows_rgb(s, d)
                }
            }
        }
        Ok(())
    }

    /// The buckets with AVX2 when the CPU has it; `false` if not run.
    ///
    /// # Safety
    /// As [`bucket_gray`] / [`bucket_rgb`].
    #[allow(unused_variables)]
    unsafe fn buckets_fast(&self, s: &[u8], d: &mut [u8], fill: [u32; 3], rgb: bool) -> bool {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // Two bytes of slack past every pair: Rgb8 pairs are read with one 8-byte load.
            let wide = self.max_pair_end + 2 <= s.len();
            // SAFETY: AVX2 is present; bounds as the caller guarantees, and the wide
            // loads' two extra bytes are in bounds (just checked).
            unsafe { buckets_avx2(s, &self.buckets, d, fill, rgb, wide, self.quads) };
            return true;
        }
        false
    }

    /// The long rows (beyond the largest bucket), Gray8, with unchecked source reads.
    ///
    /// # Safety
    /// `max_off + 1 <= s.len()`.
    unsafe fn rows_gray(&self, s: &[u8], d: &mut [u8]) {
        const HALF: u32 = 1 << (WEIGHT_BITS - 1);
        let fill = u32::from(self.fill[0]);
        let base = s.as_ptr();
        for ((&t, &fw), r) in self
            .targets
            .iter()
            .zip(&self.fill_weights)
            .zip(self.starts.windows(2))
        {
            let (a, b) = (r[0] as usize, r[1] as usize);
            let (Some(os), Some(ws), Some(out)) = (
                self.offsets.get(a..b),
                self.weights.get(a..b),
                d.get_mut(t as usize),
            ) else {
                continue;
            };
            let mut acc = HALF + fill * u32::from(fw);
            for (&o, &w) in os.iter().zip(ws) {
                // SAFETY: o ≤ max_off < s.len() (the caller's guarantee).
                let p = unsafe { *base.add(o as usize) };
                acc += u32::from(p) * u32::from(w);
            }
            *out = (acc >> WEIGHT_BITS).min(255) as u8;
        }
    }

    /// The long rows (beyond the largest bucket), Rgb8, with unchecked source reads.
    ///
    /// # Safety
    /// `max_off + 3 <= s.len()`.
    unsafe fn rows_rgb(&self, s: &[u8], d: &mut [u8]) {
        const HALF: u32 = 1 << (WEIGHT_BITS - 1);
        let base = s.as_ptr();
        for ((&t, &fw), r) in self
            .targets
            .iter()
            .zip(&self.fill_weights)
            .zip(self.starts.windows(2))
        {
            let (a, b) = (r[0] as usize, r[1] as usize);
            let t = t as usize * 3;
            let (Some(os), Some(ws), Some(out)) = (
                self.offsets.get(a..b),
                self.weights.get(a..b),
                d.get_mut(t..t + 3),
            ) else {
                continue;
            };
            let fw = u32::from(fw);
            let mut acc = self.fill.map(|f| HALF + u32::from(f) * fw);
            for (&o, &w) in os.iter().zip(ws) {
                let w = u32::from(w);
                // SAFETY: o + 2 ≤ max_off + 2 < s.len() (the caller's guarantee).
                let p = unsafe {
                    [
                        *base.add(o as usize),
                        *base.add(o as usize + 1),
                        *base.add(o as usize + 2),
                    ]
                };
                acc[0] += u32::from(p[0]) * w;
                acc[1] += u32::from(p[1]) * w;
                acc[2] += u32::from(p[2]) * w;
            }
            for c in 0..3 {
                out[c] = (acc[c] >> WEIGHT_BITS).min(255) as u8;
            }
        }
    }
}

/// Call `$f::<K>` for the bucket size `$k` (one of [`BUCKET_K`]).
macro_rules! bucket_dispatch {
    ($k:expr, $f:ident, $($arg:expr),*) => {
        match $k {
            1 => $f::<1>($($arg),*),
            2 => $f::<2>($($arg),*),
            3 => $f::<3>($($arg),*),
            4 => $f::<4>($($arg),*),
            5 => $f::<5>($($arg),*),
            6 => $f::<6>($($arg),*),
            7 => $f::<7>($($arg),*),
            8 => $f::<8>($($arg),*),
            10 => $f::<10>($($arg),*),
            12 => $f::<12>($($arg),*),
            16 => $f::<16>($($arg),*),
            24 => $f::<24>($($arg),*),
            32 => $f::<32>($($arg),*),
            // BUCKET_K lists exactly the sizes above.
            _ => {}
        }
    };
}
use bucket_dispatch;

/// Rows of exactly `K` tap pairs, Gray8, in lane groups: per group a gather pass (one
/// 2-byte load per pair and lane) and an arithmetic pass across the lanes, which the
/// compiler vectorises.
///
/// # Safety
/// Every pair's two bytes are in bounds: `offset + 2 <= s.len()`.
#[inline(always)]
unsafe fn bucket_gray<const K: usize>(s: &[u8], b: &Bucket, d: &mut [u8], fill: u32) {
    const HALF: u32 = 1 << (WEIGHT_BITS - 1);
    let base = s.as_ptr();
    let groups = b
        .offsets
        .chunks_exact(K * LANES)
        .zip(b.weights.chunks_exact(K * LANES))
        .zip(
            b.targets
                .chunks_exact(LANES)
                .zip(b.fill_weights.chunks_exact(LANES)),
        );
    let mut px = [[0u32; LANES]; K];
    for ((os, ws), (ts, fws)) in groups {
        for (p, o) in px.iter_mut().zip(os.chunks_exact(LANES)) {
            for l in 0..LANES {
                // SAFETY: the caller guarantees both bytes are in bounds.
                p[l] = u32::from(u16::from_le(unsafe {
                    base.add(o[l] as usize).cast::<u16>().read_unaligned()
                }));
            }
        }
        let mut acc = [0u32; LANES];
        for l in 0..LANES {
            acc[l] = HALF + fill * u32::from(fws[l]);
        }
        for (p, w) in px.iter().zip(ws.chunks_exact(LANES)) {
            for l in 0..LANES {
                acc[l] += (p[l] & 0xff) * (w[l] & 0xffff) + (p[l] >> 8) * (w[l] >> 16);
            }
        }
        for l in 0..LANES {
            if let Some(o) = d.get_mut(ts[l] as usize) {
                *o = (acc[l] >> WEIGHT_BITS).min(255) as u8;
            }
        }
    }
}

/// Rows of exactly `K` quads (four adjacent pixels, one 4-byte load), Gray8, in lane
/// groups, as [`bucket_gray`].
///
/// # Safety
/// Every quad's four bytes are in bounds: `offset + 4 <= s.len()`.
#[inline(always)]
unsafe fn bucket_gray_quad<const K: usize>(s: &[u8], b: &Bucket, d: &mut [u8], fill: u32) {
    const HALF: u32 = 1 << (WEIGHT_BITS - 1);
    let base = s.as_ptr();
    let groups = b
        .offsets
        .chunks_exact(K * LANES)
        .zip(b.weights.chunks_exact(K * LANES))
        .zip(b.weights_hi.chunks_exact(K * LANES))
        .zip(
            b.targets
                .chunks_exact(LANES)
                .zip(b.fill_weights.chunks_exact(LANES)),
        );
    let mut px = [[0u32; LANES]; K];
    for (((os, ws), wh), (ts, fws)) in groups {
        for (p, o) in px.iter_mut().zip(os.chunks_exact(LANES)) {
            for l in 0..LANES {
                // SAFETY: the caller guarantees the four bytes are in bounds.
                p[l] =
                    u32::from_le(unsafe { base.add(o[l] as usize).cast::<u32>().read_unaligned() });
            }
        }
        let mut acc = [0u32; LANES];
        for l in 0..LANES {
            acc[l] = HALF + fill * u32::from(fws[l]);
        }
        for ((p, w), h) in px
            .iter()
            .zip(ws.chunks_exact(LANES))
            .zip(wh.chunks_exact(LANES))
        {
            for l in 0..LANES {
                acc[l] += (p[l] & 0xff) * (w[l] & 0xffff)
                    + (p[l] >> 8 & 0xff) * (w[l] >> 16)
                    + (p[l] >> 16 & 0xff) * (h[l] & 0xffff)
                    + (p[l] >> 24) * (h[l] >> 16);
            }
        }
        for l in 0..LANES {
            if let Some(o) = d.get_mut(ts[l] as usize) {
                *o = (acc[l] >> WEIGHT_BITS).min(255) as u8;
            }
        }
    }
}

/// Rows of exactly `K` tap pairs, Rgb8, in lane groups: one 6-byte read per pair and
/// lane, then the arithmetic across the lanes per channel.
///
/// # Safety
/// Every pair's six bytes are in bounds: `offset + 6 <= s.len()`.
#[inline(always)]
unsafe fn bucket_rgb<const K: usize>(s: &[u8], b: &Bucket, d: &mut [u8], fill: [u32; 3]) {
    // SAFETY: forwarded from the caller.
    unsafe { bucket_rgb_impl::<K, false>(s, b, d, fill) }
}

/// [`bucket_rgb`] reading each pair with one 8-byte load (the two bytes past the pair are
/// ignored).
///
/// # Safety
/// `offset + 8 <= s.len()` for every pair.
#[inline(always)]
unsafe fn bucket_rgb_wide<const K: usize>(s: &[u8], b: &Bucket, d: &mut [u8], fill: [u32; 3]) {
    // SAFETY: forwarded from the caller.
    unsafe { bucket_rgb_impl::<K, true>(s, b, d, fill) }
}

/// [`bucket_rgb`] (`WIDE`: [`bucket_rgb_wide`]).
///
/// # Safety
/// As the two callers.
#[inline(always)]
unsafe fn bucket_rgb_impl<const K: usize, const WIDE: bool>(
    s: &[u8],
    b: &Bucket,
    d: &mut [u8],
    fill: [u32; 3],
) {
    const HALF: u32 = 1 << (WEIGHT_BITS - 1);
    let base = s.as_ptr();
    let groups = b
        .offsets
        .chunks_exact(K * LANES)
        .zip(b.weights.chunks_exact(K * LANES))
        .zip(
            b.targets
                .chunks_exact(LANES)
                .zip(b.fill_weights.chunks_exact(LANES)),
        );
    let mut px = [[[0u32; LANES]; K]; 3];
    for ((os, ws), (ts, fws)) in groups {
        for (t, o) in os.chunks_exact(LANES).enumerate() {
            for l in 0..LANES {
                if WIDE {
                    // SAFETY: the caller guarantees the eight bytes are in bounds.
                    let v = u64::from_le(unsafe {
                        base.add(o[l] as usize).cast::<u64>().read_unaligned()
                    });
                    for c in 0..3 {
                        px[c][t][l] =
                            (v >> (8 * c) & 0xff) as u32 | ((v >> (8 * c + 24) & 0xff) as u32) << 8;
                    }
                } else {
                    // SAFETY: the caller guarantees the six bytes are in bounds.
                    let p = unsafe { std::slice::from_raw_parts(base.add(o[l] as usize), 6) };
                    for c in 0..3 {
                        px[c][t][l] = u32::from(p[c]) | u32::from(p[c + 3]) << 8;
                    }
                }
            }
        }
        let mut out = [[0u8; LANES]; 3];
        for c in 0..3 {
            let mut acc = [0u32; LANES];
            for l in 0..LANES {
                acc[l] = HALF + fill[c] * u32::from(fws[l]);
            }
            for (p, w) in px[c].iter().zip(ws.chunks_exact(LANES)) {
                for l in 0..LANES {
                    acc[l] += (p[l] & 0xff) * (w[l] & 0xffff) + (p[l] >> 8) * (w[l] >> 16);
                }
            }
            for l in 0..LANES {
                out[c][l] = (acc[l] >> WEIGHT_BITS).min(255) as u8;
            }
        }
        for l in 0..LANES {
            let t = ts[l] as usize;
            if t == u32::MAX as usize {
                continue;
            }
            if let Some(o) = d.get_mut(3 * t..3 * t + 3) {
                o.copy_from_slice(&[out[0][l], out[1][l], out[2][l]]);
            }
        }
    }
}

/// [`bucket_gray_quad`] (`quad`), [`bucket_rgb_wide`] (`rgb && wide`), [`bucket_rgb`] or
/// [`bucket_gray`] for every bucket size, compiled with AVX2 (8 lanes in one register).
///
/// # Safety
/// The CPU supports AVX2, and the callee's bounds requirement holds (with `wide`, eight
/// bytes from every pair's offset; with `quad`, four from every quad's).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn buckets_avx2(
    s: &[u8],
    buckets: &[Bucket],
    d: &mut [u8],
    fill: [u32; 3],
    rgb: bool,
    wide: bool,
    quad: bool,
) {
    for b in buckets {
        // SAFETY: forwarded from the caller.
        unsafe {
            if quad {
                bucket_dispatch!(b.k, bucket_gray_quad, s, b, d, fill[0]);
            } else if rgb && wide {
                bucket_dispatch!(b.k, bucket_rgb_wide, s, b, d, fill);
            } else if rgb {
                bucket_dispatch!(b.k, bucket_rgb, s, b, d, fill);
            } else {
                bucket_dispatch!(b.k, bucket_gray, s, b, d, fill[0]);
            }
        }
    }
}

/// Samples per axis for a footprint of `extent` input pixels per output pixel, `density`
/// samples per input pixel (1 for the area kernel, more for the reference).
pub(crate) fn samples_per_axis(extent: [f64; 2], density: f64) -> [usize; 2] {
    extent.map(|e| {
        let n = (e * density).ceil();
        if n.is_finite() {
            (n as usize).clamp(1, MAX_SUPERSAMPLE * density.ceil().max(1.0) as usize)
        } else {
            1
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::remap::image::Image;

    /// Every row of a plan, bucketed (short) or long, is exactly the
    /// weighted sum of its taps as the builder quantised them: footprints from 1 to 400
    /// pixels (a 20 × 20 box is far past the largest bucket), holes in them,
    /// a fill weight, both pixel kinds.
    #[test]
    fn every_row_is_the_exact_sum_of_its_taps() {
        for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
            let (w, h) = (90, 70);
            let input = InputLayout::packed(w, h, kind);
            let mut b = AreaBuilder::new(input, 12, 10, [9, 90, 200]).unwrap();
            let mut long_rows = 0;
            for o in 0..120usize {
                let side = 1 + (o * 7) % 20;
                let (x0, y0) = ((o * 13) % (w - side), (o * 5) % (h - side));
                for y in y0..y0 + side {
                    for x in x0..x0 + side {
                        if (x + 2 * y + o) % 7 != 0 {
                            b.add_pixel(x as i64, y as i64, 1.0 + ((x * y) % 5) as f64);
                        }
                    }
                }
                if o % 9 == 0 {
                    b.add_fill(3.0);
                }
                long_rows += usize::from(side * side > 4 * 32);
                b.finish_pixel(o).unwrap();
            }
            assert!(long_rows > 10, "{long_rows}");
            let taps = b.plan.clone();
            let plan = b.build().unwrap();
            assert!(plan.targets.len() > 10, "long rows: {}", plan.targets.len());
            let ch = kind.channels();
            let mut src = Image::new(w, h, kind).unwrap();
            for (k, p) in src.data.iter_mut().enumerate() {
                *p = ((k as u64 * 2654435761) >> 9) as u8;
            }
            let mut out = Image::new(12, 10, kind).unwrap();
            plan.run(&src.as_ref(), &mut out.as_mut()).unwrap();
            for (r, &t) in taps.targets.iter().enumerate() {
                let (a, e) = (taps.starts[r] as usize, taps.starts[r + 1] as usize);
                for c in 0..ch {
                    let mut acc = (1u32 << (WEIGHT_BITS - 1))
                        + u32::from(plan.fill[c]) * u32::from(taps.fill_weights[r]);
                    for (&o, &wt) in taps.offsets[a..e].iter().zip(&taps.weights[a..e]) {
                        acc += u32::from(src.data[o as usize + c]) * u32::from(wt);
                    }
                    let want = (acc >> WEIGHT_BITS).min(255) as u8;
                    assert_eq!(out.data[t as usize * ch + c], want, "{kind} pixel {t} c{c}");
                }
            }
        }
    }
}
