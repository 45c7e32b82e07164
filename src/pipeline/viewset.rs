//! [`ViewSet`]: the views a pipeline publishes, built once for one input size from a
//! calibration and a list of [`ViewSpec`]s, validated, and then only run.
//!
//! A view set is immutable: reconfiguring a running pipeline builds a new one (off the
//! processing thread) and swaps it in between two frames.

use super::attention::{AttentionPlan, AttentionSpec, ATTENTION_STREAM};
use super::for_frame;
use crate::calib::{CalibError, Calibration};
use crate::remap::{InputLayout, Interp, PixelKind, Remapper};
use crate::view::{View, ViewConfig, ViewError, ViewSpec};
use std::sync::Arc;

/// Most views one set may hold (each is a job per frame and a channel slot): the view
/// module's limit, which [`ViewConfig::validate`] checks.
pub use crate::view::MAX_VIEWS;

/// How every view of a set samples its input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewSetOptions {
    /// The sampling kernel (RF views always average their footprint with `Area`).
    pub interp: Interp,
    /// Pixel kind of the decoded input and of every view.
    pub output: PixelKind,
    /// Grey level outside the field of view.
    pub fill: u8,
}

impl Default for ViewSetOptions {
    fn default() -> Self {
        ViewSetOptions {
            interp: Interp::FIXED,
            output: PixelKind::Gray8,
            fill: 0,
        }
    }
}

/// Why a view set could not be built. The running configuration (if any) is untouched.
#[derive(Debug, thiserror::Error)]
pub enum ViewSetError {
    /// No views at all.
    #[error("the view set is empty: give at least one view")]
    Empty,
    /// The calibration cannot be fitted to the input size.
    #[error("the calibration does not fit {width}×{height} frames")]
    Calibration {
        /// Input width.
        width: u32,
        /// Input height.
        height: u32,
        /// Why.
        #[source]
        source: CalibError,
    },
    /// The set breaks a rule of [`ViewConfig::validate`] (a duplicate or path-like name,
    /// a size cap), or a view could not be built.
    #[error(transparent)]
    View(#[from] ViewError),
    /// The attention stage's view is not in the set.
    #[error(
        "the attention stage runs on view '{view}', which is not in the view set (views: {})",
        .available.join(", ")
    )]
    AttentionView {
        /// The view asked for.
        view: String,
        /// The views the set has.
        available: Vec<String>,
    },
    /// A view takes the attention stream's name.
    #[error("view '{ATTENTION_STREAM}': the name is the attention stream's while the stage is on; rename the view")]
    AttentionName,
    /// The stage cannot run on its view (not a polar layout) or a setting is out of range.
    #[error(transparent)]
    Attention(#[from] crate::attention::AttentionError),
}

/// Most bands one view is cut into (see [`Band`]).
pub(crate) const MAX_BANDS: usize = 6;
/// Most views a set cuts into bands: each banded view takes more than a quarter of the
/// set's work, so at most three do.
pub(crate) const MAX_BANDED_VIEWS: usize = 3;
/// Most jobs one frame hands out: a view each, and the extra bands.
pub(crate) const MAX_JOBS: usize = MAX_VIEWS + MAX_BANDED_VIEWS * (MAX_BANDS - 1);

/// Rows `first .. first + rows` of a view, with a plan of their own: a view that takes
/// much more of the frame's work than the others is rendered as bands, one job each, so
/// that the processing thread and the view workers share it (on two cores the `whole`
/// view alone is 60 % of the default set: rendered in one piece it is the frame's
/// latency, whatever the other core does). A band's plan renders exactly those rows of
/// the view's own plan (point kernels only: each output pixel depends on its own LUT
/// entry; `tests` check it byte for byte).
#[derive(Debug)]
pub(crate) struct Band {
    pub(crate) first: usize,
    pub(crate) rows: usize,
    pub(crate) plan: Remapper,
}

/// One job of a frame: a view in one piece (`band: None`) or one of its bands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Piece {
    pub(crate) view: usize,
    pub(crate) band: Option<usize>,
}

/// The jobs of a frame, costliest first (source reads), `first`'s view ahead of all.
fn pieces_of(views: &[BuiltView], first: Option<usize>) -> Vec<Piece> {
    let mut pieces: Vec<(usize, Piece)> = Vec::new();
    for (view, built) in views.iter().enumerate() {
        if built.bands.is_empty() {
            pieces.push((built.plan.tap_count(), Piece { view, band: None }));
        }
        for (band, b) in built.bands.iter().enumerate() {
            let piece = Piece {
                view,
                band: Some(band),
            };
            pieces.push((b.plan.tap_count(), piece));
        }
    }
    pieces.sort_by_key(|&(cost, p)| (Some(p.view) != first, std::cmp::Reverse(cost)));
    pieces.into_iter().map(|(_, p)| p).collect()
}

/// One built view: its name, spec and kernel plan.
#[derive(Debug)]
pub struct BuiltView {
    name: Arc<str>,
    spec: Arc<ViewSpec>,
    plan: Remapper,
    width: usize,
    height: usize,
    /// The view's bands when it is rendered in pieces (else empty).
    bands: Vec<Band>,
}

impl BuiltView {
    /// The view's name (shared with every frame published of it).
    pub fn name(&self) -> &str {
        &self.name
    }

    pub(crate) fn name_arc(&self) -> &Arc<str> {
        &self.name
    }

    /// The parameters that made it.
    pub fn spec(&self) -> &Arc<ViewSpec> {
        &self.spec
    }

    /// The kernel's plan.
    pub fn plan(&self) -> &Remapper {
        &self.plan
    }

    /// Output size `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The bands the pipeline renders it in (empty: in one piece).
    pub(crate) fn bands(&self) -> &[Band] {
        &self.bands
    }

    /// How many pieces the pipeline renders it in.
    pub fn pieces(&self) -> usize {
        self.bands.len().max(1)
    }
}

/// How many bands a view of `taps` source reads is cut into, in a set of `total`: jobs of
/// about a sixth of the set's work, so that two threads taking jobs costliest first end
/// within a small job of each other; a view under a quarter of the set stays whole.
fn band_count(taps: usize, total: usize, height: usize) -> usize {
    let (taps, total) = (taps as f64, total as f64);
    if total <= 0.0 || taps <= 0.25 * total {
        return 1;
    }
    let n = (6.0 * taps / total).round() as usize;
    // At least 16 rows a band (a smaller one costs more in hand-offs than it shares).
    n.clamp(1, MAX_BANDS).min(height / 16).max(1)
}

/// The bands of a view of `height` rows: `n` of nearly equal height.
fn band_rows(height: usize, n: usize) -> Vec<(usize, usize)> {
    let n = n.max(1);
    (0..n)
        .map(|k| (k * height / n, (k + 1) * height / n - k * height / n))
        .filter(|&(_, rows)| rows > 0)
        .collect()
}

/// The views of a pipeline for one input size: validated, with every LUT and kernel plan
/// built.
#[derive(Debug)]
pub struct ViewSet {
    input: (u32, u32),
    layout: InputLayout,
    views: Vec<BuiltView>,
    /// The jobs of a frame, in the order they are handed out: the attention stage's view
    /// first, then costliest first.
    pieces: Vec<Piece>,
    calibration: Calibration,
    config: ViewConfig,
    options: ViewSetOptions,
    attention: Option<AttentionPlan>,
}

impl ViewSet {
    /// Build the views of `config` for `width × height` frames of a camera described by
    /// `calibration` (scaled to the frame size by [`for_frame`]'s rule). The set is first
    /// checked by [`ViewConfig::validate`], as a parsed file is.
    pub fn build(
        calibration: &Calibration,
        config: &ViewConfig,
        width: u32,
        height: u32,
        options: ViewSetOptions,
    ) -> Result<ViewSet, ViewSetError> {
        let specs = &config.views;
        if specs.is_empty() {
            return Err(ViewSetError::Empty);
        }
        // The rules every view set obeys, however it was made (parse_config checks the
        // same for files): names unique and usable as file names, sizes capped per view and
        // in all, at most MAX_VIEWS views; checked before anything is allocated.
        config.validate()?;
        let fitted =
            for_frame(calibration, width, height).map_err(|source| ViewSetError::Calibration {
                width,
                height,
                source,
            })?;
        let camera = fitted.camera();
        let layout = InputLayout::packed(width as usize, height as usize, options.output);
        let mut views = Vec::with_capacity(specs.len());
        let mut luts = Vec::with_capacity(specs.len());
        for spec in specs {
            let view = View::new(spec, &camera)?;
            let lut = view.lut()?;
            let plan = view.remapper(&lut, options.interp, layout, [options.fill; 3])?;
            views.push(BuiltView {
                name: Arc::from(view.name()),
                spec: Arc::new(spec.clone()),
                plan,
                width: view.width(),
                height: view.height(),
                bands: Vec::new(),
            });
            luts.push((view, lut));
        }
        // The views that take much more than their share are cut into bands (point
        // kernels only: an area plan's footprints look across rows).
        let total: usize = views.iter().map(|v| v.plan.tap_count()).sum();
        let mut banded = 0;
        let mut by_cost: Vec<usize> = (0..views.len()).collect();
        by_cost.sort_by_key(|&i| std::cmp::Reverse(views[i].plan.tap_count()));
        for &i in &by_cost {
            let (Some(built), Some((view, lut))) = (views.get_mut(i), luts.get(i)) else {
                continue;
            };
            let n = band_count(built.plan.tap_count(), total, built.height);
            if n < 2 || banded >= MAX_BANDED_VIEWS || matches!(built.plan, Remapper::Area(_)) {
                continue;
            }
            let mut bands = Vec::with_capacity(n);
            for (first, rows) in band_rows(built.height, n) {
                let Some(part) = lut.rows(first, rows) else {
                    continue;
                };
                let part = part.map_err(|e| ViewSetError::View(view.remap_err(e)))?;
                let plan = view.remapper(&part, options.interp, layout, [options.fill; 3])?;
                bands.push(Band { first, rows, plan });
            }
            built.bands = bands;
            banded += 1;
        }
        let pieces = pieces_of(&views, None);
        Ok(ViewSet {
            input: (width, height),
            layout,
            views,
            pieces,
            calibration: calibration.clone(),
            config: config.clone(),
            options,
            attention: None,
        })
    }

    /// The same set with the attention stage on the view `spec.view` (see
    /// [`crate::pipeline::AttentionSpec`]): an error if the set has no such view, if it is
    /// not a polar layout, if a setting is out of range, or if a view is named
    /// `attention`.
    pub fn with_attention(mut self, spec: &AttentionSpec) -> Result<ViewSet, ViewSetError> {
        if self.contains(ATTENTION_STREAM) {
            return Err(ViewSetError::AttentionName);
        }
        let Some(index) = self.views.iter().position(|v| v.name() == spec.view) else {
            return Err(ViewSetError::AttentionView {
                view: spec.view.clone(),
                available: self.names().map(String::from).collect(),
            });
        };
        let (w, h) = self.input;
        let fitted =
            for_frame(&self.calibration, w, h).map_err(|source| ViewSetError::Calibration {
                width: w,
                height: h,
                source,
            })?;
        let camera = fitted.camera();
        let Some(built) = self.views.get_mut(index) else {
            return Err(ViewSetError::AttentionView {
                view: spec.view.clone(),
                available: Vec::new(),
            });
        };
        // The stage runs as soon as its view is done: rendered in one piece, it is.
        built.bands = Vec::new();
        let view = View::new(built.spec(), &camera)?;
        let plan = AttentionPlan::build(spec, index, built.name_arc().clone(), &view)?;
        self.attention = Some(plan);
        self.pieces = pieces_of(&self.views, Some(index));
        Ok(self)
    }

    /// The attention stage this set runs, if any.
    pub fn attention(&self) -> Option<&AttentionPlan> {
        self.attention.as_ref()
    }

    /// What subscribers are told is published: the views' names, and `attention` when the
    /// stage is on.
    pub(crate) fn published(&self) -> Vec<String> {
        let mut names: Vec<String> = self.names().map(String::from).collect();
        if self.attention.is_some() {
            names.push(ATTENTION_STREAM.to_string());
        }
        names
    }

    /// The same views, calibration and attention stage for another input size.
    pub fn for_size(&self, width: u32, height: u32) -> Result<ViewSet, ViewSetError> {
        let set = ViewSet::build(&self.calibration, &self.config, width, height, self.options)?;
        match &self.attention {
            Some(plan) => set.with_attention(&plan.spec),
            None => Ok(set),
        }
    }

    /// The built views, in configuration order.
    pub fn views(&self) -> &[BuiltView] {
        &self.views
    }

    /// The views' names, in configuration order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.views.iter().map(|v| v.name())
    }

    /// Whether a view of this name is in the set.
    pub fn contains(&self, name: &str) -> bool {
        self.views.iter().any(|v| v.name() == name)
    }

    /// The input frame size it was built for.
    pub fn input_size(&self) -> (u32, u32) {
        self.input
    }

    /// The decoded input layout every plan expects.
    pub fn layout(&self) -> InputLayout {
        self.layout
    }

    /// The calibration as given (before fitting it to the input size).
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &ViewConfig {
        &self.config
    }

    /// Kernel, pixel kind and fill.
    pub fn options(&self) -> ViewSetOptions {
        self.options
    }

    /// The jobs of a frame, in the order the processing thread hands them out.
    pub(crate) fn pieces(&self) -> &[Piece] {
        &self.pieces
    }
}

/// What a reconfiguration changed, by view name.
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Serialize)]
pub struct ViewsChange {
    /// Views new in the set.
    pub added: Vec<String>,
    /// Views no longer in it.
    pub removed: Vec<String>,
    /// Views in both (rebuilt: their parameters or the calibration may differ).
    pub kept: Vec<String>,
}

impl ViewsChange {
    pub(crate) fn between(old: &ViewSet, new: &ViewSet) -> ViewsChange {
        ViewsChange {
            added: new
                .names()
                .filter(|n| !old.contains(n))
                .map(String::from)
                .collect(),
            removed: old
                .names()
                .filter(|n| !new.contains(n))
                .map(String::from)
                .collect(),
            kept: new
                .names()
                .filter(|n| old.contains(n))
                .map(String::from)
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::remap::Image;

    fn calib() -> Calibration {
        Calibration::from_ron(
            include_str!("../../calib/example-waf.ron"),
            std::path::Path::new("example-waf.ron"),
        )
        .unwrap()
    }

    /// A frame with detail everywhere (so that a wrong row or tap shows).
    fn frame(w: usize, h: usize, kind: PixelKind) -> Image {
        let mut img = Image::new(w, h, kind).unwrap();
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for b in img.as_mut().data() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            *b = (state >> 24) as u8;
        }
        img
    }

    #[test]
    fn band_counts_share_the_work_and_leave_small_views_whole() {
        assert_eq!(band_count(20, 100, 512), 1, "under a quarter: whole");
        assert_eq!(band_count(25, 100, 512), 1);
        assert_eq!(band_count(63, 100, 512), 4);
        assert_eq!(band_count(100, 100, 512), MAX_BANDS);
        assert_eq!(band_count(100, 100, 40), 2, "at least 16 rows a band");
        assert_eq!(band_count(100, 100, 10), 1);
        assert_eq!(band_count(0, 0, 512), 1);
        for (h, n) in [(512, 4), (481, 3), (17, 6), (5, 2)] {
            let rows = band_rows(h, n);
            let mut next = 0;
            for &(first, count) in &rows {
                assert_eq!(first, next, "{h} rows in {n}: {rows:?}");
                assert!(count > 0);
                next = first + count;
            }
            assert_eq!(next, h, "{h} rows in {n}: {rows:?}");
        }
    }

    #[test]
    fn a_view_in_bands_renders_exactly_what_its_own_plan_renders() {
        let (w, h) = (640u32, 480u32);
        for interp in [Interp::FIXED, Interp::Nearest, Interp::BilinearF32] {
            for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
                let options = ViewSetOptions {
                    interp,
                    output: kind,
                    fill: 7,
                };
                let set = ViewSet::build(&calib(), &ViewConfig::default(), w, h, options).unwrap();
                let whole = set.views().iter().find(|v| v.name() == "whole").unwrap();
                assert!(
                    whole.bands().len() >= 2,
                    "{interp:?}: the whole view (60 % of the work) is not cut"
                );
                let input = frame(w as usize, h as usize, kind);
                for view in set.views().iter().filter(|v| !v.bands().is_empty()) {
                    let (vw, vh) = view.size();
                    let mut one = Image::new(vw, vh, kind).unwrap();
                    view.plan().run(&input.as_ref(), &mut one.as_mut()).unwrap();
                    let mut assembled = Vec::new();
                    let mut next = 0;
                    for band in view.bands() {
                        assert_eq!(band.first, next);
                        next += band.rows;
                        let mut part = Image::new(vw, band.rows, kind).unwrap();
                        band.plan.run(&input.as_ref(), &mut part.as_mut()).unwrap();
                        assembled.extend_from_slice(part.as_ref().data());
                    }
                    assert_eq!(next, vh, "{}: bands cover every row", view.name());
                    assert!(
                        assembled == one.as_ref().data(),
                        "{} ({interp:?}, {kind:?}): bands differ from the view's plan",
                        view.name()
                    );
                }
                // Every band of every view is one job, the costliest first.
                let jobs: usize = set.views().iter().map(|v| v.pieces()).sum();
                assert_eq!(set.pieces().len(), jobs);
                assert!(jobs <= MAX_JOBS);
            }
        }
    }

    #[test]
    fn area_views_and_the_attention_view_are_rendered_in_one_piece() {
        let options = ViewSetOptions {
            interp: Interp::Area,
            ..ViewSetOptions::default()
        };
        let set = ViewSet::build(&calib(), &ViewConfig::default(), 640, 480, options).unwrap();
        assert!(set.views().iter().all(|v| v.bands().is_empty()));
        assert_eq!(set.pieces().len(), set.views().len());
        // The attention stage runs on polar as soon as it is done: polar first, whole.
        let set = ViewSet::build(
            &calib(),
            &ViewConfig::default(),
            640,
            480,
            ViewSetOptions::default(),
        )
        .unwrap()
        .with_attention(&AttentionSpec {
            view: "polar".into(),
            config: Default::default(),
        })
        .unwrap();
        let polar = set
            .views()
            .iter()
            .position(|v| v.name() == "polar")
            .unwrap();
        assert!(set.views()[polar].bands().is_empty());
        assert_eq!(
            set.pieces()[0],
            Piece {
                view: polar,
                band: None
            }
        );
    }
}
