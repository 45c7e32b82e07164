//! Rolling recording: raw frames into a directory of MCAP segments, each closed by size or
//! duration, the oldest deleted past a byte budget, and a full disk survived.
//!
//! A [`RollingRecorder`] writes every frame it is given into the current segment, a
//! [`Recorder`] of its own: `DIR/PREFIX-YYYYMMDDTHHMMSSZ-NNNN.mcap` (UTC wall-clock time
//! when the segment was opened; names sort in time order, and the budget deletes in name
//! order, so a clock set late — a robot without a real-time clock booting in 1970 — makes
//! the files of before the clock was set the first to go). A segment is closed, finished and renamed into
//! place once its file reaches [`RollingConfig::segment_mb`] or it spans
//! [`RollingConfig::segment_s`] of frame time; then the oldest files of the prefix
//! (finished segments, and `.part` files a crash left behind) are deleted until what is
//! left fits [`RollingConfig::budget_mb`].
//!
//! # A full disk
//! A write that fails (ENOSPC, a quota, any I/O error) stops the recording: the segment is
//! finished as far as the disk lets it (every chunk flushed before stays readable; the
//! [`Recorder`] flushes once a second), a segment left with no readable frame is deleted,
//! and [`RollingRecorder::write`] returns the stop once, as a [`RollingEvent::Stopped`],
//! for the caller to log and show. Later frames are dropped (counted in
//! [`RollingState::frames_skipped`]) and never block; every [`RollingConfig::retry_s`] the
//! recorder looks at the free space (`statvfs`) and starts a new segment when at least
//! [`RollingConfig::resume_free_mb`] is free ([`RollingEvent::Resumed`]). The frames keep
//! flowing to everything else: this type only ever loses its own frames.
//!
//! # What it may not touch
//! Files of its own prefix in its own directory, nothing else: it deletes only names that
//! [`RollingRecorder::segment_files`] lists. No threads (the daemon runs it on a pipeline
//! sink's thread).

use super::{scan, JsonChannelId, RecordError, Recorder, RecorderOptions, StreamId};
use crate::frame::{Frame, StreamInfo};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Bytes in a megabyte of the config (MiB).
const MB: u64 = 1 << 20;

/// Rolling recording settings (RON, in the daemon's camera config as `record: Some((...))`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RollingConfig {
    /// Directory of the segments (created when missing). Relative paths resolve against
    /// the config file's directory.
    pub dir: PathBuf,
    /// Close a segment once its file holds this many MiB (≥ 1).
    #[serde(default = "default_segment_mb")]
    pub segment_mb: u64,
    /// Close a segment once it spans this many seconds of frame time (≥ 1).
    #[serde(default = "default_segment_s")]
    pub segment_s: u64,
    /// Delete the oldest segments while all of them together hold more than this many MiB
    /// (≥ 2 × `segment_mb`: the segment being written plus one closed).
    #[serde(default = "default_budget_mb")]
    pub budget_mb: u64,
    /// After a write failed, resume once the file system has this many MiB free; default
    /// `segment_mb`.
    #[serde(default)]
    pub resume_free_mb: Option<u64>,
    /// After a write failed, look at the free space this often, seconds (> 0).
    #[serde(default = "default_retry_s")]
    pub retry_s: f64,
}

fn default_segment_mb() -> u64 {
    256
}
fn default_segment_s() -> u64 {
    300
}
fn default_budget_mb() -> u64 {
    4096
}
fn default_retry_s() -> f64 {
    5.0
}

impl RollingConfig {
    /// A config with the defaults for everything but the directory.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        RollingConfig {
            dir: dir.into(),
            segment_mb: default_segment_mb(),
            segment_s: default_segment_s(),
            budget_mb: default_budget_mb(),
            resume_free_mb: None,
            retry_s: default_retry_s(),
        }
    }

    /// Every field within its documented range; `Err((field, what is expected))`.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if self.segment_mb < 1 {
            return Err(("segment_mb", "at least 1 (MiB)".into()));
        }
        if self.segment_s < 1 {
            return Err(("segment_s", "at least 1 (second)".into()));
        }
        if self.budget_mb < 2 * self.segment_mb {
            return Err((
                "budget_mb",
                format!(
                    "at least 2 × segment_mb = {} (the segment being written plus one closed)",
                    2 * self.segment_mb
                ),
            ));
        }
        if !(self.retry_s.is_finite() && self.retry_s > 0.0 && self.retry_s <= 3600.0) {
            return Err(("retry_s", "a number of seconds in (0, 3600]".into()));
        }
        if self.dir.as_os_str().is_empty() {
            return Err(("dir", "a directory".into()));
        }
        Ok(())
    }

    fn resume_free_bytes(&self) -> u64 {
        self.resume_free_mb
            .unwrap_or(self.segment_mb)
            .saturating_mul(MB)
    }
}

/// What the recorder is doing, for status lines.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct RollingState {
    /// The segment being written (its final name), if recording.
    pub current: Option<PathBuf>,
    /// Segments closed in this run.
    pub segments_closed: u64,
    /// Segments deleted for the byte budget in this run.
    pub segments_deleted: u64,
    /// Frames written in this run.
    pub frames_written: u64,
    /// Frames not recorded because recording was stopped.
    pub frames_skipped: u64,
    /// Attention messages written in this run (each segment holds those of its frames).
    pub attention_written: u64,
    /// Bytes the prefix's files held at the last look (closed segments + current).
    pub bytes_on_disk: u64,
    /// Why recording is stopped (every cause once), while it is.
    pub stopped: Option<String>,
}

/// A change worth a log line and a status update, from [`RollingRecorder::write`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RollingEvent {
    /// Recording stopped after a write failed; frames are dropped until space returns.
    Stopped {
        /// Why, every cause once.
        reason: String,
        /// Whether the file system is full (ENOSPC, EDQUOT, EFBIG).
        disk_full: bool,
    },
    /// Recording resumed into a new segment.
    Resumed {
        /// The new segment.
        segment: PathBuf,
    },
    /// A segment was closed (finished and renamed into place).
    Closed {
        /// The segment.
        segment: PathBuf,
        /// Frames it holds.
        frames: u64,
    },
}

struct Segment {
    recorder: Recorder,
    stream: StreamId,
    path: PathBuf,
    first_ns: u64,
    frames: u64,
    /// Its attention channel, opened at its first attention message.
    attention: Option<JsonChannelId>,
    /// When its size was last looked at.
    sized_at: Instant,
    bytes: u64,
}

/// Writes raw frames into rolling MCAP segments (see the module docs).
pub struct RollingRecorder {
    config: RollingConfig,
    prefix: String,
    options: RecorderOptions,
    stream: Option<StreamInfo>,
    segment: Option<Segment>,
    counter: u32,
    /// When a stopped recorder last looked at the free space.
    stopped_at: Option<Instant>,
    state: RollingState,
}

impl std::fmt::Debug for RollingRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RollingRecorder")
            .field("dir", &self.config.dir)
            .field("prefix", &self.prefix)
            .field("state", &self.state)
            .finish()
    }
}

/// Whether an error (or any of its causes) is a full file system.
pub fn is_disk_full(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut cause = Some(e);
    while let Some(c) = cause {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            if matches!(
                io.raw_os_error(),
                Some(libc::ENOSPC) | Some(libc::EDQUOT) | Some(libc::EFBIG)
            ) || io.kind() == std::io::ErrorKind::StorageFull
            {
                return true;
            }
        }
        cause = c.source();
    }
    false
}

/// Free bytes for an unprivileged writer on the file system holding `dir`.
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    // SAFETY: statvfs fills the zeroed struct; the path is a valid C string.
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::statvfs(c.as_ptr(), &mut s) };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((s.f_bavail as u64).saturating_mul(s.f_frsize as u64))
}

/// `YYYYMMDDTHHMMSSZ` for a Unix time in seconds (proleptic Gregorian, UTC).
pub fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

impl RollingRecorder {
    /// A recorder of segments named `PREFIX-…` in `config.dir` (created if missing).
    /// `prefix` must be a plain file name (the camera's name).
    pub fn new(config: RollingConfig, prefix: &str) -> Result<RollingRecorder, RecordError> {
        if let Err((field, expected)) = config.check() {
            return Err(RecordError::Usage {
                path: config.dir.clone(),
                reason: format!("rolling recording: {field} must be {expected}"),
            });
        }
        if prefix.is_empty() || prefix.contains('/') || prefix.starts_with('.') {
            return Err(RecordError::Usage {
                path: config.dir.clone(),
                reason: format!("rolling recording: prefix {prefix:?} is not a plain file name"),
            });
        }
        std::fs::create_dir_all(&config.dir).map_err(|source| RecordError::Io {
            path: config.dir.clone(),
            op: "create the recording directory",
            source,
        })?;
        // Chunks a quarter of a segment at most, so the file's size follows the frames.
        let options = RecorderOptions {
            chunk_size_bytes: (config.segment_mb * MB / 4).clamp(64 << 10, 4 << 20),
            ..RecorderOptions::default()
        };
        Ok(RollingRecorder {
            config,
            prefix: prefix.to_string(),
            options,
            stream: None,
            segment: None,
            counter: 0,
            stopped_at: None,
            state: RollingState::default(),
        })
    }

    /// The state, for status lines.
    pub fn state(&self) -> &RollingState {
        &self.state
    }

    /// The settings.
    pub fn config(&self) -> &RollingConfig {
        &self.config
    }

    /// Files of this recorder's prefix in its directory, oldest first: finished segments
    /// (`PREFIX-….mcap`) and what a killed recorder left (`PREFIX-….mcap.PID.part`).
    pub fn segment_files(&self) -> Vec<(PathBuf, u64)> {
        let Ok(entries) = std::fs::read_dir(&self.config.dir) else {
            return Vec::new();
        };
        let head = format!("{}-", self.prefix);
        let mut files: Vec<(PathBuf, u64)> = entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let ours = name.starts_with(&head)
                    && (name.ends_with(".mcap")
                        || name.contains(".mcap.") && name.ends_with(".part"));
                let meta = e.metadata().ok()?;
                (ours && meta.is_file()).then(|| (e.path(), meta.len()))
            })
            .collect();
        files.sort();
        files
    }

    /// The stream the frames belong to; a different one (after a reconnect with another
    /// format) closes the current segment, and the next frame starts a new one.
    pub fn set_stream(&mut self, stream: &StreamInfo) -> Vec<RollingEvent> {
        let mut events = Vec::new();
        if self.stream.as_ref() != Some(stream) {
            if let Some(e) = self.close() {
                events.push(e);
            }
            self.stream = Some(stream.clone());
        }
        events
    }

    /// Record one frame (of the stream given to [`set_stream`](Self::set_stream)). Never
    /// fails: a failure stops the recording and comes back as an event.
    pub fn write(&mut self, frame: &Frame) -> Vec<RollingEvent> {
        let mut events = Vec::new();
        let Some(stream) = &self.stream else {
            self.state.frames_skipped += 1;
            return events;
        };
        // A frame of another format (a camera reconnected with other settings, its status
        // not here yet): a new segment for the new stream, rather than a failed write.
        let (f, s) = (&frame.format, &stream.format);
        if (f.fourcc, f.width, f.height) != (s.fourcc, s.width, s.height) {
            let next = StreamInfo {
                format: frame.format,
                ..stream.clone()
            };
            events.extend(self.set_stream(&next));
        }
        if self.state.stopped.is_some() {
            match self.try_resume(frame) {
                Some(ev) => events.push(ev),
                None => {
                    self.state.frames_skipped += 1;
                    return events;
                }
            }
        }
        self.poll_size();
        if self.segment.as_ref().is_some_and(|s| self.full(s, frame)) {
            events.extend(self.close());
        }
        if self.segment.is_none() {
            if let Err(e) = self.open(frame) {
                events.push(self.stop(&e));
                self.state.frames_skipped += 1;
                return events;
            }
        }
        let Some(seg) = self.segment.as_mut() else {
            return events;
        };
        match seg.recorder.write_frame(seg.stream, frame) {
            Ok(()) => {
                seg.frames += 1;
                self.state.frames_written += 1;
            }
            Err(e) => {
                self.state.frames_skipped += 1;
                events.push(self.stop(&e));
            }
        }
        events
    }

    /// Record the attention stage's output for a frame (its JSON,
    /// [`super::ATTENTION_JSON_SCHEMA`]) on the current segment's channel `/{stream}/attention`
    /// (opened at the segment's first message, with the view's name in its metadata).
    /// Written only while a segment is open: a message before the first frame, or while
    /// recording is stopped, is left out. Never fails: a failure stops the recording like a
    /// frame's.
    pub fn write_attention(
        &mut self,
        view: &str,
        sequence: u64,
        arrival_unix_ns: u64,
        timestamp_ns: u64,
        json: &[u8],
    ) -> Vec<RollingEvent> {
        let (Some(stream), Some(seg)) = (self.stream.as_ref(), self.segment.as_mut()) else {
            return Vec::new();
        };
        let channel = match seg.attention {
            Some(c) => c,
            None => {
                let mut meta = std::collections::BTreeMap::new();
                meta.insert("fovea.stream".to_string(), stream.name.clone());
                meta.insert("fovea.view".to_string(), view.to_string());
                let topic = format!("/{}/attention", stream.name);
                match seg.recorder.add_json_channel(
                    &topic,
                    super::ATTENTION_SCHEMA,
                    super::ATTENTION_JSON_SCHEMA,
                    &meta,
                ) {
                    Ok(c) => {
                        seg.attention = Some(c);
                        c
                    }
                    Err(e) => return vec![self.stop(&e)],
                }
            }
        };
        match seg.recorder.write_json(
            channel,
            sequence as u32,
            arrival_unix_ns,
            timestamp_ns,
            json,
        ) {
            Ok(()) => {
                self.state.attention_written += 1;
                Vec::new()
            }
            Err(e) => vec![self.stop(&e)],
        }
    }

    /// Close the current segment (the end of the run). A failure is returned as a
    /// [`RollingEvent::Stopped`] (the segment keeps what was flushed before).
    pub fn finish(&mut self) -> Vec<RollingEvent> {
        self.close().into_iter().collect()
    }

    fn full(&self, seg: &Segment, frame: &Frame) -> bool {
        let span = frame.arrival_unix_ns.abs_diff(seg.first_ns);
        span >= self.config.segment_s.saturating_mul(1_000_000_000)
            || seg.bytes >= self.config.segment_mb.saturating_mul(MB)
    }

    fn open(&mut self, frame: &Frame) -> Result<(), RecordError> {
        let Some(stream) = self.stream.clone() else {
            return Err(RecordError::Usage {
                path: self.config.dir.clone(),
                reason: "rolling recording: no stream".into(),
            });
        };
        // The wall clock when the segment starts, not the frame's arrival stamp: a replay
        // carries the recording's own times, which repeat when it loops.
        let unix_s = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let stamp = utc_stamp(unix_s);
        // Never replace a file: a restart in the same second continues the numbering.
        let path = loop {
            self.counter = self.counter.wrapping_add(1);
            let p = self
                .config
                .dir
                .join(format!("{}-{stamp}-{:04}.mcap", self.prefix, self.counter));
            if !p.exists() {
                break p;
            }
        };
        self.budget();
        let mut recorder = Recorder::create(&path, self.options.clone())?;
        let id = recorder.add_stream(&stream)?;
        self.state.current = Some(path.clone());
        self.segment = Some(Segment {
            recorder,
            stream: id,
            path,
            first_ns: frame.arrival_unix_ns,
            frames: 0,
            attention: None,
            sized_at: Instant::now(),
            bytes: 0,
        });
        Ok(())
    }

    /// Finish the current segment; `Closed`, or `Stopped` when the disk refused.
    fn close(&mut self) -> Option<RollingEvent> {
        let seg = self.segment.take()?;
        self.state.current = None;
        let Segment {
            recorder,
            path,
            frames,
            ..
        } = seg;
        match recorder.finish() {
            Ok(_) => {
                self.state.segments_closed += 1;
                self.budget();
                Some(RollingEvent::Closed {
                    segment: path,
                    frames,
                })
            }
            Err(e) => {
                let event = self.stop(&e);
                Some(event)
            }
        }
    }

    /// Stop after `e`: finish the segment as far as possible, delete it if it holds no
    /// readable frame, and remember why.
    fn stop(&mut self, e: &RecordError) -> RollingEvent {
        let reason = crate::error::Chain(e).to_string();
        let disk_full = is_disk_full(e);
        if let Some(seg) = self.segment.take() {
            let path = seg.path.clone();
            // The same cause again, most likely; the first report is the one that counts.
            if let Err(again) = seg.recorder.finish() {
                tracing::debug!("{}: also: {}", path.display(), crate::error::Chain(&again));
            }
            self.drop_if_unreadable(&path);
            self.state.segments_closed += 1;
        }
        self.state.current = None;
        self.state.stopped = Some(reason.clone());
        self.stopped_at = Some(Instant::now());
        self.budget();
        RollingEvent::Stopped { reason, disk_full }
    }

    fn drop_if_unreadable(&self, path: &Path) {
        let frames = scan(path, |_| {}).map_or(0, |s| s.streams.iter().map(|s| s.frames).sum());
        if frames == 0 {
            if let Err(e) = std::fs::remove_file(path) {
                if e.kind() != std::io::ErrorKind::NotFound {
                    tracing::warn!(
                        "{}: cannot delete the unreadable segment: {e}",
                        path.display()
                    );
                }
            }
        }
    }

    /// When stopped: every `retry_s`, resume if enough space is free.
    fn try_resume(&mut self, frame: &Frame) -> Option<RollingEvent> {
        let retry = Duration::from_secs_f64(self.config.retry_s);
        if self.stopped_at.is_some_and(|t| t.elapsed() < retry) {
            return None;
        }
        self.stopped_at = Some(Instant::now());
        self.budget();
        match free_bytes(&self.config.dir) {
            Ok(free) if free >= self.config.resume_free_bytes() => {}
            Ok(_) => return None,
            Err(e) => {
                tracing::debug!("{}: statvfs: {e}", self.config.dir.display());
                return None;
            }
        }
        let stopped = self.state.stopped.take();
        match self.open(frame) {
            Ok(()) => Some(RollingEvent::Resumed {
                segment: self.state.current.clone().unwrap_or_default(),
            }),
            Err(e) => {
                tracing::debug!("resume failed: {}", crate::error::Chain(&e));
                self.state.stopped = stopped;
                None
            }
        }
    }

    /// Delete the oldest files of the prefix until they fit the budget (the current
    /// segment counts, and is never deleted); refresh `bytes_on_disk`.
    fn budget(&mut self) {
        let current_part = self
            .segment
            .as_ref()
            .map(|s| s.recorder.file_being_written().to_path_buf());
        let files = self.segment_files();
        let budget = self.config.budget_mb.saturating_mul(MB);
        let mut total: u64 = files.iter().map(|(_, n)| n).sum();
        for (path, len) in &files {
            if total <= budget {
                break;
            }
            if Some(path) == current_part.as_ref() {
                continue;
            }
            match std::fs::remove_file(path) {
                Ok(()) => {
                    total -= len;
                    self.state.segments_deleted += 1;
                    tracing::info!("{}: deleted (recording budget)", path.display());
                }
                Err(e) => tracing::warn!("{}: cannot delete: {e}", path.display()),
            }
        }
        self.state.bytes_on_disk = total;
    }

    /// Look at the current segment's size (at most every 250 ms: a `stat`).
    pub fn poll_size(&mut self) {
        let Some(seg) = self.segment.as_mut() else {
            return;
        };
        if seg.sized_at.elapsed() < Duration::from_millis(250) && seg.bytes > 0 {
            return;
        }
        seg.sized_at = Instant::now();
        if let Ok(m) = std::fs::metadata(seg.recorder.file_being_written()) {
            seg.bytes = m.len();
        }
    }
}

impl Drop for RollingRecorder {
    fn drop(&mut self) {
        for e in self.finish() {
            if let RollingEvent::Stopped { reason, .. } = e {
                tracing::warn!("rolling recording: {reason}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::frame::FramePool;
    use crate::source::{open, FrameSource, OpenOptions, SourceSpec};

    /// `n` pattern frames, arrivals `step_ns` apart.
    fn frames(n: usize, step_ns: u64) -> (StreamInfo, Vec<Frame>) {
        let spec: SourceSpec = "pattern:GREY:64x48@30".parse().unwrap();
        let mut src = open(&spec, &OpenOptions::default()).unwrap();
        src.start().unwrap();
        let pool = FramePool::new(n + 2);
        let frames = (0..n)
            .map(|i| {
                let mut f = src.next_frame(&pool, Duration::from_secs(1)).unwrap();
                f.arrival_unix_ns = 1_000_000_000 + i as u64 * step_ns;
                f
            })
            .collect();
        (src.stream().clone(), frames)
    }

    fn readable(path: &Path) -> u64 {
        scan(path, |_| {})
            .unwrap()
            .streams
            .iter()
            .map(|s| s.frames)
            .sum()
    }

    #[test]
    fn segments_close_by_frame_time_and_every_one_is_readable() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = RollingConfig::new(dir.path());
        config.segment_s = 1;
        let mut rec = RollingRecorder::new(config, "cam").unwrap();
        let (stream, frames) = frames(35, 100_000_000);
        assert!(rec.set_stream(&stream).is_empty());
        let mut closed = Vec::new();
        for f in &frames {
            for e in rec.write(f) {
                match e {
                    RollingEvent::Closed { frames, .. } => closed.push(frames),
                    other => panic!("{other:?}"),
                }
            }
        }
        for e in rec.finish() {
            if let RollingEvent::Closed { frames, .. } = e {
                closed.push(frames);
            }
        }
        // 10 frames per second of frame time: 10, 10, 10, 5.
        assert_eq!(closed, [10, 10, 10, 5]);
        let files = rec.segment_files();
        assert_eq!(files.len(), 4, "{files:?}");
        let counts: Vec<u64> = files.iter().map(|(p, _)| readable(p)).collect();
        assert_eq!(counts, [10, 10, 10, 5]);
        assert_eq!(rec.state().frames_written, 35);
        // Named by the wall clock, not by the frames' arrival stamps (1970 here, and a
        // looping replay's repeat): the budget deletes in name order.
        let now = utc_stamp(
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap()
                .as_secs(),
        );
        for (p, _) in &files {
            let name = p.file_name().unwrap().to_string_lossy();
            assert_eq!(&name[4..8], &now[..4], "{name}");
        }
    }

    #[test]
    fn the_budget_deletes_the_oldest_files_of_the_prefix_only() {
        let dir = tempfile::tempdir().unwrap();
        let mb = vec![0u8; MB as usize];
        // Older segments (a part file a crash left among them), and a file not ours.
        for name in [
            "cam-20200101T000000Z-0001.mcap",
            "cam-20200101T000000Z-0002.mcap.77.part",
            "cam-20200101T000001Z-0003.mcap",
            "other-20190101T000000Z-0001.mcap",
        ] {
            std::fs::write(dir.path().join(name), &mb).unwrap();
        }
        let mut config = RollingConfig::new(dir.path());
        config.segment_mb = 1;
        config.budget_mb = 2;
        let mut rec = RollingRecorder::new(config, "cam").unwrap();
        let (stream, frames) = frames(3, 1_000_000);
        rec.set_stream(&stream);
        for f in &frames {
            assert!(rec.write(f).is_empty());
        }
        rec.finish();
        let mut left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name().into_string().unwrap())
            .filter(|n| !n.starts_with('.'))
            .collect();
        left.sort();
        // 3 MiB of ours at the start: the two oldest go, the newest old one and the new
        // segment stay; the other prefix's file is never touched.
        assert_eq!(left.len(), 3, "{left:?}");
        assert_eq!(left[0], "cam-20200101T000001Z-0003.mcap");
        assert!(
            left[1].starts_with("cam-") && left[1].ends_with("-0001.mcap"),
            "{left:?}"
        );
        assert_eq!(left[2], "other-20190101T000000Z-0001.mcap");
        assert_eq!(rec.state().segments_deleted, 2);
        assert_eq!(readable(&dir.path().join(&left[1])), 3);
    }

    #[test]
    fn a_frame_of_another_format_starts_a_new_segment() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = RollingRecorder::new(RollingConfig::new(dir.path()), "cam").unwrap();
        let (stream, first) = frames(3, 1_000_000);
        rec.set_stream(&stream);
        let spec: SourceSpec = "pattern:GREY:32x24@30".parse().unwrap();
        let mut src = open(&spec, &OpenOptions::default()).unwrap();
        src.start().unwrap();
        let pool = FramePool::new(4);
        let other = src.next_frame(&pool, Duration::from_secs(1)).unwrap();
        for f in &first {
            assert!(rec.write(f).is_empty());
        }
        let events = rec.write(&other);
        assert!(
            matches!(events.as_slice(), [RollingEvent::Closed { frames: 3, .. }]),
            "{events:?}"
        );
        rec.finish();
        assert_eq!(rec.state().stopped, None);
        let counts: Vec<u64> = rec
            .segment_files()
            .iter()
            .map(|(p, _)| readable(p))
            .collect();
        assert_eq!(counts, [3, 1]);
    }

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_781_513_445), "20260615T085045Z");
    }

    #[test]
    fn configs_out_of_range_name_their_field() {
        let mut c = RollingConfig::new("/tmp/x");
        assert!(c.check().is_ok());
        c.budget_mb = c.segment_mb;
        assert_eq!(c.check().unwrap_err().0, "budget_mb");
        c = RollingConfig::new("/tmp/x");
        c.retry_s = f64::NAN;
        assert_eq!(c.check().unwrap_err().0, "retry_s");
    }

    #[test]
    fn enospc_in_a_cause_is_disk_full() {
        let io = std::io::Error::from_raw_os_error(libc::ENOSPC);
        let e = RecordError::Io {
            path: "x".into(),
            op: "write",
            source: io,
        };
        assert!(is_disk_full(&e));
        let e = RecordError::Io {
            path: "x".into(),
            op: "write",
            source: std::io::Error::from_raw_os_error(libc::EACCES),
        };
        assert!(!is_disk_full(&e));
    }
}
