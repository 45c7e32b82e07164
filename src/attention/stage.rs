//! The stage itself: ego-motion estimation and removal, per-cell residual motion, events.
//!
//! Conventions: the *band* is the part of the grid the stage reads, the rows from the
//! para-fovea's start outwards (every column); `cur` and `prev` hold it as `f32`. A point
//! seen at band position `(x, y)` in this frame was, under the ego-motion alone, at
//! `(x − Δφ/dφ, row of (u(y) − s))` in the previous one, with `u = ln tan θ` (tangential
//! shift Δφ, scale s; [`EgoMotion`]). Columns wrap around (φ is periodic), rows do not.

use super::{
    AttentionConfig, AttentionError, AttentionFrame, AttentionPoint, CellMotion, EgoMotion,
    MotionEvent, PolarGrid, StageProfile,
};
use crate::remap::{ImageRef, PixelKind};
use std::f64::consts::{PI, TAU};
use std::time::Instant;

/// The time since `*t`, ns, and `*t` moved to now.
fn lap(t: &mut Instant) -> u64 {
    let now = Instant::now();
    let ns = now.saturating_duration_since(*t).as_nanos();
    *t = now;
    u64::try_from(ns).unwrap_or(u64::MAX)
}

/// A band cell's fit in one pass.
#[derive(Debug, Clone, Copy, Default)]
struct Fit {
    /// Residual displacement (columns, rows) after the ego-motion, Lucas–Kanade.
    dx: f64,
    dy: f64,
    /// Whether the cell has texture enough for the fit.
    ok: bool,
    residual: f32,
    change: f32,
}

/// Which part of the field a row of cells is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Zone {
    Para,
    Periphery,
}

/// The peripheral motion stage for one polar grid (see the [module docs](super)).
#[derive(Debug, Clone)]
pub struct Attention {
    grid: PolarGrid,
    config: AttentionConfig,
    /// The working band's reduction of the view (1 or 2) and its azimuth step, radians.
    k1: usize,
    dphi: f64,
    /// First grid row of the band, working band width and height.
    y0: usize,
    w: usize,
    bh: usize,
    /// Per band row: θ, u = ln tan θ, dθ per row.
    theta: Vec<f64>,
    u: Vec<f64>,
    dtheta: Vec<f64>,
    cur: Vec<f32>,
    prev: Vec<f32>,
    /// The 4×-reduced band (factor `k`) for the coarse search.
    k: usize,
    w2: usize,
    h2: usize,
    cur2: Vec<f32>,
    prev2: Vec<f32>,
    u2: Vec<f64>,
    /// Source row in `prev` of every band row (NaN: outside), for the current scale.
    src_row: Vec<f32>,
    src_row2: Vec<f32>,
    /// Cell bounds: band rows and columns.
    cy: Vec<usize>,
    cx: Vec<usize>,
    zone: Vec<Zone>,
    /// First cell row of the periphery.
    first_periphery: usize,
    fits: Vec<Fit>,
    /// The current cell row's Lucas–Kanade sums and changes per band column
    /// ([`add_row_products`]).
    ring: Vec<f32>,
    /// One warped row of `prev`, and one row of horizontal gradients.
    warped: Vec<f32>,
    gx: Vec<f32>,
    /// Residual-change threshold of every periphery cell row (ring), grey levels.
    row_tau: Vec<f64>,
    cells: Vec<CellMotion>,
    scratch: Vec<f64>,
    labels: Vec<u32>,
    stack: Vec<usize>,
    members: Vec<usize>,
    events: Vec<MotionEvent>,
    event_members: Vec<(usize, usize)>,
    /// An event's block matching: the previous frame's rows it reads, warped
    /// ([`Attention::event_flow`]), the slot of every band row among them (`u32::MAX`:
    /// none) and the band rows given a slot.
    flow_rows: Vec<f32>,
    flow_slot: Vec<u32>,
    flow_touched: Vec<usize>,
    /// The costs of an event's displacements, once each ([`search_flow`]).
    flow_costs: Vec<f64>,
    ego: EgoMotion,
    frames: u64,
    attention: Option<AttentionPoint>,
    threshold: f64,
    profile: StageProfile,
    /// Whether the hot passes run their AVX2 builds (the CPU has it; tests turn it off to
    /// compare).
    avx2: bool,
}

fn setting(setting: &'static str, value: f64, constraint: &'static str) -> AttentionError {
    AttentionError::Setting {
        setting,
        value,
        constraint,
    }
}

/// Bounds splitting `start..start + len` into chunks of at most `chunk`, as even as can be.
fn bounds(start: usize, len: usize, chunk: usize) -> Vec<usize> {
    let n = len.div_ceil(chunk.max(1)).max(1);
    (0..=n).map(|i| start + i * len / n).collect()
}

fn wrap_pi(a: f64) -> f64 {
    let a = a.rem_euclid(TAU);
    if a > PI {
        a - TAU
    } else {
        a
    }
}

/// Sub-sample position of a minimum from three costs around it.
fn parabola(a: f64, b: f64, c: f64) -> f64 {
    let d = a - 2.0 * b + c;
    if a.is_finite() && b.is_finite() && c.is_finite() && d > 1e-12 {
        (0.5 * (a - c) / d).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// Columns `xa..xa + out.len()` of row `ys` (fractional, in `[0, h − 1]`) of a
/// band-shaped buffer moved right by `shift` columns (fractional, wrapping):
/// `out[i] = buf(xa + i − shift, ys)`, bilinear; `xa + i` wraps around too.
#[inline(always)]
fn warp_range(buf: &[f32], w: usize, h: usize, ys: f32, shift: f64, xa: usize, out: &mut [f32]) {
    let y0f = ys.floor();
    let fy = ys - y0f;
    let y0 = (y0f.max(0.0) as usize).min(h - 1);
    let y1 = (y0 + 1).min(h - 1);
    let (r0, r1) = (&buf[y0 * w..(y0 + 1) * w], &buf[y1 * w..(y1 + 1) * w]);
    // x − shift = x + t, t = ⌊t⌋ + fx with 0 ≤ fx < 1.
    let t = -shift;
    let tf = t.floor();
    let fx = (t - tf) as f32;
    let offset = (tf as i64).rem_euclid(w as i64) as usize;
    let (wa, wb) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy));
    let (wc, wd) = ((1.0 - fx) * fy, fx * fy);
    let mut x = xa;
    let mut i = 0;
    while i < out.len() {
        let x0 = (x + offset) % w;
        // The run where x0 + 1 stays inside the row: no wrapping, vectorisable.
        let run = (w - 1 - x0).min(out.len() - i);
        if run > 0 {
            let dst = &mut out[i..i + run];
            let (a0, a1) = (&r0[x0..x0 + run], &r0[x0 + 1..x0 + 1 + run]);
            let (b0, b1) = (&r1[x0..x0 + run], &r1[x0 + 1..x0 + 1 + run]);
            for ((((o, p), q), u), v) in dst.iter_mut().zip(a0).zip(a1).zip(b0).zip(b1) {
                *o = wa * p + wb * q + wc * u + wd * v;
            }
            i += run;
            x += run;
        } else {
            // x0 is the last column: its right neighbour is column 0.
            out[i] = wa * r0[x0] + wb * r0[0] + wc * r1[x0] + wd * r1[0];
            i += 1;
            x += 1;
        }
    }
}

/// `out[x]` = the mean of the `K × K` block at column `K·x` of `rows` (`K` rows of `w`):
/// per row the block's `K` values summed left to right, the rows' sums added top to
/// bottom, times `norm`.
fn box_rows<const K: usize>(out: &mut [f32], rows: &[f32], w: usize, norm: f32) {
    out.iter_mut().for_each(|o| *o = 0.0);
    for row in rows.chunks_exact(w).take(K) {
        for (o, c) in out.iter_mut().zip(row.as_chunks::<K>().0) {
            let mut s = c[0];
            for v in &c[1..] {
                s += v;
            }
            *o += s;
        }
    }
    out.iter_mut().for_each(|o| *o *= norm);
}

/// Whether this CPU runs the AVX2 builds of the hot passes.
fn cpu_has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The quantities summed per cell: Σ gx², gx·gy, gy², gx·e, gy·e, |e|, |change|.
const SUMS: usize = 7;

/// The rows of one band row that the cell pass reads: `row` (the current frame), its
/// horizontal gradient `gx`, the rows above and below it (`up`, `down`: their difference
/// times `gy_norm` is the vertical gradient), the previous frame warped by the ego-motion
/// (`warped`) and unwarped (`before`); all of the band's width.
struct PassRow<'a> {
    row: &'a [f32],
    gx: &'a [f32],
    up: &'a [f32],
    down: &'a [f32],
    gy_norm: f32,
    warped: &'a [f32],
    before: &'a [f32],
}

/// One band row's products added column by column to the ring's sums (`ring`: [`SUMS`]
/// rows of `w`, quantity q of column x at `q·w + x`). Every column is its own chain of
/// additions, so the compiler vectorises this over columns with whatever the build
/// targets (the AVX2 build and the plain one do the same operations per column, hence
/// the same sums bit for bit: Rust contracts no multiply-add and reorders no sum).
#[inline(always)]
fn add_row_products(ring: &mut [f32], w: usize, r: &PassRow<'_>) {
    let (s0, rest) = ring.split_at_mut(w);
    let (s1, rest) = rest.split_at_mut(w);
    let (s2, rest) = rest.split_at_mut(w);
    let (s3, rest) = rest.split_at_mut(w);
    let (s4, rest) = rest.split_at_mut(w);
    let (s5, rest) = rest.split_at_mut(w);
    let s6 = &mut rest[..w];
    let (row, gx, up, down) = (&r.row[..w], &r.gx[..w], &r.up[..w], &r.down[..w]);
    let (warped, before) = (&r.warped[..w], &r.before[..w]);
    for x in 0..w {
        let (gx, gy) = (gx[x], (down[x] - up[x]) * r.gy_norm);
        let (e, d) = (row[x] - warped[x], row[x] - before[x]);
        s0[x] += gx * gx;
        s1[x] += gx * gy;
        s2[x] += gy * gy;
        s3[x] += gx * e;
        s4[x] += gy * e;
        s5[x] += e.abs();
        s6[x] += d.abs();
    }
}

/// An event's block-matching box: its largest width (columns) and the rows it uses at
/// most (rows are subsampled beyond): bounded work per event.
const FLOW_MAX_W: usize = 96;
const FLOW_MAX_ROWS: usize = 32;

/// Σ |a − b| over the common length, in eight lanes added at the end (one running sum
/// would be a serial chain of f32 additions the compiler may not reorder or vectorise).
#[inline(always)]
fn sad(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 8;
    let n = a.len().min(b.len());
    let (ac, at) = a[..n].as_chunks::<L>();
    let (bc, bt) = b[..n].as_chunks::<L>();
    let mut lanes = [0.0f32; L];
    for (x, y) in ac.iter().zip(bc) {
        for ((s, p), q) in lanes.iter_mut().zip(x).zip(y) {
            *s += (p - q).abs();
        }
    }
    let tail: f32 = at.iter().zip(bt).map(|(p, q)| (p - q).abs()).sum();
    lanes.iter().sum::<f32>() + tail
}

/// An event's block-matching box in band coordinates: `bw` columns from `xa` (wrapping
/// around the circle), rows `ya..yb`.
#[derive(Debug, Clone, Copy)]
struct EventBox {
    xa: usize,
    bw: usize,
    ya: usize,
    yb: usize,
}

/// The block-matching search over whole displacements within ±`b`: every other one, then
/// the neighbours of the best, then a parabola through the best's neighbours on each axis.
/// `cost(dx, dy, bound)` is the displacement's cost, or `None` when that cost is certainly
/// above `bound` (the caller may stop summing early; `f64::INFINITY` asks for the exact
/// cost). A displacement above the bound can be neither the best nor a tie of it, so the
/// result is the one of exact costs everywhere. Costs are asked once per displacement
/// when exact (`memo` keeps them: (2b + 3)² slots, displacements up to b + 1; −1 marks one
/// known only to be above some bound). The sub-pixel displacement (columns, rows), or
/// `None` when no cost is finite.
fn search_flow(
    b: isize,
    memo: &mut [f64],
    mut cost: impl FnMut(isize, isize, f64) -> Option<f64>,
) -> Option<(f64, f64)> {
    let side = 2 * b + 3;
    memo.fill(f64::NAN);
    let mut cost = |dx: isize, dy: isize, bound: f64| -> f64 {
        let i = (dy + b + 1) * side + dx + b + 1;
        match usize::try_from(i).ok().and_then(|i| memo.get_mut(i)) {
            Some(m) if *m >= 0.0 => *m,
            Some(m) => match cost(dx, dy, bound) {
                Some(v) => {
                    *m = v;
                    v
                }
                None => {
                    *m = -1.0;
                    f64::INFINITY
                }
            },
            None => cost(dx, dy, bound).unwrap_or(f64::INFINITY),
        }
    };
    // A bound for the whole grid from the start: the exact cost of its middle point (the
    // best can only be lower or equal).
    let mid = -b + 2 * (b / 2);
    let first = cost(mid, mid, f64::INFINITY);
    let mut best = (f64::INFINITY, 0isize, 0isize);
    for dy in (-b..=b).step_by(2) {
        for dx in (-b..=b).step_by(2) {
            let v = cost(dx, dy, best.0.min(first));
            if v < best.0 {
                best = (v, dx, dy);
            }
        }
    }
    let (cx0, cy0) = (best.1, best.2);
    for dy in cy0 - 1..=cy0 + 1 {
        for dx in cx0 - 1..=cx0 + 1 {
            if dx.abs() <= b && dy.abs() <= b && (dx, dy) != (cx0, cy0) {
                let v = cost(dx, dy, best.0);
                if v < best.0 {
                    best = (v, dx, dy);
                }
            }
        }
    }
    if !best.0.is_finite() {
        return None;
    }
    let (_, bx, by) = best;
    let exact = f64::INFINITY;
    let fx = bx as f64 + parabola(cost(bx - 1, by, exact), best.0, cost(bx + 1, by, exact));
    let fy = by as f64 + parabola(cost(bx, by - 1, exact), best.0, cost(bx, by + 1, exact));
    Some((fx, fy))
}

impl Attention {
    /// Build the stage for frames of `grid`'s layout; every buffer is allocated here.
    pub fn new(grid: PolarGrid, config: &AttentionConfig) -> Result<Attention, AttentionError> {
        let c = config;
        let finite = [
            c.periphery_deg,
            c.para_deg[0],
            c.para_deg[1],
            c.max_rotation_deg,
            c.max_scale,
            c.threshold,
            c.min_change,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err(setting("config", f64::NAN, "every number must be finite"));
        }
        if !(c.para_deg[0] > 0.0
            && c.para_deg[0] < c.para_deg[1]
            && c.para_deg[1] <= c.periphery_deg)
        {
            return Err(setting(
                "para_deg",
                c.para_deg[0],
                "the para-fovea band must satisfy 0 < θ0 < θ1 ≤ periphery_deg",
            ));
        }
        if c.periphery_deg >= 89.0 {
            return Err(setting(
                "periphery_deg",
                c.periphery_deg,
                "must be below 89°",
            ));
        }
        if !(1..=4).contains(&c.reduce) {
            return Err(setting("reduce", c.reduce as f64, "must be 1, 2, 3 or 4"));
        }
        if !(1..=64).contains(&c.cell[0]) || !(1..=64).contains(&c.cell[1]) {
            return Err(setting(
                "cell",
                c.cell[0].min(c.cell[1]) as f64,
                "cells are 1..=64 pixels a side",
            ));
        }
        if !(0.0..=45.0).contains(&c.max_rotation_deg) {
            return Err(setting(
                "max_rotation_deg",
                c.max_rotation_deg,
                "must be in [0°, 45°]",
            ));
        }
        if !(0.0..=1.0).contains(&c.max_scale) {
            return Err(setting("max_scale", c.max_scale, "must be in [0, 1]"));
        }
        if c.threshold < 1.0 || c.min_change < 0.0 {
            return Err(setting(
                "threshold",
                c.threshold,
                "must be ≥ 1 (and min_change ≥ 0)",
            ));
        }
        if c.search_px > 32 || c.max_events == 0 || c.max_events > 256 || c.min_cells == 0 {
            return Err(setting(
                "search_px",
                c.search_px as f64,
                "search_px ≤ 32, max_events 1..=256, min_cells ≥ 1",
            ));
        }
        let para0 = c.para_deg[0].to_radians();
        let para1 = c.para_deg[1].to_radians();
        let periphery = c.periphery_deg.to_radians();
        // The band: contiguous full rings from the para-fovea's start outwards.
        let h = grid.height();
        let Some(y0) = (0..h).find(|&y| grid.row_theta(y).is_some_and(|t| t >= para0)) else {
            return Err(setting(
                "para_deg",
                c.para_deg[0],
                "the grid shows nothing beyond the para-fovea's start",
            ));
        };
        let y1 = (y0..h)
            .find(|&y| grid.row_theta(y).is_none_or(|t| t >= 89f64.to_radians()))
            .unwrap_or(h);
        // The working band: the view's band reduced by `k1` (the `reduce` setting, when the
        // view is large enough): with 2 a quarter of the pixels, a cell of 8 × 8 view pixels
        // is 4 × 4 here.
        let view_rows = y1 - y0;
        let k1 = if view_rows >= 8 * c.reduce && grid.width() >= 32 * c.reduce {
            c.reduce
        } else {
            1
        };
        let bh = view_rows / k1;
        let w = grid.width() / k1;
        let view_theta: Vec<f64> = (y0..y1).filter_map(|y| grid.row_theta(y)).collect();
        let theta: Vec<f64> = view_theta
            .chunks_exact(k1)
            .map(|rows| rows.iter().sum::<f64>() / k1 as f64)
            .collect();
        let u: Vec<f64> = theta.iter().map(|t| t.tan().ln()).collect();
        if view_theta.len() != view_rows || bh < 4 || u.windows(2).any(|p| p[1] <= p[0]) {
            return Err(AttentionError::NotPolar {
                view: "grid".into(),
                reason: "its rings beyond the para-fovea are fewer than 4 or not outwards".into(),
            });
        }
        let dtheta: Vec<f64> = (0..bh)
            .map(|y| {
                let (a, b) = (y.saturating_sub(1), (y + 1).min(bh - 1));
                (theta[b] - theta[a]) / (b - a) as f64
            })
            .collect();
        // Cell rows: the para-fovea's up to the periphery's start, then the periphery's.
        let yp = theta.iter().position(|&t| t > periphery).unwrap_or(bh);
        let ypara_end = theta.iter().position(|&t| t > para1).unwrap_or(bh).min(yp);
        if yp >= bh || ypara_end == 0 {
            return Err(setting(
                "periphery_deg",
                c.periphery_deg,
                "the grid needs rows in both the para-fovea and the periphery",
            ));
        }
        let cell = [(c.cell[0] / k1).max(1), (c.cell[1] / k1).max(1)];
        let mut cy = bounds(0, yp, cell[0]);
        let n_para_rows = cy.len() - 1;
        let periphery_rows = bounds(yp, bh - yp, cell[0]);
        cy.extend_from_slice(&periphery_rows[1..]);
        let zone: Vec<Zone> = (0..cy.len() - 1)
            .map(|i| {
                if i < n_para_rows {
                    Zone::Para
                } else {
                    Zone::Periphery
                }
            })
            .collect();
        let cx = bounds(0, w, cell[1]);
        let n_cells = (cy.len() - 1) * (cx.len() - 1);
        let n_periphery = (periphery_rows.len() - 1) * (cx.len() - 1);
        let ncx = cx.len() - 1;
        // The coarse level: about 128 columns.
        let k = (w / 128).clamp(1, 4);
        let (w2, h2) = (w / k, bh / k);
        let u2 = (0..h2)
            .map(|j| {
                let rows = &u[j * k..(j + 1) * k];
                rows.iter().sum::<f64>() / k as f64
            })
            .collect();
        let dphi = grid.dphi() * k1 as f64;
        // Block matching reads displacements up to its radius + 1, on at most
        // FLOW_MAX_ROWS rows of the box: the rows it warps are fewer than either bound.
        let flow_pad = (c.search_px / k1).max(1) + 1;
        let flow_pool_rows = bh.min(FLOW_MAX_ROWS * (2 * flow_pad + 1));
        let mut stage = Attention {
            grid,
            k1,
            dphi,
            config: config.clone(),
            y0,
            w,
            bh,
            theta,
            u,
            dtheta,
            cur: vec![0.0; w * bh],
            prev: vec![0.0; w * bh],
            k,
            w2,
            h2,
            cur2: vec![0.0; w2 * h2],
            prev2: vec![0.0; w2 * h2],
            u2,
            src_row: vec![f32::NAN; bh],
            src_row2: vec![f32::NAN; h2],
            first_periphery: n_para_rows,
            cy,
            cx,
            zone,
            fits: vec![Fit::default(); n_cells],
            ring: vec![0.0; SUMS * w],
            row_tau: vec![0.0; n_periphery / ncx],
            warped: vec![0.0; w],
            gx: vec![0.0; w],
            cells: vec![CellMotion::default(); n_periphery],
            scratch: Vec::with_capacity(n_cells),
            labels: vec![0; n_periphery],
            stack: Vec::with_capacity(n_periphery),
            members: vec![0; n_periphery],
            events: Vec::with_capacity(config.max_events),
            event_members: Vec::with_capacity(config.max_events),
            flow_rows: vec![0.0; flow_pool_rows * (FLOW_MAX_W + 2 * flow_pad)],
            flow_slot: vec![u32::MAX; bh],
            flow_touched: Vec::with_capacity(flow_pool_rows),
            flow_costs: vec![f64::NAN; (2 * flow_pad + 1).pow(2)],
            ego: EgoMotion::default(),
            frames: 0,
            attention: None,
            threshold: 0.0,
            avx2: cpu_has_avx2(),
            profile: StageProfile {
                band: (w, bh),
                cells: n_cells,
                periphery_cells: n_periphery,
                ..StageProfile::default()
            },
        };
        stage.place_cells();
        Ok(stage)
    }

    /// The grid it was built for.
    pub fn grid(&self) -> &PolarGrid {
        &self.grid
    }

    /// Its settings.
    pub fn config(&self) -> &AttentionConfig {
        &self.config
    }

    /// Where its time went, summed over the frames taken since it was built.
    pub fn profile(&self) -> &StageProfile {
        &self.profile
    }

    /// Forget the previous frame (after a gap in the stream): the next frame only starts
    /// the comparison again.
    pub fn reset(&mut self) {
        self.frames = 0;
        self.ego = EgoMotion::default();
        self.events.clear();
        self.attention = None;
    }

    /// θ and φ of every periphery cell's centre.
    fn place_cells(&mut self) {
        let ncx = self.cx.len() - 1;
        for (ci, cell) in self.cells.iter_mut().enumerate() {
            let (r, c) = (self.first_periphery + ci / ncx, ci % ncx);
            let (ya, yb) = (self.cy[r], self.cy[r + 1]);
            let mid = (ya + yb - 1) as f64 / 2.0;
            let (lo, frac) = (mid.floor() as usize, mid - mid.floor());
            let hi = (lo + 1).min(self.bh - 1);
            cell.theta = self.theta[lo] + frac * (self.theta[hi] - self.theta[lo]);
            // Working column x covers view columns k1·x … k1·x + k1 − 1.
            let k1 = self.k1 as f64;
            let xm = (self.cx[c] + self.cx[c + 1]) as f64 / 2.0 * k1 - 0.5;
            cell.phi = self.grid.column_phi(xm, self.y0 + (ya + yb) / 2 * self.k1);
        }
    }

    /// Take one frame of the grid (Gray8, or Rgb8 whose green channel is used) and return
    /// what moves in it. The first frame (and the first after [`reset`](Self::reset)) only
    /// starts the comparison: no events.
    pub fn process(&mut self, image: &ImageRef<'_>) -> Result<AttentionFrame<'_>, AttentionError> {
        let channel = match image.kind() {
            PixelKind::Gray8 => (1, 0),
            PixelKind::Rgb8 => (3, 1),
        };
        if image.width() != self.grid.width() || image.height() != self.grid.height() {
            return Err(AttentionError::Frame {
                expected_width: self.grid.width(),
                expected_height: self.grid.height(),
                width: image.width(),
                height: image.height(),
                kind: format!("{:?}", image.kind()),
            });
        }
        let mut t = Instant::now();
        std::mem::swap(&mut self.cur, &mut self.prev);
        std::mem::swap(&mut self.cur2, &mut self.prev2);
        self.load(image, channel);
        self.frames += 1;
        self.profile.frames += 1;
        self.events.clear();
        self.event_members.clear();
        self.attention = None;
        self.profile.load_ns += lap(&mut t);
        if self.frames == 1 {
            self.threshold = 0.0;
            return Ok(self.output());
        }
        self.profile.compared += 1;
        // A search on the reduced band, two global Lucas–Kanade steps there, then one step
        // per cell of the working band that also measures what is left.
        self.coarse_search();
        self.profile.coarse_ns += lap(&mut t);
        self.global_lk();
        self.global_lk();
        self.profile.global_lk_ns += lap(&mut t);
        self.lk_pass(2);
        self.profile.cells_ns += lap(&mut t);
        self.refine(false);
        self.profile.refine_ns += lap(&mut t);
        self.detect();
        Ok(self.output())
    }

    fn output(&self) -> AttentionFrame<'_> {
        AttentionFrame {
            frame: self.frames,
            ego: self.ego,
            events: &self.events,
            attention: self.attention,
            cells: &self.cells,
            threshold: self.threshold,
        }
    }

    /// Reduce the view's band by `k1` into `cur`, and `cur` by `k` into `cur2`.
    ///
    /// The sums are the same additions in the same order whatever the path (a pixel's
    /// first term is added to 0, which changes nothing: the values are ≥ 0), so every
    /// path gives the same band bit for bit; the fast ones only avoid the passes that
    /// change nothing (adding to 0, multiplying by 1) and let the compiler vectorise.
    fn load(&mut self, image: &ImageRef<'_>, (ch, off): (usize, usize)) {
        let data = image.data();
        let stride = image.stride();
        let (k1, w) = (self.k1, self.w);
        let norm1 = 1.0 / (k1 * k1) as f32;
        for y in 0..self.bh {
            let out = &mut self.cur[y * w..(y + 1) * w];
            if k1 == 1 && ch == 1 {
                let start = self.y0 + y;
                if let Some(row) = data.get(start * stride..start * stride + w) {
                    for (o, &p) in out.iter_mut().zip(row) {
                        *o = f32::from(p);
                    }
                }
                continue;
            }
            out.iter_mut().for_each(|o| *o = 0.0);
            for dy in 0..k1 {
                let row = &data[(self.y0 + y * k1 + dy) * stride..];
                let row = &row[..(w * k1) * ch];
                if k1 == 2 && ch == 1 {
                    for (o, p) in out.iter_mut().zip(row.chunks_exact(2)) {
                        *o += f32::from(p[0]) + f32::from(p[1]);
                    }
                } else {
                    for (o, p) in out.iter_mut().zip(row.chunks_exact(k1 * ch)) {
                        *o += p
                            .iter()
                            .skip(off)
                            .step_by(ch)
                            .map(|&v| f32::from(v))
                            .sum::<f32>();
                    }
                }
            }
            out.iter_mut().for_each(|o| *o *= norm1);
        }
        let (k, w2) = (self.k, self.w2);
        let norm = 1.0 / (k * k) as f32;
        for j in 0..self.h2 {
            let out = &mut self.cur2[j * w2..(j + 1) * w2];
            let rows = self.cur.get(j * k * w..(j + 1) * k * w).unwrap_or(&[]);
            match k {
                1 => box_rows::<1>(out, rows, w, norm),
                2 => box_rows::<2>(out, rows, w, norm),
                3 => box_rows::<3>(out, rows, w, norm),
                _ => box_rows::<4>(out, rows, w, norm),
            }
        }
    }

    /// Fractional band row whose u is `target`, NaN outside the band.
    fn row_of_u(&self, target: f64) -> f64 {
        let i = self.u.partition_point(|&v| v < target);
        if i == 0 {
            return if (target - self.u[0]).abs() < 1e-12 {
                0.0
            } else {
                f64::NAN
            };
        }
        if i >= self.bh {
            return f64::NAN;
        }
        let (a, b) = (self.u[i - 1], self.u[i]);
        (i - 1) as f64 + (target - a) / (b - a)
    }

    fn set_scale_rows(&mut self, s: f64, full: bool) {
        if full {
            for y in 0..self.bh {
                self.src_row[y] = self.row_of_u(self.u[y] - s) as f32;
            }
        } else {
            let k = self.k as f64;
            for j in 0..self.h2 {
                let r = self.row_of_u(self.u2[j] - s);
                self.src_row2[j] = ((r - (k - 1.0) / 2.0) / k) as f32;
            }
        }
    }

    /// Mean |cur2 − prev2 moved by (shift columns of the band, the scale in src_row2)| on
    /// every other reduced row.
    fn coarse_cost(&mut self, shift: f64) -> f64 {
        let shift2 = shift / self.k as f64;
        let (w2, h2) = (self.w2, self.h2);
        let (mut acc, mut n) = (0.0f64, 0usize);
        for j in (0..h2).step_by(3) {
            let ys = self.src_row2[j];
            if !(ys >= 0.0 && ys <= (h2 - 1) as f32) {
                continue;
            }
            let warped = &mut self.warped[..w2];
            warp_range(&self.prev2, w2, h2, ys, shift2, 0, warped);
            let row = &self.cur2[j * w2..(j + 1) * w2];
            acc += f64::from(sad(row, warped));
            n += w2;
        }
        if n == 0 {
            f64::INFINITY
        } else {
            acc / n as f64
        }
    }

    /// The best of `lo..=hi` by `cost`; when that is a warm window around the last
    /// frame's estimate and the best lies on its edge (the motion changed more than the
    /// window), the best of the whole range `-m..=m`.
    fn best_step(
        &mut self,
        (lo, hi): (i64, i64),
        m: i64,
        mut cost: impl FnMut(&mut Self, i64) -> f64,
    ) -> (f64, i64) {
        let mut best = (f64::INFINITY, 0i64);
        for i in lo..=hi {
            let c = cost(self, i);
            if c < best.0 {
                best = (c, i);
            }
        }
        let on_edge = (best.1 == lo && lo > -m) || (best.1 == hi && hi < m);
        if (lo, hi) != (-m, m) && (on_edge || !best.0.is_finite()) {
            for i in (-m..lo).chain(hi + 1..=m) {
                let c = cost(self, i);
                if c < best.0 {
                    best = (c, i);
                }
            }
        }
        best
    }

    /// The steps to search: all of `-m..=m`, or two either side of `center` (the last
    /// frame's estimate, in steps).
    fn window(center: Option<f64>, m: i64) -> (i64, i64) {
        match center.filter(|c| c.is_finite()) {
            Some(c) => {
                let i0 = (c.round() as i64).clamp(-m, m);
                ((i0 - 2).max(-m), (i0 + 2).min(m))
            }
            None => (-m, m),
        }
    }

    /// Search the rotation (band columns) over ±max on the reduced band at the current
    /// scale; warm (`center`, radians: the last frame's), two steps either side of it
    /// first, the whole range only if the best is on the window's edge.
    fn search_rotation(&mut self, center: Option<f64>) {
        let step = self.k as f64;
        let max_px = self.config.max_rotation_deg.to_radians() / self.dphi;
        let m = (max_px / step).ceil() as i64;
        let mut costs = [f64::INFINITY; 3];
        let window = Self::window(center.map(|c| c / self.dphi / step), m);
        let best = self.best_step(window, m, |me, i| me.coarse_cost(i as f64 * step));
        for (d, cost) in costs.iter_mut().enumerate() {
            *cost = self.coarse_cost((best.1 + d as i64 - 1) as f64 * step);
        }
        let x = best.1 as f64 + parabola(costs[0], costs[1], costs[2]);
        self.ego.dphi = x * step * self.dphi;
    }

    /// Search the scale over ±max on the reduced band at the current rotation (warm like
    /// [`Self::search_rotation`]).
    fn search_scale(&mut self, center: Option<f64>) {
        let rows_per_u = self
            .u
            .windows(2)
            .map(|p| 1.0 / (p[1] - p[0]))
            .fold(0.0, f64::max);
        let max = self.config.max_scale;
        let step = (self.k as f64 / rows_per_u).min(max / 4.0).max(1e-4);
        let m = (max / step).ceil() as i64;
        let shift = self.ego.dphi / self.dphi;
        let window = Self::window(center.map(|c| c / step), m);
        let best = self.best_step(window, m, |me, i| {
            me.set_scale_rows(i as f64 * step, false);
            me.coarse_cost(shift)
        });
        let mut costs = [0.0; 3];
        for (d, cost) in costs.iter_mut().enumerate() {
            self.set_scale_rows((best.1 + d as i64 - 1) as f64 * step, false);
            *cost = self.coarse_cost(shift);
        }
        self.ego.scale = (best.1 as f64 + parabola(costs[0], costs[1], costs[2])) * step;
        self.set_scale_rows(self.ego.scale, false);
    }

    /// From the second comparison on, both searches start around the last frame's
    /// ego-motion (a camera's motion changes little from one frame to the next) and widen
    /// to the whole range only when the best is on the window's edge.
    fn coarse_search(&mut self) {
        let warm = (self.frames > 2).then_some(self.ego);
        self.set_scale_rows(warm.map_or(0.0, |e| e.scale), false);
        self.search_rotation(warm.map(|e| e.dphi));
        self.search_scale(warm.map(|e| e.scale));
    }

    /// One Lucas–Kanade step of the two-parameter ego-motion on the reduced band: the
    /// displacement at a pixel is (Δφ in columns, Δs · rows per unit of u).
    fn global_lk(&mut self) {
        let (w2, h2) = (self.w2, self.h2);
        if h2 < 3 {
            return;
        }
        let shift2 = self.ego.dphi / self.dphi / self.k as f64;
        let mut m = [0.0f64; 5];
        for j in 1..h2 - 1 {
            let ys = self.src_row2[j];
            if !(ys >= 0.0 && ys <= (h2 - 1) as f32) {
                continue;
            }
            let du = 0.5 * (self.u2[j + 1] - self.u2[j - 1]);
            if du.is_nan() || du <= 0.0 {
                continue;
            }
            let q = (1.0 / du) as f32;
            warp_range(&self.prev2, w2, h2, ys, shift2, 0, &mut self.warped[..w2]);
            let row = &self.cur2[j * w2..(j + 1) * w2];
            let (up, down) = (
                &self.cur2[(j - 1) * w2..j * w2],
                &self.cur2[(j + 1) * w2..(j + 2) * w2],
            );
            let mut a = [0.0f32; 5];
            for x in 0..w2 {
                let (l, r) = (
                    if x == 0 { w2 - 1 } else { x - 1 },
                    if x + 1 == w2 { 0 } else { x + 1 },
                );
                let gx = 0.5 * (row[r] - row[l]);
                let gq = 0.5 * (down[x] - up[x]) * q;
                let e = row[x] - self.warped[x];
                a[0] += gx * gx;
                a[1] += gx * gq;
                a[2] += gq * gq;
                a[3] += gx * e;
                a[4] += gq * e;
            }
            for (s, v) in m.iter_mut().zip(a) {
                *s += f64::from(v);
            }
        }
        let det = m[0] * m[2] - m[1] * m[1];
        if det.is_nan() || det <= 1e-9 * (m[0] * m[2]).max(1e-30) {
            return;
        }
        let dx = -(m[2] * m[3] - m[1] * m[4]) / det;
        let ds = -(m[0] * m[4] - m[1] * m[3]) / det;
        // A step is a correction, not a new search: at most a reduced pixel / a row.
        let dx = dx.clamp(-1.0, 1.0);
        let ds = ds.clamp(-self.config.max_scale, self.config.max_scale);
        self.ego.dphi = wrap_pi(self.ego.dphi + dx * self.k as f64 * self.dphi);
        self.ego.scale += ds;
        self.set_scale_rows(self.ego.scale, false);
    }

    /// One Lucas–Kanade step per band cell around the current ego-motion, on every
    /// `step`-th row; also the raw and residual change. Compiled for AVX2 where the CPU
    /// has it ([`Self::avx2`]): the same operations in the same order, in wider lanes, so
    /// the same result bit for bit (Rust fuses no multiply-add and reorders no sum).
    fn lk_pass(&mut self, step: usize) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only when the CPU has AVX2 (`Attention::new`).
            unsafe { self.lk_pass_avx2(step) };
            return;
        }
        self.lk_pass_body::<false>(step);
    }

    /// [`Self::lk_pass`] for AVX2.
    ///
    /// # Safety
    /// The CPU supports AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn lk_pass_avx2(&mut self, step: usize) {
        self.lk_pass_body::<true>(step);
    }

    /// The pass; `AVX2`: the caller runs with AVX2 (only [`Self::lk_pass_avx2`] says so).
    #[inline(always)]
    fn lk_pass_body<const AVX2: bool>(&mut self, step: usize) {
        self.set_scale_rows(self.ego.scale, true);
        let (w, bh) = (self.w, self.bh);
        let shift = self.ego.dphi / self.dphi;
        let ncx = self.cx.len() - 1;
        self.profile.cells_fitted += self.fits.len() as u64;
        for r in 0..self.cy.len() - 1 {
            self.ring.fill(0.0);
            // Rows of the ring used: a cell's pixel count is that times its width.
            let mut used = 0usize;
            for y in (self.cy[r]..self.cy[r + 1]).step_by(step) {
                let ys = self.src_row[y];
                if !(ys >= 0.0 && ys <= (bh - 1) as f32) {
                    continue;
                }
                used += 1;
                warp_range(&self.prev, w, bh, ys, shift, 0, &mut self.warped);
                let (up, down) = (y.saturating_sub(1), (y + 1).min(bh - 1));
                let row = &self.cur[y * w..(y + 1) * w];
                // gx in a row buffer (wrapping at both ends); gy, e and the change are
                // made where they are summed.
                self.gx[0] = 0.5 * (row[1] - row[w - 1]);
                self.gx[w - 1] = 0.5 * (row[0] - row[w - 2]);
                for ((g, l), rr) in self.gx[1..w - 1]
                    .iter_mut()
                    .zip(&row[..w - 2])
                    .zip(&row[2..])
                {
                    *g = 0.5 * (rr - l);
                }
                let pass = PassRow {
                    row,
                    gx: &self.gx,
                    up: &self.cur[up * w..(up + 1) * w],
                    down: &self.cur[down * w..(down + 1) * w],
                    gy_norm: 1.0 / (down - up).max(1) as f32,
                    warped: &self.warped,
                    before: &self.prev[y * w..(y + 1) * w],
                };
                add_row_products(&mut self.ring, w, &pass);
            }
            for c in 0..ncx {
                let (xa, xb) = (self.cx[c], self.cx[c + 1]);
                // Each quantity's columns of the cell, left to right.
                let [a, b, cc, bx, by, res, chg]: [f32; SUMS] = std::array::from_fn(|q| {
                    self.ring
                        .get(q * w + xa..q * w + xb)
                        .map_or(0.0, |cols| cols.iter().sum())
                });
                let n = (used * (xb - xa)) as f32;
                let fit = &mut self.fits[r * ncx + c];
                *fit = Fit::default();
                if n < 1.0 {
                    continue;
                }
                let inv = 1.0 / n;
                fit.residual = res * inv;
                fit.change = chg * inv;
                let (a, b, cc) = (f64::from(a * inv), f64::from(b * inv), f64::from(cc * inv));
                let det = a * cc - b * b;
                // Texture enough (a grey level per pixel of gradient in both directions):
                // the smaller eigenvalue tr/2 − √q above 1, i.e. tr/2 − 1 > 0 and
                // (tr/2 − 1)² > q (no square root).
                let over = 0.5 * (a + cc) - 1.0;
                let q = 0.25 * (a - cc) * (a - cc) + b * b;
                if over > 0.0 && over * over > q && det > 0.0 {
                    let (bx, by) = (f64::from(bx * inv), f64::from(by * inv));
                    // e = cur − J = −∇cur · d  ⇒  d = −G⁻¹ b.
                    fit.dx = -(cc * bx - b * by) / det;
                    fit.dy = -(a * by - b * bx) / det;
                    fit.ok = fit.dx.abs() < 3.0 && fit.dy.abs() < 3.0;
                }
            }
        }
    }

    /// Median of the selected cells' values in `scratch`, None when none.
    fn median(&mut self) -> Option<f64> {
        if self.scratch.is_empty() {
            return None;
        }
        let mid = self.scratch.len() / 2;
        let (_, m, _) = self.scratch.select_nth_unstable_by(mid, f64::total_cmp);
        Some(*m)
    }

    /// Move the ego-motion by the median residual of the cells: Δφ over every cell (the
    /// summed tangential flow), the scale over the para-fovea's.
    fn refine(&mut self, first: bool) {
        let ncx = self.cx.len() - 1;
        self.scratch.clear();
        self.scratch
            .extend(self.fits.iter().filter(|f| f.ok).map(|f| f.dx));
        let ddx = self.median().unwrap_or(0.0);
        self.scratch.clear();
        for (r, zone) in self.zone.iter().enumerate() {
            if *zone != Zone::Para {
                continue;
            }
            let mid = (self.cy[r] + self.cy[r + 1]) / 2;
            let (a, b) = (mid.saturating_sub(1), (mid + 1).min(self.bh - 1));
            let du_dy = (self.u[b] - self.u[a]) / (b - a).max(1) as f64;
            for f in &self.fits[r * ncx..(r + 1) * ncx] {
                if f.ok {
                    self.scratch.push(f.dy * du_dy);
                }
            }
        }
        let ds = self.median().unwrap_or(0.0);
        self.ego.dphi = wrap_pi(self.ego.dphi + ddx * self.dphi);
        self.ego.scale += ds;
        if first {
            return;
        }
        // The last pass's residuals were measured before this correction: take it off the
        // cells' flows (their residual change stays as measured).
        let rows_off = self.first_periphery;
        for (ci, cell) in self.cells.iter_mut().enumerate() {
            let (r, c) = (rows_off + ci / ncx, ci % ncx);
            let f = &self.fits[r * ncx + c];
            let mid = (self.cy[r] + self.cy[r + 1]) / 2;
            let (a, b) = (mid.saturating_sub(1), (mid + 1).min(self.bh - 1));
            let du_dy = (self.u[b] - self.u[a]) / (b - a).max(1) as f64;
            let dy_ego = if du_dy > 0.0 { ds / du_dy } else { 0.0 };
            cell.change = f.change;
            cell.residual_change = f.residual;
            cell.moving = false;
            if f.ok {
                cell.dphi = ((f.dx - ddx) * self.dphi) as f32;
                cell.dtheta = ((f.dy - dy_ego) * self.dtheta[mid]) as f32;
            } else {
                cell.dphi = 0.0;
                cell.dtheta = 0.0;
            }
        }
    }

    /// Threshold, connected moving cells, events, the attention point. The threshold is
    /// per ring of cells: the residual left by resampling grows towards the rim (the
    /// lens and the view compress the periphery), and an object covers few cells of a ring.
    fn detect(&mut self) {
        let mut t = Instant::now();
        let ncx = self.cx.len() - 1;
        for r in 0..self.row_tau.len() {
            self.scratch.clear();
            let ring = &self.cells[r * ncx..(r + 1) * ncx];
            self.scratch
                .extend(ring.iter().map(|c| f64::from(c.residual_change)));
            let noise = self.median().unwrap_or(0.0);
            self.row_tau[r] = (self.config.threshold * noise)
                .max(self.config.min_change)
                .max(1e-6);
        }
        let mut moving = 0u64;
        for (i, cell) in self.cells.iter_mut().enumerate() {
            cell.moving = f64::from(cell.residual_change) > self.row_tau[i / ncx];
            moving += u64::from(cell.moving);
        }
        self.profile.moving_cells += moving;
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.row_tau);
        self.threshold = self.median().unwrap_or(0.0);
        let nrows = self.cells.len() / ncx;
        self.labels.iter_mut().for_each(|l| *l = 0);
        let mut next_member = 0;
        let mut label = 0u32;
        for seed in 0..self.cells.len() {
            if !self.cells[seed].moving || self.labels[seed] != 0 {
                continue;
            }
            label += 1;
            let start = next_member;
            self.stack.clear();
            self.stack.push(seed);
            self.labels[seed] = label;
            while let Some(i) = self.stack.pop() {
                self.members[next_member] = i;
                next_member += 1;
                let (r, c) = ((i / ncx) as isize, (i % ncx) as isize);
                for dr in -1..=1isize {
                    for dc in -1..=1isize {
                        let rr = r + dr;
                        if rr < 0 || rr >= nrows as isize || (dr == 0 && dc == 0) {
                            continue;
                        }
                        let cc = (c + dc).rem_euclid(ncx as isize);
                        let j = rr as usize * ncx + cc as usize;
                        if self.cells[j].moving && self.labels[j] == 0 {
                            self.labels[j] = label;
                            self.stack.push(j);
                        }
                    }
                }
            }
            self.add_event(start, next_member);
        }
        // Strongest first, the members' ranges along (a few events: insertion sort).
        for i in 1..self.events.len() {
            let mut j = i;
            while j > 0 && self.events[j - 1].score < self.events[j].score {
                self.events.swap(j - 1, j);
                self.event_members.swap(j - 1, j);
                j -= 1;
            }
        }
        self.profile.detect_ns += lap(&mut t);
        // The event's own flow, by block matching, for the events kept only (their
        // members' ranges sorted along with them).
        for e in 0..self.events.len() {
            let (start, end) = self.event_members[e];
            let (ft, fp) = self.event_flow(start, end);
            self.events[e].flow_theta = ft;
            self.events[e].flow_phi = fp;
        }
        self.attention = self.events.first().map(|e| AttentionPoint {
            theta: e.theta,
            phi: e.phi,
            score: e.score,
        });
        self.profile.flow_ns += lap(&mut t);
        self.profile.events += self.events.len() as u64;
    }

    /// Make an event of members[start..end] and keep it if it is among the strongest.
    fn add_event(&mut self, start: usize, end: usize) {
        let ncx = self.cx.len() - 1;
        let n = end - start;
        if n < self.config.min_cells {
            return;
        }
        self.profile.events_found += 1;
        let (mut sw, mut st, mut sc, mut ss, mut peak) = (0.0, 0.0, 0.0, 0.0, 0.0f64);
        for &i in &self.members[start..end] {
            let cell = &self.cells[i];
            let w = f64::from(cell.residual_change) / self.row_tau[i / ncx];
            sw += w;
            st += w * cell.theta;
            sc += w * cell.phi.cos();
            ss += w * cell.phi.sin();
            peak = peak.max(w);
        }
        let theta = st / sw;
        let phi = ss.atan2(sc);
        let (mut et, mut ep) = (0.0f64, 0.0f64);
        for &i in &self.members[start..end] {
            let cell = &self.cells[i];
            let r = self.first_periphery + i / ncx;
            let (ya, yb) = (self.cy[r], (self.cy[r + 1] - 1).min(self.bh - 1));
            let half_t = 0.5 * (self.theta[yb] - self.theta[ya]).abs();
            let c = i % ncx;
            let half_p = 0.5 * (self.cx[c + 1] - self.cx[c]) as f64 * self.dphi;
            et = et.max((cell.theta - theta).abs() + half_t);
            ep = ep.max(wrap_pi(cell.phi - phi).abs() + half_p);
        }
        let event = MotionEvent {
            theta,
            phi,
            extent_theta: et,
            extent_phi: ep.min(PI),
            flow_theta: 0.0,
            flow_phi: 0.0,
            cells: n,
            score: sw,
            confidence: (1.0 - 1.0 / peak).clamp(0.0, 1.0),
        };
        if self.events.len() < self.config.max_events {
            self.events.push(event);
            self.event_members.push((start, end));
        } else if let Some((weakest, _)) = self
            .events
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.score.total_cmp(&b.1.score))
        {
            if self.events[weakest].score < event.score {
                self.events[weakest] = event;
                self.event_members[weakest] = (start, end);
            }
        }
    }

    /// An event's residual flow (θ, φ per frame): block matching of the box around its
    /// cells (every row of cells it touches, the columns from its first to its last cell
    /// around the circle) against the previous frame moved by the ego-motion. The whole
    /// box, not cell by cell: a cell of a textured object sees a few pixels of a periodic
    /// or edge-only pattern whose best match can be off by a period or point backwards;
    /// the box holds the object in both frames, so its own displacement wins.
    ///
    /// Every row of the previous frame a displacement reads is warped once, `FLOW_PAD`
    /// columns wider on each side (a whole-column displacement is then an offset into
    /// it), so a cost is a sum of absolute differences of two buffers.
    fn event_flow(&mut self, start: usize, end: usize) -> (f64, f64) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only when the CPU has AVX2 (`Attention::new`).
            return unsafe { self.event_flow_avx2(start, end) };
        }
        self.event_flow_body(start, end)
    }

    /// [`Self::event_flow`] for AVX2 (the sums of absolute differences in eight lanes
    /// either way, and the closures it makes inherit the feature: the same result bit for
    /// bit, in one vector instead of two).
    ///
    /// # Safety
    /// The CPU supports AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn event_flow_avx2(&mut self, start: usize, end: usize) -> (f64, f64) {
        self.event_flow_body(start, end)
    }

    #[inline(always)]
    fn event_flow_body(&mut self, start: usize, end: usize) -> (f64, f64) {
        let (w, bh) = (self.w, self.bh);
        let Some(EventBox { xa, bw, ya, yb }) = self.event_box(start, end) else {
            return (0.0, 0.0);
        };
        let row_step = (yb - ya).div_ceil(FLOW_MAX_ROWS).max(1);
        let rows = (yb - ya).div_ceil(row_step);
        let shift = self.ego.dphi / self.dphi;
        let b = self.flow_radius() as isize;
        // Displacements up to b + 1 are read (the parabola's neighbours of the best).
        let pad = b as usize + 1;
        let pw = bw + 2 * pad;
        // The current frame's box, once (a copy with wrap: shift 0 on exact rows).
        let mut now = [[0.0f32; FLOW_MAX_W]; FLOW_MAX_ROWS];
        for (row, y) in now.iter_mut().zip((ya..yb).step_by(row_step)) {
            warp_range(&self.cur, w, bh, y as f32, 0.0, xa, &mut row[..bw]);
        }
        // The previous frame's rows, warped by the ego-motion and `pad` columns wider on
        // both sides: slot of band row yy in `flow_slot` (u32::MAX: not read, or outside
        // the band's image), its pixels at `flow_rows[slot · pw..]`, pixel j showing
        // prev(xa − pad + j − shift).
        let x_left = (xa as isize - pad as isize).rem_euclid(w as isize) as usize;
        let mut used = 0usize;
        for y in (ya..yb).step_by(row_step) {
            for dy in -(pad as isize)..=pad as isize {
                let yy = y as isize - dy;
                if yy < 0 || yy >= bh as isize {
                    continue;
                }
                let yy = yy as usize;
                if self.flow_slot[yy] != u32::MAX {
                    continue;
                }
                let ys = self.src_row[yy];
                if !(ys >= 0.0 && ys <= (bh - 1) as f32) {
                    continue;
                }
                let Some(out) = self.flow_rows.get_mut(used * pw..(used + 1) * pw) else {
                    continue;
                };
                warp_range(&self.prev, w, bh, ys, shift, x_left, out);
                self.flow_slot[yy] = used as u32;
                self.flow_touched.push(yy);
                used += 1;
            }
        }
        let (flow_rows, flow_slot) = (&self.flow_rows, &self.flow_slot);
        // The previous frame's row that box row `y` is compared with at `dy`, if warped.
        let then_row = |y: usize, dy: isize, off: usize| {
            let yy = usize::try_from(y as isize - dy).ok()?;
            let slot = *flow_slot.get(yy)?;
            if slot == u32::MAX {
                return None;
            }
            let at = slot as usize * pw + off;
            flow_rows.get(at..at + bw)
        };
        // Mean |now − then| over the rows compared; `None` as soon as the sum so far
        // shows it above `bound` (the sum only grows: every term is ≥ 0, and adding one
        // to a float never lowers it).
        let cost = |dx: isize, dy: isize, bound: f64| {
            let off = (pad as isize - dx) as usize;
            let box_rows = || (ya..yb).step_by(row_step);
            let n = box_rows()
                .filter(|&y| then_row(y, dy, off).is_some())
                .count()
                * bw;
            if n * 2 < rows * bw {
                return Some(f64::INFINITY);
            }
            // Above this sum, acc / n > bound whatever the rounding.
            let stop = bound * n as f64 * (1.0 + 1e-9);
            let mut acc = 0.0f32;
            for (now, y) in now.iter().zip(box_rows()) {
                let Some(then) = then_row(y, dy, off) else {
                    continue;
                };
                acc += sad(&now[..bw], then);
                if f64::from(acc) > stop {
                    return None;
                }
            }
            Some(f64::from(acc) / n as f64)
        };
        let mid = ((ya + yb) / 2).min(bh - 1);
        let flow = search_flow(b, &mut self.flow_costs, cost).map_or((0.0, 0.0), |(fx, fy)| {
            (fy * self.dtheta[mid], fx * self.dphi)
        });
        for yy in self.flow_touched.drain(..) {
            if let Some(s) = self.flow_slot.get_mut(yy) {
                *s = u32::MAX;
            }
        }
        flow
    }

    /// The box around an event's cells: every row of cells it touches, the columns from
    /// its first to its last cell around the circle, at most [`FLOW_MAX_W`] wide (centred);
    /// `None` for an empty one.
    fn event_box(&self, start: usize, end: usize) -> Option<EventBox> {
        let ncx = self.cx.len() - 1;
        let w = self.w;
        let first = *self.members.get(start)?;
        let c_ref = (first % ncx) as isize;
        let half = (ncx / 2) as isize;
        let (mut dmin, mut dmax) = (0isize, 0isize);
        let (mut ya, mut yb) = (usize::MAX, 0usize);
        for &i in self.members.get(start..end)? {
            let r = self.first_periphery + i / ncx;
            ya = ya.min(self.cy[r]);
            yb = yb.max(self.cy[r + 1]);
            let d = ((i % ncx) as isize - c_ref + half).rem_euclid(ncx as isize) - half;
            dmin = dmin.min(d);
            dmax = dmax.max(d);
        }
        let c_first = (c_ref + dmin).rem_euclid(ncx as isize) as usize;
        let mut xa = self.cx[c_first];
        let mut bw: usize = (dmin..=dmax)
            .map(|d| {
                let c = (c_ref + d).rem_euclid(ncx as isize) as usize;
                self.cx[c + 1] - self.cx[c]
            })
            .sum();
        if bw > FLOW_MAX_W {
            xa = (xa + (bw - FLOW_MAX_W) / 2) % w;
            bw = FLOW_MAX_W;
        }
        let bw = bw.min(w);
        (ya < yb && bw > 0).then_some(EventBox { xa, bw, ya, yb })
    }

    /// The block-matching search radius in working pixels.
    fn flow_radius(&self) -> usize {
        (self.config.search_px / self.k1).max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::remap::ImageRef;

    /// A deterministic texture value of band pixel (x, y).
    fn tex(x: f64, y: f64) -> f64 {
        128.0 + 70.0 * (x * 0.37).sin() * (y * 0.23).cos() + 40.0 * (x * 0.11 + y * 0.31).sin()
    }

    fn rng(state: &mut u64) -> f32 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 40) as f32 / (1u64 << 24) as f32 * 255.0
    }

    #[test]
    fn sad_is_the_sum_of_absolute_differences_at_every_length() {
        let mut s = 7u64;
        for n in 0..40 {
            let a: Vec<f32> = (0..n).map(|_| rng(&mut s)).collect();
            let b: Vec<f32> = (0..n + 3).map(|_| rng(&mut s)).collect();
            let naive: f64 = a
                .iter()
                .zip(&b)
                .map(|(p, q)| f64::from((p - q).abs()))
                .sum();
            let got = f64::from(sad(&a, &b));
            assert!(
                (got - naive).abs() <= 1e-4 * naive.max(1.0),
                "n {n}: {got} vs {naive}"
            );
        }
    }

    /// The AVX2 builds of the cell pass and of block matching give the plain builds'
    /// output bit for bit: every cell, fit and event (with its flow) of frames with a
    /// moved box (on a CPU without AVX2 both runs are the plain build, and the test says
    /// nothing).
    #[test]
    fn the_avx2_cell_pass_gives_the_plain_one_bit_for_bit() {
        let (w, h) = (256, 128);
        let grid = PolarGrid::pinhole(w, h, 60f64.to_radians()).unwrap();
        let mut fast = Attention::new(grid.clone(), &AttentionConfig::default()).unwrap();
        let mut plain = Attention::new(grid, &AttentionConfig::default()).unwrap();
        plain.avx2 = false;
        let frames = [
            frame(w, h, None),
            frame(w, h, Some((2.0, 1.0))),
            frame(w, h, Some((-1.5, 2.5))),
            frame(w, h, Some((0.5, -2.0))),
        ];
        let mut events = 0;
        for f in &frames {
            let img = ImageRef::packed(f, w, h, PixelKind::Gray8).unwrap();
            let a = fast.process(&img).unwrap();
            let (a_cells, a_events, a_ego) = (a.cells.to_vec(), a.events.to_vec(), a.ego);
            let b = plain.process(&img).unwrap();
            assert_eq!(a_ego, b.ego);
            assert_eq!(a_events, b.events);
            for (x, y) in a_cells.iter().zip(b.cells) {
                assert_eq!(
                    [x.change, x.residual_change, x.dtheta, x.dphi].map(f32::to_bits),
                    [y.change, y.residual_change, y.dtheta, y.dphi].map(f32::to_bits)
                );
            }
            events += b.events.len();
        }
        assert!(events > 0, "the moved box raises events");
        for (x, y) in fast.fits.iter().zip(&plain.fits) {
            assert_eq!(
                (x.dx.to_bits(), x.dy.to_bits(), x.ok),
                (y.dx.to_bits(), y.dy.to_bits(), y.ok)
            );
        }
    }

    /// The search with costs that stop early at the bound finds what it finds with every
    /// cost exact: random cost surfaces (sums of non-negative terms, as block matching's
    /// are), ties included, every radius 1–8.
    #[test]
    fn block_matching_search_stopping_at_the_bound_finds_what_exact_costs_find() {
        let mut s = 99u64;
        let mut stopped = 0usize;
        for trial in 0..400 {
            let b = 1 + trial % 8;
            let side = 2 * b + 3;
            // Terms of every displacement's sum; coarse values make ties common.
            let terms: Vec<Vec<f32>> = (0..side * side)
                .map(|_| (0..12).map(|_| (rng(&mut s) / 32.0).floor()).collect())
                .collect();
            let at = |dx: isize, dy: isize| {
                let i = (dy + b as isize + 1) * side as isize + dx + b as isize + 1;
                &terms[i as usize]
            };
            let exact = |dx: isize, dy: isize| {
                let t = at(dx, dy);
                f64::from(t.iter().sum::<f32>()) / t.len() as f64
            };
            let mut asked = 0usize;
            let bounded = |dx: isize, dy: isize, bound: f64| {
                asked += 1;
                let t = at(dx, dy);
                let stop = bound * t.len() as f64 * (1.0 + 1e-9);
                let mut acc = 0.0f32;
                for v in t {
                    acc += v;
                    if f64::from(acc) > stop {
                        stopped += 1;
                        return None;
                    }
                }
                Some(f64::from(acc) / t.len() as f64)
            };
            let mut memo = vec![0.0; side * side];
            let want = search_flow(b as isize, &mut memo, |dx, dy, _| Some(exact(dx, dy)));
            let got = search_flow(b as isize, &mut memo, bounded);
            assert_eq!(got, want, "trial {trial}, radius {b}");
            assert!(asked > 0);
        }
        assert!(stopped > 1000, "costs stop early: {stopped}");
    }

    /// A textured pinhole-grid frame; with `moved`, the box of rows 70..100 and columns
    /// 40..80 shows the texture `moved` (columns, rows) further on.
    fn frame(w: usize, h: usize, moved: Option<(f64, f64)>) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let inside = (40.0..80.0).contains(&x) && (70.0..100.0).contains(&y);
                let (dx, dy) = moved.filter(|_| inside).unwrap_or((0.0, 0.0));
                tex(x - dx, y - dy).round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn block_matching_on_shared_rows_gives_the_flow_of_warping_every_cost_again() {
        let (w, h) = (256, 128);
        for moved in [(2.0, 1.0), (-3.0, 2.0), (1.0, -2.0)] {
            let grid = PolarGrid::pinhole(w, h, 60f64.to_radians()).unwrap();
            let mut stage = Attention::new(grid, &AttentionConfig::default()).unwrap();
            let a = frame(w, h, None);
            let b = frame(w, h, Some(moved));
            stage
                .process(&ImageRef::packed(&a, w, h, PixelKind::Gray8).unwrap())
                .unwrap();
            let events = stage
                .process(&ImageRef::packed(&b, w, h, PixelKind::Gray8).unwrap())
                .unwrap()
                .events
                .len();
            assert!(events > 0, "the moved box is an event ({moved:?})");
            for e in 0..events {
                let (start, end) = stage.event_members[e];
                let (ft, fp) = event_flow_reference(&stage, start, end);
                let ev = stage.events[e];
                assert!(
                    (ev.flow_theta - ft).abs() < 1e-6 && (ev.flow_phi - fp).abs() < 1e-6,
                    "{moved:?}, event {e}: ({}, {}) against ({ft}, {fp})",
                    ev.flow_theta,
                    ev.flow_phi
                );
            }
            // The strongest event moves the way the box did.
            let ev = stage.events[0];
            assert!(ev.flow_phi * moved.0 > 0.0, "{moved:?}: {ev:?}");
            assert!(ev.flow_theta * moved.1 > 0.0, "{moved:?}: {ev:?}");
        }
    }

    /// The block matching as it was before the warped rows were shared: every cost warps
    /// its rows of the previous frame again (the same box and search).
    fn event_flow_reference(st: &Attention, start: usize, end: usize) -> (f64, f64) {
        let (w, bh) = (st.w, st.bh);
        let Some(EventBox { xa, bw, ya, yb }) = st.event_box(start, end) else {
            return (0.0, 0.0);
        };
        let row_step = (yb - ya).div_ceil(FLOW_MAX_ROWS).max(1);
        let rows = (yb - ya).div_ceil(row_step);
        let shift = st.ego.dphi / st.dphi;
        let b = st.flow_radius() as isize;
        let mut now = [[0.0f32; FLOW_MAX_W]; FLOW_MAX_ROWS];
        for (row, y) in now.iter_mut().zip((ya..yb).step_by(row_step)) {
            warp_range(&st.cur, w, bh, y as f32, 0.0, xa, &mut row[..bw]);
        }
        let mut then = [0.0f32; FLOW_MAX_W];
        let mut cost = |dx: isize, dy: isize| {
            let (mut acc, mut n) = (0.0f32, 0usize);
            for (now, y) in now.iter().zip((ya..yb).step_by(row_step)) {
                let yy = y as isize - dy;
                if yy < 0 || yy >= bh as isize {
                    continue;
                }
                let ys = st.src_row[yy as usize];
                if !(ys >= 0.0 && ys <= (bh - 1) as f32) {
                    continue;
                }
                let shifted = shift + dx as f64;
                warp_range(&st.prev, w, bh, ys, shifted, xa, &mut then[..bw]);
                acc += now[..bw]
                    .iter()
                    .zip(&then[..bw])
                    .map(|(a, b)| (a - b).abs())
                    .sum::<f32>();
                n += bw;
            }
            if n * 2 < rows * bw {
                f64::INFINITY
            } else {
                f64::from(acc) / n as f64
            }
        };
        let mut memo = vec![f64::NAN; ((2 * b + 3) * (2 * b + 3)) as usize];
        let mid = ((ya + yb) / 2).min(bh - 1);
        search_flow(b, &mut memo, |dx, dy, _| Some(cost(dx, dy)))
            .map_or((0.0, 0.0), |(fx, fy)| (fy * st.dtheta[mid], fx * st.dphi))
    }
}
