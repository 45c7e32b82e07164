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
//! # Nothing recorded is lost
//! - Writes are exclusive: a [`Recorder`] takes an advisory lock (`flock`) on `.NAME.lock`
//!   beside its output, writes to `NAME.PID.part` (created with `O_EXCL`) and renames it onto
//!   `NAME` when finished, so a second recorder on the same path fails at once
//!   ([`RecordError::Busy`]) and an existing file is replaced only by a finished recording.
//!   A killed recorder leaves its `.part` file, which the reader opens like any other.
//! - [`ensure_not_input`] refuses to record onto the file being replayed (through a
//!   symlink or a hard link too).
//! - The recorder closes the current chunk and flushes (and, by default, `fdatasync`s) the
//!   file whenever a second of frame time has passed since the last flush, so a crash or
//!   power cut loses at most about a second.
//! - A run whose writes fail ([`record_from`]) still finishes the file as far as it can and
//!   reports [`RecordStatus::Partial`] with how many frames the file holds.
//! - The reader recovers everything recoverable (see [`RecordingReader`]): it
//!   resynchronises after a corrupt record, uses the summary's chunk index, and keeps the
//!   well-framed messages of a chunk whose CRC fails, flagged.
//!
//! # Limits
//! Records and decompressed chunks: [`MAX_RECORD_BYTES`]. Frames: [`MAX_FRAME_PIXELS`]
//! pixels, and a raw frame's data must hold `stride × rows` bytes ([`check_frame`]); both
//! are checked before anything is allocated for the frame.
//!
//! # Layering
//! `record` sits beside `source` above `frame`: it imports nothing from `source` (which
//! uses the reader for replays). [`record_from`] reads from a [`FrameFeed`], which every
//! `source::FrameSource` is.

mod damage;
mod meta;
mod parse;
pub mod proto;
mod reader;
pub mod rolling;
mod writer;

pub use damage::{damage_trial, DamageTrial};
pub use meta::stream_metadata;
pub use reader::{
    Damage, FrameLocation, JsonChannel, JsonMessage, ReadEnd, RecordedFrame, RecordingReader,
    MAX_RECORD_BYTES,
};
pub use writer::{
    Compression, JsonChannelId, Recorder, RecorderOptions, RecorderSummary, StreamId,
};

/// The schema name of the attention stream's channel (topic `/{stream}/attention`,
/// message encoding `json`): one message per processed frame, the JSON form of
/// `fovea::pipeline::AttentionOutput` (`sequence`, `timestamp_ns`, `arrival_unix_ns`,
/// `view`, `frame`, `ego {dphi, scale}`, `threshold`, `attention {theta, phi, score}` or
/// null, `events [{theta, phi, extent_theta, extent_phi, flow_theta, flow_phi, cells,
/// score, confidence}]`, `cost_ns`; angles in radians). Its log time is the frame's arrival,
/// its publish time the frame's driver timestamp.
pub const ATTENTION_SCHEMA: &str = "fovea.Attention";

/// The JSON Schema written with [`ATTENTION_SCHEMA`].
pub const ATTENTION_JSON_SCHEMA: &str = r#"{"title":"fovea.Attention","type":"object","properties":{"sequence":{"type":"integer"},"timestamp_ns":{"type":"integer"},"arrival_unix_ns":{"type":"integer"},"view":{"type":"string"},"frame":{"type":"integer"},"ego":{"type":"object","properties":{"dphi":{"type":"number"},"scale":{"type":"number"}}},"threshold":{"type":"number"},"attention":{"type":["object","null"],"properties":{"theta":{"type":"number"},"phi":{"type":"number"},"score":{"type":"number"}}},"events":{"type":"array","items":{"type":"object","properties":{"theta":{"type":"number"},"phi":{"type":"number"},"extent_theta":{"type":"number"},"extent_phi":{"type":"number"},"flow_theta":{"type":"number"},"flow_phi":{"type":"number"},"cells":{"type":"integer"},"score":{"type":"number"},"confidence":{"type":"number"}}}},"cost_ns":{"type":"integer"}}}"#;

use crate::error::Chain;
use crate::frame::{Frame, FrameFormat, FramePool, SequenceTracker, SourceStats, StreamInfo};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;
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
    /// Another recorder holds the lock on this output.
    #[error(
        "{path}: another recording is writing to it (lock {} held); \
         choose another output or wait for it to finish",
        lock.display()
    )]
    Busy {
        /// The output asked for.
        path: PathBuf,
        /// The lock file.
        lock: PathBuf,
    },
    /// The output is the recording being read.
    #[error(
        "{out}: is the recording being read ({input}); recording onto it would destroy it: \
         choose another output",
        out = out.display(),
        input = input.display()
    )]
    OwnInput {
        /// The output asked for.
        out: PathBuf,
        /// The input it is.
        input: PathBuf,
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
    /// Frames from chunks whose CRC failed (framing intact, pixels maybe not).
    pub crc_failed: u64,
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
            crc_failed: 0,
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
    /// Chunks lost whole because they were corrupt.
    pub skipped_chunks: u64,
    /// Chunks whose CRC failed but whose well-framed messages were kept (flagged).
    pub crc_failed_chunks: u64,
    /// Whether the summary's chunk index was there to relocate chunks.
    pub chunk_index: bool,
    /// Every stretch of the file skipped or framed by other means.
    pub damage: Vec<Damage>,
    /// Messages skipped because they could not be decoded.
    pub skipped_messages: u64,
    /// Metadata records (name → map).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Channels of JSON messages (the attention stream, [`ATTENTION_SCHEMA`]) with their
    /// message counts; empty for a recording of frames only.
    pub json_channels: Vec<JsonChannel>,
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
        s.crc_failed += u64::from(rec.crc_failed);
        s.bytes += f.bytes().len() as u64;
        seq.observe_u64(f.sequence);
        s.gaps = seq.dropped();
        s.first_timestamp_ns.get_or_insert(f.timestamp_ns);
        s.last_timestamp_ns = Some(f.timestamp_ns);
        s.first_arrival_unix_ns.get_or_insert(f.arrival_unix_ns);
        s.last_arrival_unix_ns = Some(f.arrival_unix_ns);
        n += 1;
        if n.is_multiple_of(64) {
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
        crc_failed_chunks: reader.crc_failed_chunks(),
        chunk_index: reader.has_chunk_index(),
        damage: reader.damage().to_vec(),
        skipped_messages: reader.skipped_messages(),
        metadata: reader.metadata().to_vec(),
        json_channels: reader.json_channels().to_vec(),
    })
}

/// Largest frame (width × height) the reader accepts and `recording export` decodes:
/// 8192 × 8192 pixels (8K UHD is 7680 × 4320). A header claiming more is corrupt or from a
/// camera fovea does not support; either way nothing is allocated for it.
pub const MAX_FRAME_PIXELS: u64 = 8192 * 8192;

/// Why a frame's header does not fit its data.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameCheckError {
    /// More pixels than [`MAX_FRAME_PIXELS`].
    #[error("frame {width}x{height}: more than the {MAX_FRAME_PIXELS}-pixel limit")]
    Size {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// A raw frame whose stride or data is too short for its size.
    #[error("{format}: needs {needed} bytes (stride at least {min_stride}), the data has {got}")]
    Short {
        /// The format claimed.
        format: FrameFormat,
        /// Bytes the format needs.
        needed: u64,
        /// The smallest stride for its width.
        min_stride: u32,
        /// Bytes present.
        got: usize,
    },
}

/// Check a frame's header against its data before anything is sized by it: at most
/// [`MAX_FRAME_PIXELS`] pixels, and for raw formats a stride of at least a row and data of
/// at least `stride × rows` bytes. (MJPEG sizes come from the JPEG itself; only the limit
/// applies.) Unknown pixel formats pass: nothing decodes them. A zero dimension passes too:
/// it sizes nothing, and the decoder rejects it.
pub fn check_frame(format: &FrameFormat, data_len: usize) -> Result<(), FrameCheckError> {
    let (w, h) = (format.width, format.height);
    if u64::from(w) * u64::from(h) > MAX_FRAME_PIXELS {
        return Err(FrameCheckError::Size {
            width: w,
            height: h,
        });
    }
    let Some(pixel) = format.fourcc.pixel_format() else {
        return Ok(());
    };
    if pixel.is_compressed() {
        return Ok(());
    }
    let min_stride = pixel.min_stride(w).unwrap_or(u32::MAX);
    let needed = pixel
        .frame_len(format.stride, h)
        .map_or(u64::MAX, |n| n as u64);
    if format.stride < min_stride || needed > data_len as u64 {
        return Err(FrameCheckError::Short {
            format: *format,
            needed,
            min_stride,
            got: data_len,
        });
    }
    Ok(())
}

/// A name taken from a file (a stream, a view) as a safe file name: ASCII letters, digits,
/// `-`, `_` and `.` kept, anything else (path separators, `..`, control characters)
/// replaced by `_`, no leading dot, at most 64 bytes. A name that had to change gets a
/// short hash of the original appended, so two different names never map to the same file.
///
/// ```
/// use fovea::record::safe_file_name;
/// assert_eq!(safe_file_name("cam0"), "cam0");
/// assert!(!safe_file_name("../../escape").contains('/'));
/// assert_ne!(safe_file_name("a/b"), safe_file_name("a_b"));
/// ```
pub fn safe_file_name(name: &str) -> String {
    let mut out: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    while out.starts_with('.') {
        out.replace_range(..1, "_");
    }
    out.truncate(64);
    if out != name || out.is_empty() {
        // FNV-1a of the original: stable across runs and platforms.
        let hash = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        });
        out.push_str(&format!("-{:08x}", hash as u32));
    }
    out
}

/// Refuse to record onto `input` (the file a replay reads): `out` is rejected if it is the
/// same file, by path after canonicalising or by device and inode (a symlink or a hard
/// link to it). A missing `out` is never the input.
pub fn ensure_not_input(out: &Path, input: &Path) -> Result<(), RecordError> {
    use std::os::unix::fs::MetadataExt;
    let same_inode = match (std::fs::metadata(out), std::fs::metadata(input)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    };
    let canonical = |p: &Path| {
        // The output may not exist yet: canonicalise its directory.
        std::fs::canonicalize(p).ok().or_else(|| {
            let dir = match p.parent() {
                Some(d) if !d.as_os_str().is_empty() => d,
                _ => Path::new("."),
            };
            Some(std::fs::canonicalize(dir).ok()?.join(p.file_name()?))
        })
    };
    let same_path = matches!((canonical(out), canonical(input)), (Some(a), Some(b)) if a == b);
    if same_inode || same_path {
        return Err(RecordError::OwnInput {
            out: out.to_path_buf(),
            input: input.to_path_buf(),
        });
    }
    Ok(())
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

/// Why a [`record_from`] run ended.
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
    /// Writing the recording failed (e.g. the disk is full): the message.
    WriteFailed(String),
}

/// Whether the recording holds everything the run wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RecordStatus {
    /// Finished cleanly: every frame written is in the file, with summary and footer.
    Complete,
    /// Writing failed: the file was finished as far as possible and holds
    /// `readable_frames` frames (counted by reading it back).
    Partial {
        /// What failed (with the OS error).
        error: String,
        /// Frames a reader gets from the file.
        readable_frames: u64,
    },
}

/// What a [`record_from`] run did.
#[derive(Debug, Clone, Serialize)]
pub struct RecordRun {
    /// Frames handed to the writer.
    pub frames: u64,
    /// The source's counters at the end.
    pub source: SourceStats,
    /// Why it ended.
    pub end: RunEnd,
    /// Whether the file holds them all.
    pub status: RecordStatus,
    /// File size, bytes.
    pub file_bytes: u64,
}

/// What a [`FrameFeed`] returned.
#[derive(Debug)]
pub enum Fed {
    /// A frame.
    Frame(Frame),
    /// Nothing within the timeout; call again.
    Timeout,
    /// No more frames.
    End,
    /// The feed failed for good: why.
    Failed(String),
}

/// What [`record_from`] records: a stream and its frames. Every `source::FrameSource` is a
/// feed (the impl lives in `source`, so `record` needs nothing from it).
pub trait FrameFeed {
    /// The stream the frames belong to. (The names differ from `FrameSource`'s, so a
    /// caller with both traits in scope calls either without ambiguity.)
    fn feed_stream(&self) -> &StreamInfo;
    /// The next frame, waiting at most `timeout`.
    fn next_fed(&mut self, pool: &FramePool, timeout: Duration) -> Fed;
    /// Counters so far.
    fn feed_stats(&self) -> SourceStats;
}

/// Record frames from `feed` into a new MCAP file at `path` until `limit`, the end of the
/// feed, a feed failure, or `stop` is raised. The file is finished in every case; a failed
/// write ends the run with [`RunEnd::WriteFailed`] and [`RecordStatus::Partial`] (an `Err`
/// only when the file could not be started). `progress(frames, seconds)` is called after
/// every frame. Timeouts are waited out (checking `stop` every 100 ms).
pub fn record_from(
    feed: &mut dyn FrameFeed,
    path: &Path,
    options: RecorderOptions,
    limit: Limit,
    stop: &std::sync::atomic::AtomicBool,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<RecordRun, RecordError> {
    use std::sync::atomic::Ordering;
    let mut recorder = Recorder::create(path, options)?;
    let id = recorder.add_stream(feed.feed_stream())?;
    // In flight at once: the frame being written; two buffers are plenty.
    let pool = FramePool::new(2);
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
        match feed.next_fed(&pool, Duration::from_millis(100)) {
            Fed::Frame(frame) => {
                let t0 = *first_ts.get_or_insert(frame.timestamp_ns);
                let secs = frame.timestamp_ns.saturating_sub(t0) as f64 * 1e-9;
                if let Limit::Seconds(s) = limit {
                    if secs >= s {
                        break RunEnd::Limit;
                    }
                }
                if let Err(e) = recorder.write_frame(id, &frame) {
                    break RunEnd::WriteFailed(Chain(&e).to_string());
                }
                frames += 1;
                progress(frames, secs);
            }
            Fed::Timeout => continue,
            Fed::End => break RunEnd::EndOfStream,
            Fed::Failed(e) => break RunEnd::SourceFailed(e),
        }
    };
    let source = feed.feed_stats();
    let finished = recorder.finish();
    let failure = match (&end, &finished) {
        (RunEnd::WriteFailed(e), _) => Some(e.clone()),
        (_, Err(e)) => Some(Chain(e).to_string()),
        _ => None,
    };
    let file_bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let status = match failure {
        None => RecordStatus::Complete,
        Some(error) => RecordStatus::Partial {
            error,
            readable_frames: scan(path, |_| {})
                .map(|s| s.streams.iter().map(|s| s.frames).sum())
                .unwrap_or(0),
        },
    };
    let end = match (end, finished) {
        (RunEnd::WriteFailed(e), _) => RunEnd::WriteFailed(e),
        (_, Err(e)) => RunEnd::WriteFailed(Chain(&e).to_string()),
        (end, Ok(_)) => end,
    };
    Ok(RecordRun {
        frames,
        source,
        end,
        status,
        file_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn safe_file_names_stay_in_their_directory() {
        for name in [
            "../../escape",
            "/tmp/x",
            "..",
            ".",
            "",
            "a\0b",
            "a/../../b",
            "é",
        ] {
            let s = safe_file_name(name);
            assert!(!s.is_empty() && !s.starts_with('.'), "{name:?} -> {s:?}");
            assert!(s
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)));
            let p = Path::new("/out").join(&s);
            assert_eq!(p.parent(), Some(Path::new("/out")), "{name:?} -> {s:?}");
        }
        assert_eq!(safe_file_name("cam0.left_1"), "cam0.left_1");
        assert_ne!(safe_file_name("a/b"), safe_file_name("a_b"));
        assert!(safe_file_name(&"x".repeat(500)).len() <= 64 + 9);
    }

    #[test]
    fn frame_headers_are_checked_against_their_data() {
        let f = FrameFormat::packed(crate::frame::FourCc::GREY, 1 << 31, 1);
        assert!(matches!(
            check_frame(&f, 10),
            Err(FrameCheckError::Size { .. })
        ));
        let f = FrameFormat::packed(crate::frame::FourCc::YUYV, 40000, 40000);
        assert!(check_frame(&f, 100).is_err());
        let f = FrameFormat::packed(crate::frame::FourCc::YUYV, 4, 2);
        assert!(check_frame(&f, 16).is_ok());
        assert!(matches!(
            check_frame(&f, 15),
            Err(FrameCheckError::Short { .. })
        ));
        let f = FrameFormat { stride: 7, ..f };
        assert!(check_frame(&f, 100).is_err());
    }
}
