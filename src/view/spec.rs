//! `ViewSpec`: a view's description as written in RON.

use crate::model::paper::FIG4_DEG;
use crate::model::{AdWaf, LensSpec, ModelError, RfLayout};
use serde::{Deserialize, Serialize};

/// The AdWAF image every view samples: the model's boundaries and scale factors, and its
/// radius `rmax_px` (the image height of θmax with all cᵢ = 1) in pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdWafParams {
    /// Fovea boundary θ0, degrees.
    #[serde(default = "d_theta0")]
    pub theta0_deg: f64,
    /// Para-fovea boundary θ1, degrees.
    #[serde(default = "d_theta1")]
    pub theta1_deg: f64,
    /// Near-periphery boundary θ2, degrees.
    #[serde(default = "d_theta2")]
    pub theta2_deg: f64,
    /// Half field of view θmax, degrees.
    #[serde(default = "d_theta_max")]
    pub theta_max_deg: f64,
    /// Scale factors c0..c3.
    #[serde(default = "d_c")]
    pub c: [f64; 4],
    /// AdWAF image radius R, pixels: `r_px = R · r`.
    #[serde(default = "d_rmax")]
    pub rmax_px: f64,
}

fn d_theta0() -> f64 {
    FIG4_DEG[0]
}
fn d_theta1() -> f64 {
    FIG4_DEG[1]
}
fn d_theta2() -> f64 {
    FIG4_DEG[2]
}
fn d_theta_max() -> f64 {
    FIG4_DEG[3]
}
fn d_c() -> [f64; 4] {
    [1.0; 4]
}
fn d_rmax() -> f64 {
    256.0
}

impl Default for AdWafParams {
    /// The paper's boundaries (Figs. 4–6: θ0 9.826°, θ1 19.107°, θ2 34.715°, θmax 60°),
    /// all cᵢ = 1, and R = 256 px (a 512 × 512 whole view).
    fn default() -> Self {
        AdWafParams {
            theta0_deg: d_theta0(),
            theta1_deg: d_theta1(),
            theta2_deg: d_theta2(),
            theta_max_deg: d_theta_max(),
            c: d_c(),
            rmax_px: d_rmax(),
        }
    }
}

impl AdWafParams {
    /// Build (and so validate) the model.
    pub fn model(&self) -> Result<AdWaf, ModelError> {
        AdWaf::from_degrees(
            self.theta0_deg,
            self.theta1_deg,
            self.theta2_deg,
            self.theta_max_deg,
            self.c,
        )
    }
}

/// What a view shows and at what size. Omitted sizes default to the AdWAF image's own
/// sampling density (see each variant).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum ViewKind {
    /// The whole AdWAF image (Fig. 3a, 6b): a square of side `2 · ceil(R · r(θmax))`;
    /// with `lens` another output lens of the same radius instead of the AdWAF model.
    Whole {
        /// Output lens instead of the AdWAF model.
        #[serde(default)]
        lens: Option<LensSpec>,
    },
    /// The fovea as a planar Cartesian image (translation-invariant, Fig. 6d): the square
    /// around the disc `θ ≤ θ0`, `size × size` pixels. Default: the AdWAF fovea's own
    /// density, `size = 2 · round(R · r0)`.
    Fovea {
        /// Side, pixels.
        #[serde(default)]
        size: Option<u32>,
    },
    /// The para-fovea θ0 … θ1 as a log-polar image (RS-invariant, Fig. 6c): rows are
    /// image height (∝ ln tan θ), columns azimuth. Default rings `R · (r1 − r0)` (the
    /// AdWAF density) and sectors `2π R c1 K` (square log-polar cells).
    ParaFovea {
        /// Rows.
        #[serde(default)]
        rings: Option<u32>,
        /// Columns.
        #[serde(default)]
        sectors: Option<u32>,
    },
    /// The whole field unwrapped as (r, φ) (Fig. 11): rows AdWAF image height 0 … r(θmax),
    /// columns azimuth. Default rings `R · r(θmax)`, sectors as the para-fovea's.
    Polar {
        /// Rows.
        #[serde(default)]
        rings: Option<u32>,
        /// Columns.
        #[serde(default)]
        sectors: Option<u32>,
    },
    /// A log-polar chip emulation (eqs. 20–22): one row per ring of receptive fields, one
    /// column per RF (`n0` columns; fovea rings with fewer RFs leave the rest as fill).
    /// Each RF averages its footprint with the area kernel.
    Rf {
        /// Sandini or Bolduc.
        #[serde(default = "d_layout")]
        layout: RfLayout,
        /// RFs per peripheral ring.
        #[serde(default = "d_n0")]
        n0: u32,
    },
}

fn d_layout() -> RfLayout {
    RfLayout::Sandini
}
fn d_n0() -> u32 {
    64
}

impl ViewKind {
    /// The default name of a view of this kind (`whole`, `fovea`, `parafovea`, `polar`,
    /// `rf`).
    pub fn default_name(&self) -> &'static str {
        match self {
            ViewKind::Whole { .. } => "whole",
            ViewKind::Fovea { .. } => "fovea",
            ViewKind::ParaFovea { .. } => "parafovea",
            ViewKind::Polar { .. } => "polar",
            ViewKind::Rf { .. } => "rf",
        }
    }
}

/// One view: its AdWAF image and what of it to show.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewSpec {
    /// Name (output file stem); default the kind's name.
    #[serde(default)]
    pub name: Option<String>,
    /// The AdWAF image the view samples.
    #[serde(default)]
    pub adwaf: AdWafParams,
    /// What to show.
    pub kind: ViewKind,
}

impl ViewSpec {
    /// A view of `kind` on the default AdWAF image.
    pub fn new(kind: ViewKind) -> Self {
        ViewSpec {
            name: None,
            adwaf: AdWafParams::default(),
            kind,
        }
    }

    /// The view's name.
    pub fn name(&self) -> &str {
        self.name.as_deref().unwrap_or(self.kind.default_name())
    }
}

/// A set of views, as in a `--config VIEWS.ron` file:
///
/// ```ron
/// ViewConfig(views: [
///     (kind: Whole()),
///     (kind: Fovea(size: Some(200))),
///     (name: Some("pf"), adwaf: (c: (0.93, 0.93, 0.93, 0.93)), kind: ParaFovea()),
///     (kind: Rf(layout: bolduc, n0: 48)),
/// ])
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewConfig {
    /// The views, in order.
    pub views: Vec<ViewSpec>,
}

impl Default for ViewConfig {
    /// The default view set: whole, fovea, parafovea, polar and a Sandini RF grid of 64
    /// RFs per ring, all on the paper's AdWAF image with R = 256.
    fn default() -> Self {
        ViewConfig {
            views: vec![
                ViewSpec::new(ViewKind::Whole { lens: None }),
                ViewSpec::new(ViewKind::Fovea { size: None }),
                ViewSpec::new(ViewKind::ParaFovea {
                    rings: None,
                    sectors: None,
                }),
                ViewSpec::new(ViewKind::Polar {
                    rings: None,
                    sectors: None,
                }),
                ViewSpec::new(ViewKind::Rf {
                    layout: RfLayout::Sandini,
                    n0: 64,
                }),
            ],
        }
    }
}
