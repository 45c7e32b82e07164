//! What a stream is, as every layer above `frame` sees it: its name, negotiated format,
//! frame interval and origin ([`StreamInfo`]), and a source's counters ([`SourceStats`]).
//!
//! These live here, below both `source` (which produces streams) and `record` (which stores
//! and reads them back), so neither has to import the other for them. No I/O.

use super::FrameFormat;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Time between frames, seconds = `numerator / denominator` (V4L2 `v4l2_fract`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameInterval {
    /// Numerator.
    pub numerator: u32,
    /// Denominator.
    pub denominator: u32,
}

impl FrameInterval {
    /// `1 / fps`.
    pub fn from_fps(fps: u32) -> FrameInterval {
        FrameInterval {
            numerator: 1,
            denominator: fps,
        }
    }

    /// Frames per second (0 for a degenerate interval).
    pub fn fps(&self) -> f64 {
        if self.numerator == 0 {
            0.0
        } else {
            f64::from(self.denominator) / f64::from(self.numerator)
        }
    }

    /// Interval in ns (`None` for a zero denominator).
    pub fn ns(&self) -> Option<u64> {
        if self.denominator == 0 {
            return None;
        }
        Some(u64::from(self.numerator) * 1_000_000_000 / u64::from(self.denominator))
    }

    /// Parse "1/30".
    pub fn parse(s: &str) -> Option<FrameInterval> {
        let (n, d) = s.split_once('/')?;
        Some(FrameInterval {
            numerator: n.trim().parse().ok()?,
            denominator: d.trim().parse().ok()?,
        })
    }
}

impl fmt::Display for FrameInterval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.numerator, self.denominator)
    }
}

/// A stream as it is actually delivered: negotiated format, rate and where it comes from.
/// Recordings store it as channel metadata, so a replay reports the same.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamInfo {
    /// Stream name (topic stem in recordings), e.g. `cam0`.
    pub name: String,
    /// Negotiated format.
    pub format: FrameFormat,
    /// Negotiated frame interval, if the driver reports one.
    pub interval: Option<FrameInterval>,
    /// Device path (`/dev/video0`) of the camera the frames came from.
    pub device: String,
    /// Driver name (V4L2 `driver`), or "" if unknown.
    pub driver: String,
    /// Device name (V4L2 `card`), or "".
    pub card: String,
    /// Bus (V4L2 `bus_info`), or "".
    pub bus: String,
    /// Calibration file this stream is to be remapped with, if known.
    pub calibration: Option<String>,
}

impl StreamInfo {
    /// A stream described by its format alone.
    pub fn new(name: &str, format: FrameFormat) -> StreamInfo {
        StreamInfo {
            name: name.to_string(),
            format,
            interval: None,
            device: String::new(),
            driver: String::new(),
            card: String::new(),
            bus: String::new(),
            calibration: None,
        }
    }
}

/// Counters a source keeps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SourceStats {
    /// Frames delivered.
    pub frames: u64,
    /// Frames missing from the driver's sequence numbers (dropped before fovea saw them).
    pub dropped: u64,
    /// Buffers the driver flagged as corrupt, skipped.
    pub corrupt: u64,
    /// Calls that timed out.
    pub timeouts: u64,
}
