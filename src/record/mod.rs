//! MCAP recordings: [`Recorder`] writes frames in their native format, one channel per
//! camera stream, with the Foxglove image schemas (`foxglove.RawImage` for raw formats,
//! `foxglove.CompressedImage` for MJPEG, protobuf-encoded) so Foxglove opens a recording as
//! is; [`RecordingReader`] reads them back, including files a killed recorder left without
//! a summary or footer.
//!
//! # What a recording holds
//! - per stream one channel, topic `/{name}/image`, whose metadata (`fovea.*` keys) is the
//!   negotiated format, frame interval, device, driver and calibration reference; the same
//!   map is also written as a Metadata record named `fovea.stream`.
//! - per frame one message: `log_time` = arrival (Unix ns), `publish_time` = driver
//!   timestamp (`CLOCK_MONOTONIC` ns, not Unix time: MCAP's convention is Unix time, but a
//!   replay must give back the driver's clock exactly), `sequence` = the driver's 32-bit
//!   sequence number; the image's own `timestamp` is the arrival time, so Foxglove shows
//!   wall-clock time.
//!
//! # Crash safety
//! The recorder closes the current chunk and flushes (and, by default, `fdatasync`s) the
//! file whenever a second of frame time has passed since the last flush, so a crash or power
//! cut loses at most about a second. The reader walks the file record by record and keeps
//! every frame of every complete chunk; [`ReadEnd`] says where and why it stopped.

pub mod proto;
mod reader;
mod writer;

pub use reader::{ReadEnd, RecordedFrame, RecordingReader};
pub use writer::{Compression, Recorder, RecorderOptions, RecorderSummary, StreamId};

use crate::frame::SequenceTracker;
use crate::source::StreamInfo;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a recording could not be written or read.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The file could not be created, read or written.
    #[error("{path}: {op}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What fovea was doing.
        op: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not an MCAP file.
    #[error("{path}: not an MCAP file ({reason})")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The MCAP library refused a write.
    #[error("{path}: writing MCAP")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The library's error.
        #[source]
        source: mcap::McapError,
    },
    /// A frame does not match the stream it is written to.
    #[error("{path}: stream '{stream}': frame is {got}, the stream is {expected}")]
    FormatMismatch {
        /// The file.
        path: PathBuf,
        /// Stream name.
        stream: String,
        /// The stream's format.
        expected: String,
        /// The frame's.
        got: String,
    },
    /// No such stream id, or the recorder was already finished.
    #[error("{path}: {reason}")]
    Usage {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
}

/// Per-stream figures of a recording, from reading every frame.
#[derive(Debug, Clone, Serialize)]
pub struct StreamStats {
    /// The stream as recorded.
    pub info: StreamInfo,
    /// MCAP topic.
    pub topic: String,
    /// Frames read.
    pub frames: u64,
    /// Frames missing from the driver's sequence numbers.
    pub gaps: u64,
    /// Bytes of frame data.
    pub bytes: u64,
    /// First and last driver timestamps, ns.
    pub first_timestamp_ns: Option<u64>,
    /// Last driver timestamp, ns.
    pub last_timestamp_ns: Option<u64>,
    /// First arrival, Unix ns.
    pub first_arrival_unix_ns: Option<u64>,
    /// Last arrival, Unix ns.
    pub last_arrival_unix_ns: Option<u64>,
}

impl StreamStats {
    /// A stream with no frames seen yet.
    fn empty(info: &StreamInfo, topic: &str) -> Self {
        StreamStats {
            info: info.clone(),
            topic: topic.to_string(),
            frames: 0,
            gaps: 0,
            bytes: 0,
            first_timestamp_ns: None,
            last_timestamp_ns: None,
            first_arrival_unix_ns: None,
            last_arrival_unix_ns: None,
        }
    }

    /// Driver-clock duration first → last frame, seconds.
    pub fn duration_s(&self) -> f64 {
        match (self.first_timestamp_ns, self.last_timestamp_ns) {
            (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
            _ => 0.0,
        }
    }
}

/// What `fovea recording info` shows: every stream and how the file ends.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingStats {
    /// The file.
    pub path: PathBuf,
    /// File size, bytes.
    pub file_bytes: u64,
    /// Streams in order of appearance.
    pub streams: Vec<StreamStats>,
    /// How reading ended.
    pub end: ReadEnd,
    /// Chunks skipped because they were corrupt.
    pub skipped_chunks: u64,
    /// Messages skipped because they could not be decoded.
    pub skipped_messages: u64,
    /// Metadata records (name → map).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
}

/// Read a whole recording and gather its figures (works on truncated files too). Calls
/// `progress(bytes_read)` now and then.
pub fn scan(path: &Path, mut progress: impl FnMut(u64)) -> Result<RecordingStats, RecordError> {
    let mut reader = RecordingReader::open(path)?;
    let pool = crate::frame::FramePool::new(2);
    let mut per: Vec<(StreamStats, SequenceTracker)> = Vec::new();
    let mut n = 0u64;
    while let Some(rec) = reader.next_frame(&pool)? {
        while per.len() <= rec.stream {
            let i = per.len();
            let Some((info, topic)) = reader.stream_info(i) else {
                break;
            };
            per.push((StreamStats::empty(info, topic), SequenceTracker::new()));
        }
        let Some((s, seq)) = per.get_mut(rec.stream) else {
            continue;
        };
        let f = &rec.frame;
        s.frames += 1;
        s.bytes += f.bytes().len() as u64;
        seq.observe_u64(f.sequence);
        s.gaps = seq.dropped();
        s.first_timestamp_ns.get_or_insert(f.timestamp_ns);
        s.last_timestamp_ns = Some(f.timestamp_ns);
        s.first_arrival_unix_ns.get_or_insert(f.arrival_unix_ns);
        s.last_arrival_unix_ns = Some(f.arrival_unix_ns);
        n += 1;
        if n % 64 == 0 {
            progress(reader.position());
        }
    }
    // Streams declared but without frames.
    for i in per.len()..reader.stream_count() {
        let Some((info, topic)) = reader.stream_info(i) else {
            break;
        };
        per.push((StreamStats::empty(info, topic), SequenceTracker::new()));
    }
    progress(reader.position());
    Ok(RecordingStats {
        path: path.to_path_buf(),
        file_bytes: reader.file_len(),
        streams: per.into_iter().map(|(s, _)| s).collect(),
        end: reader.end().cloned().unwrap_or(ReadEnd::Complete),
        skipped_chunks: reader.skipped_chunks(),
        skipped_messages: reader.skipped_messages(),
        metadata: reader.metadata().to_vec(),
    })
}

/// When [`record_from`] stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Limit {
    /// After this many frames.
    Frames(u64),
    /// After this much driver-clock time since the first frame.
    Seconds(f64),
    /// Only when interrupted or the source ends.
    Unlimited,
}

/// Why a [`record_from`] run ended (the file is finished cleanly in every case).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub enum RunEnd {
    /// The frame or time limit was reached.
    Limit,
    /// The stop flag was raised (Ctrl-C).
    Interrupted,
    /// The source had no more frames.
    EndOfStream,
    /// The source failed (e.g. the camera was unplugged): the message.
    SourceFailed(String),
}

/// What a [`record_from`] run did.
#[derive(Debug, Clone, Serialize)]
pub struct RecordRun {
    /// Frames written.
    pub frames: u64,
    /// The source's counters at the end.
    pub source: crate::source::SourceStats,
    /// Why it ended.
    pub end: RunEnd,
    /// File size, bytes.
    pub file_bytes: u64,
}

/// Record frames from `source` into a new MCAP file at `path` until `limit`, the end of
/// the source, a source failure, or `stop` is raised; the file is finished cleanly in every
/// case. `progress(frames, seconds)` is called after every frame. Timeouts are waited out
/// (checking `stop` every 100 ms).
pub fn record_from(
    source: &mut dyn crate::source::FrameSource,
    path: &Path,
    options: RecorderOptions,
    limit: Limit,
    stop: &std::sync::atomic::AtomicBool,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<RecordRun, RecordError> {
    use crate::source::SourceError;
    use std::sync::atomic::Ordering;
    let mut recorder = Recorder::create(path, options)?;
    let id = recorder.add_stream(source.stream())?;
    // In flight at once: the frame being written; two buffers are plenty.
    let pool = crate::frame::FramePool::new(2);
    let mut frames = 0u64;
    let mut first_ts = None;
    let end = loop {
        if stop.load(Ordering::Relaxed) {
            break RunEnd::Interrupted;
        }
        if let Limit::Frames(n) = limit {
            if frames >= n {
                break RunEnd::Limit;
            }
        }
        match source.next_frame(&pool, std::time::Duration::from_millis(100)) {
            Ok(frame) => {
                let t0 = *first_ts.get_or_insert(frame.timestamp_ns);
                let secs = frame.timestamp_ns.saturating_sub(t0) as f64 * 1e-9;
                if let Limit::Seconds(s) = limit {
                    if secs >= s {
                        break RunEnd::Limit;
                    }
                }
                recorder.write_frame(id, &frame)?;
                frames += 1;
                progress(frames, secs);
            }
            Err(SourceError::Timeout { .. }) => continue,
            Err(SourceError::EndOfStream { .. }) => break RunEnd::EndOfStream,
            Err(e) => break RunEnd::SourceFailed(crate::error::Chain(&e).to_string()),
        }
    };
    let summary = recorder.finish()?;
    Ok(RecordRun {
        frames,
        source: source.stats(),
        end,
        file_bytes: summary.file_bytes,
    })
}
