//! [`PatternSource`]: a synthetic camera that renders [`test_pattern`] frames in any
//! supported format, with deterministic timestamps and optional dropped frames. It drives
//! the recorder's tests; the sample recordings in `recordings/` are rendered WAF-lens
//! scenes from the simulator (`sim:SCENE.ron`) instead.
//!
//! Spec syntax: `pattern:FOURCC:WIDTHxHEIGHT@FPS[:drop=N]` — e.g. `pattern:YUYV:320x240@30`;
//! `drop=N` leaves a one-frame gap in the sequence after every N frames.

use super::{FrameInterval, FrameSource, SourceError, SourceStats, StreamInfo};
use crate::frame::encode::{encode_rgb8, test_pattern};
use crate::frame::{FourCc, Frame, FrameFormat, FramePool, SequenceTracker};
use std::time::Duration;

/// 2026-01-01T00:00:00Z: the arrival clock of synthetic frames starts here, so recordings
/// made from a pattern are byte-for-byte reproducible.
pub const PATTERN_EPOCH_UNIX_NS: u64 = 1_767_225_600_000_000_000;

/// What to synthesise.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PatternSpec {
    /// Pixel format.
    pub fourcc: FourCc,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Frames per second (timestamps only: frames come as fast as asked for).
    pub fps: u32,
    /// Skip one sequence number after every `drop_every` frames.
    pub drop_every: Option<u64>,
}

impl std::str::FromStr for PatternSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<PatternSpec, String> {
        let bad = |why: &str| format!("pattern '{s}': {why} (expected FOURCC:WxH@FPS[:drop=N])");
        let mut parts = s.split(':');
        let fourcc = parts
            .next()
            .and_then(FourCc::parse)
            .filter(|f| f.pixel_format().is_some())
            .ok_or_else(|| bad("unknown pixel format"))?;
        let geometry = parts.next().ok_or_else(|| bad("no size"))?;
        let (size, fps) = geometry.split_once('@').ok_or_else(|| bad("no @FPS"))?;
        let (w, h) = size.split_once('x').ok_or_else(|| bad("size is not WxH"))?;
        let num = |v: &str| v.parse::<u32>().ok().filter(|&n| n > 0);
        let (width, height) = (
            num(w).ok_or_else(|| bad("bad width"))?,
            num(h).ok_or_else(|| bad("bad height"))?,
        );
        if width > 8192 || height > 8192 {
            return Err(bad("at most 8192x8192"));
        }
        let mut spec = PatternSpec {
            fourcc,
            width,
            height,
            fps: num(fps).ok_or_else(|| bad("bad fps"))?,
            drop_every: None,
        };
        for opt in parts {
            match opt.split_once('=') {
                Some(("drop", n)) => {
                    spec.drop_every = Some(
                        n.parse::<u64>()
                            .ok()
                            .filter(|&n| n > 0)
                            .ok_or_else(|| bad("bad drop=N"))?,
                    )
                }
                _ => return Err(bad(&format!("unknown option '{opt}'"))),
            }
        }
        Ok(spec)
    }
}

impl std::fmt::Display for PatternSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}x{}@{}",
            self.fourcc.to_string().trim_end(),
            self.width,
            self.height,
            self.fps
        )?;
        if let Some(n) = self.drop_every {
            write!(f, ":drop={n}")?;
        }
        Ok(())
    }
}

/// A synthetic camera.
#[derive(Debug)]
pub struct PatternSource {
    spec: PatternSpec,
    info: StreamInfo,
    index: u64,
    sequence: u64,
    stats: SourceStats,
    seq: SequenceTracker,
}

impl PatternSource {
    /// A source for `spec`; fails if the format cannot be made at that size.
    pub fn new(spec: PatternSpec) -> Result<PatternSource, SourceError> {
        // Render one frame now so a bad size is an error here, not at the first frame.
        let rgb = test_pattern(spec.width, spec.height, 0);
        let (format, _) = encode_rgb8(&rgb, spec.width, spec.height, spec.fourcc)
            .map_err(|e| SourceError::Unsupported(format!("pattern:{spec}: {e}")))?;
        let mut info = StreamInfo::new("cam0", format);
        info.interval = Some(FrameInterval::from_fps(spec.fps));
        info.device = format!("pattern:{spec}");
        info.driver = "fovea-pattern".into();
        info.card = "fovea test pattern".into();
        Ok(PatternSource {
            spec,
            info,
            index: 0,
            sequence: 0,
            stats: SourceStats::default(),
            seq: SequenceTracker::new(),
        })
    }

    /// The format frames come in.
    pub fn format(&self) -> FrameFormat {
        self.info.format
    }
}

impl FrameSource for PatternSource {
    fn stream(&self) -> &StreamInfo {
        &self.info
    }

    fn start(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn next_frame(&mut self, pool: &FramePool, _timeout: Duration) -> Result<Frame, SourceError> {
        let s = &self.spec;
        let rgb = test_pattern(s.width, s.height, self.index);
        let (format, bytes) = encode_rgb8(&rgb, s.width, s.height, s.fourcc)
            .map_err(|e| SourceError::Unsupported(format!("pattern:{s}: {e}")))?;
        let interval_ns = 1_000_000_000 / u64::from(s.fps.max(1));
        // Driver-style clock: starts at one second of "uptime".
        let timestamp_ns = 1_000_000_000 + self.sequence * interval_ns;
        let frame = Frame {
            sequence: self.sequence,
            timestamp_ns,
            arrival_unix_ns: PATTERN_EPOCH_UNIX_NS + timestamp_ns,
            format,
            data: pool.copy_from(&bytes),
        };
        self.index += 1;
        self.sequence += 1;
        if let Some(n) = s.drop_every {
            if self.index.is_multiple_of(n) {
                self.sequence += 1;
            }
        }
        self.seq.observe_u64(frame.sequence);
        self.stats.frames += 1;
        self.stats.dropped = self.seq.dropped();
        Ok(frame)
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}
