//! Where to look next: peripheral motion detection and the attention point, the paper's
//! low-level task (Sec. I, conclusions 6–8).
//!
//! The stage runs on a view the pipeline already makes — the `Polar` view (rows image
//! height, columns azimuth) or an `Rf` chip view — never on the raw frame: it is told the
//! view's layout once ([`PolarGrid`]) and then gets one view image per frame. Per frame it
//! 1. measures the camera's own motion as the two global motions the paper separates:
//!    the rotation about the optical axis (a uniform tangential flow Δφ over the whole
//!    field, conclusion 8, estimated as the median Δφ over every cell) and the
//!    forward/backward motion (a uniform shift of `ln tan θ`, which is the AdWAF
//!    para-fovea's uniform Δr, estimated as the median over the para-fovea's cells);
//!    a coarse search on a 4×-reduced image gives the start, one Lucas–Kanade step per cell
//!    the refinement;
//! 2. removes it: every cell of the periphery (θ > θ1, configurable) compares the frame
//!    with the previous one moved by that ego-motion, giving the temporal change that is
//!    left and the radial/tangential flow that is left ([`CellMotion`]);
//! 3. groups the cells whose residual change stands out of the noise (a multiple of the
//!    median of their ring of cells) into motion events ([`MotionEvent`]: field angles of the centre,
//!    extent, residual flow measured by block matching, confidence) and names the
//!    strongest one the attention point ([`AttentionPoint`]), or none.
//!
//! What it may not touch: files, devices, threads and the raw frame. It allocates
//! everything when it is built: per frame it writes into its own buffers and returns a
//! borrow of them ([`AttentionFrame`]).
//!
//! In a live pipeline, let the pipeline run it: [`PipelineBuilder::attention`] publishes
//! its output per frame as [`Event::Attention`] (and records it, and draws it on
//! snapshots). By hand, a robot's controller, on the polar view of each frame:
//!
//! [`PipelineBuilder::attention`]: crate::pipeline::PipelineBuilder::attention
//! [`Event::Attention`]: crate::pipeline::Event::Attention
//!
//! ```
//! use fovea::attention::{Attention, AttentionConfig, PolarGrid};
//! use fovea::calib::Calibration;
//! use fovea::remap::{Image, PixelKind};
//! use fovea::view::{View, ViewKind, ViewSpec};
//!
//! let calib = Calibration::load("calib/example-waf.ron".as_ref())?;
//! let camera = calib.camera();
//! let view = View::new(&ViewSpec::new(ViewKind::Polar { rings: None, sectors: None }), &camera)?;
//! let mut attention = Attention::new(PolarGrid::of_view(&view)?, &AttentionConfig::default())?;
//!
//! // Every frame: the polar view's image (from the pipeline's "polar" stream).
//! let polar = Image::new(view.width(), view.height(), PixelKind::Gray8)?;
//! let out = attention.process(&polar.as_ref())?;
//! if let Some(gaze) = out.attention {
//!     println!("turn to θ {:.1}°, φ {:.1}°", gaze.theta.to_degrees(), gaze.phi.to_degrees());
//! }
//! for event in out.events {
//!     println!("motion at θ {:.1}° (confidence {:.2})", event.theta.to_degrees(), event.confidence);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod eval;
mod grid;
mod stage;

pub use grid::PolarGrid;
pub use stage::Attention;

use crate::remap::RemapError;
use serde::{Deserialize, Serialize};

/// The stage's settings. Angles in degrees as in every fovea file; the defaults suit the
/// default `Polar` view (515 × 256).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttentionConfig {
    /// Where the periphery starts, θ1 in degrees: only cells beyond it raise events.
    pub periphery_deg: f64,
    /// The band whose uniform shift of `ln tan θ` measures forward/backward motion: the
    /// para-fovea θ0 … θ1, degrees.
    pub para_deg: [f64; 2],
    /// A cell's size in view pixels: (rings, sectors).
    pub cell: [usize; 2],
    /// Work on the view reduced by this factor (1–4; box average): 2 costs about a
    /// quarter, but the resampling residual of a sharper image hides weaker motion.
    pub reduce: usize,
    /// Largest camera rotation about the axis searched for, degrees per frame.
    pub max_rotation_deg: f64,
    /// Largest forward/backward motion searched for, as `|Δ ln tan θ|` per frame (0.1 is
    /// a tenth of the distance to the scene per frame).
    pub max_scale: f64,
    /// A cell is in motion when its residual change exceeds this many times the median
    /// residual change of its ring of cells...
    pub threshold: f64,
    /// ... and this many grey levels (of 255).
    pub min_change: f64,
    /// Block-matching search radius for an event's own flow, view pixels.
    pub search_px: usize,
    /// Fewest cells an event has.
    pub min_cells: usize,
    /// Most events reported per frame (the strongest).
    pub max_events: usize,
}

impl Default for AttentionConfig {
    fn default() -> Self {
        let [t0, t1, ..] = crate::model::paper::FIG4_DEG;
        AttentionConfig {
            periphery_deg: t1,
            para_deg: [t0, t1],
            cell: [8, 8],
            reduce: 1,
            max_rotation_deg: 12.0,
            max_scale: 0.08,
            threshold: 4.0,
            min_change: 4.0,
            search_px: 6,
            min_cells: 1,
            max_events: 8,
        }
    }
}

/// Where the stage's time went and how much it found, summed over the frames it has taken
/// since it was built ([`Attention::profile`]): each phase's wall time on the calling
/// thread, ns, and the counts that drive them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct StageProfile {
    /// The working band the stage computes on: (columns, rows).
    pub band: (usize, usize),
    /// Its cells (para-fovea and periphery).
    pub cells: usize,
    /// Of those, the periphery's.
    pub periphery_cells: usize,
    /// Frames taken, and of those compared with the one before (all but the first).
    pub frames: u64,
    /// Frames compared.
    pub compared: u64,
    /// Reading the view into the working band and its reduced copy.
    pub load_ns: u64,
    /// The rotation and scale search on the reduced band.
    pub coarse_ns: u64,
    /// The two global Lucas–Kanade steps on the reduced band.
    pub global_lk_ns: u64,
    /// The per-cell pass over the working band (gradients, Lucas–Kanade sums, changes).
    pub cells_ns: u64,
    /// The median refinement of the ego-motion and the cells' flows.
    pub refine_ns: u64,
    /// Thresholds and grouping the moving cells into events.
    pub detect_ns: u64,
    /// The events' block matching.
    pub flow_ns: u64,
    /// Cells whose Lucas–Kanade sums were computed, summed over the frames.
    pub cells_fitted: u64,
    /// Moving periphery cells, summed over the frames.
    pub moving_cells: u64,
    /// Events found (before the `max_events` cut), summed over the frames.
    pub events_found: u64,
    /// Events reported, summed over the frames.
    pub events: u64,
}

impl StageProfile {
    /// Every phase's time, ns.
    pub fn total_ns(&self) -> u64 {
        self.load_ns
            + self.coarse_ns
            + self.global_lk_ns
            + self.cells_ns
            + self.refine_ns
            + self.detect_ns
            + self.flow_ns
    }

    /// The phases by name with their mean time per frame taken, ms.
    pub fn phases_ms(&self) -> [(&'static str, f64); 7] {
        let n = self.frames.max(1) as f64 * 1e6;
        [
            ("load", self.load_ns as f64 / n),
            ("coarse search", self.coarse_ns as f64 / n),
            ("global LK", self.global_lk_ns as f64 / n),
            ("cell pass", self.cells_ns as f64 / n),
            ("refine", self.refine_ns as f64 / n),
            ("detect", self.detect_ns as f64 / n),
            ("block matching", self.flow_ns as f64 / n),
        ]
    }

    /// One line: band, mean ms per phase, per-frame counts.
    pub fn summary(&self) -> String {
        let n = self.compared.max(1) as f64;
        let phases: Vec<String> = self
            .phases_ms()
            .iter()
            .map(|(name, ms)| format!("{name} {ms:.3}"))
            .collect();
        format!(
            "band {}×{}, {} cells ({} periphery); ms a frame: {} (Σ {:.3}); a compared frame: \
             {:.0} cells fitted, {:.1} moving, {:.2} events found, {:.2} reported",
            self.band.0,
            self.band.1,
            self.cells,
            self.periphery_cells,
            phases.join(", "),
            self.total_ns() as f64 / self.frames.max(1) as f64 / 1e6,
            self.cells_fitted as f64 / n,
            self.moving_cells as f64 / n,
            self.events_found as f64 / n,
            self.events as f64 / n,
        )
    }
}

/// The camera's own motion between the previous frame and this one, as the image shows it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EgoMotion {
    /// Rotation of the image about the optical axis, radians per frame (a uniform Δφ; the
    /// camera rolled by its negative).
    pub dphi: f64,
    /// Uniform shift of `ln tan θ` per frame: > 0 when the camera moves forward (the scene
    /// expands), < 0 backward.
    pub scale: f64,
}

/// One periphery cell's motion in this frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct CellMotion {
    /// Incident angle of the cell's centre, radians.
    pub theta: f64,
    /// Azimuth of the cell's centre, radians in [0, 2π).
    pub phi: f64,
    /// Mean |frame − previous frame|, grey levels: the raw temporal change.
    pub change: f32,
    /// Mean |frame − previous frame moved by the ego-motion|, grey levels.
    pub residual_change: f32,
    /// Radial flow left after the ego-motion (Lucas–Kanade, valid for small motions),
    /// radians of θ per frame.
    pub dtheta: f32,
    /// Tangential flow left after the ego-motion, radians of φ per frame.
    pub dphi: f32,
    /// Whether the cell's residual change stands out (it is part of an event).
    pub moving: bool,
}

/// A region of the periphery that moves on its own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotionEvent {
    /// Incident angle of its centre, radians.
    pub theta: f64,
    /// Azimuth of its centre, radians in (−π, π].
    pub phi: f64,
    /// Half its extent in θ, radians.
    pub extent_theta: f64,
    /// Half its extent in φ, radians.
    pub extent_phi: f64,
    /// Its own flow after the ego-motion is removed, radians of θ per frame.
    pub flow_theta: f64,
    /// Its own flow after the ego-motion is removed, radians of φ per frame.
    pub flow_phi: f64,
    /// Cells it covers.
    pub cells: usize,
    /// Strength: the sum over its cells of residual change / their ring's threshold.
    pub score: f64,
    /// 0 … 1: how far above its ring's threshold its strongest cell is
    /// (`1 − threshold/residual`).
    pub confidence: f64,
}

/// Where to look next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AttentionPoint {
    /// Incident angle, radians.
    pub theta: f64,
    /// Azimuth, radians in (−π, π].
    pub phi: f64,
    /// The event's score.
    pub score: f64,
}

/// The stage's output for one frame, borrowed from the stage until the next frame.
#[derive(Debug, Clone, Copy)]
pub struct AttentionFrame<'a> {
    /// Frames processed so far, this one included.
    pub frame: u64,
    /// The ego-motion removed (zero for the first frame).
    pub ego: EgoMotion,
    /// The motion events, strongest first.
    pub events: &'a [MotionEvent],
    /// The strongest event's centre, if any.
    pub attention: Option<AttentionPoint>,
    /// Every periphery cell, row by row (outwards), then by azimuth.
    pub cells: &'a [CellMotion],
    /// The median over the rings of cells of the residual-change threshold this frame
    /// used, grey levels (each ring has its own: the residual grows towards the rim).
    pub threshold: f64,
}

/// Why the stage cannot be built or cannot take a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AttentionError {
    /// The view is not a polar layout.
    #[error("view '{view}' cannot feed the attention stage: {reason} (use a Polar or Rf view)")]
    NotPolar {
        /// The view's name.
        view: String,
        /// What is wrong.
        reason: String,
    },
    /// A setting out of its range.
    #[error("attention setting {setting} = {}: {constraint}", crate::model::fmt_number(*value))]
    Setting {
        /// The setting.
        setting: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        constraint: &'static str,
    },
    /// A frame whose size or pixel kind is not the grid's.
    #[error(
        "the attention stage was built for {expected_width}×{expected_height} Gray8 or Rgb8 \
         views, got {width}×{height} {kind}: rebuild it for the new view"
    )]
    Frame {
        /// The grid's width.
        expected_width: usize,
        /// The grid's height.
        expected_height: usize,
        /// The frame's width.
        width: usize,
        /// The frame's height.
        height: usize,
        /// The frame's pixel kind.
        kind: String,
    },
    /// A LUT could not be built.
    #[error("cannot build the grid's LUT")]
    Remap(#[source] RemapError),
}
