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

/// One built view: its name, spec and kernel plan.
#[derive(Debug)]
pub struct BuiltView {
    name: Arc<str>,
    spec: Arc<ViewSpec>,
    plan: Remapper,
    width: usize,
    height: usize,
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
}

/// The views of a pipeline for one input size: validated, with every LUT and kernel plan
/// built.
#[derive(Debug)]
pub struct ViewSet {
    input: (u32, u32),
    layout: InputLayout,
    views: Vec<BuiltView>,
    /// Indices of `views`, costliest first (the order jobs are handed to the workers).
    order: Vec<usize>,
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
            });
        }
        let mut order: Vec<usize> = (0..views.len()).collect();
        order.sort_by_key(|&i| std::cmp::Reverse(views[i].plan.tap_count()));
        Ok(ViewSet {
            input: (width, height),
            layout,
            views,
            order,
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
        let built = &self.views[index];
        let view = View::new(built.spec(), &camera)?;
        let plan = AttentionPlan::build(spec, index, built.name_arc().clone(), &view)?;
        self.attention = Some(plan);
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

    /// Indices of the views, costliest first.
    pub(crate) fn order(&self) -> &[usize] {
        &self.order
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
