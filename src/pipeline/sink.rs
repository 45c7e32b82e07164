//! Sinks: whatever consumes the pipeline's output — raw frames, published views, status —
//! each on its own thread behind its own bounded channel.
//!
//! A sink that is slow loses its own oldest items (counted per sink in [`SinkStats`]); one
//! that fails stops being fed, is reported once (in the statistics and in
//! [`Stats::result`](super::Stats::result)) and the pipeline goes on. Neither can stall
//! capture, processing or any other subscriber or sink: the capture thread and the
//! publisher only ever `try_send`.
//!
//! [`RecorderSink`] writes raw frames to MCAP (`fovea run --record`); the binary's PNG
//! writer (`fovea run --out-dir`) is another implementation, and so will be the network
//! publisher.

use super::attention::AttentionOutput;
use super::publisher::{lock, Feed};
use super::{Status, ViewFrame};
use crate::frame::Frame;
use crate::record::{self, JsonChannelId, RecordError, Recorder, RecorderOptions, StreamId};
use crate::remap::PixelAllocator;
use crate::source::StreamInfo;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Which views a sink (or subscriber) receives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ViewFilter {
    /// No views (status only, or raw frames only).
    Nothing,
    /// Every view.
    All,
    /// The views of these names.
    Only(Vec<String>),
}

impl ViewFilter {
    pub(crate) fn accepts(&self, view: &str) -> bool {
        match self {
            ViewFilter::Nothing => false,
            ViewFilter::All => true,
            ViewFilter::Only(names) => names.iter().any(|n| n == view),
        }
    }
}

/// What a sink asks to be fed. Status events always come.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SinkInput {
    /// Raw frames as captured (before decoding), from the capture thread.
    pub raw_frames: bool,
    /// Published views.
    pub views: ViewFilter,
    /// The attention stage's output ([`SinkItem::Attention`]), when the pipeline runs it.
    pub attention: bool,
    /// Items its channel holds before the oldest is dropped.
    pub depth: usize,
}

impl SinkInput {
    /// Raw frames only.
    pub fn raw_frames(depth: usize) -> Self {
        SinkInput {
            raw_frames: true,
            views: ViewFilter::Nothing,
            attention: false,
            depth,
        }
    }

    /// Views (no raw frames).
    pub fn views(views: ViewFilter, depth: usize) -> Self {
        SinkInput {
            raw_frames: false,
            views,
            attention: false,
            depth,
        }
    }

    /// Also the attention stage's output.
    pub fn with_attention(mut self) -> Self {
        self.attention = true;
        self
    }
}

/// One item for a sink.
#[derive(Debug, Clone)]
pub enum SinkItem {
    /// A raw frame, shared with the rest of the pipeline.
    Frame(Arc<Frame>),
    /// A published view.
    View(Arc<ViewFrame>),
    /// The attention stage's output for one frame.
    Attention(Arc<AttentionOutput>),
    /// A status change.
    Status(Status),
}

/// What a sink did, from [`Sink::finish`].
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct SinkReport {
    /// Items it kept (frames recorded and readable, files written, …).
    pub kept: u64,
    /// One line for people: what and where.
    pub summary: String,
}

/// Why a sink failed. Its message names the sink's target; the cause is the `source`.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// A file could not be written.
    #[error("cannot {op} {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done (`write`, `rename`, …).
        op: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The recorder failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// Anything else, said in full.
    #[error("{0}")]
    Other(String),
    /// Finishing failed (closing a file, say); what survived is in `report`.
    #[error("cannot finish ({})", .report.summary)]
    Unfinished {
        /// What the sink kept despite the failure.
        report: SinkReport,
        /// Why it could not finish.
        #[source]
        source: Box<SinkError>,
    },
}

/// A consumer of the pipeline's output, run on its own thread.
///
/// The pipeline calls [`open`](Sink::open) on the thread that starts it (so a sink that
/// cannot start is a start error), then [`consume`](Sink::consume) for every item on the
/// sink's thread until the first error or the end, then [`finish`](Sink::finish) once,
/// also after a failure (to close what it has and say what it kept).
pub trait Sink: Send {
    /// A short name for the statistics and messages (`record`, `png`, …).
    fn name(&self) -> &str;
    /// What to feed it.
    fn wants(&self) -> SinkInput;
    /// Buffers to render the views it is fed into, when it publishes them from memory of
    /// its own (the Zenoh sink's shared memory: no copy between the remap kernel and a
    /// subscriber on the host). Asked once, when the pipeline starts; the first sink that
    /// offers one and takes a view supplies that view's buffers. Default: none (the
    /// pipeline's heap).
    fn pixel_allocator(&self) -> Option<Arc<dyn PixelAllocator>> {
        None
    }
    /// The source is open and delivers `stream`.
    fn open(&mut self, stream: &StreamInfo) -> Result<(), SinkError> {
        let _ = stream;
        Ok(())
    }
    /// One item. An error stops the feeding; the pipeline goes on.
    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError>;
    /// The end (of the pipeline, or after this sink's failure).
    fn finish(&mut self) -> Result<SinkReport, SinkError>;
}

/// A sink's figures in the pipeline statistics.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SinkStats {
    /// Its name.
    pub name: String,
    /// Frames and views it consumed successfully (status events not counted).
    pub consumed: u64,
    /// Items it lost by not keeping up.
    pub dropped: u64,
    /// Why it failed, with every cause (once failed it is fed no more).
    pub error: Option<String>,
    /// What it reported at the end (after `stop()`).
    pub report: Option<SinkReport>,
}

/// The state a sink's thread and the statistics share.
#[derive(Debug)]
pub(crate) struct SinkShared {
    pub(crate) name: String,
    pub(crate) consumed: AtomicU64,
    pub(crate) dropped: Arc<AtomicU64>,
    pub(crate) error: Mutex<Option<String>>,
    pub(crate) report: Mutex<Option<SinkReport>>,
}

impl SinkShared {
    pub(crate) fn new(name: &str) -> Self {
        SinkShared {
            name: name.to_string(),
            consumed: AtomicU64::new(0),
            dropped: Arc::new(AtomicU64::new(0)),
            error: Mutex::new(None),
            report: Mutex::new(None),
        }
    }

    pub(crate) fn stats(&self) -> SinkStats {
        SinkStats {
            name: self.name.clone(),
            consumed: self.consumed.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            error: lock(&self.error).clone(),
            report: lock(&self.report).clone(),
        }
    }

    /// Record the first failure; later ones (often the same cause again) only go to the
    /// debug log, so each cause is reported once.
    pub(crate) fn fail(&self, message: String) -> bool {
        let mut e = lock(&self.error);
        if e.is_none() {
            *e = Some(message);
            true
        } else {
            tracing::debug!("sink {}: also: {message}", self.name);
            false
        }
    }
}

/// An error and all its causes on one line, each once: the crate's one printer.
pub(crate) fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    crate::error::Chain(e).to_string()
}

/// The body of a sink's thread: feed it until the channel closes or it fails, then finish.
pub(crate) fn run_sink(
    mut sink: Box<dyn Sink>,
    rx: crossbeam_channel::Receiver<SinkItem>,
    shared: &SinkShared,
    on_failure: impl Fn(&str),
) {
    let mut failed = false;
    for item in rx.iter() {
        if failed {
            continue;
        }
        let counted = !matches!(item, SinkItem::Status(_));
        match sink.consume(item) {
            Ok(()) => {
                if counted {
                    shared.consumed.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(e) => {
                failed = true;
                let message = chain(&e);
                if shared.fail(message.clone()) {
                    on_failure(&message);
                }
            }
        }
    }
    match sink.finish() {
        Ok(report) => *lock(&shared.report) = Some(report),
        Err(SinkError::Unfinished { report, source }) => {
            *lock(&shared.report) = Some(report);
            let message = chain(&*source);
            if shared.fail(message.clone()) {
                on_failure(&message);
            }
        }
        Err(e) => {
            let message = chain(&e);
            if shared.fail(message.clone()) {
                on_failure(&message);
            }
        }
    }
}

/// Where a sink is fed from: its channel's sending side, shared by the capture thread (raw
/// frames) and the publisher (views, status).
pub(crate) type SinkFeed = Feed<SinkItem>;

/// Records the raw frames to an MCAP file (`fovea run --record`), and the attention
/// stage's output, when the pipeline runs it, on a channel of its own (topic
/// `/{stream}/attention`, JSON, schema [`record::ATTENTION_SCHEMA`]), opened at its first
/// message.
///
/// After a write error (a full disk, say) it stops, closes what it can, and reports how
/// many frames the file actually holds, read back from it.
pub struct RecorderSink {
    path: PathBuf,
    options: RecorderOptions,
    recorder: Option<Recorder>,
    stream: Option<StreamId>,
    written: u64,
    failed: bool,
    calibration: Option<String>,
    stream_name: String,
    attention: Option<JsonChannelId>,
    attention_written: u64,
    json: Vec<u8>,
}

impl RecorderSink {
    /// A recorder for `path` (created when the pipeline starts).
    pub fn new(path: &Path, options: RecorderOptions) -> Self {
        RecorderSink {
            path: path.to_path_buf(),
            options,
            recorder: None,
            stream: None,
            written: 0,
            failed: false,
            calibration: None,
            stream_name: String::new(),
            attention: None,
            attention_written: 0,
            json: Vec::with_capacity(4096),
        }
    }

    /// Store this calibration reference in the recording instead of the source's (which,
    /// from a replay, is relative to that other recording). Make it with
    /// [`crate::calib::reference_for`].
    pub fn calibration_reference(mut self, reference: String) -> Self {
        self.calibration = Some(reference);
        self
    }

    /// Frames the file holds, read back (0 when it cannot be read at all).
    fn readable_frames(&self) -> u64 {
        match record::scan(&self.path, |_| {}) {
            Ok(stats) => stats.streams.iter().map(|s| s.frames).sum(),
            Err(e) => {
                tracing::debug!("{}: cannot read back: {e}", self.path.display());
                0
            }
        }
    }
}

impl Sink for RecorderSink {
    fn name(&self) -> &str {
        "record"
    }

    fn wants(&self) -> SinkInput {
        let mut input = SinkInput::raw_frames(16);
        input.attention = true;
        input
    }

    fn open(&mut self, stream: &StreamInfo) -> Result<(), SinkError> {
        self.stream_name = stream.name.clone();
        let mut recorder = Recorder::create(&self.path, self.options.clone())?;
        let id = match &self.calibration {
            Some(reference) => {
                let mut stream = stream.clone();
                stream.calibration = Some(reference.clone());
                recorder.add_stream(&stream)?
            }
            None => recorder.add_stream(stream)?,
        };
        self.stream = Some(id);
        self.recorder = Some(recorder);
        Ok(())
    }

    fn consume(&mut self, item: SinkItem) -> Result<(), SinkError> {
        let frame = match item {
            SinkItem::Frame(frame) => frame,
            SinkItem::Attention(out) => return self.write_attention(&out),
            _ => return Ok(()),
        };
        let (Some(rec), Some(id)) = (self.recorder.as_mut(), self.stream) else {
            return Err(SinkError::Other(format!(
                "{}: the recorder was not opened",
                self.path.display()
            )));
        };
        if let Err(e) = rec.write_frame(id, &frame) {
            self.failed = true;
            return Err(e.into());
        }
        self.written += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        let finished = match self.recorder.take() {
            Some(rec) => rec.finish().map(|_| ()),
            None => Ok(()),
        };
        if self.failed || finished.is_err() {
            // Say what survived, read back from the file.
            let kept = self.readable_frames();
            let report = SinkReport {
                kept,
                summary: format!(
                    "{}: recording failed after {} frames; the file holds {kept} readable frames",
                    self.path.display(),
                    self.written
                ),
            };
            return match finished {
                // The write error was reported; closing after it usually fails the same way
                // and is not news.
                Err(_) if self.failed => Ok(report),
                Ok(()) => Ok(report),
                Err(e) => Err(SinkError::Unfinished {
                    report,
                    source: Box::new(e.into()),
                }),
            };
        }
        let attention = if self.attention.is_some() {
            format!(" and {} attention messages", self.attention_written)
        } else {
            String::new()
        };
        Ok(SinkReport {
            kept: self.written,
            summary: format!(
                "{}: {} frames{attention} recorded",
                self.path.display(),
                self.written
            ),
        })
    }
}

impl RecorderSink {
    fn write_attention(&mut self, out: &AttentionOutput) -> Result<(), SinkError> {
        let Some(rec) = self.recorder.as_mut() else {
            return Err(SinkError::Other(format!(
                "{}: the recorder was not opened",
                self.path.display()
            )));
        };
        let channel = match self.attention {
            Some(c) => c,
            None => {
                let mut meta = std::collections::BTreeMap::new();
                meta.insert("fovea.stream".to_string(), self.stream_name.clone());
                meta.insert("fovea.view".to_string(), out.view.to_string());
                let topic = format!("/{}/attention", self.stream_name);
                let c = rec
                    .add_json_channel(
                        &topic,
                        record::ATTENTION_SCHEMA,
                        record::ATTENTION_JSON_SCHEMA,
                        &meta,
                    )
                    .inspect_err(|_| self.failed = true)?;
                self.attention = Some(c);
                c
            }
        };
        self.json.clear();
        serde_json::to_writer(&mut self.json, out)
            .map_err(|e| SinkError::Other(format!("cannot encode the attention output: {e}")))?;
        if let Err(e) = rec.write_json(
            channel,
            out.sequence as u32,
            out.arrival_unix_ns,
            out.timestamp_ns,
            &self.json,
        ) {
            self.failed = true;
            return Err(e.into());
        }
        self.attention_written += 1;
        Ok(())
    }
}
