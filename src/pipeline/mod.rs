//! The live pipeline, and the main entry point for embedding fovea in a program: a capture
//! thread feeding calibrated views to any number of subscribers and sinks, the same code
//! for a camera, a recording or a simulated scene, reconfigurable while it runs.
//!
//! ```text
//! FrameSource ─capture thread─▶ bounded queue ──▶ processing thread + view workers ──▶ Publisher
//!  dequeue, copy into a pooled   (drop oldest,     decode once; every view of the        one bounded
//!  buffer, stamp; reopen with     drops counted)   current ViewSet from its prebuilt     channel per
//!  backoff on Disconnected                         LUT, on persistent workers, into      subscriber
//!        │                                         recycled output frames                and per sink
//!        │                                                 ▲                                 │
//!        │            reconfigure(calibration, views):     │ swapped in between two frames   │
//!        │            the new ViewSet is built on the ─────┘ (ViewsChanged / ViewsMissing)   │
//!        │            caller's thread, checked first                                          ▼
//!        └──── raw frames ─────────────────────────────────────────────────▶ Sinks, one thread each:
//!                                                                            recorder (MCAP), PNG writer,
//!                                                                            network publisher, …
//! ```
//!
//! Everything that crosses threads is immutable and shared: frames as `Arc<Frame>`, views
//! as `Arc<ViewFrame>`, so a view is made once and read by every subscriber without copies.
//! In steady state nothing is spawned or allocated per frame: the view workers are
//! persistent, and every frame and view buffer is recycled once its last reader drops it.
//!
//! Nothing here may block the capture thread: subscribers and sinks each have a bounded
//! channel that loses its own oldest frames (counted) when they fall behind. A sink that
//! fails, or any pipeline thread that panics, is reported once, in [`Stats`] and in
//! [`Stats::result`], and the rest goes on.
//!
//! This module owns threads and channels; it does no maths of its own (views come from
//! [`view`](crate::view), kernels from [`remap`](crate::remap)) and touches files only
//! through sinks and sources.
//!
//! # Embedding
//! ```no_run
//! use fovea::calib::Calibration;
//! use fovea::pipeline::{Event, Pipeline, Status};
//! use fovea::source::SourceSpec;
//! use fovea::view::ViewConfig;
//! use std::time::Duration;
//!
//! let calib = Calibration::load("calib/example-waf.ron".as_ref())?;
//! let pipeline = Pipeline::builder()
//!     .source("v4l2:/dev/video0".parse::<SourceSpec>()?, Default::default())
//!     .calibration(calib.clone())
//!     .views(ViewConfig::default())
//!     .start()?;
//! let fovea_only = pipeline.subscribe(Some(&["fovea"]), 4);
//! // Later, from any thread: new calibration or views, subscribers stay subscribed.
//! let handle = pipeline.handle();
//! handle.reconfigure(&calib, &ViewConfig::default())?;
//! while let Some(event) = fovea_only.recv_timeout(Duration::from_secs(1)) {
//!     match event {
//!         Event::Frame(view) => {
//!             println!("{} #{}: {}×{}", view.view, view.sequence, view.image.width, view.image.height)
//!         }
//!         Event::Status(Status::ViewsMissing { views }) => println!("no longer published: {views:?}"),
//!         Event::Attention(_) | Event::Status(_) => {}
//!     }
//! }
//! let stats = pipeline.stop();
//! stats.result()?; // a failed sink or a panicked thread is an error here
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod attention;
mod cadence;
#[cfg(feature = "png")]
mod png;
mod process;
mod publisher;
mod ring;
mod sink;
mod stats;
mod viewset;

pub use attention::{AttentionOutput, AttentionPlan, AttentionSpec, ATTENTION_STREAM};
#[cfg(feature = "png")]
pub use png::{save_png, PngError, PngSink};
pub use publisher::{SubscriberStats, Subscription};
pub use sink::{
    RecorderSink, Sink, SinkError, SinkInput, SinkItem, SinkReport, SinkStats, ViewFilter,
};
pub use stats::{LatencyPartsMs, RunFailed, Stats};
pub use viewset::{BuiltView, ViewSet, ViewSetError, ViewSetOptions, ViewsChange, MAX_VIEWS};

use crate::attention::AttentionConfig;
use crate::calib::{CalibError, Calibration};
use crate::frame::{FourCc, Frame, FrameFormat, FramePool, PooledBuf};
use crate::record::RecorderOptions;
use crate::remap::{Interp, PixelKind};
use crate::source::{self, FrameSource, OpenOptions, SourceError, SourceSpec, StreamInfo};
use crate::view::{ViewConfig, ViewSpec};
use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use process::{panic_message, CurrentFormat, ProcessCtx, Reload};
use publisher::{lock, Feed, Publisher};
use ring::ArcRing;
use sink::{SinkFeed, SinkShared};
use stats::Counters;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Opens (and after a disconnect, reopens) the source.
pub type SourceFactory = Box<dyn FnMut() -> Result<Box<dyn FrameSource>, SourceError> + Send>;

/// A frame as the capture thread handed it on, with when it did.
struct Captured {
    frame: Arc<Frame>,
    at: Instant,
}

/// One view of one frame, shared by every subscriber.
#[derive(Debug)]
pub struct ViewFrame {
    /// The source frame's sequence number.
    pub sequence: u64,
    /// The source frame's driver timestamp (monotonic ns).
    pub timestamp_ns: u64,
    /// When the source says the frame arrived, ns since the Unix epoch (for a replay: when
    /// it arrived at the recording).
    pub arrival_unix_ns: u64,
    /// Capture-to-publish latency of this view: from the capture thread receiving the
    /// frame to publication, ns.
    pub latency_ns: u64,
    /// When this view was published, ns since the Unix epoch.
    pub published_unix_ns: u64,
    /// The view's name (as in the view configuration), shared by every frame of the view.
    pub view: Arc<str>,
    /// The parameters that made it.
    pub spec: Arc<ViewSpec>,
    /// The pixels (a recycled buffer: it goes back to the pipeline when the last `Arc` of
    /// this frame is dropped; in the heap, or in memory a sink lent the pipeline, e.g. the
    /// Zenoh sink's shared memory: [`Pixels`](crate::remap::Pixels)).
    pub image: crate::remap::Image,
}

/// A change of the pipeline's state, sent to every subscriber in order with the frames.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// The source delivers this stream.
    Streaming(StreamInfo),
    /// The source was lost; the pipeline is reopening it with backoff.
    Disconnected {
        /// What showed it.
        reason: String,
    },
    /// The source was reopened.
    Reconnected(StreamInfo),
    /// The source ended (a recording without looping, or the frame limit).
    EndOfStream,
    /// Views could not be built for a frame size (its frames are skipped), or a view could
    /// not be rendered (counted in [`Stats::views_failed`]); sent once per distinct cause.
    ViewsFailed {
        /// Why, with the view's name.
        reason: String,
    },
    /// A new view set is in place from the next frame on (after
    /// [`PipelineHandle::reconfigure`]).
    ViewsChanged(ViewsChange),
    /// Views this subscriber asked for are not published (any more, or never were); sent
    /// only to the subscribers concerned.
    ViewsMissing {
        /// The names asked for and not in the view set.
        views: Vec<String>,
    },
    /// A sink failed; it is fed no more, the pipeline goes on.
    SinkFailed {
        /// The sink's name.
        sink: String,
        /// Why, every cause once.
        reason: String,
    },
    /// A pipeline thread panicked; the run is failed ([`Stats::result`]).
    ThreadPanicked {
        /// Which thread (`capture`, `processing`).
        thread: String,
        /// The panic message.
        message: String,
    },
    /// The pipeline stopped; no more events follow. It comes once the sinks have finished
    /// too, so a sink that fails while it drains is heard of first; each sink gets it as
    /// its last item, before it finishes.
    Stopped,
}

/// What a subscriber receives.
#[derive(Debug, Clone)]
pub enum Event {
    /// A view frame.
    Frame(Arc<ViewFrame>),
    /// The attention stage's output for one frame (when the pipeline runs it, see
    /// [`PipelineBuilder::attention`]); to subscribers of every stream or of
    /// [`ATTENTION_STREAM`].
    Attention(Arc<AttentionOutput>),
    /// A status change.
    Status(Status),
}

/// Why the pipeline could not start.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The builder lacks something.
    #[error("pipeline: {0}")]
    Config(String),
    /// The source could not be opened.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The calibration does not fit the source's frames.
    #[error(transparent)]
    Calibration(#[from] CalibError),
    /// The view set is invalid for the source's frames.
    #[error(transparent)]
    Views(#[from] ViewSetError),
    /// A sink could not start.
    #[error("sink '{sink}' cannot start")]
    Sink {
        /// The sink's name.
        sink: String,
        /// Why.
        #[source]
        source: SinkError,
    },
    /// A thread could not be started.
    #[error("pipeline: cannot start the {what} thread")]
    Thread {
        /// Which thread.
        what: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Why a reconfiguration was not applied. In every case the running configuration is
/// untouched.
#[derive(Debug, thiserror::Error)]
pub enum ReconfigureError {
    /// The new calibration or views are invalid.
    #[error("the new configuration was rejected; the running one goes on")]
    Invalid(#[source] ViewSetError),
    /// The pipeline has stopped.
    #[error("the pipeline has stopped; nothing to reconfigure")]
    Stopped,
    /// The processing thread did not take the new views in time (it will, at its next
    /// frame, unless it is stuck).
    #[error("the processing thread did not take the new views within {0:?}")]
    Timeout(Duration),
}

/// Configures and starts a [`Pipeline`].
pub struct PipelineBuilder {
    publisher: Arc<Publisher>,
    factory: Option<(String, SourceFactory)>,
    calibration: Option<Calibration>,
    views: ViewConfig,
    options: ViewSetOptions,
    queue_depth: usize,
    frame_timeout: Duration,
    backoff: (Duration, Duration),
    max_frames: Option<u64>,
    parallel_views: bool,
    low_latency: bool,
    sinks: Vec<Box<dyn Sink>>,
    lossless: bool,
    attention: Option<AttentionSpec>,
}

impl Default for PipelineBuilder {
    fn default() -> Self {
        PipelineBuilder {
            publisher: Arc::new(Publisher::default()),
            factory: None,
            calibration: None,
            views: ViewConfig::default(),
            options: ViewSetOptions::default(),
            queue_depth: 2,
            frame_timeout: Duration::from_millis(500),
            backoff: (Duration::from_millis(50), Duration::from_secs(2)),
            max_frames: None,
            parallel_views: true,
            low_latency: true,
            sinks: Vec::new(),
            lossless: false,
            attention: None,
        }
    }
}

impl PipelineBuilder {
    /// Open frames from a source spec (`v4l2:/dev/video0`, `replay:FILE.mcap`, …),
    /// reopening it the same way after a disconnect.
    pub fn source(mut self, spec: SourceSpec, options: OpenOptions) -> Self {
        let name = spec.to_string();
        self.factory = Some((name, Box::new(move || source::open(&spec, &options))));
        self
    }

    /// Open frames with a function of your own (called again after a disconnect).
    pub fn source_factory(mut self, name: &str, factory: SourceFactory) -> Self {
        self.factory = Some((name.to_string(), factory));
        self
    }

    /// The camera's calibration (scaled to the frame size when the aspect ratio matches).
    pub fn calibration(mut self, calibration: Calibration) -> Self {
        self.calibration = Some(calibration);
        self
    }

    /// The views to publish.
    pub fn views(mut self, views: ViewConfig) -> Self {
        self.views = views;
        self
    }

    /// The sampling kernel for every view (RF views always average their footprint with
    /// `Area`).
    pub fn interp(mut self, interp: Interp) -> Self {
        self.options.interp = interp;
        self
    }

    /// Decode to Gray8 (default) or Rgb8.
    pub fn output(mut self, kind: PixelKind) -> Self {
        self.options.output = kind;
        self
    }

    /// Grey level outside the field of view.
    pub fn fill(mut self, fill: u8) -> Self {
        self.options.fill = fill;
        self
    }

    /// Frames waiting for processing before the oldest is dropped (default 2).
    pub fn queue_depth(mut self, depth: usize) -> Self {
        self.queue_depth = depth.max(1);
        self
    }

    /// How long the capture thread waits for one frame (default 500 ms).
    pub fn frame_timeout(mut self, timeout: Duration) -> Self {
        self.frame_timeout = timeout;
        self
    }

    /// Reconnect backoff: first wait and the cap it doubles up to.
    pub fn backoff(mut self, first: Duration, max: Duration) -> Self {
        self.backoff = (first, max.max(first));
        self
    }

    /// Stop after this many frames from the source.
    pub fn max_frames(mut self, frames: u64) -> Self {
        self.max_frames = Some(frames);
        self
    }

    /// Render the views of a frame on several cores (default: persistent workers, one per
    /// core besides the processing thread) or all on the processing thread.
    pub fn parallel_views(mut self, parallel: bool) -> Self {
        self.parallel_views = parallel;
        self
    }

    /// Low-latency waiting (default on): around the predicted arrival of each frame of a
    /// steady source, the processing thread and the view workers poll instead of
    /// blocking, so no thread has to be woken to handle a frame (0.1–0.5 ms per hand-off on
    /// an idle machine); the cost is a fraction of a millisecond of CPU per frame and
    /// thread (`fovea bench pipeline` measures both). Off: every wait blocks.
    pub fn low_latency(mut self, on: bool) -> Self {
        self.low_latency = on;
        self
    }

    /// Lossless hand-off: when processing is behind, the capture thread waits instead of
    /// dropping the oldest frame. For replaying recordings as fast as possible (every frame
    /// processed); never for a live camera, whose driver would drop frames instead.
    pub fn lossless(mut self, lossless: bool) -> Self {
        self.lossless = lossless;
        self
    }

    /// Run the attention stage ([`crate::attention`]) on the view named `view` (a Polar
    /// or Rf view of the set) of every frame, after the views are rendered; its output goes
    /// to subscribers as [`Event::Attention`] and to sinks that ask for it as
    /// [`SinkItem::Attention`]. A view set without that view is a start error, and a
    /// reconfiguration to one is rejected (see [`AttentionSpec`]).
    pub fn attention(mut self, config: AttentionConfig, view: &str) -> Self {
        self.attention = Some(AttentionSpec {
            view: view.to_string(),
            config,
        });
        self
    }

    /// Subscribe before the pipeline starts, so the subscription sees every frame from the
    /// first (a subscription made on the running [`Pipeline`] sees what comes after it).
    pub fn subscribe(&self, views: Option<&[&str]>, depth: usize) -> Subscription {
        self.publisher.subscribe(
            views.map(|v| v.iter().map(|s| s.to_string()).collect()),
            depth,
        )
    }

    /// Feed a sink (its own thread and bounded channel; see [`Sink`]).
    pub fn sink(mut self, sink: Box<dyn Sink>) -> Self {
        self.sinks.push(sink);
        self
    }

    /// Also record the raw frames to an MCAP file (a [`RecorderSink`]).
    pub fn record(self, path: PathBuf) -> Self {
        self.sink(Box::new(RecorderSink::new(
            &path,
            RecorderOptions::default(),
        )))
    }

    /// Open the source, build the views, open the sinks, start the threads.
    pub fn start(self) -> Result<Pipeline, PipelineError> {
        let (name, mut factory) = self
            .factory
            .ok_or_else(|| PipelineError::Config("no source given".into()))?;
        let calibration = self
            .calibration
            .ok_or_else(|| PipelineError::Config("no calibration given".into()))?;
        let mut src = factory()?;
        let stream = src.stream().clone();
        // Build the views now, so a calibration or view that cannot work is an error at
        // start, not a silent stream of skipped frames.
        let set = ViewSet::build(
            &calibration,
            &self.views,
            stream.format.width,
            stream.format.height,
            self.options,
        )?;
        let set = match &self.attention {
            Some(spec) => set.with_attention(spec)?,
            None => set,
        };
        let publisher = self.publisher.clone();
        let counters = Arc::new(Mutex::new(Counters::new()));
        let stop = Arc::new(AtomicBool::new(false));

        // Sinks: opened here (an error is a start error), then each on its thread.
        let mut raw_feeds = Vec::new();
        let mut sinks = Vec::new();
        let sink_threads = Arc::new(SinkThreads::default());
        let mut raw_depth = 0;
        for mut sink in self.sinks {
            let sink_name = sink.name().to_string();
            sink.open(&stream).map_err(|source| PipelineError::Sink {
                sink: sink_name.clone(),
                source,
            })?;
            let wants = sink.wants();
            let shared = Arc::new(SinkShared::new(&sink_name));
            let (feed, rx): (SinkFeed, _) = Feed::new(wants.depth, shared.dropped.clone());
            if wants.raw_frames {
                raw_feeds.push(feed.clone());
                raw_depth += wants.depth.max(1);
            }
            publisher.add_sink(
                wants.views.clone(),
                wants.attention,
                feed,
                sink.pixel_allocator(),
            );
            let thread = {
                let shared = shared.clone();
                let publisher = publisher.clone();
                std::thread::Builder::new()
                    .name(format!("fovea-sink-{sink_name}"))
                    .spawn(move || {
                        let fail = |reason: &str| {
                            publisher.status(&Status::SinkFailed {
                                sink: shared.name.clone(),
                                reason: reason.to_string(),
                            })
                        };
                        let r = catch_unwind(AssertUnwindSafe(|| {
                            sink::run_sink(sink, rx, &shared, fail)
                        }));
                        if let Err(p) = r {
                            let reason = format!("the sink panicked: {}", panic_message(&*p));
                            if shared.fail(reason.clone()) {
                                fail(&reason);
                            }
                        }
                    })
                    .map_err(|source| PipelineError::Thread {
                        what: "sink",
                        source,
                    })?
            };
            sinks.push(shared.clone());
            lock(&sink_threads.0).push((shared, thread));
        }

        src.start()?;
        publisher.set_stream(stream.clone());
        // Subscribers that were there before the start learn the stream now (then, if they
        // asked for views that are not in the set, that too); later ones when they subscribe.
        publisher.status(&Status::Streaming(stream.clone()));
        publisher.set_views(set.published());
        let (tx, rx) = bounded::<Captured>(self.queue_depth);
        let format: CurrentFormat = Arc::new(Mutex::new(stream.format));
        let (control_tx, control_rx) = bounded::<Reload>(1);
        let handle = PipelineHandle {
            control: control_tx,
            format: format.clone(),
            options: self.options,
            publisher: publisher.clone(),
            attention: self.attention.clone(),
        };
        let capture = {
            let ring_slots = self.queue_depth + raw_depth + 4;
            // Every frame slot and buffer the worst case can hold, made now: a frame can
            // only be held by the queue, a raw sink's channel and their consumers, so no
            // later peak makes the capture thread allocate.
            let mut ring = ArcRing::new(ring_slots);
            let held: Vec<_> = (0..ring_slots)
                .map(|_| ring.take(|| Ok::<_, std::convert::Infallible>(empty_frame())))
                .filter_map(Result::ok)
                .collect();
            for slot in held {
                ring.put(slot);
            }
            let pool = FramePool::new(ring_slots + 4);
            if let Some(len) = stream.format.frame_len() {
                let bufs: Vec<_> = (0..ring_slots + 2).map(|_| pool.take(len)).collect();
                drop(bufs);
            }
            let mut ctx = CaptureCtx {
                name,
                factory,
                tx,
                oldest: rx.clone(),
                raw: raw_feeds,
                ring,
                pool,
                publisher: publisher.clone(),
                counters: counters.clone(),
                stop: stop.clone(),
                timeout: self.frame_timeout,
                backoff: self.backoff,
                max_frames: self.max_frames,
                lossless: self.lossless,
            };
            std::thread::Builder::new()
                .name("fovea-capture".into())
                .spawn(move || {
                    let r = catch_unwind(AssertUnwindSafe(|| ctx.run(src)));
                    if let Err(p) = r {
                        // Reported before `ctx` (and with it the queue's sender) goes, so
                        // subscribers hear of it before `Stopped`.
                        ctx.panicked("capture", &*p);
                    }
                    drop(ctx);
                })
                .map_err(|source| PipelineError::Thread {
                    what: "capture",
                    source,
                })?
        };
        let processing = {
            let workers = if self.parallel_views {
                std::thread::available_parallelism()
                    .map_or(1, |n| n.get())
                    .clamp(1, 8)
                    - 1
            } else {
                0
            };
            let ctx = ProcessCtx {
                set: Arc::new(set),
                workers,
                low_latency: self.low_latency,
                publisher: publisher.clone(),
                counters: counters.clone(),
                control: control_rx,
                format,
            };
            let publisher = publisher.clone();
            let counters = counters.clone();
            let (stop, sink_threads) = (stop.clone(), sink_threads.clone());
            std::thread::Builder::new()
                .name("fovea-process".into())
                .spawn(move || {
                    if let Err(p) = catch_unwind(AssertUnwindSafe(|| ctx.run(rx))) {
                        report_panic(&publisher, &counters, "processing", &*p);
                        // No views without it: capture ends too, so the raw sinks can.
                        stop.store(true, Ordering::SeqCst);
                    }
                    // Capture has ended (it held the queue's sender); the sinks finish what
                    // they were given, and any failure of theirs is heard before `Stopped`.
                    sink_threads.finish(&publisher);
                    publisher.status(&Status::Stopped);
                })
                .map_err(|source| PipelineError::Thread {
                    what: "processing",
                    source,
                })?
        };
        Ok(Pipeline {
            publisher,
            counters,
            stop,
            capture: Some(capture),
            processing: Some(processing),
            sinks,
            sink_threads,
            handle,
            stream,
        })
    }
}

fn report_panic(
    publisher: &Publisher,
    counters: &Mutex<Counters>,
    thread: &str,
    payload: &(dyn std::any::Any + Send),
) {
    let message = panic_message(payload);
    lock(counters)
        .failures
        .push(format!("the {thread} thread panicked: {message}"));
    publisher.status(&Status::ThreadPanicked {
        thread: thread.to_string(),
        message,
    });
}

/// A cloneable handle on a running pipeline, for other threads (a daemon's reload signal,
/// a control socket): reconfigure it, subscribe to it.
#[derive(Clone)]
pub struct PipelineHandle {
    control: Sender<Reload>,
    format: CurrentFormat,
    options: ViewSetOptions,
    publisher: Arc<Publisher>,
    attention: Option<AttentionSpec>,
}

impl PipelineHandle {
    /// How long [`reconfigure`](Self::reconfigure) waits for the processing thread.
    pub const RELOAD_TIMEOUT: Duration = Duration::from_secs(10);

    /// Swap in a new calibration and view set between two frames, every subscriber staying
    /// subscribed. The LUTs are built here, on the caller's thread, while the pipeline goes
    /// on with the old ones; an invalid configuration is rejected with the old one still
    /// running. Returns once the processing thread has the new set: subscribers get
    /// `ViewsChanged` before its first frame, and a subscriber that asked for a view no
    /// longer published gets `ViewsMissing`. The attention stage, if on, is rebuilt on
    /// its view of the new set; a set without that view is rejected.
    pub fn reconfigure(
        &self,
        calibration: &Calibration,
        views: &ViewConfig,
    ) -> Result<ViewsChange, ReconfigureError> {
        let format = *lock(&self.format);
        let set = ViewSet::build(
            calibration,
            views,
            format.width,
            format.height,
            self.options,
        )
        .map_err(ReconfigureError::Invalid)?;
        self.install(set)
    }

    /// Swap in a view set built elsewhere (for another input size it is rebuilt for the
    /// frames' size on the processing thread). A set without an attention stage gets the
    /// pipeline's, if it runs one (an error if the set lacks its view).
    pub fn install(&self, set: ViewSet) -> Result<ViewsChange, ReconfigureError> {
        let set = match (&self.attention, set.attention().is_some()) {
            (Some(spec), false) => set
                .with_attention(spec)
                .map_err(ReconfigureError::Invalid)?,
            _ => set,
        };
        let (done, applied) = bounded(1);
        self.control
            .send_timeout(Reload { set, done }, Self::RELOAD_TIMEOUT)
            .map_err(|e| match e {
                crossbeam_channel::SendTimeoutError::Timeout(_) => {
                    ReconfigureError::Timeout(Self::RELOAD_TIMEOUT)
                }
                crossbeam_channel::SendTimeoutError::Disconnected(_) => ReconfigureError::Stopped,
            })?;
        applied
            .recv_timeout(Self::RELOAD_TIMEOUT)
            .map_err(|e| match e {
                crossbeam_channel::RecvTimeoutError::Timeout => {
                    ReconfigureError::Timeout(Self::RELOAD_TIMEOUT)
                }
                crossbeam_channel::RecvTimeoutError::Disconnected => ReconfigureError::Stopped,
            })
    }

    /// Subscribe (as [`Pipeline::subscribe`]).
    pub fn subscribe(&self, views: Option<&[&str]>, depth: usize) -> Subscription {
        self.publisher.subscribe_late(
            views.map(|v| v.iter().map(|s| s.to_string()).collect()),
            depth,
        )
    }
}

/// A running pipeline. Dropping it stops it.
pub struct Pipeline {
    publisher: Arc<Publisher>,
    counters: Arc<Mutex<Counters>>,
    stop: Arc<AtomicBool>,
    capture: Option<JoinHandle<()>>,
    processing: Option<JoinHandle<()>>,
    sinks: Vec<Arc<SinkShared>>,
    sink_threads: Arc<SinkThreads>,
    handle: PipelineHandle,
    stream: StreamInfo,
}

impl Pipeline {
    /// A builder.
    pub fn builder() -> PipelineBuilder {
        PipelineBuilder::default()
    }

    /// Subscribe to some views (by name; `None`: all) with a channel of `depth` events. The
    /// first event is `Streaming` with the current stream (then `ViewsMissing` if a name
    /// asked for is not published); frames published before this call are not seen (use
    /// [`PipelineBuilder::subscribe`] to see every frame).
    pub fn subscribe(&self, views: Option<&[&str]>, depth: usize) -> Subscription {
        self.handle.subscribe(views, depth)
    }

    /// A handle for other threads (reconfigure, subscribe).
    pub fn handle(&self) -> PipelineHandle {
        self.handle.clone()
    }

    /// [`PipelineHandle::reconfigure`] on this pipeline.
    pub fn reconfigure(
        &self,
        calibration: &Calibration,
        views: &ViewConfig,
    ) -> Result<ViewsChange, ReconfigureError> {
        self.handle.reconfigure(calibration, views)
    }

    /// The stream the source delivered at start.
    pub fn stream(&self) -> &StreamInfo {
        &self.stream
    }

    /// Statistics so far.
    pub fn stats(&self) -> Stats {
        let subs = self.publisher.stats();
        let sinks = self.sinks.iter().map(|s| s.stats()).collect();
        lock(&self.counters).snapshot(subs, sinks)
    }

    /// Whether the source has ended, every frame is processed and every sink has finished.
    pub fn is_finished(&self) -> bool {
        self.processing.as_ref().is_none_or(|h| h.is_finished())
    }

    /// Block until [`is_finished`](Self::is_finished), or `timeout` passes;
    /// whether it finished.
    pub fn wait(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while !self.is_finished() {
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    /// Stop capture, let processing finish the frames already captured, join every
    /// thread, finish every sink; the final statistics (see [`Stats::result`]).
    pub fn stop(mut self) -> Stats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Each thread catches its own panic and reports it; a join error is left only for a
        // panic inside that reporting, which must not bring the caller down as well.
        for (what, h) in [
            ("capture", self.capture.take()),
            ("processing", self.processing.take()),
        ] {
            if let Some(h) = h {
                if h.join().is_err() {
                    lock(&self.counters)
                        .failures
                        .push(format!("the {what} thread panicked"));
                }
            }
        }
        // The processing thread finished the sinks and sent `Stopped` before it ended;
        // unless it could not.
        self.sink_threads.finish(&self.publisher);
        if !self.publisher.has_stopped() {
            self.publisher.status(&Status::Stopped);
        }
    }
}

/// The sinks' threads, joined by whichever of the processing thread (at its end) and
/// [`Pipeline::stop`] comes first.
#[derive(Default)]
struct SinkThreads(Mutex<Vec<(Arc<SinkShared>, JoinHandle<()>)>>);

impl SinkThreads {
    /// The capture thread has let go of its feeds; now the publisher does (with `Stopped`,
    /// each sink's last item), and each sink drains its channel and finishes.
    fn finish(&self, publisher: &Publisher) {
        publisher.stop_sinks();
        let threads = std::mem::take(&mut *lock(&self.0));
        for (shared, h) in threads {
            if h.join().is_err() {
                shared.fail("the sink thread panicked".into());
            }
        }
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        self.shutdown();
    }
}

struct CaptureCtx {
    name: String,
    factory: SourceFactory,
    tx: Sender<Captured>,
    oldest: Receiver<Captured>,
    /// Sinks that take raw frames.
    raw: Vec<SinkFeed>,
    /// Recycled `Arc<Frame>`s.
    ring: ArcRing<Frame>,
    pool: FramePool,
    lossless: bool,
    publisher: Arc<Publisher>,
    counters: Arc<Mutex<Counters>>,
    stop: Arc<AtomicBool>,
    timeout: Duration,
    backoff: (Duration, Duration),
    max_frames: Option<u64>,
}

fn empty_frame() -> Frame {
    Frame {
        sequence: 0,
        timestamp_ns: 0,
        arrival_unix_ns: 0,
        format: FrameFormat::packed(FourCc::GREY, 0, 0),
        data: PooledBuf::default(),
    }
}

impl CaptureCtx {
    fn count(&self, f: impl FnOnce(&mut Counters)) {
        f(&mut lock(&self.counters));
    }

    fn panicked(&self, thread: &str, payload: &(dyn std::any::Any + Send)) {
        report_panic(&self.publisher, &self.counters, thread, payload);
    }

    /// The frame in a recycled `Arc` (its previous frame's buffer goes back to the pool).
    fn share(&mut self, frame: Frame) -> Arc<Frame> {
        let Ok(mut slot) = self
            .ring
            .take(|| Ok::<_, std::convert::Infallible>(empty_frame()));
        let shared = match Arc::get_mut(&mut slot) {
            Some(f) => {
                *f = frame;
                slot
            }
            None => Arc::new(frame),
        };
        self.ring.put(shared.clone());
        shared
    }

    fn run(&mut self, mut src: Box<dyn FrameSource>) {
        let mut frames = 0u64;
        // Source counters of earlier connections, so reopening does not reset them.
        let (mut base_dropped, mut base_corrupt) = (0u64, 0u64);
        loop {
            if self.stop.load(Ordering::SeqCst) {
                let _ = src.stop();
                break;
            }
            if self.max_frames.is_some_and(|m| frames >= m) {
                let _ = src.stop();
                self.publisher.status(&Status::EndOfStream);
                break;
            }
            match src.next_frame(&self.pool, self.timeout) {
                Ok(frame) => {
                    frames += 1;
                    let s = src.stats();
                    self.count(|c| {
                        c.frames_in += 1;
                        c.source_dropped = base_dropped + s.dropped;
                        c.source_corrupt = base_corrupt + s.corrupt;
                    });
                    let frame = self.share(frame);
                    for feed in &self.raw {
                        // Bounded too; a full sink loses its oldest frame, counted there.
                        feed.offer(SinkItem::Frame(frame.clone()));
                    }
                    self.hand_on(Captured {
                        frame,
                        at: Instant::now(),
                    });
                }
                Err(SourceError::Timeout { .. }) => self.count(|c| c.timeouts += 1),
                Err(SourceError::EndOfStream { .. }) => {
                    self.publisher.status(&Status::EndOfStream);
                    break;
                }
                Err(e) => {
                    // Disconnected, or an I/O error mid-stream: the device is in no state to
                    // go on. Reopen it with backoff; subscribers stay subscribed.
                    let s = src.stats();
                    base_dropped += s.dropped;
                    base_corrupt += s.corrupt;
                    let _ = src.stop();
                    drop(src);
                    self.count(|c| c.disconnects += 1);
                    let reason = crate::error::Chain(&e).to_string();
                    tracing::warn!("{}: {reason}; reopening", self.name);
                    self.publisher.status(&Status::Disconnected { reason });
                    match self.reopen() {
                        Some(new) => {
                            src = new;
                            self.count(|c| c.reconnects += 1);
                            self.publisher
                                .status(&Status::Reconnected(src.stream().clone()));
                        }
                        None => break,
                    }
                }
            }
        }
        // Dropping the sender (with `self`) lets processing drain what is queued and finish.
    }

    /// Newest wins: when processing is behind, drop the oldest waiting frame (or, lossless,
    /// wait for room while watching the stop flag).
    fn hand_on(&self, item: Captured) {
        let mut item = item;
        if self.lossless {
            loop {
                match self.tx.send_timeout(item, Duration::from_millis(20)) {
                    Ok(()) => return,
                    Err(crossbeam_channel::SendTimeoutError::Timeout(back)) => {
                        if self.stop.load(Ordering::SeqCst) {
                            return;
                        }
                        item = back;
                    }
                    Err(crossbeam_channel::SendTimeoutError::Disconnected(_)) => return,
                }
            }
        }
        for _ in 0..4 {
            match self.tx.try_send(item) {
                Ok(()) => return,
                Err(TrySendError::Full(back)) => {
                    if self.oldest.try_recv().is_ok() {
                        self.count(|c| c.dropped_queue += 1);
                    }
                    item = back;
                }
                Err(TrySendError::Disconnected(_)) => return,
            }
        }
        self.count(|c| c.dropped_queue += 1);
    }

    /// Reopen with exponential backoff until it works or the pipeline stops.
    fn reopen(&mut self) -> Option<Box<dyn FrameSource>> {
        let mut wait = self.backoff.0;
        loop {
            // Sleep in small steps so stop() is prompt.
            let until = Instant::now() + wait;
            while Instant::now() < until {
                if self.stop.load(Ordering::SeqCst) {
                    return None;
                }
                std::thread::sleep(Duration::from_millis(5).min(wait));
            }
            match (self.factory)() {
                Ok(mut src) => match src.start() {
                    Ok(()) => return Some(src),
                    Err(e) => tracing::debug!(
                        "{}: restart failed: {}",
                        self.name,
                        crate::error::Chain(&e)
                    ),
                },
                Err(e) => {
                    tracing::debug!("{}: reopen failed: {}", self.name, crate::error::Chain(&e))
                }
            }
            wait = (wait * 2).min(self.backoff.1);
        }
    }
}

/// The calibration for frames of `w × h`: the crate's one rule,
/// [`Calibration::for_frame`] (as is, scaled for the same aspect ratio, an error
/// otherwise).
pub fn for_frame(calibration: &Calibration, w: u32, h: u32) -> Result<Calibration, CalibError> {
    calibration.for_frame(w, h)
}
