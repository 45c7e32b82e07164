//! [`ReplaySource`]: a recording as a [`FrameSource`], frames exactly as recorded (same
//! bytes, sequence numbers, driver timestamps, arrival times), paced in real time, at a
//! fixed rate, or as fast as possible, optionally looping.
//!
//! Paced, a frame is read (and decompressed) shortly before it is due — twice the last
//! read's time plus 1 ms ahead, but never earlier than half an interval after the last
//! delivery — and then held until it is due: as with a camera, whose frame is in memory
//! when the driver wakes the capture thread, the moment a frame is delivered costs the
//! capture thread no more than the hand-off, and the frame is still in the caches. (Read
//! right after the last delivery, the 1280×960 recording's decompression, ~1–2 ms, ran on
//! the core the pipeline's view worker needed for that frame: `fovea bench pipeline` saw
//! the worker start its first view 1.5 ms after the frame.)
//!
//! When looping, every pass after the first shifts sequence numbers and driver timestamps
//! forward by the length of the recording, so downstream sees one continuous stream rather
//! than time running backwards; the first pass is untouched.

use super::{FrameSource, SourceError, SourceStats, StreamInfo};
use crate::frame::{Frame, FramePool, SequenceTracker};
use crate::record::{ReadEnd, RecordError, RecordingReader};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The longest wait real-time pacing honours between two frames (see `ReplaySource::due`).
const MAX_PACING_GAP: Duration = Duration::from_secs(1);

/// How fast a replay delivers frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Pacing {
    /// As fast as the caller asks (tests, batch processing).
    #[default]
    AsFastAsPossible,
    /// At the recorded driver timestamps' spacing.
    RealTime,
    /// At this many frames per second.
    FixedRate(f64),
}

/// How to replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// Pacing.
    pub pacing: Pacing,
    /// Start again at the end.
    pub looping: bool,
    /// Stream to replay, by name; the first stream when `None`.
    pub stream: Option<String>,
}

/// A recording as a frame source.
#[derive(Debug)]
pub struct ReplaySource {
    path: PathBuf,
    reader: RecordingReader,
    stream_index: usize,
    info: StreamInfo,
    options: ReplayOptions,
    stats: SourceStats,
    seq: SequenceTracker,
    /// Pacing origin: the instant the first frame was due and its driver timestamp.
    origin: Option<(Instant, u64)>,
    delivered_in_pass: u64,
    /// A frame read but not yet due when the caller's timeout ran out.
    held: Option<(Frame, Instant)>,
    pass: Pass,
    /// A timestamp jump was logged (once per source).
    warned_jump: bool,
    /// When the last frame was due, and the interval before it (paced replays): when to
    /// read the next frame (module docs).
    last_due: Option<Instant>,
    last_interval: Option<Duration>,
    /// How long the last read took.
    read_cost: Duration,
}

#[derive(Debug, Default, Clone, Copy)]
struct Pass {
    seq_offset: u64,
    ts_offset: u64,
    first: Option<(u64, u64)>,
    last: Option<(u64, u64)>,
}

impl ReplaySource {
    /// Open a recording for replay.
    pub fn open(path: &Path, options: ReplayOptions) -> Result<ReplaySource, SourceError> {
        // Find the stream with a throw-away reader: read until it has been declared.
        let mut probe = RecordingReader::open(path)?;
        let pool = FramePool::new(2);
        let names = |r: &RecordingReader| {
            (0..r.stream_count())
                .filter_map(|i| r.stream_info(i).map(|(s, _)| s.name.clone()))
                .collect::<Vec<_>>()
        };
        let mut at_end = false;
        let stream_index = loop {
            let found = match &options.stream {
                None => (probe.stream_count() > 0).then_some(0),
                Some(want) => names(&probe).iter().position(|n| n == want),
            };
            if let Some(i) = found {
                break i;
            }
            if at_end {
                let have = names(&probe);
                return Err(SourceError::Unsupported(match &options.stream {
                    Some(want) => format!(
                        "{}: no stream '{want}' (streams: {})",
                        path.display(),
                        if have.is_empty() {
                            "none".into()
                        } else {
                            have.join(", ")
                        }
                    ),
                    None => format!("{}: no camera streams in this recording", path.display()),
                }));
            }
            at_end = probe.next_frame(&pool)?.is_none();
        };
        let info = probe
            .stream_info(stream_index)
            .map(|(s, _)| s.clone())
            .ok_or_else(|| {
                SourceError::Unsupported(format!("{}: stream vanished", path.display()))
            })?;
        drop(probe);
        let reader = RecordingReader::open(path)?;
        Ok(ReplaySource {
            path: path.to_path_buf(),
            reader,
            stream_index,
            info,
            options,
            stats: SourceStats::default(),
            seq: SequenceTracker::new(),
            origin: None,
            delivered_in_pass: 0,
            held: None,
            pass: Pass::default(),
            warned_jump: false,
            last_due: None,
            last_interval: None,
            read_cost: Duration::ZERO,
        })
    }

    /// How the underlying read ended (once it has).
    pub fn read_end(&self) -> Option<&ReadEnd> {
        self.reader.end()
    }

    fn name(&self) -> String {
        format!("replay:{}", self.path.display())
    }

    /// The next frame of our stream from the file, loop offsets applied; `None` at the end.
    fn read_next(&mut self, pool: &FramePool) -> Result<Option<Frame>, RecordError> {
        loop {
            match self.reader.next_frame(pool)? {
                Some(rec) if rec.stream == self.stream_index => {
                    let mut f = rec.frame;
                    self.pass.first.get_or_insert((f.sequence, f.timestamp_ns));
                    self.pass.last = Some((f.sequence, f.timestamp_ns));
                    f.sequence += self.pass.seq_offset;
                    f.timestamp_ns += self.pass.ts_offset;
                    return Ok(Some(f));
                }
                Some(_) => continue,
                None => {
                    if !self.options.looping || self.delivered_in_pass == 0 {
                        return Ok(None);
                    }
                    if let (Some((s0, t0)), Some((s1, t1))) = (self.pass.first, self.pass.last) {
                        let interval =
                            self.info.interval.and_then(|i| i.ns()).unwrap_or_else(|| {
                                let n = s1.saturating_sub(s0).max(1);
                                t1.saturating_sub(t0) / n
                            });
                        self.pass.seq_offset += s1.saturating_sub(s0) + 1;
                        self.pass.ts_offset += t1.saturating_sub(t0) + interval;
                    }
                    self.pass.first = None;
                    self.pass.last = None;
                    self.delivered_in_pass = 0;
                    self.reader.rewind()?;
                }
            }
        }
    }

    /// When `frame` is due. Real-time pacing follows the recorded timestamps, except across
    /// a jump: a frame due more than [`MAX_PACING_GAP`] (or 4 nominal frame intervals, if
    /// longer) after now, or stamped before the pacing origin — a recording spliced an hour
    /// apart, a publish time of 2⁶³ — restarts the pacing at that frame instead of
    /// stalling, logged the first time; so does falling that far behind (silently: a slow
    /// consumer), instead of bursting to catch up. No input makes the arithmetic overflow.
    fn due(&mut self, frame: &Frame) -> Option<Instant> {
        let now = Instant::now();
        match self.options.pacing {
            Pacing::AsFastAsPossible => None,
            Pacing::RealTime => {
                let cap = self
                    .info
                    .interval
                    .and_then(|i| i.ns())
                    .map_or(MAX_PACING_GAP, |ns| {
                        MAX_PACING_GAP.max(Duration::from_nanos(ns.saturating_mul(4)))
                    });
                let (t0, ts0) = *self.origin.get_or_insert((now, frame.timestamp_ns));
                let due = frame
                    .timestamp_ns
                    .checked_sub(ts0)
                    .and_then(|d| t0.checked_add(Duration::from_nanos(d)));
                match due {
                    Some(due) if due <= now + cap => {
                        if now.saturating_duration_since(due) > cap {
                            // Far behind (a consumer slower than the recording): go on
                            // from here rather than burst to catch up.
                            self.origin = Some((now, frame.timestamp_ns));
                            return Some(now);
                        }
                        Some(due)
                    }
                    _ => {
                        if !self.warned_jump {
                            self.warned_jump = true;
                            tracing::warn!(
                                "{}: frame {}: its timestamp jumps by more than {:.1} s; \
                                 pacing restarts there instead of waiting (logged once)",
                                self.path.display(),
                                frame.sequence,
                                cap.as_secs_f64()
                            );
                        }
                        self.origin = Some((now, frame.timestamp_ns));
                        Some(now)
                    }
                }
            }
            Pacing::FixedRate(fps) => {
                let (t0, _) = *self.origin.get_or_insert((now, 0));
                let period = if fps > 0.0 { 1.0 / fps } else { 0.0 };
                let n = self.stats.frames as f64;
                // A rate so low that the time cannot be represented: no pacing, not a panic.
                Duration::try_from_secs_f64(period * n)
                    .ok()
                    .and_then(|d| t0.checked_add(d))
            }
        }
    }
}

impl FrameSource for ReplaySource {
    fn stream(&self) -> &StreamInfo {
        &self.info
    }

    fn start(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        // Pacing restarts from the next frame.
        self.origin = None;
        self.last_due = None;
        self.last_interval = None;
        Ok(())
    }

    fn next_frame(&mut self, pool: &FramePool, timeout: Duration) -> Result<Frame, SourceError> {
        let (frame, due) = match self.held.take() {
            Some(held) => (held.0, Some(held.1)),
            None => {
                // Paced: read shortly before the frame is due (module docs).
                let ahead = self.read_cost.saturating_mul(2) + Duration::from_millis(1);
                if let Some(read_at) =
                    self.last_due
                        .zip(self.last_interval)
                        .and_then(|(due, interval)| {
                            due.checked_add(interval.saturating_sub(ahead).max(interval / 2))
                        })
                {
                    let now = Instant::now();
                    if read_at > now {
                        let wait = read_at - now;
                        if wait > timeout {
                            std::thread::sleep(timeout);
                            self.stats.timeouts += 1;
                            return Err(SourceError::Timeout {
                                source_name: self.name(),
                                waited: timeout,
                            });
                        }
                        std::thread::sleep(wait);
                    }
                }
                let reading = Instant::now();
                let read = self.read_next(pool)?;
                self.read_cost = reading.elapsed();
                let Some(frame) = read else {
                    if let Some(end) = self.reader.end() {
                        if *end != ReadEnd::Complete {
                            tracing::warn!("{}: recording ends early: {end}", self.path.display());
                        }
                    }
                    return Err(SourceError::EndOfStream {
                        source_name: self.name(),
                    });
                };
                let due = self.due(&frame);
                (frame, due)
            }
        };
        if let Some(due) = due {
            let now = Instant::now();
            if due > now {
                let wait = due - now;
                if wait > timeout {
                    std::thread::sleep(timeout);
                    self.held = Some((frame, due));
                    self.stats.timeouts += 1;
                    return Err(SourceError::Timeout {
                        source_name: self.name(),
                        waited: timeout,
                    });
                }
                std::thread::sleep(wait);
            }
        }
        if let Some(due) = due {
            self.last_interval = self
                .last_due
                .map(|last| due.saturating_duration_since(last));
            self.last_due = Some(due);
        }
        self.seq.observe_u64(frame.sequence);
        self.stats.dropped = self.seq.dropped();
        self.stats.frames += 1;
        self.delivered_in_pass += 1;
        Ok(frame)
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}
