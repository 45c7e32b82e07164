//! [`PolarGrid`]: the (ring, sector) layout of a view the attention stage reads — which
//! incident angle θ every row shows and which azimuth φ every column.

use super::AttentionError;
use crate::remap::Lut;
use crate::view::{Projector, View};
use std::f64::consts::TAU;

/// How a grid's rows map to incident angles.
#[derive(Debug, Clone, PartialEq)]
enum Radial {
    /// Taken from a view, one θ per row centre (NaN for a row the stage cannot use).
    Table,
    /// The pinhole's polar image: row `y` shows `tan θ = y / rings · tan θmax`.
    Pinhole {
        /// tan θmax.
        tan_max: f64,
    },
}

/// A polar-layout image: rows are rings of growing incident angle θ, columns are sectors
/// of azimuth φ evenly spaced around the axis (φ from +x towards +y). The AdWAF `Polar`
/// view, an `Rf` chip view (its peripheral rings) and the pinhole comparison grid of
/// [`PolarGrid::pinhole`] all are one.
#[derive(Debug, Clone, PartialEq)]
pub struct PolarGrid {
    width: usize,
    height: usize,
    /// θ of every row's centre, radians; NaN where the row is not a full ring.
    theta: Vec<f64>,
    /// φ of column 0's centre on every row, radians.
    phi0: Vec<f64>,
    /// Azimuth step between columns, radians (`2π / width`).
    dphi: f64,
    radial: Radial,
}

impl PolarGrid {
    /// The grid of a built view: a `Polar`, `ParaFovea` or `Rf` view (an error for the
    /// Cartesian `Whole` and `Fovea` views, whose columns are not azimuths). Rows that do
    /// not show a full ring of `width` columns (an RF chip's fovea rings) are skipped by
    /// the stage.
    pub fn of_view(view: &View<'_>) -> Result<PolarGrid, AttentionError> {
        let (w, h) = (view.width(), view.height());
        let not_polar = |why: &str| AttentionError::NotPolar {
            view: view.name().to_string(),
            reason: why.to_string(),
        };
        if w < 8 || h < 2 {
            return Err(not_polar("it is smaller than 8 sectors × 2 rings"));
        }
        let dphi = TAU / w as f64;
        let mut theta = vec![f64::NAN; h];
        let mut phi0 = vec![0.0; h];
        let mut full_rows = 0;
        for y in 0..h {
            let yc = y as f64 + 0.5;
            let (Some((t0, p0)), Some((t1, p1))) =
                (view.ray(0.5, yc), view.ray(w as f64 - 0.5, yc))
            else {
                continue;
            };
            // Columns must be azimuths evenly spaced over the full circle on one ring.
            let span = (p1 - p0).rem_euclid(TAU);
            if (t1 - t0).abs() > 1e-9 || (span - (TAU - dphi)).abs() > 1e-6 {
                if y == h / 2 {
                    return Err(not_polar("its columns are not evenly spaced azimuths"));
                }
                continue;
            }
            theta[y] = t0;
            phi0[y] = p0;
            full_rows += 1;
        }
        if full_rows < 2 {
            return Err(not_polar("fewer than 2 of its rows are full rings"));
        }
        Ok(PolarGrid {
            width: w,
            height: h,
            theta,
            phi0,
            dphi,
            radial: Radial::Table,
        })
    }

    /// The pinhole's polar image of `rings × sectors` out to `theta_max` (< 90°): row `y`
    /// shows `tan θ = (y + 0.5) / rings · tan θmax`, column `x` shows `φ = 2π (x + 0.5) /
    /// sectors` — the polar unwrapping of a pinhole (PHC) image, the comparison of the
    /// paper's claim (6). Render it from a camera with [`PolarGrid::lut`].
    pub fn pinhole(
        sectors: usize,
        rings: usize,
        theta_max: f64,
    ) -> Result<PolarGrid, AttentionError> {
        if !(theta_max > 0.0 && theta_max < 89f64.to_radians()) {
            return Err(AttentionError::Setting {
                setting: "theta_max",
                value: theta_max.to_degrees(),
                constraint: "a pinhole grid needs 0° < θmax < 89°",
            });
        }
        if !(8..=65536).contains(&sectors) || !(2..=65536).contains(&rings) {
            return Err(AttentionError::Setting {
                setting: "sectors",
                value: sectors as f64,
                constraint: "a grid needs 8..=65536 sectors and 2..=65536 rings",
            });
        }
        let tan_max = theta_max.tan();
        let dphi = TAU / sectors as f64;
        Ok(PolarGrid {
            width: sectors,
            height: rings,
            theta: (0..rings)
                .map(|y| ((y as f64 + 0.5) / rings as f64 * tan_max).atan())
                .collect(),
            phi0: vec![0.5 * dphi; rings],
            dphi,
            radial: Radial::Pinhole { tan_max },
        })
    }

    /// Width (sectors).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (rings).
    pub fn height(&self) -> usize {
        self.height
    }

    /// θ of row `y`'s centre, radians; `None` for a row that is not a full ring.
    pub fn row_theta(&self, y: usize) -> Option<f64> {
        self.theta.get(y).copied().filter(|t| t.is_finite())
    }

    /// φ of column `x`'s centre on row `y`, radians in [0, 2π).
    pub fn column_phi(&self, x: f64, y: usize) -> f64 {
        (self.phi0.get(y).copied().unwrap_or(0.0) + x * self.dphi).rem_euclid(TAU)
    }

    /// Where the ray `(theta, phi)` is on the grid: `(x, y)` in the image frame (pixel
    /// centres at +0.5), `x` in `[0, width)`; `None` outside the rows that are full rings.
    /// The inverse of [`row_theta`](Self::row_theta) and
    /// [`column_phi`](Self::column_phi), for drawing on the view.
    pub fn position_of(&self, theta: f64, phi: f64) -> Option<(f64, f64)> {
        if !theta.is_finite() || !phi.is_finite() {
            return None;
        }
        // Full rows grow outwards: the last at or below θ and the first above it.
        let full = || {
            self.theta
                .iter()
                .enumerate()
                .filter(|(_, t)| t.is_finite())
                .map(|(y, t)| (y, *t))
        };
        let below = full().take_while(|&(_, t)| t <= theta).last();
        let above = full().find(|&(_, t)| t > theta);
        let (y, row) = match (below, above) {
            (Some((a, ta)), Some((b, tb))) => {
                let f = (theta - ta) / (tb - ta);
                (a as f64 + f * (b - a) as f64 + 0.5, a)
            }
            // Beyond the outermost or inside the innermost full row: that row's pixel, if
            // θ is within it.
            (Some((a, ta)), None) => {
                let step = ta - full().take_while(|&(y, _)| y < a).last()?.1;
                ((theta - ta <= 0.5 * step).then_some((a as f64 + 0.5, a)))?
            }
            (None, Some((b, tb))) => {
                let step = full().find(|&(y, _)| y > b)?.1 - tb;
                ((tb - theta <= 0.5 * step).then_some((b as f64 + 0.5, b)))?
            }
            (None, None) => return None,
        };
        let phi0 = self.phi0.get(row).copied().unwrap_or(0.0);
        let x = ((phi - phi0) / self.dphi + 0.5).rem_euclid(self.width as f64);
        Some((x, y))
    }

    /// Azimuth step between columns, radians.
    pub fn dphi(&self) -> f64 {
        self.dphi
    }

    /// The ray at grid position `(x, y)` (image frame, pixel centres at +0.5), for a
    /// pinhole grid; `None` for a grid taken from a view (render that with the view).
    pub fn ray(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        match self.radial {
            Radial::Pinhole { tan_max } => (0.0..=self.height as f64).contains(&y).then(|| {
                (
                    (y / self.height as f64 * tan_max).atan(),
                    (x * self.dphi).rem_euclid(TAU),
                )
            }),
            Radial::Table => None,
        }
    }

    /// The LUT that renders a pinhole grid from `input` (a camera's frame); an error for a
    /// grid taken from a view.
    pub fn lut(&self, input: &dyn Projector) -> Result<Lut, AttentionError> {
        if self.radial == Radial::Table {
            return Err(AttentionError::Setting {
                setting: "grid",
                value: 0.0,
                constraint:
                    "only a pinhole grid has its own LUT; render a view's grid with the view",
            });
        }
        let (iw, ih) = input.size();
        Lut::build(self.width, self.height, iw, ih, |x, y| {
            let (theta, phi) = self.ray(x, y)?;
            input.position_of_ray(theta, phi)
        })
        .map_err(AttentionError::Remap)
    }
}
