//! The live pipeline: a capture thread feeding calibrated views to any number of
//! subscribers, the same code for a camera, a recording or a simulated scene.
//!
//! ```text
//! FrameSource ──capture thread──▶ bounded queue (drop oldest) ──processing thread──▶ Publisher
//!   dequeue, copy into a pooled       newest frame wins,        decode, every view     one bounded
//!   buffer, stamp; reopen with        every drop counted        from its prebuilt LUT  channel per
//!   backoff on Disconnected                 │                   (views in parallel)    subscriber
//!                                           └──▶ recorder thread (optional, raw frames to MCAP)
//! ```
//!
//! Everything that crosses threads is immutable and shared: frames as `Arc<Frame>`, views
//! as `Arc<ViewFrame>`, so a view is made once and read by every subscriber without copies.
//!
//! # Embedding
//! ```no_run
//! use fovea::calib::Calibration;
//! use fovea::pipeline::{Event, Pipeline};
//! use fovea::source::SourceSpec;
//! use fovea::view::ViewConfig;
//! use std::time::Duration;
//!
//! let calib = Calibration::load("calib/example-waf.ron".as_ref())?;
//! let pipeline = Pipeline::builder()
//!     .source("v4l2:/dev/video0".parse::<SourceSpec>()?, Default::default())
//!     .calibration(calib)
//!     .views(ViewConfig::default())
//!     .start()?;
//! let fovea_only = pipeline.subscribe(Some(&["fovea"]), 4);
//! while let Some(event) = fovea_only.recv_timeout(Duration::from_secs(1)) {
//!     if let Event::Frame(view) = event {
//!         println!("{} #{}: {}×{}", view.view, view.sequence, view.image.width, view.image.height);
//!     }
//! }
//! let stats = pipeline.stop();
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod publisher;
mod stats;

pub use publisher::{SubscriberStats, Subscription};
pub use stats::Stats;

use crate::calib::{CalibError, Calibration};
use crate::frame::decode::Decoder;
use crate::frame::{Frame, FrameFormat, FramePool};
use crate::record::RecordError;
use crate::record::{Recorder, RecorderOptions};
use crate::remap::{Image, ImageRef, InputLayout, Interp, PixelKind, Remapper};
use crate::source::{self, FrameSource, OpenOptions, SourceError, SourceSpec, StreamInfo};
use crate::view::{View, ViewConfig, ViewError, ViewSpec};
use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use publisher::Publisher;
use stats::Counters;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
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
    /// The view's name (as in the view configuration).
    pub view: String,
    /// The parameters that made it.
    pub spec: Arc<ViewSpec>,
    /// The pixels.
    pub image: Image,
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
    /// The views could not be built for a frame format; frames of it are skipped.
    ViewsFailed {
        /// Why.
        reason: String,
    },
    /// The recorder failed; recording stopped, the pipeline goes on.
    RecordingFailed {
        /// Why.
        reason: String,
    },
    /// The pipeline stopped; no more events follow.
    Stopped,
}

/// What a subscriber receives.
#[derive(Debug, Clone)]
pub enum Event {
    /// A view frame.
    Frame(Arc<ViewFrame>),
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
    /// A view could not be built.
    #[error(transparent)]
    View(#[from] ViewError),
    /// The recording could not be created.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A thread could not be started.
    #[error("pipeline: cannot start the {what} thread: {source}")]
    Thread {
        /// Which thread.
        what: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
}

/// Configures and starts a [`Pipeline`].
pub struct PipelineBuilder {
    publisher: Arc<Publisher>,
    factory: Option<(String, SourceFactory)>,
    calibration: Option<Calibration>,
    views: ViewConfig,
    interp: Interp,
    output: PixelKind,
    fill: u8,
    queue_depth: usize,
    frame_timeout: Duration,
    backoff: (Duration, Duration),
    max_frames: Option<u64>,
    parallel_views: bool,
    record: Option<PathBuf>,
    lossless: bool,
}

impl Default for PipelineBuilder {
    fn default() -> Self {
        PipelineBuilder {
            publisher: Arc::new(Publisher::default()),
            factory: None,
            calibration: None,
            views: ViewConfig::default(),
            interp: Interp::FIXED,
            output: PixelKind::Gray8,
            fill: 0,
            queue_depth: 2,
            frame_timeout: Duration::from_millis(500),
            backoff: (Duration::from_millis(50), Duration::from_secs(2)),
            max_frames: None,
            parallel_views: true,
            record: None,
            lossless: false,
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
        self.interp = interp;
        self
    }

    /// Decode to Gray8 (default) or Rgb8.
    pub fn output(mut self, kind: PixelKind) -> Self {
        self.output = kind;
        self
    }

    /// Grey level outside the field of view.
    pub fn fill(mut self, fill: u8) -> Self {
        self.fill = fill;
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

    /// Compute the views of a frame in parallel (default) or one after another.
    pub fn parallel_views(mut self, parallel: bool) -> Self {
        self.parallel_views = parallel;
        self
    }

    /// Lossless hand-off: when processing is behind, the capture thread waits instead of
    /// dropping the oldest frame. For replaying recordings as fast as possible (every frame
    /// processed); never for a live camera, whose driver would drop frames instead.
    pub fn lossless(mut self, lossless: bool) -> Self {
        self.lossless = lossless;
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

    /// Also record the raw frames to an MCAP file.
    pub fn record(mut self, path: PathBuf) -> Self {
        self.record = Some(path);
        self
    }

    /// Open the source, build the views, start the threads.
    pub fn start(self) -> Result<Pipeline, PipelineError> {
        let (name, mut factory) = self
            .factory
            .ok_or_else(|| PipelineError::Config("no source given".into()))?;
        let calibration = self
            .calibration
            .ok_or_else(|| PipelineError::Config("no calibration given".into()))?;
        if self.views.views.is_empty() {
            return Err(PipelineError::Config("the view set is empty".into()));
        }
        let output = self.output;
        let mut src = factory()?;
        let stream = src.stream().clone();
        // Build the views now, so a calibration or view that cannot work is an error at
        // start, not a silent stream of skipped frames.
        let specs: Vec<Arc<ViewSpec>> = self.views.views.iter().cloned().map(Arc::new).collect();
        let viewset = ViewSet::build(
            &calibration,
            &specs,
            &stream.format,
            self.interp,
            output,
            self.fill,
        )?;
        src.start()?;

        let publisher = self.publisher.clone();
        publisher.set_stream(stream.clone());
        let counters = Arc::new(Mutex::new(Counters::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = bounded::<Captured>(self.queue_depth);
        let recorder = match &self.record {
            Some(path) => Some(RecorderThread::start(path, &stream, &publisher)?),
            None => None,
        };
        let capture = {
            let ctx = CaptureCtx {
                name,
                factory,
                tx,
                oldest: rx.clone(),
                recorder: recorder.as_ref().map(|r| r.tx.clone()),
                publisher: publisher.clone(),
                counters: counters.clone(),
                stop: stop.clone(),
                timeout: self.frame_timeout,
                backoff: self.backoff,
                max_frames: self.max_frames,
                lossless: self.lossless,
            };
            let stream = stream.clone();
            std::thread::Builder::new()
                .name("fovea-capture".into())
                .spawn(move || ctx.run(src, stream))
                .map_err(|source| PipelineError::Thread {
                    what: "capture",
                    source,
                })?
        };
        let processing = {
            let ctx = ProcessCtx {
                calibration,
                specs,
                interp: self.interp,
                output,
                fill: self.fill,
                parallel: self.parallel_views,
                publisher: publisher.clone(),
                counters: counters.clone(),
            };
            std::thread::Builder::new()
                .name("fovea-process".into())
                .spawn(move || ctx.run(rx, viewset))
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
            recorder,
            stream,
        })
    }
}

/// A running pipeline. Dropping it stops it.
pub struct Pipeline {
    publisher: Arc<Publisher>,
    counters: Arc<Mutex<Counters>>,
    stop: Arc<AtomicBool>,
    capture: Option<JoinHandle<()>>,
    processing: Option<JoinHandle<()>>,
    recorder: Option<RecorderThread>,
    stream: StreamInfo,
}

impl Pipeline {
    /// A builder.
    pub fn builder() -> PipelineBuilder {
        PipelineBuilder::default()
    }

    /// Subscribe to some views (by name; `None`: all) with a channel of `depth` events. The
    /// first event is `Streaming` with the current stream; frames published before this
    /// call are not seen (use [`PipelineBuilder::subscribe`] to see every frame).
    pub fn subscribe(&self, views: Option<&[&str]>, depth: usize) -> Subscription {
        let sub = self.publisher.subscribe(
            views.map(|v| v.iter().map(|s| s.to_string()).collect()),
            depth,
        );
        self.publisher.greet(sub.id());
        sub
    }

    /// The stream the source delivered at start.
    pub fn stream(&self) -> &StreamInfo {
        &self.stream
    }

    /// Statistics so far.
    pub fn stats(&self) -> Stats {
        let subs = self.publisher.stats();
        self.counters
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .snapshot(subs)
    }

    /// Whether the source has ended and every frame is processed.
    pub fn is_finished(&self) -> bool {
        self.processing.as_ref().is_none_or(|h| h.is_finished())
    }

    /// Wait until the source ends and every frame is processed, or `timeout` passes;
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
    /// thread, finish the recording; the final statistics.
    pub fn stop(mut self) -> Stats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // A thread that panicked has already reported through the panic hook; joining it
        // must not bring the caller down as well.
        if let Some(h) = self.capture.take() {
            let _ = h.join();
        }
        if let Some(h) = self.processing.take() {
            let _ = h.join();
        }
        if let Some(r) = self.recorder.take() {
            r.finish(&self.publisher);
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
    recorder: Option<Sender<Arc<Frame>>>,
    lossless: bool,
    publisher: Arc<Publisher>,
    counters: Arc<Mutex<Counters>>,
    stop: Arc<AtomicBool>,
    timeout: Duration,
    backoff: (Duration, Duration),
    max_frames: Option<u64>,
}

impl CaptureCtx {
    fn count(&self, f: impl FnOnce(&mut Counters)) {
        f(&mut self.counters.lock().unwrap_or_else(PoisonError::into_inner));
    }

    fn run(mut self, mut src: Box<dyn FrameSource>, stream: StreamInfo) {
        let pool = FramePool::new(self.tx.capacity().unwrap_or(2) + 6);
        // Subscribers that were there before the start learn the stream now; later ones get
        // it when they subscribe.
        self.publisher.status(&Status::Streaming(stream));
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
            match src.next_frame(&pool, self.timeout) {
                Ok(frame) => {
                    frames += 1;
                    let s = src.stats();
                    self.count(|c| {
                        c.frames_in += 1;
                        c.source_dropped = base_dropped + s.dropped;
                        c.source_corrupt = base_corrupt + s.corrupt;
                    });
                    let frame = Arc::new(frame);
                    if let Some(rec) = &self.recorder {
                        // The recorder is bounded too; a full one loses the frame, counted there.
                        let _ = rec.try_send(frame.clone());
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
        // Dropping the sender lets processing drain what is queued and finish.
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

/// The remappers for one input format.
struct ViewSet {
    format: (u32, u32),
    layout: InputLayout,
    views: Vec<(Arc<ViewSpec>, String, Remapper, usize, usize)>,
}

impl ViewSet {
    fn build(
        calibration: &Calibration,
        specs: &[Arc<ViewSpec>],
        format: &FrameFormat,
        interp: Interp,
        output: PixelKind,
        fill: u8,
    ) -> Result<ViewSet, PipelineError> {
        let (w, h) = (format.width, format.height);
        let calib = for_frame(calibration, w, h)?;
        let camera = calib.camera();
        let kind = output;
        let layout = InputLayout::packed(w as usize, h as usize, kind);
        let mut views = Vec::with_capacity(specs.len());
        for spec in specs {
            let view = View::new(spec, &camera)?;
            let lut = view.lut()?;
            let plan = view.remapper(&lut, interp, layout, [fill; 3])?;
            views.push((
                spec.clone(),
                view.name().to_string(),
                plan,
                view.width(),
                view.height(),
            ));
        }
        Ok(ViewSet {
            format: (w, h),
            layout,
            views,
        })
    }
}

/// The calibration for frames of `w × h`: the crate's one rule,
/// [`Calibration::for_frame`] (as is, scaled for the same aspect ratio, an error
/// otherwise).
pub fn for_frame(calibration: &Calibration, w: u32, h: u32) -> Result<Calibration, CalibError> {
    calibration.for_frame(w, h)
}

struct ProcessCtx {
    calibration: Calibration,
    specs: Vec<Arc<ViewSpec>>,
    interp: Interp,
    output: PixelKind,
    fill: u8,
    parallel: bool,
    publisher: Arc<Publisher>,
    counters: Arc<Mutex<Counters>>,
}

impl ProcessCtx {
    fn count(&self, f: impl FnOnce(&mut Counters)) {
        f(&mut self.counters.lock().unwrap_or_else(PoisonError::into_inner));
    }

    fn run(self, rx: Receiver<Captured>, first: ViewSet) {
        let mut decoder = Decoder::new();
        let mut decoded: Vec<u8> = Vec::new();
        let mut viewset = Some(first);
        let mut failed_format: Option<(u32, u32)> = None;
        for Captured { frame, at } in rx.iter() {
            let (w, h) = (frame.format.width, frame.format.height);
            if viewset.as_ref().is_none_or(|v| v.format != (w, h)) {
                if failed_format == Some((w, h)) {
                    self.count(|c| c.dropped_remap += 1);
                    continue;
                }
                match ViewSet::build(
                    &self.calibration,
                    &self.specs,
                    &frame.format,
                    self.interp,
                    self.output,
                    self.fill,
                ) {
                    Ok(v) => {
                        viewset = Some(v);
                        failed_format = None;
                    }
                    Err(e) => {
                        failed_format = Some((w, h));
                        viewset = None;
                        self.publisher.status(&Status::ViewsFailed {
                            reason: crate::error::Chain(&e).to_string(),
                        });
                        self.count(|c| c.dropped_remap += 1);
                        continue;
                    }
                }
            }
            let Some(vs) = viewset.as_ref() else { continue };
            let need = self.output.len(w, h);
            if decoded.len() != need {
                decoded.resize(need, 0);
            }
            if let Err(e) =
                decoder.decode_into(&frame.format, frame.bytes(), self.output, &mut decoded)
            {
                tracing::debug!("frame {}: {e}", frame.sequence);
                self.count(|c| c.dropped_decode += 1);
                continue;
            }
            let Ok(src) =
                ImageRef::packed(&decoded, vs.layout.width, vs.layout.height, vs.layout.kind)
            else {
                self.count(|c| c.dropped_decode += 1);
                continue;
            };
            let images = self.remap_all(vs, &src);
            let published = crate::frame::unix_now_ns();
            let latency = at.elapsed().as_nanos() as u64;
            let mut n = 0;
            for ((spec, name, ..), image) in vs.views.iter().zip(images) {
                let Some(image) = image else { continue };
                n += 1;
                self.publisher.publish(&Arc::new(ViewFrame {
                    sequence: frame.sequence,
                    timestamp_ns: frame.timestamp_ns,
                    arrival_unix_ns: frame.arrival_unix_ns,
                    latency_ns: latency,
                    published_unix_ns: published,
                    view: name.clone(),
                    spec: spec.clone(),
                    image,
                }));
            }
            self.count(|c| {
                if n == vs.views.len() {
                    c.frames_out += 1;
                } else {
                    c.dropped_remap += 1;
                }
                c.views_out += n as u64;
                c.latency(latency);
            });
        }
        self.publisher.status(&Status::Stopped);
    }

    fn remap_all(&self, vs: &ViewSet, src: &ImageRef<'_>) -> Vec<Option<Image>> {
        let one = |(_, _, plan, w, h): &(Arc<ViewSpec>, String, Remapper, usize, usize)| -> Option<Image> {
            let mut out = Image::new(*w, *h, vs.layout.kind).ok()?;
            plan.run(src, &mut out.as_mut()).ok()?;
            Some(out)
        };
        if !self.parallel || vs.views.len() < 2 {
            return vs.views.iter().map(one).collect();
        }
        std::thread::scope(|scope| {
            let handles: Vec<_> = vs
                .views
                .iter()
                .map(|v| scope.spawn(move || one(v)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().ok().flatten())
                .collect()
        })
    }
}

/// Writes raw frames to MCAP off the capture thread.
struct RecorderThread {
    tx: Sender<Arc<Frame>>,
    handle: JoinHandle<Result<(), RecordError>>,
}

impl RecorderThread {
    fn start(
        path: &std::path::Path,
        stream: &StreamInfo,
        publisher: &Arc<Publisher>,
    ) -> Result<Self, PipelineError> {
        let mut recorder = Recorder::create(path, RecorderOptions::default())?;
        let id = recorder.add_stream(stream)?;
        let (tx, rx) = bounded::<Arc<Frame>>(16);
        let publisher = publisher.clone();
        let handle = std::thread::Builder::new()
            .name("fovea-record".into())
            .spawn(move || {
                for frame in rx.iter() {
                    if let Err(e) = recorder.write_frame(id, &frame) {
                        publisher.status(&Status::RecordingFailed {
                            reason: crate::error::Chain(&e).to_string(),
                        });
                        // Finish what was written; drain the rest unrecorded.
                        let _ = recorder.finish();
                        for _ in rx.iter() {}
                        return Err(e);
                    }
                }
                recorder.finish().map(|_| ())
            })
            .map_err(|source| PipelineError::Thread {
                what: "recorder",
                source,
            })?;
        Ok(RecorderThread { tx, handle })
    }

    fn finish(self, publisher: &Arc<Publisher>) {
        drop(self.tx);
        match self.handle.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!("recording: {}", crate::error::Chain(&e)),
            Err(_) => publisher.status(&Status::RecordingFailed {
                reason: "the recorder thread panicked".into(),
            }),
        }
    }
}
