//! The optional attention stage of a pipeline ([`PipelineBuilder::attention`]): the
//! [`Attention`] stage run on one named Polar or Rf view of every frame, on the processing
//! thread once that frame's views are rendered, its output published as
//! [`Event::Attention`](super::Event::Attention) to subscribers and as
//! [`SinkItem::Attention`](super::SinkItem::Attention) to the sinks that ask for it
//! ([`SinkInput::attention`](super::SinkInput::attention)).
//!
//! Steady state allocates nothing: the output of a frame is written into a recycled
//! [`AttentionOutput`] whose event list was sized for `max_events` when the stage was
//! built.
//!
//! **Reconfiguration.** The stage is a setting of the pipeline, like the sampling kernel:
//! every view set swapped in by [`PipelineHandle::reconfigure`] or
//! [`PipelineHandle::install`] gets it again, on the same view name. A set without that
//! view is rejected ([`ViewSetError::AttentionView`]) and the running one goes on; a set
//! with it rebuilds the stage for the new view (its first frame only starts the
//! comparison: no events), as does a change of the input frame size.
//!
//! [`PipelineBuilder::attention`]: super::PipelineBuilder::attention
//! [`PipelineHandle::reconfigure`]: super::PipelineHandle::reconfigure
//! [`PipelineHandle::install`]: super::PipelineHandle::install
//! [`ViewSetError::AttentionView`]: super::ViewSetError::AttentionView

use crate::attention::{
    Attention, AttentionConfig, AttentionFrame, AttentionPoint, EgoMotion, MotionEvent, PolarGrid,
};
use crate::view::View;
use serde::{Deserialize, Serialize, Serializer};
use std::sync::Arc;

/// The name under which the attention stream is published: subscribe to it by this name
/// (with or without views), and no view may take it while the stage is on.
pub const ATTENTION_STREAM: &str = "attention";

/// The attention stage of a pipeline: which view it runs on, with what settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttentionSpec {
    /// The name of a Polar, ParaFovea or Rf view of the view set.
    pub view: String,
    /// The stage's settings.
    #[serde(default)]
    pub config: AttentionConfig,
}

fn ser_arc_str<S: Serializer>(s: &Arc<str>, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(s)
}

/// The attention stage's output for one frame, shared by every subscriber and sink (a
/// recycled slot: it goes back to the pipeline when the last `Arc` is dropped).
///
/// Serialised as JSON it is also the message of a recording's attention channel
/// (schema `fovea.Attention`, see [`crate::record`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttentionOutput {
    /// The source frame's sequence number.
    pub sequence: u64,
    /// The source frame's driver timestamp (monotonic ns).
    pub timestamp_ns: u64,
    /// When the source says the frame arrived, ns since the Unix epoch.
    pub arrival_unix_ns: u64,
    /// The view it was computed on.
    #[serde(serialize_with = "ser_arc_str")]
    pub view: Arc<str>,
    /// Frames the stage has taken since it was (re)built, this one included (the first
    /// only starts the comparison).
    pub frame: u64,
    /// The camera's own motion, removed.
    pub ego: EgoMotion,
    /// The median residual-change threshold of the rings, grey levels.
    pub threshold: f64,
    /// Where to look next, if anything moves.
    pub attention: Option<AttentionPoint>,
    /// The motion events, strongest first.
    pub events: Vec<MotionEvent>,
    /// What the stage cost on this frame, ns (on the processing thread).
    pub cost_ns: u64,
    /// The layout of the view it was computed on (to draw the events on it:
    /// [`PolarGrid::position_of`]); not serialised.
    #[serde(skip)]
    pub grid: Arc<PolarGrid>,
}

impl AttentionOutput {
    pub(crate) fn empty(
        view: Arc<str>,
        grid: Arc<PolarGrid>,
        max_events: usize,
    ) -> AttentionOutput {
        AttentionOutput {
            sequence: 0,
            timestamp_ns: 0,
            arrival_unix_ns: 0,
            view,
            frame: 0,
            ego: EgoMotion::default(),
            threshold: 0.0,
            attention: None,
            events: Vec::with_capacity(max_events),
            cost_ns: 0,
            grid,
        }
    }

    /// Copy a frame's result in (no allocation: the event list holds `max_events`).
    pub(crate) fn fill(&mut self, out: &AttentionFrame<'_>) {
        self.frame = out.frame;
        self.ego = out.ego;
        self.threshold = out.threshold;
        self.attention = out.attention;
        self.events.clear();
        let room = self.events.capacity();
        self.events
            .extend_from_slice(out.events.get(..room.min(out.events.len())).unwrap_or(&[]));
    }
}

/// The stage as a view set carries it: checked against the set's views and built for its
/// input size (the processing thread runs a copy of `stage`).
#[derive(Debug, Clone)]
pub struct AttentionPlan {
    pub(crate) spec: AttentionSpec,
    pub(crate) index: usize,
    pub(crate) name: Arc<str>,
    pub(crate) stage: Attention,
}

impl AttentionPlan {
    /// The spec it was built from.
    pub fn spec(&self) -> &AttentionSpec {
        &self.spec
    }

    /// The grid of the view it runs on.
    pub fn grid(&self) -> &PolarGrid {
        self.stage.grid()
    }

    pub(crate) fn build(
        spec: &AttentionSpec,
        index: usize,
        name: Arc<str>,
        view: &View<'_>,
    ) -> Result<AttentionPlan, crate::attention::AttentionError> {
        let stage = Attention::new(PolarGrid::of_view(view)?, &spec.config)?;
        Ok(AttentionPlan {
            spec: spec.clone(),
            index,
            name,
            stage,
        })
    }
}
