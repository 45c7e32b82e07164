//! The AdWAF views: from a [`ViewSpec`] and an input [`Projector`] (a calibrated WAF
//! camera, or any lens), the output→input map of every view, its LUT and its kernels.
//!
//! The chain for one output pixel: output position → AdWAF image height `r` and azimuth
//! `φ` (each view has its own layout of `(r, φ)`) → incident angle `θ` from the AdWAF
//! inverse → input position from the input lens (`r_in = a0 θ³ + a1 θ² + a2 θ` for a WAF
//! lens, then `rmax_px` and the optical centre). Any [`RadialLens`] can be the output
//! (the `Whole` view's `lens`) and any [`Projector`] the input.
//!
//! | view | output pixel `(x, y)` | size (defaults: the AdWAF image's own density) |
//! |---|---|---|
//! | whole | `r = |(x, y) − centre| / R`, `φ = atan2` | `2⌈R r(θmax)⌉` square |
//! | fovea | planar: `tan θ = |(x, y) − centre| / (S/2) · tan θ0` | `S = 2 round(R r0)` |
//! | para-fovea | `r = r0 + y/rings · (r1 − r0)`, `φ = 2π x / sectors` | `R (r1 − r0)` × `2π R c1 K` |
//! | polar | `r = y/rings · r(θmax)`, `φ = 2π x / sectors` | `R r(θmax)` × para-fovea's sectors |
//! | rf | ring `⌊y⌋`, RF `⌊x⌋` of a log-polar chip grid | rings × N0 |
//!
//! Rows grow outwards and columns with φ (from +x towards +y), so scaling the scene by α
//! shifts the para-fovea down by `ln α / Δ` rows and a rotation shifts it sideways.
//!
//! This module does no I/O: configuration arrives as text ([`parse_config`]).
//!
//! ```
//! use fovea::calib::Calibration;
//! use fovea::remap::{Image, InputLayout, Interp, PixelKind};
//! use fovea::view::{View, ViewKind, ViewSpec};
//!
//! let calib = Calibration::from_ron(
//!     "Calibration(width: 640, height: 480, cx: 320.0, cy: 240.0, rmax_px: 235.0,
//!                  theta_max_deg: 60.0, a: (0.2646, -1.2751, 2.0))",
//!     "inline".as_ref(),
//! )?;
//! let camera = calib.camera();
//! let frame = Image::new(640, 480, PixelKind::Gray8)?; // a frame from the camera
//!
//! // Once: the view, its LUT and the kernel's plan.
//! let view = View::new(&ViewSpec::new(ViewKind::ParaFovea { rings: None, sectors: None }), &camera)?;
//! let lut = view.lut()?;
//! let plan = view.remapper(&lut, Interp::FIXED, InputLayout::of(&frame.as_ref()), [0; 3])?;
//!
//! // Every frame: no allocation, the caller's buffer.
//! let mut out = Image::new(view.width(), view.height(), PixelKind::Gray8)?;
//! plan.run(&frame.as_ref(), &mut out.as_mut())?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod camera;
pub mod scene;
mod spec;

pub use camera::{Camera, PlanarTarget, Projector};
pub use spec::{AdWafParams, ViewConfig, ViewKind, ViewSpec};

use crate::model::{AdWaf, Lens, ModelError, RadialLens, RfGrid};
use crate::remap::reference::{bilinear_f64, Accumulator};
use crate::remap::{
    AreaBuilder, AreaPlan, Image, ImageRef, InputLayout, Interp, Lut, RemapError, Remapper,
};
use std::f64::consts::TAU;

/// Why a view could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ViewError {
    /// The view's lens parameters are invalid (the model's error is the `source()`, not
    /// repeated here: print with [`crate::error::Chain`] or anyhow's `{:#}`).
    #[error("view '{view}'")]
    Model {
        /// The view's name.
        view: String,
        /// What is wrong.
        #[source]
        source: ModelError,
    },
    /// The LUT or plan could not be built (size, memory); the remap error is the
    /// `source()`, not repeated here.
    #[error("view '{view}'")]
    Remap {
        /// The view's name.
        view: String,
        /// What is wrong.
        #[source]
        source: RemapError,
    },
    /// A size field that is zero or too large.
    #[error(
        "view '{view}': {field} = {} is invalid: {constraint}",
        crate::model::fmt_number(*value)
    )]
    InvalidSize {
        /// The view's name.
        view: String,
        /// Field name.
        field: &'static str,
        /// Value.
        value: f64,
        /// What it must satisfy.
        constraint: &'static str,
    },
    /// A view larger than [`MAX_VIEW_PIXELS`].
    #[error(
        "view '{view}' would be {width}×{height} = {} pixels, more than the {MAX_VIEW_PIXELS} \
         a view may have (about 24 bytes of LUT and plan each); give it explicit smaller \
         sizes or a smaller rmax_px",
        *width as u64 * *height as u64
    )]
    TooLarge {
        /// The view's name.
        view: String,
        /// Width it would have.
        width: usize,
        /// Height it would have.
        height: usize,
    },
    /// A view set larger than [`MAX_VIEW_SET_PIXELS`] or [`MAX_VIEWS`].
    #[error(
        "the view set has {views} views of {pixels} pixels in all; at most {MAX_VIEWS} views \
         of {MAX_VIEW_SET_PIXELS} pixels in all are accepted (each pixel costs about 24 bytes \
         of LUT and plan): drop or shrink views"
    )]
    SetTooLarge {
        /// Views in the set.
        views: usize,
        /// Their pixels in all.
        pixels: u64,
    },
    /// Two views of a set with the same name (their outputs would overwrite each other).
    #[error(
        "views {first} and {second} are both named '{name}': names must be unique (give one \
         a `name`)"
    )]
    DuplicateName {
        /// The name.
        name: String,
        /// 1-based position of the first.
        first: usize,
        /// 1-based position of the second.
        second: usize,
    },
    /// A name that cannot be an output file name.
    #[error(
        "view name {name:?} is not allowed: a name is 1 to 64 letters, digits, '_', '-' or \
         '.', not starting with '.' (it becomes a file name)"
    )]
    BadName {
        /// The name.
        name: String,
    },
    /// The configuration text is not a valid `ViewConfig`.
    #[error("line {line}, column {column}: {message}")]
    Parse {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser expected.
        message: String,
    },
}

/// Most output pixels one view may have: 2²⁴ (16.8 Mpx, e.g. 4096 × 4096), about 400 MB
/// of LUT and kernel plan. Checked from the spec, before anything is allocated.
pub const MAX_VIEW_PIXELS: u64 = 1 << 24;

/// Most output pixels a view set may have in all: 2²⁶ (67 Mpx), about 1.6 GB of LUTs and
/// plans.
pub const MAX_VIEW_SET_PIXELS: u64 = 1 << 26;

/// Most views in a set.
pub const MAX_VIEWS: usize = 64;

/// Parse a `ViewConfig` from RON text (unknown fields are errors with a position) and
/// [validate](ViewConfig::validate) it.
pub fn parse_config(text: &str) -> Result<ViewConfig, ViewError> {
    let config: ViewConfig = ron::from_str(text).map_err(|e| ViewError::Parse {
        line: e.position.line,
        column: e.position.col,
        message: e.code.to_string(),
    })?;
    config.validate()?;
    Ok(config)
}

impl ViewSpec {
    /// The output size `(width, height)` this spec gives, computed without allocating;
    /// an error for an invalid spec or one beyond [`MAX_VIEW_PIXELS`].
    pub fn output_size(&self) -> Result<(usize, usize), ViewError> {
        let (_, w, h, _) = layout(self)?;
        Ok((w, h))
    }
}

impl ViewConfig {
    /// Check the set before anything is built: every view valid and within
    /// [`MAX_VIEW_PIXELS`], names unique and usable as file names, at most [`MAX_VIEWS`]
    /// views and [`MAX_VIEW_SET_PIXELS`] pixels in all.
    pub fn validate(&self) -> Result<(), ViewError> {
        let mut pixels: u64 = 0;
        for (i, spec) in self.views.iter().enumerate() {
            let name = spec.name();
            let ok = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
            if name.is_empty() || name.len() > 64 || name.starts_with('.') || !name.chars().all(ok)
            {
                return Err(ViewError::BadName {
                    name: name.to_string(),
                });
            }
            if let Some(j) = self.views[..i].iter().position(|v| v.name() == name) {
                return Err(ViewError::DuplicateName {
                    name: name.to_string(),
                    first: j + 1,
                    second: i + 1,
                });
            }
            let (w, h) = spec.output_size()?;
            pixels = pixels.saturating_add(w as u64 * h as u64);
        }
        if self.views.len() > MAX_VIEWS || pixels > MAX_VIEW_SET_PIXELS {
            return Err(ViewError::SetTooLarge {
                views: self.views.len(),
                pixels,
            });
        }
        Ok(())
    }
}

/// The per-view layout of `(r, φ)` over the output image.
#[derive(Debug, Clone)]
enum Geometry {
    Whole {
        lens: Lens,
        radius: f64,
        centre: f64,
    },
    Fovea {
        tan_theta0: f64,
        half: f64,
    },
    Band {
        model: AdWaf,
        r_start: f64,
        r_end: f64,
        rings: f64,
        sectors: f64,
    },
    Rf {
        grid: RfGrid,
        chip: AdWaf,
        tan_max: f64,
    },
}

/// A view bound to its input: size, output→input map, LUT and kernels.
#[derive(Debug)]
pub struct View<'a> {
    name: String,
    width: usize,
    height: usize,
    geometry: Geometry,
    input: &'a dyn Projector,
}

const MAX_VIEW_SIDE: f64 = crate::remap::MAX_SIDE as f64;

fn size_field(view: &str, field: &'static str, value: f64) -> Result<usize, ViewError> {
    let v = value.round();
    if v.is_finite() && (1.0..=MAX_VIEW_SIDE).contains(&v) {
        Ok(v as usize)
    } else {
        Err(ViewError::InvalidSize {
            view: view.to_string(),
            field,
            value,
            constraint: "sizes must be between 1 and 65536 pixels",
        })
    }
}

/// A view's name, size and `(r, φ)` layout: everything but its input, so sizes are known
/// before anything is allocated.
fn layout(spec: &ViewSpec) -> Result<(String, usize, usize, Geometry), ViewError> {
    let name = spec.name().to_string();
    let model_err = |source| ViewError::Model {
        view: name.clone(),
        source,
    };
    let adwaf = spec.adwaf.model().map_err(model_err)?;
    let big_r = spec.adwaf.rmax_px;
    if !(big_r.is_finite() && big_r > 0.0 && big_r <= MAX_VIEW_SIDE / 2.0) {
        return Err(ViewError::InvalidSize {
            view: name,
            field: "rmax_px",
            value: big_r,
            constraint: "the AdWAF radius must be > 0 and ≤ 32768 pixels",
        });
    }
    let [r0, r1, _, r_max] = adwaf.boundary_heights();
    let [theta0, ..] = adwaf.boundaries();
    let default_sectors = TAU * big_r * adwaf.c()[1] * adwaf.k();
    let opt = |v: Option<u32>, default: f64| v.map_or(default, f64::from);
    let (width, height, geometry) = match &spec.kind {
        ViewKind::Whole { lens } => {
            let lens = match lens {
                Some(l) => l.build().map_err(model_err)?,
                None => Lens::AdWaf(adwaf.clone()),
            };
            let side = 2 * size_field(&name, "radius", (big_r * lens.r_max() - 1e-6).ceil())?;
            (
                side,
                side,
                Geometry::Whole {
                    lens,
                    radius: big_r,
                    centre: side as f64 / 2.0,
                },
            )
        }
        ViewKind::Fovea { size } => {
            let s = size_field(&name, "size", opt(*size, 2.0 * (big_r * r0).round()))?;
            (
                s,
                s,
                Geometry::Fovea {
                    tan_theta0: theta0.tan(),
                    half: s as f64 / 2.0,
                },
            )
        }
        ViewKind::ParaFovea { rings, sectors } => {
            let h = size_field(&name, "rings", opt(*rings, big_r * (r1 - r0)))?;
            let w = size_field(&name, "sectors", opt(*sectors, default_sectors))?;
            (
                w,
                h,
                Geometry::Band {
                    model: adwaf.clone(),
                    r_start: r0,
                    r_end: r1,
                    rings: h as f64,
                    sectors: w as f64,
                },
            )
        }
        ViewKind::Polar { rings, sectors } => {
            let h = size_field(&name, "rings", opt(*rings, big_r * r_max))?;
            let w = size_field(&name, "sectors", opt(*sectors, default_sectors))?;
            (
                w,
                h,
                Geometry::Band {
                    model: adwaf.clone(),
                    r_start: 0.0,
                    r_end: r_max,
                    rings: h as f64,
                    sectors: w as f64,
                },
            )
        }
        ViewKind::Rf { layout, n0 } => {
            let [_, _, _, theta_max] = adwaf.boundaries();
            let grid = RfGrid::new(*layout, *n0 as usize, theta0, theta_max).map_err(model_err)?;
            let chip = grid.model().map_err(model_err)?;
            let h = size_field(&name, "rings", grid.rings.len() as f64)?;
            let w = size_field(&name, "n0", f64::from(*n0))?;
            (
                w,
                h,
                Geometry::Rf {
                    grid,
                    chip,
                    tan_max: theta_max.tan(),
                },
            )
        }
    };
    if width as u64 * height as u64 > MAX_VIEW_PIXELS {
        return Err(ViewError::TooLarge {
            view: name,
            width,
            height,
        });
    }
    Ok((name, width, height, geometry))
}

impl<'a> View<'a> {
    /// Bind `spec` to `input` (the image the view is sampled from).
    pub fn new(spec: &ViewSpec, input: &'a dyn Projector) -> Result<View<'a>, ViewError> {
        let (name, width, height, geometry) = layout(spec)?;
        Ok(View {
            name,
            width,
            height,
            geometry,
            input,
        })
    }

    /// The view's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Output width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Output height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The ray `(θ, φ)` shown at output position `(x, y)` (image frame), or `None` where
    /// the view shows nothing.
    pub fn ray(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        match &self.geometry {
            Geometry::Whole {
                lens,
                radius,
                centre,
            } => {
                let (dx, dy) = (x - centre, y - centre);
                let theta = lens.theta(dx.hypot(dy) / radius).ok()?;
                Some((theta, dy.atan2(dx)))
            }
            Geometry::Fovea { tan_theta0, half } => {
                let (dx, dy) = (x - half, y - half);
                let t = dx.hypot(dy) / half * tan_theta0;
                Some((t.atan(), dy.atan2(dx)))
            }
            Geometry::Band {
                model,
                r_start,
                r_end,
                rings,
                sectors,
            } => {
                if !(0.0..=*rings).contains(&y) {
                    return None;
                }
                let r = r_start + y / rings * (r_end - r_start);
                let theta = model.theta(r.min(model.r_max())).ok()?;
                Some((theta, TAU * x / sectors))
            }
            Geometry::Rf { grid, chip, .. } => {
                if y < 0.0 {
                    return None;
                }
                let ring = grid.rings.get(y as usize)?;
                if !(0.0..ring.count as f64).contains(&x) {
                    return None;
                }
                let phi = (x - 0.5 + ring.phase) * TAU / ring.count as f64;
                let r = (y / grid.rmax).min(chip.r_max());
                Some((chip.theta(r).ok()?, phi))
            }
        }
    }

    /// Where the ray `(θ, φ)` appears in the view (image frame), if it does: the forward
    /// map, for tests and overlays. For the RF view, the centre of the RF that sees it.
    pub fn position(&self, theta: f64, phi: f64) -> Option<[f64; 2]> {
        let phi = phi.rem_euclid(TAU);
        match &self.geometry {
            Geometry::Whole {
                lens,
                radius,
                centre,
            } => {
                let r = lens.r(theta).ok()? * radius;
                Some([centre + r * phi.cos(), centre + r * phi.sin()])
            }
            Geometry::Fovea { tan_theta0, half } => {
                let t = theta.tan() / tan_theta0 * half;
                Some([half + t * phi.cos(), half + t * phi.sin()])
            }
            Geometry::Band {
                model,
                r_start,
                r_end,
                rings,
                sectors,
            } => {
                let r = model.r(theta).ok()?;
                let y = (r - r_start) / (r_end - r_start) * rings;
                (0.0..=*rings)
                    .contains(&y)
                    .then_some([phi / TAU * sectors, y])
            }
            Geometry::Rf { .. } => {
                let (ring, j) = self.rf_index(theta, phi)?;
                Some([j as f64 + 0.5, ring as f64 + 0.5])
            }
        }
    }

    /// The RF (ring, index on the ring) that sees the ray `(θ, φ)`; RF views only.
    fn rf_index(&self, theta: f64, phi: f64) -> Option<(usize, usize)> {
        let Geometry::Rf { grid, tan_max, .. } = &self.geometry else {
            return None;
        };
        let h = theta.tan() / tan_max;
        let k = grid.rings.partition_point(|r| r.h_outer <= h);
        let ring = grid.rings.get(k)?;
        if h < ring.h_inner {
            return None;
        }
        let n = ring.count as f64;
        let j = (phi.rem_euclid(TAU) / TAU * n - ring.phase + 0.5).floor();
        Some((k, (j.rem_euclid(n) as usize).min(ring.count - 1)))
    }

    /// The input position shown at output position `(x, y)`: the view's map.
    pub fn input_from_output(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let (theta, phi) = self.ray(x, y)?;
        self.input.position_of_ray(theta, phi)
    }

    /// Build the LUT (every output pixel's input position).
    pub fn lut(&self) -> Result<Lut, ViewError> {
        let (iw, ih) = self.input.size();
        Lut::build(self.width, self.height, iw, ih, |x, y| {
            self.input_from_output(x, y)
        })
        .map_err(|source| self.remap_err(source))
    }

    pub(crate) fn remap_err(&self, source: RemapError) -> ViewError {
        ViewError::Remap {
            view: self.name.clone(),
            source,
        }
    }

    /// Build the kernel plan of `interp` from `lut` (this view's LUT) for frames of
    /// layout `input`. For the RF view, `Area` averages every RF's whole footprint.
    pub fn remapper(
        &self,
        lut: &Lut,
        interp: Interp,
        input: InputLayout,
        fill: [u8; 3],
    ) -> Result<Remapper, ViewError> {
        if let (Interp::Area, Geometry::Rf { .. }) = (interp, &self.geometry) {
            return self
                .rf_area(input, fill)
                .map(|p| Remapper::Area(Box::new(p)))
                .map_err(|e| self.remap_err(e));
        }
        Remapper::new(
            lut,
            &|x, y| self.input_from_output(x, y),
            interp,
            input,
            fill,
        )
        .map_err(|e| self.remap_err(e))
    }

    /// The RF plan: every input pixel whose centre an RF's footprint contains, equally
    /// weighted; an RF that contains no pixel centre (smaller than a pixel) is a 4 × 4
    /// grid of bilinear samples over its footprint.
    fn rf_area(&self, input: InputLayout, fill: [u8; 3]) -> Result<AreaPlan, RemapError> {
        let (w, h) = (self.width, self.height);
        let n_out = w * h;
        // Which RF each input pixel centre falls in (counting sort by RF).
        let mut owner = crate::remap::try_vec("RF plan", input.width * input.height, u32::MAX)?;
        let mut count = crate::remap::try_vec("RF plan", n_out + 1, 0u32)?;
        for y in 0..input.height {
            for x in 0..input.width {
                let Some((theta, phi)) = self.input.ray_at(x as f64 + 0.5, y as f64 + 0.5) else {
                    continue;
                };
                if let Some((ring, j)) = self.rf_index(theta, phi) {
                    let o = ring * w + j;
                    owner[y * input.width + x] = o as u32;
                    count[o + 1] += 1;
                }
            }
        }
        for k in 0..n_out {
            count[k + 1] += count[k];
        }
        let mut next = count.clone();
        let mut members = crate::remap::try_vec("RF plan", count[n_out] as usize, 0u32)?;
        for (p, &o) in owner.iter().enumerate() {
            if o != u32::MAX {
                let slot = &mut next[o as usize];
                members[*slot as usize] = p as u32;
                *slot += 1;
            }
        }
        drop(owner);
        let mut b = AreaBuilder::new(input, w, h, fill)?;
        for o in 0..n_out {
            let ps = &members[count[o] as usize..count[o + 1] as usize];
            if ps.is_empty() {
                let (i, j) = ((o % w) as f64, (o / w) as f64);
                for a in 0..4 {
                    for c in 0..4 {
                        let x = i + (c as f64 + 0.5) / 4.0;
                        let y = j + (a as f64 + 0.5) / 4.0;
                        if let Some([u, v]) = self.input_from_output(x, y) {
                            b.add_bilinear(u, v, 1.0);
                        }
                    }
                }
            } else {
                for &p in ps {
                    let p = p as usize;
                    b.add_pixel((p % input.width) as i64, (p / input.width) as i64, 1.0);
                }
            }
            b.finish_pixel(o)?;
        }
        b.build()
    }

    /// The `f64` reference image of this view of `src` and the mask of pixels it shows:
    /// the footprint mean of the bilinear input (see [`crate::remap::reference`]). For the
    /// RF view, the mean over each RF's footprint sampled 3 × 3 per input pixel.
    pub fn reference(
        &self,
        src: &ImageRef<'_>,
        lut: &Lut,
        fill: [u8; 3],
    ) -> Result<(Image, Vec<bool>), ViewError> {
        let err = |e| self.remap_err(e);
        if !matches!(self.geometry, Geometry::Rf { .. }) {
            return crate::remap::reference::render(
                src,
                lut,
                &|x, y| self.input_from_output(x, y),
                fill,
            )
            .map_err(err);
        }
        let mut acc = Accumulator::new(self.width, self.height, src.kind()).map_err(err)?;
        let mut v = [0.0f64; 3];
        const N: usize = 3;
        for y in 0..src.height() {
            for x in 0..src.width() {
                for a in 0..N {
                    for c in 0..N {
                        let u = x as f64 + (c as f64 + 0.5) / N as f64;
                        let vv = y as f64 + (a as f64 + 0.5) / N as f64;
                        let Some((theta, phi)) = self.input.ray_at(u, vv) else {
                            continue;
                        };
                        if let Some((ring, j)) = self.rf_index(theta, phi) {
                            bilinear_f64(src, u, vv, fill, &mut v);
                            acc.add(ring * self.width + j, &v, 1.0);
                        }
                    }
                }
            }
        }
        Ok(acc.finish(fill))
    }

    /// For an RF view, a LUT that draws its chip image as a retina: a `2·radius` square
    /// in fish-eye layout (distance from the centre ∝ θ), each pixel showing the RF that
    /// sees that ray. Apply it to the chip image with the nearest kernel. `None` for
    /// other views.
    pub fn rf_retina_lut(&self, radius: usize) -> Option<Result<Lut, ViewError>> {
        let Geometry::Rf { grid, .. } = &self.geometry else {
            return None;
        };
        let side = 2 * radius.clamp(1, crate::remap::MAX_SIDE / 2);
        let c = side as f64 / 2.0;
        let theta_max = grid.theta_max;
        Some(
            Lut::build(side, side, self.width, self.height, |x, y| {
                let (dx, dy) = (x - c, y - c);
                let theta = dx.hypot(dy) / c * theta_max;
                if theta > theta_max {
                    return None;
                }
                self.position(theta, dy.atan2(dx))
            })
            .map_err(|e| self.remap_err(e)),
        )
    }

    /// The RF grid of an RF view.
    pub fn rf_grid(&self) -> Option<&RfGrid> {
        match &self.geometry {
            Geometry::Rf { grid, .. } => Some(grid),
            _ => None,
        }
    }
}
